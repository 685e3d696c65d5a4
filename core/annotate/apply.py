"""What "Apply" does: a corrected skeleton becomes the demo's new starting rope (a revision).

`particles_from_skeleton` is the geometry (over strands on top, then arc-length resampling to
the rope's particle count); `current_skeleton` and `apply_edits` are the same steps the
inspector takes, for scripts that correct a demo without the app.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.annotate.edit import EditableSkeleton
from core.annotate.lift import lift_over_strands
from core.data.demo import Demo
from core.data.polyline import resample_polyline
from core.data.revisions import Revision, StaleRevisionError
from core.data.rope_params import RopeParams


def particles_from_skeleton(skel: EditableSkeleton, params: RopeParams) -> np.ndarray:
    """(N, 3) particles of a corrected skeleton: over strands lifted, then resampled to N."""
    lifted = lift_over_strands(skel.nodes, skel.to_arclength(), params.radius)
    return resample_polyline(np.asarray(lifted, dtype=np.float64), params.n_particles)


def current_skeleton(demo: Demo, revision: int | None = None) -> EditableSkeleton:
    """The skeleton a correction starts from: revision `revision` (latest when None), or the
    derived perception's when the demo has no revision. LookupError when it has neither."""
    from core.perception.derived import read_perception

    store = demo.revisions()
    rev = store.latest() if revision is None else store.get(revision)
    if rev is not None:
        return EditableSkeleton.from_arclength(rev.skeleton, list(rev.crossings))
    res = read_perception(demo)
    if res is None:
        raise LookupError(f"demo {demo.id!r} has no perception result and no revision")
    return EditableSkeleton.from_arclength(res.skeleton.nodes, res.crossings)


def apply_edits(
    demo: Demo,
    edits: list[dict[str, Any]],
    author: str,
    base: int | None = None,
    code_version: str | None = None,
) -> Revision:
    """Apply `edits` on top of revision `base` (None = the raw perception) and save the result
    as the demo's next revision; its particles are what the playback will start from.

    Raises EditError for an edit that does not apply, StaleRevisionError when `base` is not the
    latest revision (someone saved in between).
    """
    store = demo.revisions()
    latest = store.latest_number()
    if base != latest:
        raise StaleRevisionError(base, latest)
    new = current_skeleton(demo, base).apply_all(edits)  # base is the latest (None: perception)
    return store.append(
        base=base,
        author=author,
        edits=edits,
        skeleton=new.nodes,
        crossings=new.to_arclength(),
        particles=particles_from_skeleton(new, demo.rope_params()),
        code_version=code_version,
    )
