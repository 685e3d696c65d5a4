"""Time-bounded mutation fuzzing of every loader the server and CLI use, plus `trace_mask`.

Seeds are valid files written by the real writers (cameras.json, rgb/depth/mask PNGs, teleop
CSV/NPZ, meta.json, perception.json, a revision); each iteration applies 1-3 random byte or
JSON-structure mutations and feeds the result to the loader (tests/reliability/fuzz_targets.py).
Documented errors (DemoFormatError/SnapshotError, PerceptionError, CheckpointMismatchError)
are fine; anything else is a finding: its type and innermost frame are recorded once, and the
input is saved under --out so it can be replayed. Masks for `trace_mask` are random strokes.

    .venv/bin/python benchmarks/fuzz_loaders.py [--seconds 300] [--seed 0] [--out fuzz-findings]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import numpy as np  # noqa: E402
from bench_machine import describe
from fuzz_targets import FILE_TARGETS, Seeds, allowed_errors, mutate, trace  # noqa: E402


def random_mask(rng: np.random.Generator) -> np.ndarray:
    import cv2

    h, w = int(rng.integers(8, 120)), int(rng.integers(8, 120))
    kind = rng.integers(4)
    if kind == 0:
        return rng.random((h, w)) < rng.random()
    m = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(0, 5))):
        n = int(rng.integers(2, 9))
        pts = np.stack([rng.integers(-10, w + 10, n), rng.integers(-10, h + 10, n)], 1)
        pts = pts.astype(np.int32)
        cv2.polylines(m, [pts], bool(rng.integers(2)), 255, int(rng.integers(1, 12)))
    if kind == 2:
        m[rng.random((h, w)) < 0.05] = 255  # speckle
    if kind == 3:
        m = 255 - m  # inverted: almost everything is rope
    return m > 0


def signature(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    inner = next((f for f in reversed(tb) if "/work/" in f.filename or "core/" in f.filename), None)
    where = f"{Path(inner.filename).name}:{inner.lineno}" if inner else "?"
    return f"{type(exc).__name__} at {where}"


def fuzz(seconds: float, seed: int, out: Path) -> dict:
    rng = np.random.default_rng(seed)
    allowed = allowed_errors()
    seeds = Seeds()
    names = sorted(FILE_TARGETS) + ["trace_mask"]
    counts = {n: 0 for n in names}
    documented = {n: 0 for n in names}
    findings: dict[str, dict] = {}
    t0 = time.perf_counter()
    per = seconds / len(names)
    try:
        for name in names:
            end = time.perf_counter() + per
            while time.perf_counter() < end:
                counts[name] += 1
                if name == "trace_mask":
                    data = random_mask(rng)
                    fn = trace
                    arg = data
                else:
                    data = mutate(name, seeds.files[name], rng)

                    def fn(b, name=name):
                        return FILE_TARGETS[name](seeds, b)

                    arg = data
                try:
                    fn(arg)
                except allowed:
                    documented[name] += 1
                except Exception as exc:  # a finding: anything undocumented
                    sig = f"{name}: {signature(exc)}"
                    if sig not in findings:
                        out.mkdir(parents=True, exist_ok=True)
                        f = out / f"{len(findings):03d}-{name}"
                        if isinstance(arg, np.ndarray):
                            np.save(f.with_suffix(".npy"), arg)
                        else:
                            f.write_bytes(arg)
                        findings[sig] = {"message": str(exc)[:300], "input": str(f), "count": 0}
                    findings[sig]["count"] += 1
    finally:
        seeds.close()
    return {
        "machine": describe(),
        "seconds": round(time.perf_counter() - t0, 1),
        "seed": seed,
        "iterations": counts,
        "iterations_total": sum(counts.values()),
        "documented_errors": documented,
        "findings": findings,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=300.0, help="total time, split over targets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("fuzz-findings"), help="reproducers")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    res = fuzz(args.seconds, args.seed, args.out)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    if res["findings"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
