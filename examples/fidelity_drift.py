"""How far does the twin drift? Measure one processed demo against what it observed.

Loads the demo's observations once (wrist streams segmented without weights, later snapshots
perceived, world truth when synthetic), then measures two playbacks against them: the demo's
own (started from perception) and, for a synthetic demo, one started from the true rope; saves
a wrist frame with the twin projected over it.

    .venv/bin/python examples/fidelity_drift.py sessions/sample [--demo synth_0001]
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("dataset", type=Path, help="a processed dataset (ropetwin process)")
    ap.add_argument("--demo", default=None, help="demo id (default: the first one)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_drift.png"))
    args = ap.parse_args()

    import numpy as np

    from core.data.store import Dataset
    from core.fidelity.drift import WristProjector, load_observations_for, measure_drift
    from core.sim.derived import read_playback
    from core.sim.playback import playback

    ds = Dataset.open(args.dataset)
    demo = ds.demo(args.demo or ds.demo_ids()[0])
    obs = load_observations_for(demo)  # the expensive part, once
    pb = read_playback(demo)
    runs = {"perceived start": pb}
    start = demo.ground_truth("particles100")
    if start is not None:
        runs["true start"] = playback(start, demo.poses(), demo.rope_params())
    for name, res in runs.items():
        s = measure_drift(obs, res.particles, res.gripper_poses, res.openness)["summary"]
        mm = {k: v and round(1000 * v, 1) for k, v in s.items() if k.endswith("_m")}
        print(f"{demo.id}, twin from the {name}: {mm} mm; wrist IoU {s['wrist_iou']}")
    view = WristProjector(demo)
    if view.cameras:
        import cv2

        f = len(pb) // 2
        got = view.frame(view.cameras[0], f)
        img = got["rgb"].copy()
        img[got["seen"]] = (0.5 * img[got["seen"]] + [0, 0, 127]).astype(np.uint8)
        img[got["twin_rope"]] = [255, 255, 0]
        cv2.imwrite(str(args.out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        print(f"{args.out}: {view.cameras[0]} wrist frame {f}, twin in yellow, seen rope blue")


if __name__ == "__main__":
    main()
