"""Crash safety: SIGKILL the real `ropetwin serve` process while corrections (and exports) are
being saved, many times, and check that nothing acknowledged is lost and nothing is half-written.

Corrections phase (`--iterations`, default 200): start the server on free loopback ports, let
two clients post corrections to two demos as fast as they can, SIGKILL the whole process group
after a random delay, then check every revision acknowledged (HTTP 200) before the kill is on
disk with exactly its edits, numbering is contiguous, every JSON file parses, leftover temp
files are never named like revisions, and the dataset opens. Revisions accumulate over all
iterations, so later kills also hit a dataset that already holds hundreds of revisions.

Export phase (`--export-iterations`): (a) POST /api/export to a new folder and SIGKILL the
server at a random moment of the export: a killed export must leave no visible output folder
(only a hidden `.name.tmp-*`), completed ones stay valid; (b) `ropetwin export --overwrite`
over a valid previous export, SIGKILLed at a random moment: the folder must still be a valid
export (the previous or the new one).

    .venv/bin/python benchmarks/reliability_crash.py [--iterations 200] [--export-iterations 40]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import httpx  # noqa: E402
from bench_machine import describe  # noqa: E402
from reliability_helpers import (  # noqa: E402
    PYTHON,
    REPO,
    build_dataset,
    check_dataset,
    move_edit,
    start_server,
)


# ----------------------------------------------------------------------------- corrections
def _client(
    api: str, demo_id: str, acked: dict, stop: threading.Event, tag0: int, headers: dict
) -> dict[str, int]:
    """Post corrections back to back; record each acknowledged revision's edit tag."""
    counts = {"ok": 0, "stale": 0, "conn": 0, "other": 0}
    tag = tag0
    with httpx.Client(timeout=10) as http:
        try:
            base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
        except (httpx.HTTPError, ValueError):
            counts["conn"] += 1
            return counts
        while not stop.is_set():
            tag += 1
            edit = move_edit(tag % 40, tag)
            try:
                r = http.post(
                    f"{api}/api/demos/{demo_id}/corrections",
                    json={"base": base, "author": "crash", "edits": [edit]},
                    headers=headers,
                )
            except httpx.HTTPError:
                counts["conn"] += 1
                return counts  # the server is gone: whatever was in flight is unknown
            if r.status_code == 200:
                base = r.json()["revision"]
                acked[(demo_id, base)] = tag
                counts["ok"] += 1
            elif r.status_code == 409:
                counts["stale"] += 1
                base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
            else:
                counts["other"] += 1
    return counts


def verify_acked(root: Path, acked: dict) -> list[str]:
    """Problems with the dataset, plus acknowledged revisions missing or altered."""
    report = check_dataset(root)
    problems = list(report["problems"])
    for (demo_id, number), tag in acked.items():
        revs = {r["number"]: r for r in report["revisions"].get(demo_id, [])}
        rev = revs.get(number)
        if rev is None:
            problems.append(f"acknowledged revision {demo_id}/{number} is missing")
        elif [e.get("tag") for e in rev["edits"]] != [tag]:
            problems.append(f"acknowledged revision {demo_id}/{number} has other edits")
    return problems


