"""Perceive a snapshot: render an overhand knot with core.synth (or pass a snapshot folder),
run perception, print the crossings and save a top-view plot of the particles.

    .venv/bin/python examples/perception_snapshot.py [SNAPSHOT_DIR] [--out perception.png]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("snapshot", nargs="?", type=Path, help="snapshot folder (default: render one)")
    ap.add_argument("--out", type=Path, default=Path("perception.png"))
    args = ap.parse_args()

    from core.perception import load_snapshot, perceive

    snap_dir = args.snapshot
    if snap_dir is None:
        from core.synth.knots import make_layout
        from core.synth.render import default_wrist_cameras, render_snapshot

        lay = make_layout("overhand", 0.8, 0.005, np.random.default_rng(0))
        snap_dir = Path(tempfile.mkdtemp()) / "snapshot"
        render_snapshot(
            snap_dir,
            lay.centerline,
            lay.radius,
            (0.8, 0.2, 0.2),
            default_wrist_cameras(4),
            rng=np.random.default_rng(0),
        )
        print(
            f"rendered an overhand knot into {snap_dir} (true crossings: "
            + ", ".join(f"over {c.s_over:.2f} / under {c.s_under:.2f}" for c in lay.crossings)
            + ")"
        )
    res = perceive(load_snapshot(snap_dir), n_particles=100)
    d = res.diagnostics
    print(
        f"{len(res.particles)} particles, rope {d.info['rope_length_m']:.3f} m, "
        f"{d.timings_ms['total']:.0f} ms"
    )
    for c in res.crossings:
        print(
            f"  crossing: over s={c.s_over:.2f}, under s={c.s_under:.2f}, "
            f"confidence {c.confidence:.2f}, at {np.round(c.position, 3)}"
        )
    for w in d.warnings:
        print("  warning:", w)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    pts = res.cloud.points
    ax.scatter(pts[:, 0], pts[:, 1], s=1, c=res.cloud.colours, alpha=0.3)
    p = res.particles
    sc = ax.scatter(p[:, 0], p[:, 1], c=np.arange(len(p)), cmap="viridis", s=12, zorder=3)
    ax.plot(p[:, 0], p[:, 1], "k-", lw=0.5)
    for c in res.crossings:
        ax.annotate(f"{c.s_over:.2f} over {c.s_under:.2f}", c.position[:2], fontsize=8)
    fig.colorbar(sc, label="particle index")
    ax.set_aspect("equal")
    ax.set_title("perceived rope (particles over the fused cloud)")
    fig.savefig(args.out, dpi=110)
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
