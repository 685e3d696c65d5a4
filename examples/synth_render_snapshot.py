"""Lay a knot on the table, settle it in the world sim, render a 4-view RGB-D snapshot.

Writes the snapshot folder (cameras.json, <cam>/rgb.png, depth.png, mask.png) and a contact
sheet (RGB, depth, mask per view) so you can look at what perception gets.

    .venv/bin/python examples/synth_render_snapshot.py [--kind overhand] [--rope rope_a]
        [--out /tmp/ropetwin_snapshot] [--no-settle]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--kind", default="overhand", help="overhand | loop | figure_eight | s_curve")
    ap.add_argument("--rope", default="rope_a", help="rope preset (rope_a .. rope_d)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_snapshot"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-settle", action="store_true", help="skip the physical settling")
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from core.data.rope_params import ROPE_PRESETS
    from core.data.snapshot import read_snapshot
    from core.synth.knots import find_crossings, make_layout
    from core.synth.render import default_wrist_cameras, render_snapshot
    from core.synth.world import make_settled_layout, world_params

    rng = np.random.default_rng(args.seed)
    params = world_params(ROPE_PRESETS[args.rope])
    if args.no_settle:
        layout = make_layout(args.kind, params.length, params.radius, rng)
        centerline = layout.centerline
    else:
        settled = make_settled_layout(args.kind, params, rng)
        centerline = settled.particles
    crossings = find_crossings(centerline)
    print(f"{args.kind} on {args.rope}: {len(crossings)} crossings")
    for c in crossings:
        print(f"  over s={c.s_over:.3f}  under s={c.s_under:.3f}  at {np.round(c.position, 3)}")

    cams = default_wrist_cameras(4, center=np.r_[centerline[:, :2].mean(0), 0.0])
    snap_dir = render_snapshot(
        args.out / "snapshot", centerline, params.radius, params.colour, cams, rng
    )
    snap = read_snapshot(snap_dir)  # the format round-trips through core.data's reader
    fig, axes = plt.subplots(3, len(cams), figsize=(4 * len(cams), 9))
    for j, cam in enumerate(snap.camera_names):
        axes[0, j].imshow(snap.rgb(cam))
        d = snap.depth(cam)
        axes[1, j].imshow(np.where(d > 0, d, np.nan), cmap="viridis")
        axes[2, j].imshow(snap.mask(cam), cmap="gray")
        axes[0, j].set_title(cam)
        for a in axes[:, j]:
            a.axis("off")
    sheet = args.out / "contact_sheet.png"
    fig.tight_layout()
    fig.savefig(sheet, dpi=80)
    print(f"snapshot: {snap_dir}\ncontact sheet: {sheet}")


if __name__ == "__main__":
    main()
