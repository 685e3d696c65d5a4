"""Shared fixtures: synthetic snapshots rendered once per session with core.synth."""

from __future__ import annotations

import json

import numpy as np
import pytest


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


@pytest.fixture(scope="session")
def layouts():
    from core.synth.knots import make_layout

    return {
        "overhand": make_layout("overhand", 0.8, 0.005, np.random.default_rng(0)),
        "loop": make_layout("loop", 0.8, 0.005, np.random.default_rng(1)),
        "s_curve": make_layout("s_curve", 0.7, 0.005, np.random.default_rng(3)),
    }


@pytest.fixture(scope="session")
def snapshots(tmp_path_factory, layouts):
    tmp = tmp_path_factory.mktemp("snapshots")
    return {k: render_layout(tmp, k, lay) for k, lay in layouts.items()}
