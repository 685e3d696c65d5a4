"""Correct a skeleton through the inspector's REST API (a running `ropetwin serve`).

    .venv/bin/python examples/app_rest_correction.py [API_URL] [DEMO_ID]
Flips the first crossing of the demo on top of its latest revision; a 409 means someone saved
in between: read the new latest revision and decide again. Open browsers show the change.
"""

from __future__ import annotations

import sys

import httpx

if __name__ == "__main__":
    api = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8081"
    with httpx.Client(base_url=api, timeout=60) as h:
        demos = h.get("/api/demos").json()
        demo_id = sys.argv[2] if len(sys.argv) > 2 else demos[0]["id"]  # worst warnings first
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
