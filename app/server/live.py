"""The live twin: the XPBD rope stepped in the server one frame at a time while a tab plays.

A tab in Live mode asks for frame t; the sim has stepped to some earlier frame and steps on
to t. Scrubbing backwards (or jumping far ahead) starts it again from the settled rope, since
a simulation only runs forwards.
"""

from __future__ import annotations

from typing import Any

import numpy as np

MAX_STEP_AHEAD = 30  # frames: a longer jump restarts from frame 0 instead of stepping on


class LiveSim:
    """A rope twin that follows a demo's gripper poses frame by frame (built on first use)."""

    def __init__(self, particles0: np.ndarray, poses: np.ndarray, params: Any) -> None:
        self.particles0 = np.asarray(particles0, dtype=np.float64)
        self.poses = np.asarray(poses)
        self.params = params
        self.sim: Any = None
        self.frame = -1  # the last frame stepped (-1: settled, no frame yet)

    def restart(self) -> None:
        """Build and settle the rope again (the next state is frame 0's)."""
        from core.sim.rope import RopeSim

        sim = RopeSim(self.particles0, self.params)
        sim.settle(0.5)
        self.sim, self.frame = sim, -1

    def state_at(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rope particles (N, 3), gripper poses (2, 7) and openness (2,) at frame t."""
        if self.sim is None or t < self.frame or t > self.frame + MAX_STEP_AHEAD:
            self.restart()
        for k in range(self.frame + 1, t + 1):
            self.sim.step(self.poses[k])
        self.frame = max(self.frame, t)
        gs = self.sim.gripper_state()
        return self.sim.particles(), gs.poses, gs.openness
