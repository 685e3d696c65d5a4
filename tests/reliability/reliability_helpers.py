"""Shared pieces of the reliability tests and benchmarks: a tiny dataset built with the real
writers, a real `ropetwin serve` subprocess on free loopback ports, and integrity checks.

Used by tests/reliability/*.py and benchmarks/reliability_*.py (which put this folder on
sys.path), so the quick tests and the full benchmark runs exercise exactly the same code.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


# ----------------------------------------------------------------------------- dataset
def rope_nodes(length: float, radius: float, n: int = 40) -> tuple[np.ndarray, list[dict]]:
    """An open loop lying on the table (n nodes) with one crossing near its middle."""
    u = np.linspace(-np.pi - 1.2, np.pi + 1.2, 2000)
    r, d = 0.06, 0.12
    xy = np.stack([r * u - d * np.sin(u), d * np.cos(u)], axis=1)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    xy *= length * 0.97 / cum[-1]
    cum *= length * 0.97 / cum[-1]
    u0 = 1.8954942670339809  # r*u0 = d*sin(u0): where the loop crosses itself
    s_a = float(np.interp(-u0, u, cum) / cum[-1])
    s_b = float(np.interp(u0, u, cum) / cum[-1])
    pts = np.concatenate([xy, np.full((len(u), 1), radius)], axis=1)
    targets = np.linspace(0, cum[-1], n)
    nodes = np.stack([np.interp(targets, cum, pts[:, k]) for k in range(3)], axis=1)
    pos = [float(np.interp(s_b * cum[-1], cum, pts[:, k])) for k in range(3)]
    return nodes, [{"s_over": s_b, "s_under": s_a, "position": pos, "confidence": 0.9}]


def parked_poses(n_frames: int) -> np.ndarray:
    """Both grippers open and parked above the table: a valid (T, 16) trajectory."""
    poses = np.zeros((n_frames, 16))
    down = [1.0, 0.0, 0.0, 0.0]
    for arm, x in ((0, -0.3), (1, 0.3)):
        b = arm * 8
        poses[:, b : b + 3] = [x, 0.35, 0.3]
        poses[:, b + 3 : b + 7] = down
        poses[:, b + 7] = 1.0
    poses[:, 2] += np.linspace(0.0, 0.01, n_frames)  # move a little so frames differ
    return poses


def build_dataset(
    root: Path, n_demos: int = 2, n_frames: int = 6, static_playback: bool = True
) -> Path:
    """A small dataset: demos with teleop + a perception result made from known geometry.

    With `static_playback`, derived/playback.npz holds the initial particles repeated (what
    `ropetwin export --missing-playback static` would use), so exports work without running
    the simulator here; the server still re-simulates in the background after each
    correction, which is part of the load a crash has to survive.
    """
    from core.data.polyline import resample_polyline as resample
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.perception.result import Crossing, Diagnostics, PerceptionResult, PointCloud
    from core.perception.skeleton import Skeleton

    params = ROPE_PRESETS["rope_a"]
    ds = Dataset.create(root, name="reliability", ropes={"rope_a": params})
    rng = np.random.default_rng(0)
    for i in range(n_demos):
        demo = ds.add_demo(
            f"demo_{i:03d}",
            "rope_a",
            "train" if i % 2 == 0 else "val",
            "synthetic",
            parked_poses(n_frames),
        )
        nodes, crossings = rope_nodes(params.length, params.radius)
        particles = resample(nodes, params.n_particles)
        cr = [
            Crossing(c["s_over"], c["s_under"], np.asarray(c["position"]), c["confidence"])
            for c in crossings
        ]
        cloud = particles + rng.normal(0, 0.001, particles.shape)
        res = PerceptionResult(
            particles=particles,
            crossings=cr,
            skeleton=Skeleton(nodes=nodes, crossings=cr),
            cloud=PointCloud(cloud, np.tile([0.8, 0.2, 0.1], (len(cloud), 1))),
            diagnostics=Diagnostics(warnings=[]),
        )
        res.to_json(demo.derived_dir / "perception.json")
        if static_playback:
            from core.sim.playback import PlaybackResult

            poses = demo.poses()
            PlaybackResult(
                particles=np.repeat(particles[None], n_frames, 0).astype(np.float32),
                gripper_poses=np.stack([poses[:, 0:7], poses[:, 8:15]], 1).astype(np.float32),
                openness=poses[:, [7, 15]].astype(np.float32),
                grasped=np.zeros((n_frames, 2), bool),
            ).save(demo.derived_dir / "playback.npz")
            demo.record_provenance("playback", params={"static": True}, revision=None)
    return root


def move_edit(node: int, seed: int) -> dict[str, Any]:
    """A deterministic 'move' edit whose position encodes `seed` (so each edit is unique)."""
    rng = np.random.default_rng(seed)
    pos = [float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2)), 0.0025]
    return {"op": "move", "node": int(node), "position": pos, "tag": int(seed)}


# ----------------------------------------------------------------------------- server
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class ServerProcess:
    """A real `ropetwin serve DATASET` child process (its own process group)."""

    proc: subprocess.Popen
    api_url: str
    viser_url: str
    token: str | None
    output: list[str] = field(default_factory=list)

    @property
    def viser_port(self) -> int:
        return int(self.viser_url.rsplit(":", 1)[1])

    def kill(self) -> None:
        """SIGKILL the whole process group (no clean-up code runs)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM (the server's clean shutdown), then SIGKILL if it does not exit."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(timeout=15)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                self.kill()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}


def _reader(proc: subprocess.Popen, lines: list[str]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))


