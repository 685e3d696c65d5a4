"""RopeParams validation, serialisation and the four presets (no simulation)."""

from __future__ import annotations

import json

import pytest

from core.data.rope_params import ROPE_PRESETS, RopeParams


def test_round_trip_through_json():
    for p in ROPE_PRESETS.values():
        d = json.loads(json.dumps(p.to_dict()))
        assert RopeParams.from_dict(d) == p


def test_presets_differ_and_rope_d_is_stiffest():
    assert sorted(ROPE_PRESETS) == ["rope_a", "rope_b", "rope_c", "rope_d"]
    ps = list(ROPE_PRESETS.values())
    for key in ("length", "radius", "colour", "bend_stiffness"):
        assert len({getattr(p, key) for p in ps}) == 4, key
    d = ROPE_PRESETS["rope_d"]
    others = [p for n, p in ROPE_PRESETS.items() if n != "rope_d"]
    assert all(d.bend_stiffness >= 3 * p.bend_stiffness for p in others)
    assert all(d.twist_stiffness > p.twist_stiffness for p in others)


@pytest.mark.parametrize(
    "change",
    [
        {"length": 0.0},
        {"radius": -0.001},
        {"mass_per_m": float("nan")},
        {"bend_stiffness": -1.0},
        {"friction": float("inf")},
        {"n_particles": 2},
        {"colour": (1.0, 2.0, 0.0)},
    ],
)
def test_invalid_values_are_rejected(change):
    with pytest.raises(ValueError):
        RopeParams(**change)


def test_unknown_key_is_rejected():
    with pytest.raises(ValueError, match="unknown keys"):
        RopeParams.from_dict({"length": 1.0, "colour_name": "red"})
