"""How much rope do the world's two grips let through when they pull a lying rope apart?

Both grips take the rope lying on the table (straight, or in an S of `--amplitude`) at 30 % and
70 % of its length, lift it 3 cm and pull it apart along their line to `--chord` in 1.5 s, then
hold it 0.5 s. A grip that slides only as the rope goes taut leaves the rope between the two
grippers about as long as they are apart; one that slides on VBD's iteration-limited stretch
(`core.synth.world_rope.SPAN_SLIP_STRETCH`) lets centimetres more through. Prints the slack
(rest length of rope between the grippers minus their distance) per threshold and layout.

    python benchmarks/world_slip_bench.py --span-stretch 0.005 0.05
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pull_apart_slack(amplitude: float = 0.0, chord: float = 0.5, frames: int = 45) -> dict:
    """Slack [m] left between the world's grippers after pulling rope_a apart (module doc)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.geometry import resample_to_rest
    from core.sim.scenes import pose16
    from core.synth.world import world_params
    from core.synth.world_rope import WorldRope

    rope = ROPE_PRESETS["rope_a"]
    x = np.linspace(-0.3, 0.3, 400)
    y = amplitude * np.sin(2 * np.pi * x / 0.3)
    pts = resample_to_rest(np.stack([x, y, np.full_like(x, rope.radius)], 1), 100, rope.length)
    sim = WorldRope(pts, world_params(rope))
    sim.settle(0.3)
    nodes = sim.nodes()
    n = len(nodes) - 1
    a, b = nodes[int(0.3 * n)].copy(), nodes[int(0.7 * n)].copy()
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    d = b - a
    d[2] = 0.0
    d /= np.linalg.norm(d)
    pull = 0.5 * (chord - np.linalg.norm(b - a))
    for t in range(1, frames + 16):
        s = pull * min(t, frames) / frames
        up = np.array([0.0, 0.0, 0.03 * min(1.0, 3 * t / frames)])
        pa, pb = a - s * d + up, b + s * d + up
        sim.step(pose16(pa, 0.0, pb, 0.0))
    nodes = sim.nodes()
    i, j = sorted(int(np.argmin(np.linalg.norm(nodes - p, axis=1))) for p in (pa, pb))
    return {
        "grasped": bool(sim.grasped().all()),
        "slack_m": float((j - i) * sim.seg - np.linalg.norm(pb - pa)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--span-stretch",
        type=float,
        nargs="+",
        default=[0.005, 0.05],
        help="values of SPAN_SLIP_STRETCH to compare (0.005: the rule before session 10)",
    )
    ap.add_argument(
        "--amplitude", type=float, nargs="+", default=[0.0, 0.05], help="S amplitudes [m]"
    )
    ap.add_argument("--chord", type=float, default=0.5, help="final gripper distance [m]")
    args = ap.parse_args()
    from core.synth import world_rope

    print("| SPAN_SLIP_STRETCH | layout | slack between the grippers, mm | s |\n|---|---|---|---|")
    for stretch in args.span_stretch:
        world_rope.SPAN_SLIP_STRETCH = stretch
        for amp in args.amplitude:
            t0 = time.perf_counter()
            r = pull_apart_slack(amp, args.chord)
            layout = "straight" if amp == 0 else f"S, {1e3 * amp:.0f} mm"
            held = "" if r["grasped"] else " (let go)"
            dt = time.perf_counter() - t0
            print(f"| {stretch} | {layout} | {1e3 * r['slack_m']:.1f}{held} | {dt:.0f} |")


if __name__ == "__main__":
    main()
