"""Does each rope model realise the bending stiffness it is given? -> JSON + table.

The probe (core.sim.accuracy.cantilever): a straight rope grasped `--free` from one end and
lifted, so that end stands out as a heavy cantilever; the bending stiffness an inextensible
elastica needs for the tip's drop is the stiffness the model realises. Run on the twin
(RopeSim) and on the synthetic world's VBD cable (core.synth.world_rope, at the world's own
segment count) over a sweep of set stiffnesses; the rest of rope_a's parameters are kept.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe  # noqa: E402
from rope_model_bench import CableFace  # noqa: E402

from core.data.rope_params import ROPE_PRESETS  # noqa: E402
from core.sim import accuracy  # noqa: E402


def world(points, params, **kw):
    """The synthetic world's cable at its own resolution (4 segments per 3 radii)."""
    return CableFace(points, params, factor=4, **kw)


def sweep(model: str, stiffnesses: list[float], free: float, rope: str) -> list[dict]:
    kw = {"make": world} if model == "world" else {}
    rows = []
    for ei in stiffnesses:
        params = ROPE_PRESETS[rope].with_(bend_stiffness=ei)
        c0 = time.process_time()
        row = {"model": model, "set_bend": ei, **accuracy.cantilever(params, free=free, **kw)}
        row["cpu_s"] = round(time.process_time() - c0, 2)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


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
    ap.add_argument("--models", default="twin,world", help="twin, world or both (comma list)")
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
    if args.json:
        out = {"machine": describe(), "rope": args.rope, "free_m": args.free, "rows": rows}
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
