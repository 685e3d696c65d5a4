"""Synthetic teleoperation dataset generator (knots, renders, scripted operator).

Modules: `knots` (knot diagrams with over/under), `world` (settling and executing on the
150-particle world rope), `operator` (scripted bimanual teleoperator at 100 Hz), `render`
(ray-cast RGB-D with depth noise), `wrist` (wrist-camera streams), `generate` (presets,
`generate_dataset`). Each synthetic demo is a normal demo of core.data plus `ground_truth/`:
`centerline.npy` (Nw,3) world rope at the snapshot, `particles100.npy` (100,3) the same
resampled to the twin's count, `crossings.json` (s_over, s_under, position, gap),
`world_particles.npy` (T,Nw,3) at 30 Hz, `grasp_events.json`, `layout.json`, `operator.json`
(the operator's plan), `world_rope.json` (RopeParams of the world rope).
Nothing is imported here so `ropetwin --help` stays light.
"""
