"""Import a 100 Hz teleop CSV into a dataset (resampled to 30 Hz) and plot raw vs resampled.

.venv/bin/python examples/data_import_teleop.py [--out /tmp/ropetwin_import]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from core.data.store import Dataset
from core.data.teleop import FIELDS, import_teleop


def write_recording(path: Path, seconds: float = 3.0, rate: float = 100.0) -> None:
    """A made-up rig recording: both grippers approach, close, lift; quaternion signs flip."""
    t = np.arange(0, seconds, 1 / rate) + 1_700_000_000.0  # wall-clock timestamps
    s = (t - t[0]) / seconds
    rows = []
    for i, ti in enumerate(t):
        row = [ti]
        for arm in (0, 1):
            q = Rotation.from_euler("z", 0.8 * s[i] + arm).as_quat()
            if i % 7 == 3:
                q = -q  # same rotation, other sign, as some rigs log
            pos = [0.3 * arm - 0.15 + 0.05 * s[i], 0.02 * np.sin(4 * s[i]), 0.1 - 0.08 * s[i]]
            row += [*pos, *q, 1.0 if s[i] < 0.5 else 0.2]
        rows.append(row)
    header = ["timestamp"] + [f"{a}_{f}" for a in ("left", "right") for f in FIELDS]
    lines = [",".join(header)] + [",".join(f"{v:.9f}" for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_import"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    csv = args.out / "recording_100hz.csv"
    write_recording(csv)

    t30, poses30 = import_teleop(csv)  # what `ropetwin import-teleop` does
    root = args.out / "dataset"
    ds = (
        Dataset.open(root)
        if (root / "dataset.json").exists()
        else Dataset.create(root, "imported", {"rope_a": {"length": 1.0, "radius": 0.005}})
    )
    demo = ds.add_demo(
        "rec_001",
        "rope_a",
        "train",
        "teleop-import",
        poses30,
        t=t30,
        teleop_raw=csv,
        overwrite=True,
    )
    print(f"{demo.path}: {demo.meta.n_frames} frames at 30 Hz from {csv.name}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    raw = np.loadtxt(csv, delimiter=",", skiprows=1)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(raw[:, 0] - raw[0, 0], raw[:, 1], ".", ms=2, label="raw 100 Hz")
    ax[0].plot(t30, poses30[:, 0], "o-", ms=3, label="30 Hz")
    ax[0].set(xlabel="t [s]", ylabel="left x [m]", title="positions: linear")
    ax[1].plot(raw[:, 0] - raw[0, 0], raw[:, 7], ".", ms=2, label="raw qw (sign flips)")
    ax[1].plot(t30, poses30[:, 6], "o-", ms=3, label="30 Hz qw (slerp, consistent)")
    ax[1].set(xlabel="t [s]", title="rotations: slerp")
    for a in ax:
        a.legend()
    fig.tight_layout()
    png = args.out / "teleop_resampling.png"
    fig.savefig(png, dpi=100)
    print(f"plot: {png}")


if __name__ == "__main__":
    main()
