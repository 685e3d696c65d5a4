"""Twin fidelity: how far the twin's rope drifts from what was observed during a demo.

Modules: `rope_distance` (particle distances with the direction handled, over/under
sequences), `wrist` (the twin projected into a calibrated wrist camera, the rope's pixels
segmented without weights, IoU and chamfer), `observations` (what a demo holds to check the
twin against: wrist streams, later snapshots as perceived, synthetic world truth), `drift`
(all measures per demo: derived/drift.json). Nothing is imported here, so the CLI stays light.
"""
