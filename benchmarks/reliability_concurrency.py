"""Concurrency: several clients editing at once through the real server, on one demo and on
different demos. Every accepted edit must be in the revision log exactly once, stale bases must
get 409, and the final state must equal a replay of the log from the perception skeleton.

Half of the clients are REST clients, half are viser tabs (headless websocket clients that
send the GUI messages a browser sends). REST clients post `move` edits (each carries a unique
tag) on the base they last saw; on 409 they re-read the latest revision and try again with a
new edit. Every 5th request is sent on a deliberately stale base, which must get 409.
A tab clicks "Flip over/under" then "Apply" (author `tab<i>`); the app refuses an Apply on a
stale view ("Someone saved first", the pending edit kept) and the tab then goes back to the
latest revision through the Revision dropdown and tries again. Every 5th tab edit is made
while viewing an older revision (picked in the Revision dropdown), which must be refused.
`--ws-clients` idle tabs may stay connected too, receiving the updates.

    .venv/bin/python benchmarks/reliability_concurrency.py [--clients 4] [--edits 250]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import httpx  # noqa: E402
import numpy as np  # noqa: E402
from bench_machine import describe  # noqa: E402
from reliability_helpers import (  # noqa: E402
    build_dataset,
    check_dataset,
    move_edit,
    replay_revisions,
    start_server,
)


def rest_client(
    api: str, demo_id: str, n_edits: int, client: int, out: dict, barrier: threading.Barrier
) -> None:
    """Make `n_edits` accepted edits; count 409s; send a stale base every 5th request."""
    accepted: list[tuple[int, int]] = []  # (revision, tag)
    stale_ok = stale_bad = conflicts = errors = 0
    latencies = []
    tag = client * 1_000_000
    with httpx.Client(timeout=60) as http:
        base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
        barrier.wait()
        sent = 0
        while len(accepted) < n_edits:
            sent += 1
            tag += 1
            deliberate = sent % 5 == 0 and base is not None
            use_base = (base - 1 if base > 1 else None) if deliberate else base
            body = {"base": use_base, "author": f"c{client}", "edits": [move_edit(tag % 40, tag)]}
            t = time.perf_counter()
            r = http.post(f"{api}/api/demos/{demo_id}/corrections", json=body)
            latencies.append(time.perf_counter() - t)
            if r.status_code == 200:
                if deliberate:
                    stale_bad += 1  # a stale base was accepted: a lost update
                base = r.json()["revision"]
                accepted.append((base, tag))
            elif r.status_code == 409:
                if deliberate:
                    stale_ok += 1
                else:
                    conflicts += 1
                base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
            else:
                errors += 1
                if errors > 20:
                    break
    out[client] = {
        "kind": "rest",
        "demo": demo_id,
        "accepted": accepted,
        "conflicts_409": conflicts,
        "deliberate_stale_refused": stale_ok,
        "deliberate_stale_accepted": stale_bad,
        "errors": errors,
        "latencies": latencies,
    }


RAW_LABEL, LATEST = "perception (raw)", "latest"  # app/ui/panels/fix.py's Revision options
REPLIES = ("Saved", "Someone saved first", "Error", "Nothing to apply")


def tab_client(
    port: int, demo_id: str, n_edits: int, client: int, out: dict, barrier: threading.Barrier
) -> None:
    """A viser tab making `n_edits` accepted Flip + Apply edits through the GUI messages."""
    from reliability_ws import ViserWsClient

    accepted: list[tuple[int, None]] = []
    stale_ok = stale_bad = conflicts = errors = kept = 0
    latencies: list[float] = []
    problems: list[str] = []
    tab = ViserWsClient(port).connect()

    def status() -> str:
        return tab.markdown_with("pending edits (") or ""

    def on_latest() -> bool:
        st = status()
        return "pending edits (0)" in st and "(not latest)" not in st

    def choose_revision(label: str) -> None:
        tab.send_update(tab.wait_for_gui("Revision"), value=label)

    try:
        tab.wait_for_gui("Apply")
        tab.send_update(tab.wait_for_gui("Author"), value=f"tab{client}")
        tab.wait_until(lambda: tab.markdown_with("rope **"), "a demo opened")
        if not tab.markdown_with(f"`{demo_id}`"):

            def label() -> str | None:
                opts = tab.prop("Demo", "options") or []
                return next((o for o in opts if re.search(rf"\b{demo_id}\b", o)), None)

            tab.send_update(tab.gui["Demo"], value=tab.wait_until(label, "the demo list"))
        tab.wait_until(lambda: tab.markdown_with(f"`{demo_id}`"), f"{demo_id} opened")
        tab.wait_until(on_latest, "the Fix status")
        barrier.wait()
        sent = 0
        while len(accepted) < n_edits and errors <= 20:
            sent += 1
            deliberate = False
            if sent % 5 == 0:
                older = [o for o in (tab.prop("Revision", "options") or [])[2:] if o[:1] == "r"]
                if older:
                    deliberate = True
                    choose_revision(older[0])
                    tab.wait_until(lambda: "(not latest)" in status(), "viewing an old revision")
            k = tab.n_notifications()
            tab.click("Flip over/under")

            def flip_done(k: int = k) -> bool:  # other news (a playback rebuild) is not an answer
                with tab._lock:
                    refused = any(title == "Error" for title, _ in tab.notifications[k:])
                return "pending edits (1)" in status() or refused

            tab.wait_until(flip_done, "the flip")
            if "pending edits (1)" not in status():
                errors += 1
                problems.append(f"tab{client}: flip refused: {tab.notifications[k:]}")
                continue
            k = tab.n_notifications()
            t = time.perf_counter()
            tab.click("Apply")
            title, body = tab.wait_new_notification(k, REPLIES)
            latencies.append(time.perf_counter() - t)
            if title == "Saved":
                hit = re.search(r"revision (\d+) of (\S+)", body)
                if hit is None or hit.group(2) != demo_id:
                    problems.append(f"tab{client}: odd Saved notification {body!r}")
                    errors += 1
                    continue
                accepted.append((int(hit.group(1)), None))
                if deliberate:
                    stale_bad += 1  # an Apply on an old revision overwrote the latest one
                    problems.append(f"tab{client}: Apply on an old revision was saved")
                    choose_revision(LATEST)
                    tab.wait_until(on_latest, "back on the latest revision")
            elif title == "Someone saved first":
                if deliberate:
                    stale_ok += 1
                else:
                    conflicts += 1
                if "pending edits (1)" in status():
                    kept += 1  # the refused edit is still there to redo
                if not deliberate:  # the dropdown says "latest": view a fixed revision, come back
                    pick = tab.wait_until(
                        lambda: next(
                            (o for o in (tab.prop("Revision", "options") or []) if o[:1] == "r"),
                            None,
                        ),
                        "a saved revision in the list",
                    )
                    choose_revision(pick)
                    tab.wait_until(
                        lambda: "(not latest)" in status() and "pending edits (0)" in status(),
                        "edits dropped",
                    )
                choose_revision(LATEST)
                tab.wait_until(on_latest, "back on the latest revision")
            else:
                errors += 1
                problems.append(f"tab{client}: {title}: {body}")
    except Exception as exc:  # a wait that timed out: report it, do not hang the run
        errors += 1
        problems.append(
            f"tab{client}: {type(exc).__name__}: {exc} (status {status()!r}; "
            f"Revision shows {tab.prop('Revision', 'value')!r}; "
            f"last notifications {tab.notifications[-3:]!r})"
        )
    finally:
        tab.close()
    out[client] = {
        "kind": "tab",
        "demo": demo_id,
        "author": f"tab{client}",
        "accepted": accepted,
        "conflicts_409": conflicts,
        "deliberate_stale_refused": stale_ok,
        "deliberate_stale_accepted": stale_bad,
        "refused_edit_kept": kept,
        "errors": errors,
        "latencies": latencies,
        "problems": problems + ([f"tab{client}: {tab.error}"] if tab.error else []),
    }


def run_mode(
    root: Path, demos: list[str], n_edits: int, ws_clients: int = 0, tabs: int = 0
) -> dict[str, Any]:
    """One server, len(demos) clients (client i edits demos[i]); checks the log afterwards.

    Clients 1, 3, ... (the odd ones, `tabs` of them) are viser tabs, the others REST clients.
    """
    tab_ids = set(range(1, 2 * tabs, 2))
    if max(tab_ids, default=0) >= len(demos):
        raise ValueError(f"{tabs} tabs need at least {2 * tabs} clients")
    server = start_server(root)
    ws = None
    try:
        if ws_clients:
            from reliability_ws import WsFleet

            ws = WsFleet(server.viser_port, ws_clients)
            ws.start()
        out: dict[int, dict] = {}
        barrier = threading.Barrier(len(demos), timeout=120)
        threads = [
            threading.Thread(
                target=tab_client if i in tab_ids else rest_client,
                args=(server.viser_port if i in tab_ids else server.api_url, d, n_edits, i),
                kwargs={"out": out, "barrier": barrier},
            )
            for i, d in enumerate(demos)
        ]
        t0 = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        seconds = time.perf_counter() - t0
        served = {
            d: httpx.get(f"{server.api_url}/api/demos/{d}/skeleton", timeout=60).json()
            for d in set(demos)
        }
        ws_stats = ws.stop() if ws is not None else None
        ws = None
    finally:
        if ws is not None:
            ws.stop()
        server.stop()
    problems: list[str] = [p for c in out.values() for p in c.get("problems", [])]
    if len(out) != len(demos):
        problems.append(f"only {len(out)} of {len(demos)} clients finished")
    report = check_dataset(root)
    problems += report["problems"]
    for d in sorted(set(demos)):
        log = report["revisions"][d]
        tags = [e["tag"] for rev in log for e in rev["edits"] if e.get("tag") is not None]
        accepted = [
            (n, t, c["kind"], c.get("author"))
            for c in out.values()
            if c["demo"] == d
            for n, t in c["accepted"]
        ]
        if len(log) != len(accepted):
            problems.append(f"{d}: {len(log)} revisions in the log, {len(accepted)} accepted")
        if sorted(n for n, *_ in accepted) != sorted(rev["number"] for rev in log):
            problems.append(f"{d}: accepted revision numbers differ from the log's")
        by_number = {rev["number"]: rev for rev in log}
        for n, t, kind, author in accepted:
            rev = by_number.get(n)
            if rev is None:
                problems.append(f"{d}: accepted revision {n} ({kind}) is not in the log")
            elif kind == "rest" and [e.get("tag") for e in rev["edits"]] != [t]:
                problems.append(f"{d}: accepted edit {t} is not revision {n}")
            elif kind == "tab" and (
                rev["author"] != author or [e.get("op") for e in rev["edits"]] != ["flip"]
            ):
                problems.append(f"{d}: revision {n} is not {author}'s flip")
        if len(set(tags)) != len(tags):
            problems.append(f"{d}: some edit appears twice in the log")
        replayed, stored = replay_revisions(root, d)
        if not np.allclose(replayed, stored, atol=1e-9):
            problems.append(f"{d}: final skeleton differs from a replay of the log")
        if not np.allclose(np.asarray(served[d]["nodes"]), stored, atol=1e-6):
            problems.append(f"{d}: served skeleton differs from the last revision")
        if served[d]["revision"] != len(log):
            problems.append(
                f"{d}: server says revision {served[d]['revision']}, log has {len(log)}"
            )
    lat = [x for c in out.values() if c["kind"] == "rest" for x in c["latencies"]]
    tab_lat = [x for c in out.values() if c["kind"] == "tab" for x in c["latencies"]]
    res = {
        "clients": len(demos),
        "demos": sorted(set(demos)),
        "edits_per_client": n_edits,
        "accepted": sum(len(c["accepted"]) for c in out.values()),
        "conflicts_409": sum(c["conflicts_409"] for c in out.values()),
        "deliberate_stale_refused": sum(c["deliberate_stale_refused"] for c in out.values()),
        "deliberate_stale_accepted": sum(c["deliberate_stale_accepted"] for c in out.values()),
        "errors": sum(c["errors"] for c in out.values()),
        "per_kind": {
            kind: {
                key: sum(c[key] for c in out.values() if c["kind"] == kind)
                for key in (
                    "conflicts_409",
                    "deliberate_stale_refused",
                    "deliberate_stale_accepted",
                    "errors",
                )
            }
            | {
                "clients": sum(1 for c in out.values() if c["kind"] == kind),
                "accepted": sum(len(c["accepted"]) for c in out.values() if c["kind"] == kind),
            }
            for kind in ("rest", "tab")
        },
        "tab_refused_edit_kept": sum(c.get("refused_edit_kept", 0) for c in out.values()),
        "seconds": round(seconds, 1),
        "post_latency_ms_median": round(1000 * statistics.median(lat), 1) if lat else None,
        "post_latency_ms_p99": round(1000 * float(np.percentile(lat, 99)), 1) if lat else None,
        "tab_apply_ms_median": round(1000 * statistics.median(tab_lat), 1) if tab_lat else None,
        "tab_apply_ms_p99": round(1000 * float(np.percentile(tab_lat, 99)), 1) if tab_lat else None,
        "problems": problems[:20],
    }
    if ws_stats is not None:
        res["websocket"] = ws_stats
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=4, help="clients in all (REST and tabs)")
    ap.add_argument("--tabs", type=int, default=2, help="how many of them are viser tabs")
    ap.add_argument("--edits", type=int, default=250, help="accepted edits per client")
    ap.add_argument("--ws-clients", type=int, default=0, help="extra idle viser tabs")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ropetwin-conc-"))
    try:
        res: dict[str, Any] = {"machine": describe()}
        ds = build_dataset(work / "same", n_demos=1, n_frames=6)
        res["same_demo"] = run_mode(
            ds, ["demo_000"] * args.clients, args.edits, args.ws_clients, args.tabs
        )
        print(json.dumps(res["same_demo"], indent=2), flush=True)
        ds = build_dataset(work / "diff", n_demos=args.clients, n_frames=6)
        ids = [f"demo_{i:03d}" for i in range(args.clients)]
        res["different_demos"] = run_mode(ds, ids, args.edits, args.ws_clients, args.tabs)
        print(json.dumps(res["different_demos"], indent=2), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
