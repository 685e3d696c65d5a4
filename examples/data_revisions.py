"""Corrections as append-only revisions: two editors, one stale save refused, then a restore.

.venv/bin/python examples/data_revisions.py [--out /tmp/ropetwin_revisions]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from core.data.revisions import StaleRevisionError
from core.data.store import Dataset
from core.perception.derived import initial_particles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_revisions"))
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    ds = Dataset.create(args.out, "revisions-demo", {"rope_a": {"length": 1.0}})
    poses = np.zeros((10, 16))
    poses[:, [6, 14, 7, 15]] = 1.0
    demo = ds.add_demo("demo_000", "rope_a", "train", "real", poses)
    line = np.stack([np.linspace(-0.5, 0.5, 100), np.zeros(100), np.full(100, 0.005)], 1)
    store = demo.revisions()

    base = store.latest_number()  # both editors open the demo at the same time
    r1 = store.append(
        base,
        "ana",
        [{"op": "lift_node", "node": 40, "dz": 0.01}],
        line[::10],
        [],
        line + [0, 0, 0.001],
    )
    print(f"ana saved revision {r1.number} on top of {r1.base}")
    try:
        store.append(base, "ben", [{"op": "move_end"}], line[::10], [], line)
    except StaleRevisionError as exc:
        print(f"ben's save refused: {exc} (the app answers 409 and reloads)")
    r2 = store.append(store.latest_number(), "ben", [{"op": "move_end"}], line[::10], [], line)
    print(f"ben saved revision {r2.number} on top of {r2.base}")
    r3 = store.restore(1, author="ana")
    print(f"ana restored revision 1 as revision {r3.number}")
    print("history:", [(r.number, r.author, r.edits[0]["op"]) for r in store.list()])
    print("current initial z of particle 40:", initial_particles(demo)[40, 2])
    demo.set_review("reviewed", by="ana")
    print("review:", demo.review())


if __name__ == "__main__":
    main()
