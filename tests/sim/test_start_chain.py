"""The twin's start chain (core.sim.geometry.fit_chain): rest-length links along the rope,
strands apart by the clearance, the crossing kept and lifted only as far as that needs."""

from __future__ import annotations

import numpy as np

from core.data.rope_params import RopeParams
from core.fidelity.rope_distance import rope_distance
from core.sim.geometry import crossings, fit_chain, min_self_distance, resample_to_rest


def _tight_loop(params: RopeParams, n: int = 100) -> np.ndarray:
    """A small loop (radius 4 r) whose upper strand lies only 1.6 r above the lower one."""
    r = params.radius
    th = np.linspace(-0.4 * np.pi, 2.4 * np.pi, 400)
    loop = np.stack([4 * r * np.sin(th) + 1.6 * r * th, 4 * r * (1 - np.cos(th))], axis=1)
    tail = (params.length - np.sum(np.linalg.norm(np.diff(loop, axis=0), axis=1))) / 2
    a = loop[0] + tail * np.array([-1.0, 0.0])
    b = loop[-1] + tail * np.array([1.0, 0.0])
    xy = np.concatenate([a[None], loop, b[None]])
    pts = np.concatenate([xy, np.full((len(xy), 1), r)], axis=1)
    top = np.argmin(np.abs(th - 2.0 * np.pi)) + 1  # the later strand crosses over the earlier
    pts[:, 2] += 0.6 * r * np.exp(-0.5 * ((np.arange(len(pts)) - top) / 20.0) ** 2)
    return resample_to_rest(pts, n, params.length)


def test_chain_has_rest_links_clearance_and_the_crossing():
    p = RopeParams()
    rope = _tight_loop(p)
    n = 34
    chain = fit_chain(rope, p, n, clearance=2.32)
    links = np.linalg.norm(np.diff(chain, axis=0), axis=1)
    np.testing.assert_allclose(links, p.length / (n - 1), rtol=1e-3)
    assert min_self_distance(chain, p.radius) >= 2.3 * p.radius
    assert chain[:, 2].min() >= p.radius
    want = [top for _, _, top in crossings(rope)]
    assert want and [top for _, _, top in crossings(chain)] == want


def test_chain_stays_on_the_rope_and_lifts_the_crossing_only_as_needed():
    p = RopeParams()
    rope = _tight_loop(p)
    chain = fit_chain(rope, p, 34, clearance=2.32)
    assert rope_distance(rope, chain).mean <= 0.5 * p.radius
    # the upper strand's joints end about a contact distance above the lower strand on the
    # table (a third of a radius more: the crossing can lie between two joints), no higher
    assert chain[:, 2].max() <= (1.04 + 2.32 + 0.33) * p.radius