def crash_corrections(
    root: Path, iterations: int, seed: int = 0, max_delay: float = 1.5, log=print
) -> dict[str, Any]:
    """Kill the server `iterations` times while two clients post corrections."""
    rng = random.Random(seed)
    acked: dict[tuple[str, int], int] = {}
    totals = {"ok": 0, "stale": 0, "conn": 0, "other": 0}
    kill_delays, problems_per_iter, temp_counts = [], [], []
    t0 = time.perf_counter()
    for it in range(iterations):
        server = start_server(root)
        stop = threading.Event()
        results: list[dict] = []

        def run(demo_id: str, tag0: int, api=server.api_url, results=results, stop=stop) -> None:
            results.append(_client(api, demo_id, acked, stop, tag0, {}))

        threads = [
            threading.Thread(target=run, args=(d, (it * 2 + k) * 100_000), daemon=True)
            for k, d in enumerate(("demo_000", "demo_001"))
        ]
        for th in threads:
            th.start()
        delay = rng.uniform(0.02, max_delay)
        time.sleep(delay)
        server.kill()  # SIGKILL, process group: no clean-up runs
        stop.set()
        for th in threads:
            th.join(30)
        for r in results:
            for k in totals:
                totals[k] += r[k]
        problems = verify_acked(root, acked)
        temps = check_dataset(root)["temp_files"]
        kill_delays.append(delay)
        temp_counts.append(len(temps))
        problems_per_iter.append(problems)
        if problems:
            log(f"iteration {it}: PROBLEMS {problems[:5]}")
        if (it + 1) % 10 == 0 or it == iterations - 1:
            log(
                f"corrections: {it + 1}/{iterations} kills, {len(acked)} acknowledged revisions, "
                f"{sum(map(len, problems_per_iter))} problems, {temps and len(temps)} temp files"
            )
    # The dataset opens and serves afterwards.
    server = start_server(root)
    try:
        demos = httpx.get(f"{server.api_url}/api/demos", timeout=30).json()
        opened = sorted(d["id"] for d in demos) == ["demo_000", "demo_001"]
        revs_served = {
            d: len(httpx.get(f"{server.api_url}/api/demos/{d}/revisions", timeout=60).json())
            for d in ("demo_000", "demo_001")
        }
    finally:
        server.stop()
    final = check_dataset(root)
    return {
        "iterations": iterations,
        "acknowledged_revisions": len(acked),
        "revisions_on_disk": {d: len(v) for d, v in final["revisions"].items()},
        "revisions_served_after": revs_served,
        "unacknowledged_but_saved": sum(len(v) for v in final["revisions"].values()) - len(acked),
        "requests": totals,
        "kill_delay_s": [round(min(kill_delays), 3), round(max(kill_delays), 3)],
        "iterations_with_problems": sum(1 for p in problems_per_iter if p),
        "problems": [p for ps in problems_per_iter for p in ps][:20],
        "leftover_temp_files_max": max(temp_counts) if temp_counts else 0,
        "leftover_temp_files_final": len(final["temp_files"]),
        "dataset_opens_after": opened,
        "seconds": round(time.perf_counter() - t0, 1),
    }


# ----------------------------------------------------------------------------- exports
def check_export(out: Path) -> list[str]:
    """Problems with an export folder: manifest, and every data file readable."""
    problems = []
    manifest = out / "ropetwin_manifest.json"
    try:
        doc = json.loads(manifest.read_text())
    except (OSError, ValueError) as exc:
        return [f"{manifest}: {exc}"]
    if not doc.get("episodes"):
        problems.append(f"{manifest}: no episodes")
    for p in out.rglob("*"):
        if not p.is_file():
            continue
        try:
            if p.suffix == ".json":
                json.loads(p.read_text())
            elif p.suffix == ".parquet":
                import pyarrow.parquet as pq

                pq.read_table(p)
            elif p.suffix == ".npz":
                import numpy as np

                with np.load(p) as z:
                    for k in z.files:
                        z[k]
            elif p.suffix in (".hdf5", ".h5"):
                import h5py

                with h5py.File(p, "r") as f:
                    f.visititems(lambda _n, o: o[()] if isinstance(o, h5py.Dataset) else None)
        except Exception as exc:  # any unreadable file makes the export invalid
            problems.append(f"{p}: {type(exc).__name__}: {exc}")
    return problems


def _unacknowledged(root: Path, finished: set[str]) -> list[str]:
    """Visible export folders whose request never got its 200: the kill came after the rename
    (a complete export, its answer lost) or the rename was not atomic (a partial one)."""
    return [p.name for p in root.iterdir() if not p.name.startswith(".") and p.name not in finished]


