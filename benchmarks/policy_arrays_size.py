"""What a policy-arrays NPZ costs to carry: compressed bytes per frame of each kind of array
(poses, particles, wrist videos, depth, ...), extrapolated to a frame count (e.g. the paper
preset's ~14,900 frames) and to 56 MiB parts (../shared/tools/device-parts.sh).

    python benchmarks/policy_arrays_size.py A.npz [B.npz ...] [--frames 14900]
"""

from __future__ import annotations

import argparse
import json
import zipfile
from collections import defaultdict
from pathlib import Path

import numpy as np

PART = 56 * 2**20


def kind(name: str) -> str:
    """Array name -> its kind (video_left_3 -> video, depth_left -> depth)."""
    stem = name.removesuffix(".npy")
    for prefix in ("video_", "depth_", "frames_", "start_"):
        if stem.startswith(prefix):
            return prefix[:-1]
    return stem


def sizes(path: Path) -> dict:
    """Compressed bytes per kind of array and the frame count of one NPZ."""
    with np.load(path) as z:
        n_frames = int(z["lengths"].sum())
    per: dict[str, int] = defaultdict(int)
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            per[kind(info.filename)] += info.compress_size
    return {"file": str(path), "bytes": path.stat().st_size, "frames": n_frames, "by_kind": per}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("npz", nargs="+", type=Path, help="NPZ files from `ropetwin policy-arrays`")
    ap.add_argument("--frames", type=int, default=14_900, help="frames to extrapolate to")
    a = ap.parse_args()
    rows = []
    for p in a.npz:
        s = sizes(p)
        per_frame = s["bytes"] / s["frames"]
        total = per_frame * a.frames
        s.update(
            bytes_per_frame=per_frame,
            extrapolated_mb=total / 1e6,
            parts_of_56mib=int(np.ceil(total / PART)),
            by_kind_per_frame={k: v / s["frames"] for k, v in s["by_kind"].items()},
        )
        rows.append(s)
        print(
            f"{p.name}: {s['frames']} frames, {per_frame / 1e3:.1f} kB/frame -> "
            f"{total / 1e6:.0f} MB for {a.frames} frames ({s['parts_of_56mib']} parts); "
            + ", ".join(f"{k} {v / 1e3:.1f}" for k, v in sorted(s["by_kind_per_frame"].items()))
            + " kB/frame"
        )
    print(json.dumps(rows, indent=2, default=float))


if __name__ == "__main__":
    main()
