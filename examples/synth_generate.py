"""Generate a small synthetic dataset and print what one demo holds.

Same code path as `ropetwin synth OUT --preset sample` but with only a few demos and
small images, so it runs in well under a minute.

    .venv/bin/python examples/synth_generate.py [--out /tmp/ropetwin_synth] [--demos 2]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_synth"))
    ap.add_argument("--demos", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from core.synth.generate import generate_dataset

    shutil.rmtree(args.out, ignore_errors=True)
    ds = generate_dataset(
        args.out,
        "sample",
        seed=args.seed,
        n_demos=args.demos,
        snapshot_size=(320, 240),
        wrist_size=(112, 112),
        on_demo=lambda r: print(
            f"  {r['demo_id']}: {r['kind']} on {r['rope_id']}, "
            f"{r['n_frames']} frames, {r['grasps']} grasps, "
            f"{r['seconds']:.1f} s"
        ),
    )
    demo = ds.demo(ds.demo_ids()[0])
    print(f"\n{demo.path}")
    for p in sorted(demo.path.rglob("*")):
        if p.is_file():
            print(f"  {p.relative_to(demo.path)}  ({p.stat().st_size // 1024} KiB)")
    print("true crossings:", demo.ground_truth("crossings"))
    print("grasp events:", demo.ground_truth("grasp_events"))
    print("teleop (30 Hz):", demo.poses().shape, " wrist left:", demo.wrist_frames("left").shape)


if __name__ == "__main__":
    main()
