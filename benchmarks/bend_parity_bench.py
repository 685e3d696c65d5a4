"""Does each rope model realise the bending stiffness it is given? -> JSON + table.

The probe (core.sim.accuracy.cantilever): a straight rope grasped `--free` from one end and
lifted, so that end stands out as a heavy cantilever; the bending stiffness an inextensible
elastica needs for the tip's drop is the stiffness the model realises. Run on the twin
(RopeSim) and on the synthetic world's VBD cable (core.synth.world_rope, at the world's own
segment count) over a sweep of set stiffnesses; the rest of rope_a's parameters are kept.
A second probe needs no grip: an arc (r = 0.15 m) laid on a nearly frictionless table
(mu = 0.05) for 2 s; a rope with bending stiffness springs open (its end-to-end chord grows).
Why it matters: system identification (issue 13) compares fitted with the world's hidden
parameters, which only means something where each model does what its parameter says.

    taskset -c 0 python benchmarks/bend_parity_bench.py --json benchmarks/results/bend_parity.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe  # noqa: E402
from rope_model_bench import CableFace  # noqa: E402

from core.data.rope_params import ROPE_PRESETS  # noqa: E402
from core.sim import accuracy  # noqa: E402

WORLD_BENDING = {"world": "solver", "world_calibrated": "calibrated"}  # model name -> mode


def world(bending: str):
    """The synthetic world's cable at its own resolution (4 segments per 3 radii)."""
    return lambda points, params, **kw: CableFace(points, params, 4, bending, **kw)


def sweep(model: str, stiffnesses: list[float], free: float, rope: str) -> list[dict]:
    kw = {"make": world(WORLD_BENDING[model])} if model in WORLD_BENDING else {}
    rows = []
    for ei in stiffnesses:
        params = ROPE_PRESETS[rope].with_(bend_stiffness=ei)
        c0 = time.process_time()
        row = {"model": model, "set_bend": ei, **accuracy.cantilever(params, free=free, **kw)}
        row["cpu_s"] = round(time.process_time() - c0, 2)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def arc_opening(model: str, stiffnesses: list[float], rope: str) -> list[dict]:
    """End-to-end chord of the arc at 0 / 0.5 / 1 / 2 s on a table of friction 0.05."""
    from twin_hold_bench import arc

    from core.sim.playback import playback
    from core.synth.world_rope import world_params_equal, world_playback

    still = np.zeros((61, 16))
    still[:, :7] = [-0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    still[:, 8:15] = [0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    still[:, [7, 15]] = 1.0
    rows = []
    for ei in stiffnesses:
        params = ROPE_PRESETS[rope].with_(bend_stiffness=ei, friction=0.05)
        pts = arc(params)
        if model in WORLD_BENDING:
            wp = world_params_equal(params, bending=WORLD_BENDING[model])
            res = world_playback(pts, still, wp, settle_seconds=0.0)
        else:
            res = playback(pts, still, params, settle_seconds=0.0)
        chord = [float(np.linalg.norm(res.particles[t, -1] - res.particles[t, 0])) for t in ARC_T]
        row = {"model": model, "set_bend": ei, "arc_chord_m": [round(c, 4) for c in chord]}
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


ARC_T = (0, 15, 30, 60)  # frames at 30 Hz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--rope", default="rope_a", help="catalogue rope whose other parameters are used"
    )
    ap.add_argument("--free", type=float, default=0.15, help="grasp this far from the end [m]")
    ap.add_argument(
        "--stiffness",
        default="1e-5,1e-4,1e-3,1e-2",
        help="bending stiffnesses EI to set [N m^2], comma list",
    )
    ap.add_argument(
        "--models",
        default="twin,world,world_calibrated",
        help="comma list of: twin, world (the cable as Newton takes its parameters), "
        "world_calibrated (its joint stiffness scaled to bend as EI says)",
    )
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    eis = [float(v) for v in args.stiffness.split(",")]
    rows = [r for m in args.models.split(",") for r in sweep(m, eis, args.free, args.rope)]
    print("\n| model | set EI | free length | tip drop | realised EI (elastica) |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['model']} | {r['set_bend']:.0e} | {1000 * r['free']:.0f} mm | "
            f"{1000 * r['drop']:.1f} mm | {r['apparent_bend']:.2g} |"
        )
    arcs = [r for m in args.models.split(",") for r in arc_opening(m, eis, args.rope)]
    print("\n| model | set EI | arc chord at 0 / 0.5 / 1 / 2 s (friction 0.05) |\n|---|---|---|")
    for r in arcs:
        chord = " / ".join(f"{1000 * c:.0f}" for c in r["arc_chord_m"])
        print(f"| {r['model']} | {r['set_bend']:.0e} | {chord} mm |")
    if args.json:
        out = {
            "machine": describe(),
            "rope": args.rope,
            "free_m": args.free,
            "rows": rows,
            "arc_rows": arcs,
        }
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
