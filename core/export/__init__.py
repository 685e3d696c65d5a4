"""Dataset exports for training elsewhere: LeRobot v3.0, ACT HDF5, plain NPZ.

`core.export.exporter.export_dataset` selects demos, loads each episode (teleop, the latest
revision's playback particles, wrist video) and hands them to one writer module per format.
Exports live outside core.data because they read playbacks through core.sim (their owner).
"""
