"""Rope twin: Newton XPBD rope, kinematic grippers and trajectory playback."""
