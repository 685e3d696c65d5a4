"""DDP code path: `torchrun` with 2 CPU processes (gloo) runs two training steps."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

from policy_demos import make_demo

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
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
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
        "-m",
        "core.policy.train",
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
    assert summary["ranks_in_sync"] is True  # DDP averaged the gradients of both ranks
    tensors, cfg = read_weights(out / "last.safetensors")
    assert cfg is not None and cfg.dim_model == 32
    assert all(bool(v.isfinite().all()) for v in tensors.values() if v.is_floating_point())
    assert "trained 2 steps" in proc.stdout
