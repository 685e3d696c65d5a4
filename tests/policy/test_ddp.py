"""DDP code path: `torchrun` with 2 CPU processes (gloo) runs two training steps; both ranks
end with the same weights (compared here, tensor by tensor, from each rank's own copy)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import torch
from policy_demos import make_demo
from safetensors.torch import load_file

from core.policy.checkpoint import read_weights
from core.policy.dataset import save_npz


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_cpu_processes_two_steps(tmp_path):
    demos = [make_demo(f"d{i}", "train", 30, i) for i in range(3)]
    demos.append(make_demo("v", "val", 25, 9))
    data = tmp_path / "arrays.npz"
    save_npz(data, demos)
    out = tmp_path / "run"
    root = str(Path(__file__).resolve().parents[2])
    path = os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1", PYTHONPATH=path)
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_addr",
        "127.0.0.1",
        "--master_port",
        str(_free_port()),
        str(Path(__file__).with_name("ddp_rank_weights.py")),  # core.policy.train + weights
        str(data),
        "--out",
        str(out),
        "--tiny",
        "--steps",
        "2",
        "--eval-every",
        "1",
        "--batch-size",
        "2",
        "--device",
        "cpu",
        "--no-progress",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    summary = json.loads((out / "train.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 2
    # Each rank drew its own samples; DDP averaged the gradients, so both hold one model.
    rank0, rank1 = (load_file(str(out / f"rank{r}.safetensors")) for r in (0, 1))
    assert sorted(rank0) == sorted(rank1)
    differ = [k for k in rank0 if not torch.equal(rank0[k], rank1[k])]
    assert not differ, f"ranks disagree on {len(differ)} tensors, e.g. {differ[:3]}"
    tensors, cfg = read_weights(out / "last.safetensors")  # what rank 0 saved is that model
    assert cfg is not None and cfg.dim_model == 32
    assert all(torch.equal(tensors[k], rank0[k]) for k in rank0)
    assert all(bool(v.isfinite().all()) for v in tensors.values() if v.is_floating_point())
    assert "trained 2 steps" in proc.stdout
