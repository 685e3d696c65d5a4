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
    plot = args.out / "demo_overview.png"
    overview(demo, plot)
    print(f"overview plot: {plot}")


def overview(demo, path: Path) -> None:
    """Top view of the world rope at four times, the gripper paths, the grasps; wrist frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    world = demo.ground_truth("world_particles")
    poses = demo.poses()
    events = demo.ground_truth("grasp_events")
    fig, (ax, axl, axr) = plt.subplots(1, 3, figsize=(15, 5))
    for f, c in zip(np.linspace(0, len(world) - 1, 4).astype(int), "kbgr", strict=True):
        ax.plot(world[f, :, 0], world[f, :, 1], c, lw=1.5, label=f"frame {f}")
    ax.plot(poses[:, 0], poses[:, 1], "m:", label="left gripper")
    ax.plot(poses[:, 8], poses[:, 9], "c:", label="right gripper")
    for c in demo.ground_truth("crossings"):
        ax.plot(*c["position"][:2], "kx")
    for e in events:
        if e["type"] == "grasp":
            k = 0 if e["arm"] == "left" else 8
            ax.plot(*poses[e["frame"], k : k + 2], "o", mfc="none", mec="k")
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    ax.set_title(f"{demo.id}: {demo.meta.extra['knot']} on {demo.meta.rope_id}")
    mid = len(world) // 2
    axl.imshow(demo.wrist_frames("left")[mid])
    axr.imshow(demo.wrist_frames("right")[mid])
    axl.set_title(f"left wrist, frame {mid}")
    axr.set_title(f"right wrist, frame {mid}")
    for a in (axl, axr):
        a.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    main()