def start_server(
    dataset: Path,
    host: str = "127.0.0.1",
    token: str | None = None,
    timeout: float = 90.0,
    extra_env: dict[str, str] | None = None,
) -> ServerProcess:
    """Start `ropetwin serve` on free ports; wait until /api/health answers."""
    import httpx

    cmd = [
        PYTHON,
        "-m",
        "app",
        "serve",
        str(dataset),
        "--host",
        host,
        "--port",
        str(free_port()),
        "--api-port",
        str(free_port()),
    ]
    if token:
        cmd += ["--token", token]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(extra_env or {})}
    proc = subprocess.Popen(
        cmd,
        cwd=str(REPO),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        start_new_session=True,
    )
    lines: list[str] = []
    threading.Thread(target=_reader, args=(proc, lines), daemon=True).start()
    end = time.monotonic() + timeout
    api = viser = tok = None
    while time.monotonic() < end:
        text = "\n".join(lines)
        m_api = re.search(r"REST API:\s+(http://\S+?)/api", text)
        m_vis = re.search(r"inspector \(viser\):\s+(http://\S+)", text)
        m_tok = re.search(r"write token:\s+(\S+)", text)
        if m_api and m_vis:
            api, viser = m_api.group(1), m_vis.group(1)
            tok = m_tok.group(1) if m_tok else token
            try:
                if httpx.get(f"{api}/api/health", timeout=2).status_code == 200:
                    return ServerProcess(proc, api, viser, tok, lines)
            except httpx.HTTPError:
                pass
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    server = ServerProcess(proc, api or "", viser or "", tok, lines)
    server.kill()
    raise RuntimeError("ropetwin serve did not come up:\n" + "\n".join(lines[-40:]))


# ----------------------------------------------------------------------------- integrity
REV_NAME = re.compile(r"^\d{6}\.json$")


def check_dataset(root: Path) -> dict[str, Any]:
    """Open the dataset the way users do and check every saved file; returns a report.

    report["problems"] lists anything wrong: a revision that does not parse or load, a gap
    in the numbering, a JSON file that does not parse, a leftover temp file (counted apart).
    """
    from core.data.store import Dataset
    from core.sim.derived import read_playback_particles

    problems: list[str] = []
    temp_files: list[str] = []
    revisions: dict[str, list[dict]] = {}
    ds = Dataset.open(root)
    for info in ds.list_demos():
        demo = ds.demo(info.id)
        store = demo.revisions()
        nums = store.numbers()
        if nums != list(range(1, len(nums) + 1)):
            problems.append(f"{info.id}: revision numbers not contiguous: {nums}")
        revs = []
        for n in nums:
            try:
                rev = store.get(n)
            except Exception as exc:  # any failure to load a revision is a defect
                problems.append(f"{info.id}: revision {n}: {exc}")
                continue
            if rev.number != n:
                problems.append(f"{info.id}: file {n} holds revision {rev.number}")
            if rev.base != (n - 1 if n > 1 else None):
                problems.append(f"{info.id}: revision {n} has base {rev.base}")
            revs.append(rev.to_dict())
        revisions[info.id] = revs
        demo.review()
        demo.provenance()
        if (demo.derived_dir / "playback.npz").exists():
            try:
                read_playback_particles(demo)
            except Exception as exc:
                problems.append(f"{info.id}: derived/playback.npz unreadable: {exc}")
    for p in root.rglob("*"):
        if p.is_file() and p.suffix == ".json":
            if p.name.startswith(".") and p.name.endswith(".tmp"):
                continue
            try:
                json.loads(p.read_text(encoding="utf-8"))
            except (ValueError, UnicodeDecodeError) as exc:
                problems.append(f"{p}: does not parse: {exc}")
        if p.is_file() and p.name.endswith(".tmp"):
            temp_files.append(str(p.relative_to(root)))
            if REV_NAME.match(p.name):
                problems.append(f"{p}: temp file named like a revision")
    return {"problems": problems, "temp_files": temp_files, "revisions": revisions}


def replay_revisions(root: Path, demo_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Replay a demo's revision log from the perception skeleton: (replayed, stored) nodes."""
    from core.annotate.edit import EditableSkeleton
    from core.data.store import Dataset
    from core.perception.derived import read_perception

    demo = Dataset.open(root).demo(demo_id)
    res = read_perception(demo)
    skel = EditableSkeleton.from_arclength(res.skeleton.nodes, res.crossings)
    last = None
    for rev in demo.revisions().list():
        skel = skel.apply_all(rev.edits)
        last = rev
    stored = np.asarray(last.skeleton) if last is not None else res.skeleton.nodes
    return skel.nodes, stored
