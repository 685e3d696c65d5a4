"""A tab's play actions: a playback thread that shows frame after frame at the demo rate
(times the speed), and stepping. Mixed into `Tab`."""

from __future__ import annotations

import threading
import time

import numpy as np

from core.data.conventions import FPS


class PlayingActions:
    """Play shows frames from a thread of its own; one path (`show_frame`) for every move."""

    def set_speed(self, speed: float) -> None:
        self.speed = float(speed)

    def set_playing(self, playing: bool) -> None:
        with self.lock:
            if playing and not self.playing:
                self.playing = True
                self._play_thread = threading.Thread(
                    target=self._play_loop, name="inspector-play", daemon=True
                )
                self._play_thread.start()
            elif not playing:
                self.playing = False

    def stop_playing(self) -> None:
        self.playing = False
        th = self._play_thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout=2.0)
        self._play_thread = None

    def _play_loop(self) -> None:
        next_time = time.perf_counter()
        while self.playing and not self.closed:
            t = self.frame + 1
            if t >= self.n_frames:
                t = 0
            self.guarded(self.show_frame, t)
            next_time += 1.0 / (FPS * max(self.speed, 0.05))
            delay = next_time - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_time = time.perf_counter()  # fell behind: do not try to catch up

    def step(self, delta: int) -> None:
        self.set_playing(False)
        self.show_frame(int(np.clip(self.frame + delta, 0, self.n_frames - 1)))
