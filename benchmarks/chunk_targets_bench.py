"""Ground-truth chunks for training and evaluation, built once per demo vs once per frame -> JSON.

Issue 20 item 6: evaluation stacked `demo.actions()[t : t + k]` for every t (each call rebuilt
the demo's (T, 16) actions: quadratic in T), and ChunkDataset built its (T, k) index table one
frame at a time in Python. Both are now one vectorised call per demo; this times the old
pattern (reproduced here) beside the code in core.policy.

python benchmarks/chunk_targets_bench.py --out benchmarks/results/chunk_targets.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe

from core.policy.dataset import ChunkDataset, DemoArrays, all_chunk_indices, chunk_indices  # noqa: E402


def _demos(n_demos: int, n_frames: int) -> list[DemoArrays]:
    rng = np.random.default_rng(0)
    return [
        DemoArrays(
            f"d{i}",
            "test",
            "rope_a",
            rng.normal(size=(n_frames, 16)).astype(np.float32),
            np.zeros((n_frames, 4, 3), np.float32),  # a stand-in rope: only indices are timed
        )
        for i in range(n_demos)
    ]


def _best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=1800, help="frames per demo")
    ap.add_argument("--demos", type=int, default=10, help="demos")
    ap.add_argument("--k", type=int, default=20, help="chunk length")
    ap.add_argument("--out", type=Path, default=Path("chunk_targets.json"), help="JSON out")
    args = ap.parse_args()
    demos, k = _demos(args.demos, args.frames), args.k
    which = [(i, t) for i, d in enumerate(demos) for t in range(d.n_frames - k + 1)]

    def eval_old():
        return np.stack([demos[i].actions()[t : t + k] for i, t in which])

    def eval_new():  # as core.policy.evaluate.accuracy_metrics now does
        return np.concatenate(
            [d.actions()[all_chunk_indices(d.n_frames, k)[0][: d.n_frames - k + 1]] for d in demos]
        )

    def index_old():
        rows = []
        for d in demos:
            for t in range(d.n_frames):
                rows.append(chunk_indices(d.n_frames, t, k))
        return rows

    def index_new():
        return ChunkDataset(demos, k, "particles")

    assert np.array_equal(eval_old(), eval_new())
    res = {
        "machine": describe(),
        "load_average": os.getloadavg(),
        "demos": args.demos,
        "frames": args.frames,
        "k": k,
        "eval_targets_per_frame_s": _best(eval_old, 1),
        "eval_targets_once_s": _best(eval_new),
        "index_per_frame_s": _best(index_old),
        "chunkdataset_init_s": _best(index_new),  # the index table and the tensors
    }
    print(json.dumps(res, indent=2))
    args.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
