"""trace_mask on a binary mask: two ropes crossing plus a loop, traced into ordered paths.

.venv/bin/python examples/perception_trace_mask.py [MASK.png] [--out trace.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def demo_mask() -> np.ndarray:
    import cv2

    m = np.zeros((360, 480), np.uint8)
    cv2.line(m, (20, 40), (460, 320), 255, 11)
    cv2.line(m, (20, 320), (460, 40), 255, 11)
    t = np.linspace(-2.8, 2.8, 400)
    loop = np.column_stack([90 + 30 * (t - 2.2 * np.sin(t)), 175 - 40 * np.cos(t)])
    cv2.polylines(m, [loop.astype(np.int32)], False, 255, 9)
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mask", nargs="?", type=Path, help="mask image (nonzero = rope)")
    ap.add_argument("--out", type=Path, default=Path("trace.png"))
    args = ap.parse_args()

    from core.perception import trace_mask

    if args.mask is not None:
        import cv2

        mask = cv2.imread(str(args.mask), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise SystemExit(f"{args.mask}: cannot read the image")
    else:
        mask = demo_mask()
    paths = trace_mask(mask)
    print(f"{len(paths)} path(s):")
    for k, p in enumerate(paths):
        print(f"  {k}: {len(p)} points from {p[0].round(1)} to {p[-1].round(1)}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6))
    ax.imshow(mask, cmap="gray")
    for k, p in enumerate(paths):
        ax.plot(p[:, 0], p[:, 1], lw=2, label=f"path {k}")
        ax.plot(*p[0], "go")
        ax.plot(*p[-1], "rs")
    ax.legend()
    ax.set_title("trace_mask: ordered paths (green = start, red = end)")
    fig.savefig(args.out, dpi=100)
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
