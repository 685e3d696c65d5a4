"""Chunk series stored with their run: runs/<name>/series/<demo_id>.npz plus series/index.json.

A stored series is valid while two keys match: the run's `weights_key` (a content hash of
config.json and model.safetensors, so a retrained run invalidates every series and a copied
run folder keeps them) and the demo's inputs key (core.policy.series.SeriesInputs.key: a new
revision's playback invalidates a particle series, a vision series follows the wrist videos).
Each .npz carries both keys, so a stale or missing index never serves a wrong series; the index
lists what is stored for people and for `ropetwin series`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_bytes, atomic_write_json
from core.data.conventions import validate_demo_id
from core.data.locking import file_lock
from core.data.provenance import code_version, now
from core.policy.series import ChunkSeries, SeriesInputs

SERIES_DIR = "series"
INDEX = "index.json"
FORMAT = "ropetwin-series"
VERSION = 1


WEIGHTS_KEY_FILE = "weights_key.json"


@functools.lru_cache(maxsize=64)
def _hash_files(paths: tuple[str, ...], stamps: tuple[tuple[int, int], ...]) -> str:
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as f:
            h.update(hashlib.file_digest(f, "sha256").digest())
    return h.hexdigest()


def weights_key(run_dir: str | Path) -> str:
    """Content hash of a run's config.json + model.safetensors.

    Hashing a full-size run's weights (277 MB for the particle policy) takes seconds, so the
    key is remembered per (mtime, size) of the two files, in this process and in
    series/weights_key.json: a run folder copied from another machine (new mtimes) is hashed
    once, then looked up; retrained weights get new stamps and are hashed again."""
    run = Path(run_dir)
    paths = tuple(str(run / n) for n in ("config.json", "model.safetensors"))
    try:
        stamps = tuple((st.st_mtime_ns, st.st_size) for st in map(os.stat, paths))
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{run}: not a policy run ({exc.filename} missing)") from None
    side = run / SERIES_DIR / WEIGHTS_KEY_FILE
    try:
        doc = json.loads(side.read_text())
        if [list(s) for s in stamps] == doc["stamps"] and isinstance(doc["key"], str):
            return doc["key"]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    key = _hash_files(paths, stamps)
    try:
        side.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(side, {"key": key, "stamps": [list(s) for s in stamps]})
    except OSError:  # a read-only run folder: hashed again by the next process
        pass
    return key


@dataclass
class StoreReport:
    """What `store_run_series` did: demo ids computed, already stored, or skipped (why)."""

    computed: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0


class SeriesStore:
    """The stored chunk series of one run folder."""

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.dir = self.run_dir / SERIES_DIR

    def weights_key(self) -> str:
        return weights_key(self.run_dir)

    def path(self, demo_id: str) -> Path:
        return self.dir / f"{validate_demo_id(demo_id)}.npz"

    def index(self) -> dict[str, Any]:
        """series/index.json: {"format", "version", "run", "demos": {id: entry}} (empty if none)."""
        try:
            doc = json.loads((self.dir / INDEX).read_text())
        except (OSError, ValueError):
            doc = {}
        if not isinstance(doc.get("demos"), dict):
            doc = {"format": FORMAT, "version": VERSION, "run": self.run_dir.name, "demos": {}}
        return doc

    def load(self, demo_id: str, inputs_key: str, weights: str | None = None) -> ChunkSeries | None:
        """The stored series of a demo if it was made from these weights and inputs, else None
        (also None for an unreadable file: it is recomputed, never trusted)."""
        file = self.path(demo_id)
        if not file.is_file():
            return None
        weights = weights or self.weights_key()
        try:
            with np.load(file, allow_pickle=False) as z:
                if str(z["weights_key"]) != weights or str(z["inputs_key"]) != inputs_key:
                    return None
                return ChunkSeries(
                    str(z["run"]),
                    str(z["variant"]),
                    z["chunks"],
                    z["l1_end"],
                    z["infer_ms"],
                    origin="stored",
                )
        except (OSError, ValueError, KeyError, EOFError):
            return None

    def save(
        self,
        series: ChunkSeries,
        inputs: SeriesInputs,
        device: str = "cpu",
        weights: str | None = None,
    ) -> Path:
        """Write a complete series (atomically) and its index entry (under a file lock)."""
        if not series.complete:
            raise ValueError(f"demo {inputs.demo_id}: only a complete series is stored")
        weights = weights or self.weights_key()
        file = self.path(inputs.demo_id)
        buf = io.BytesIO()
        np.savez(
            buf,
            run=np.array(series.run),
            variant=np.array(series.variant),
            chunks=np.asarray(series.chunks, np.float32),
            l1_end=np.asarray(series.l1_end, np.float64),
            infer_ms=np.asarray(series.infer_ms, np.float64),
            weights_key=np.array(weights),
            inputs_key=np.array(inputs.key),
        )
        self.dir.mkdir(parents=True, exist_ok=True)
        entry = {
            "file": file.name,
            "variant": series.variant,
            "n_frames": len(series.chunks),
            "chunk_size": series.chunk_size,
            "revision": inputs.revision,
            "weights_key": weights,
            "inputs_key": inputs.key,
            "device": device,
            "infer_ms_mean": round(float(np.mean(series.infer_ms)), 4),
            "code_version": code_version(),
            "time": now(),
        }
        with file_lock(self.dir / ".lock"):
            atomic_write_bytes(file, buf.getvalue())
            doc = self.index()
            doc["demos"][inputs.demo_id] = entry
            doc["demos"] = dict(sorted(doc["demos"].items()))
            atomic_write_json(self.dir / INDEX, doc)
        return file


@contextlib.contextmanager
def _full_fp32(device: str) -> Iterator[None]:
    """Keep CUDA matmuls and convolutions in full fp32 (no TF32) while series are computed,
    so GPU-made series match the CPU's within float32 rounding."""
    import torch

    if not device.startswith("cuda"):
        yield
        return
    old = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    try:
        yield
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = old