def crash_exports(root: Path, exports: Path, iterations: int, seed: int = 1, log=print) -> dict:
    """(a) kill the server during POST /api/export; (b) kill `ropetwin export --overwrite`."""
    rng = random.Random(seed)
    exports.mkdir(parents=True, exist_ok=True)
    # (a) REST export, a new folder each time
    finished: set[str] = set()
    killed_mid, problems, answer_lost = 0, [], 0
    server = start_server(root)
    t = time.perf_counter()
    r = httpx.post(
        f"{server.api_url}/api/export",
        json={"format": "lerobot", "out": str(exports / "ref")},
        timeout=600,
    )
    full = time.perf_counter() - t
    server.stop()
    assert r.status_code == 200, r.text
    finished.add("ref")
    for i in range(iterations):
        server = start_server(root)
        name = f"rest-{i:03d}"
        result: dict = {}

        def post(name=name, result=result, api=server.api_url) -> None:
            try:
                resp = httpx.post(
                    f"{api}/api/export",
                    json={"format": "lerobot", "out": str(exports / name)},
                    timeout=600,
                )
                result["status"] = resp.status_code
            except httpx.HTTPError:
                result["status"] = None

        th = threading.Thread(target=post, daemon=True)
        th.start()
        time.sleep(rng.uniform(0.0, full * 1.1))
        server.kill()
        th.join(30)
        if result.get("status") == 200:
            finished.add(name)
        else:
            killed_mid += 1
        for n in finished:
            problems += check_export(exports / n)
        for n in _unacknowledged(exports, finished):
            found = check_export(exports / n)
            problems += [f"visible partial export {n}: {p}" for p in found]
            if not found:  # done on disk, killed before it could answer
                finished.add(n)
                answer_lost += 1
    hidden_partials = [p.name for p in exports.iterdir() if p.name.startswith(".")]
    # (b) CLI export over a previous one
    target = exports / "cli"
    subprocess.run(
        [PYTHON, "-m", "app", "export", str(root), str(target), "-f", "lerobot"],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    t = time.perf_counter()
    subprocess.run(
        [PYTHON, "-m", "app", "export", str(root), str(target), "-f", "lerobot", "--overwrite"],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    cli_full = time.perf_counter() - t
    cli_killed, cli_problems, missing_after = 0, [], 0
    for _ in range(iterations):
        proc = subprocess.Popen(
            [PYTHON, "-m", "app", "export", str(root), str(target), "-f", "lerobot", "--overwrite"],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        time.sleep(rng.uniform(0.0, cli_full * 1.1))
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            cli_killed += 1
        proc.wait()
        if not target.exists():
            # Killed between moving the old export aside and renaming the new one in:
            # the previous export is intact under .cli.old-* (recover it for the next round).
            missing_after += 1
            olds = sorted(exports.glob(".cli.old-*"))
            cli_problems.append(f"{target} missing after a kill (old copies: {len(olds)})")
            if olds:
                os.rename(olds[-1], target)
            continue
        cli_problems += check_export(target)
    leftovers_during = sorted(p.name for p in exports.glob(".cli.*"))
    subprocess.run(  # one export that is not killed: it removes the dead writers' temp folders
        [PYTHON, "-m", "app", "export", str(root), str(target), "-f", "lerobot", "--overwrite"],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    cli_problems += check_export(target)
    log(f"exports: REST {iterations} kills ({killed_mid} mid-export), CLI {cli_killed} kills")
    return {
        "iterations": iterations,
        "rest_export_seconds": round(full, 2),
        "rest_killed_mid_export": killed_mid,
        "rest_complete_but_unanswered": answer_lost,
        "rest_completed_exports_valid": not problems,
        "rest_problems": problems[:20],
        "rest_hidden_partials_left": len(hidden_partials),
        "cli_export_seconds": round(cli_full, 2),
        "cli_killed": cli_killed,
        "cli_target_missing_after_kill": missing_after,
        "cli_problems": cli_problems[:20],
        "cli_hidden_leftovers_before_last_export": leftovers_during[:10],
        "cli_hidden_leftovers": sorted(p.name for p in exports.glob(".cli.*"))[:10],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--iterations", type=int, default=200, help="server kills during corrections (0: skip)"
    )
    ap.add_argument("--export-iterations", type=int, default=40, help="kills during exports")
    ap.add_argument("--export-demos", type=int, default=12, help="demos in the export dataset")
    ap.add_argument("--export-frames", type=int, default=150, help="frames per export demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="work folder to keep (default: tmp)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="ropetwin-crash-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        ds = build_dataset(work / "ds", n_demos=2, n_frames=6)
        res = {"machine": describe()}
        if args.iterations > 0:
            res["corrections"] = crash_corrections(ds, args.iterations, seed=args.seed)
        eds = build_dataset(work / "eds", n_demos=args.export_demos, n_frames=args.export_frames)
        res["exports"] = crash_exports(eds, work / "exports", args.export_iterations, args.seed)
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
