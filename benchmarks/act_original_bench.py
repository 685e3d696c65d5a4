"""The original ACT code (Zhao et al. 2023, github.com/tonyzhaozh/act) timed at batch 1: the
baseline beside our two variants in docs/results.md.

The ACT repository is not part of ropetwin and is never committed: fetch it, copy its `detr/`
folder and `policy.py` into a git-ignored folder (e.g. `.act_orig/`), and point `--act-root` at
it. The model is built exactly as `imitate_episodes.py` builds it for a 2-camera ACT policy with
our chunk length; its ResNet-18 starts from random weights (no download on these machines),
which does not change the timing.

    python benchmarks/act_original_bench.py --act-root .act_orig --out act_orig.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import types
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.data.conventions import DEFAULT_CHUNK_SIZE  # noqa: E402


def build_original(act_root: Path, chunk: int, cameras: list[str]) -> torch.nn.Module:
    """ACT's own ACTPolicy with the hyper-parameters of its README's bimanual tasks."""
    sys.path[:0] = [str(act_root), str(act_root / "detr")]
    sys.modules.setdefault("IPython", types.SimpleNamespace(embed=lambda *a, **k: None))
    sys.argv = [sys.argv[0], "--ckpt_dir", "x", "--policy_class", "ACT", "--task_name", "x",
                "--seed", "0", "--num_epochs", "1"]  # fmt: skip
    import models.backbone as backbone  # ACT's detr/models/backbone.py

    backbone.is_main_process = lambda: False  # pretrained=False: nothing is downloaded
    from policy import ACTPolicy  # ACT's policy.py

    overrides = {
        "lr": 1e-5, "num_queries": chunk, "kl_weight": 10, "hidden_dim": 512,
        "dim_feedforward": 3200, "lr_backbone": 1e-5, "backbone": "resnet18",
        "enc_layers": 4, "dec_layers": 7, "nheads": 8, "camera_names": cameras,
    }  # fmt: skip
    return ACTPolicy(overrides)


def time_batch1(policy, height: int, width: int, n_cams: int, warmup: int, iters: int) -> dict:
    """Per-step latency (CUDA events around each synchronised call) and peak memory."""
    dev = torch.device("cuda")
    torch.cuda.synchronize()
    qpos = torch.randn(1, 14, device=dev)
    image = torch.rand(1, n_cams, 3, height, width, device=dev)
    torch.cuda.reset_peak_memory_stats()
    base = torch.cuda.memory_allocated()
    times = []
    with torch.inference_mode():
        for i in range(warmup + iters):
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            policy(qpos, image)
            end.record()
            torch.cuda.synchronize()
            if i >= warmup:
                times.append(start.elapsed_time(end))
    t = np.asarray(times)
    return {
        "image": [height, width],
        "ms_mean": float(t.mean()),
        "ms_std": float(t.std()),
        "ms_median": float(np.median(t)),
        "peak_mb_above_weights": (torch.cuda.max_memory_allocated() - base) / 2**20,
        "weights_mb": base / 2**20,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--act-root", type=Path, required=True, help="folder with ACT's detr/ and policy.py"
    )
    ap.add_argument("--chunk", type=int, default=DEFAULT_CHUNK_SIZE, help="action chunk length k")
    ap.add_argument("--sizes", default="224x224,480x640", help="image sizes HxW, comma separated")
    ap.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    ap.add_argument("--iters", type=int, default=300, help="timed steps")
    ap.add_argument("--out", type=Path, default=Path("act_original.json"), help="JSON results")
    args = ap.parse_args()
    cameras = ["left", "right"]
    policy = build_original(args.act_root, args.chunk, cameras).cuda().eval()
    n_params = sum(p.numel() for p in policy.parameters())
    rows = []
    for size in args.sizes.split(","):
        h, w = (int(v) for v in size.split("x"))
        rows.append(time_batch1(policy, h, w, len(cameras), args.warmup, args.iters))
        print(json.dumps(rows[-1]), flush=True)
    res = {
        "what": "original ACT (tonyzhaozh/act), vision, 2 cameras, eager fp32, batch 1",
        "gpu": torch.cuda.get_device_name(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "chunk": args.chunk,
        "parameters": n_params,
        "timings": rows,
    }
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