def iter_inputs(config: Any, source: str | Path, demo_ids: Sequence[str] | None = None):
    """(demo_id, SeriesInputs | error message) for every demo of a dataset folder or an NPZ
    made by `ropetwin policy-arrays` (every split)."""
    from core.policy.series import inputs_from_arrays, inputs_from_demo

    src = Path(source)
    want = None if demo_ids is None else set(demo_ids)
    if src.suffix == ".npz":
        from core.policy.dataset import load_npz

        for d in load_npz(src, cameras=(), keep_videos=True):
            if want is None or d.demo_id in want:
                try:
                    yield d.demo_id, inputs_from_arrays(config, d)
                except ValueError as exc:
                    yield d.demo_id, str(exc)
        return
    from core.data.store import Dataset

    ds = Dataset.open(src)
    for info in ds.list_demos():
        if want is None or info.id in want:
            try:
                yield info.id, inputs_from_demo(config, ds.demo(info.id))
            except (ValueError, OSError) as exc:
                yield info.id, str(exc)


def store_run_series(
    run_dir: str | Path,
    source: str | Path,
    device: str = "cpu",
    demo_ids: Sequence[str] | None = None,
    force: bool = False,
    progress: bool = True,
) -> StoreReport:
    """Compute and store the chunk series of every demo of `source` that the run folder does
    not hold yet for its current weights (all of them with `force`)."""
    import time

    from core.policy.run import load_run
    from core.policy.series import compute_series

    t_start = time.perf_counter()
    store = SeriesStore(run_dir)
    weights = store.weights_key()
    run = load_run(run_dir, device=device)
    report = StoreReport()
    items = list(iter_inputs(run.config, source, demo_ids))
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc=f"chunk series ({run.path.name})", unit="demo")
    with _full_fp32(device):
        for demo_id, inputs in items:
            if isinstance(inputs, str):
                report.skipped[demo_id] = inputs
                continue
            if not force and store.load(demo_id, inputs.key, weights) is not None:
                report.kept.append(demo_id)
                continue
            series = compute_series(run, run.path.name, inputs)
            inputs.release()  # one demo's decoded frames in memory at a time
            store.save(series, inputs, device=device, weights=weights)
            report.computed.append(demo_id)
    report.seconds = time.perf_counter() - t_start
    return report
