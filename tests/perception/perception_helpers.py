"""Drawing and rendering helpers of the perception tests (a module of its own name: `from
conftest import` finds whichever conftest was imported first when several test folders run)."""

from __future__ import annotations

import json

import numpy as np


def draw_polyline(shape: tuple[int, int], pts: np.ndarray, width: int) -> np.ndarray:
    import cv2

    m = np.zeros(shape, np.uint8)
    cv2.polylines(m, [np.round(pts).astype(np.int32)], False, 255, width)
    return m


def render_layout(tmp, name, layout, cameras=None, colour=(0.8, 0.2, 0.2), seed=0, **kw):
    from core.synth.render import default_wrist_cameras, render_snapshot

    cams = cameras if cameras is not None else default_wrist_cameras(4)
    d = tmp / name
    render_snapshot(
        d, layout.centerline, layout.radius, colour, cams, rng=np.random.default_rng(seed), **kw
    )
    (d / "truth.json").write_text(json.dumps([c.to_dict() for c in layout.crossings]))
    np.save(d / "truth_centerline.npy", layout.centerline)
    return d


def imperfect_masks(src, dst, seed: int = 0):
    """Copy a snapshot with each mask.png spoilt the way a real segmenter (SAM2 or a person)
    spoils it, not the renderer's exact silhouette: the outline 1 px too wide on one side of a
    random line and 1 px too narrow on the other, a few pixels missing inside the rope, and a
    few small false blobs on the table."""
    import cv2

    from core.data.snapshot import read_snapshot, write_snapshot

    snap = read_snapshot(src)
    rng = np.random.default_rng(seed)
    masks = {}
    for cam in snap.cameras:
        m = snap.mask(cam.name).astype(np.uint8)
        h, w = m.shape
        kernel = np.ones((3, 3), np.uint8)
        wide, narrow = cv2.dilate(m, kernel), cv2.erode(m, kernel)
        yy, xx = np.mgrid[0:h, 0:w]
        angle = rng.uniform(0, np.pi)
        side = (xx - w / 2) * np.cos(angle) + (yy - h / 2) * np.sin(angle) > 0
        out = np.where(side, wide, narrow).astype(bool)
        rope = np.argwhere(out)
        for y, x in rope[rng.choice(len(rope), size=min(6, len(rope)), replace=False)]:
            out[y : y + 2, x : x + 2] = False  # holes
        for _ in range(3):  # false blobs away from the rope
            y, x = int(rng.integers(0, h - 4)), int(rng.integers(0, w - 4))
            if not m[max(0, y - 8) : y + 12, max(0, x - 8) : x + 12].any():
                out[y : y + 4, x : x + 4] = True
        masks[cam.name] = out
    write_snapshot(
        dst,
        snap.cameras,
        {c.name: snap.rgb(c.name) for c in snap.cameras},
        {c.name: snap.depth(c.name) for c in snap.cameras},
        masks,
    )
    for name in ("truth.json", "truth_centerline.npy"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst
