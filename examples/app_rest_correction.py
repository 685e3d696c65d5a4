"""Correct a skeleton through the inspector's REST API.

    .venv/bin/python examples/app_rest_correction.py [API_URL | DATASET] [DEMO_ID]
Talks to a running `ropetwin serve` at API_URL (default http://127.0.0.1:8081), or, given a
dataset folder, starts the inspector on it first (app.launch, as `ropetwin serve` does) and
stops it at the end. Flips the first crossing of the demo on top of its latest revision; a 409
means someone saved in between: read the new latest revision and decide again. Open browsers
show the change.
"""

from __future__ import annotations

import sys
from pathlib import Path

import httpx


def flip_first_crossing(api: str, demo_id: str | None) -> None:
    with httpx.Client(base_url=api, timeout=60) as h:
        demos = h.get("/api/demos").json()
        demo_id = demo_id or demos[0]["id"]  # worst warnings first
        skel = h.get(f"/api/demos/{demo_id}/skeleton").json()
        if not skel["crossings"]:
            sys.exit(f"{demo_id} has no crossing to flip")
        body = {
            "base": skel["revision"],
            "author": "example script",
            "edits": [{"op": "flip", "crossing": 0}],
        }
        r = h.post(f"/api/demos/{demo_id}/corrections", json=body)
        if r.status_code == 409:
            sys.exit(f"stale base: {r.json()['message']}")
        r.raise_for_status()
        print(f"{demo_id}: saved revision {r.json()['revision']}")
        for rev in h.get(f"/api/demos/{demo_id}/revisions").json():
            print(rev["number"], rev["author"], rev["edits"], rev["code_version"])


if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8081"
    demo = sys.argv[2] if len(sys.argv) > 2 else None
    if (Path(target) / "dataset.json").is_file():
        from app.launch import launch

        running = launch(target, port=0, api_port=0)
        try:
            flip_first_crossing(running.api_url, demo)
        finally:
            running.stop()
    else:
        flip_first_crossing(target, demo)
