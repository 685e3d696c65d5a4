"""The inspector's policy comparison on CPU: chunks at every frame of a demo, one frame per
forward pass vs `predict_chunks` batches -> JSON.

python benchmarks/chunk_series_bench.py --dataset sessions/paper --demo synth_0090 --frames 32

Uses a randomly initialised full-size policy (timing does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.data.store import Dataset  # noqa: E402
from core.policy.configuration_act import ACTConfig  # noqa: E402
from core.policy.modeling_act import ACTPolicy  # noqa: E402
from core.policy.run import PolicyRun, predict_chunk, predict_chunks  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, default=Path("sessions/paper"), help="dataset folder")
    ap.add_argument("--demo", default="synth_0090", help="demo id")
    ap.add_argument("--frames", type=int, default=32, help="frames timed per mode")
    ap.add_argument("--batch-size", type=int, default=16, help="frames per batched forward pass")
    ap.add_argument("--out", type=Path, default=Path("chunk_series_bench.json"), help="JSON out")
    args = ap.parse_args()
    torch.manual_seed(0)
    demo = Dataset.open(args.dataset).demo(args.demo)
    res = {"machine": f"{platform.node()} ({torch.get_num_threads()} torch threads)", "rows": []}
    for variant in ("particles", "vision"):
        cfg = ACTConfig(variant=variant)
        policy = ACTPolicy(cfg).eval()
        run = PolicyRun(Path("."), cfg, policy, torch.device("cpu"))
        frames = list(range(min(args.frames, len(demo.poses()))))
        predict_chunks(run, demo, frames[:2], args.batch_size)  # warm-up, input caches
        t0 = time.perf_counter()
        one = np.stack([predict_chunk(run, demo, t) for t in frames])
        t_one = time.perf_counter() - t0
        t0 = time.perf_counter()
        many = predict_chunks(run, demo, frames, args.batch_size)
        t_many = time.perf_counter() - t0
        row = {
            "variant": variant,
            "frames": len(frames),
            "ms_per_frame_one_by_one": 1e3 * t_one / len(frames),
            "ms_per_frame_batched": 1e3 * t_many / len(frames),
            "batch_size": args.batch_size,
            "speedup": t_one / t_many,
            "max_abs_diff": float(np.abs(one - many).max()),
        }
        print(json.dumps(row), flush=True)
        res["rows"].append(row)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
