"""Synthetic teleoperation dataset generator (knots, renders, scripted operator).

Modules: `knots` (knot diagrams with over/under), `world_rope` (the world: Newton's VBD cable
at 4x the twin's segments with hidden parameters), `world` (settling layouts and executing the
teleoperation in it), `operator` (scripted bimanual teleoperator at 100 Hz), `render`
(ray-cast RGB-D with depth noise), `wrist` (wrist-camera streams and their calibration),
`generate` (presets, `generate_dataset`). Each synthetic demo is a normal demo of core.data
(with wrist/cameras.json and a later snapshot after each release, snapshots/<frame>/) plus
`ground_truth/`: `centerline.npy` (Nw,3) world rope at the snapshot, `particles100.npy`
(100,3) the same resampled to the twin's count, `crossings.json` (s_over, s_under, position,
gap), `world_particles.npy` (T,Nw,3) at 30 Hz, `grasp_events.json`, `layout.json`,
`operator.json` (the operator's plan), `world_rope.json` (the world rope's true parameters,
`WorldRopeParams`: the twin never sees them).
Nothing is imported here so `ropetwin --help` stays light.
"""
