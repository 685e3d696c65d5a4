import numpy as np
import pytest

from core.data.polyline import arc_fraction
from core.data.polyline import resample_polyline as resample
from core.perception.skeleton import point_fraction


def test_resample_even_spacing_and_ends():
    t = np.linspace(0, np.pi, 37) ** 1.7  # uneven input spacing
    nodes = np.column_stack([np.cos(t), np.sin(t), 0.1 * t])
    out = resample(nodes, 100)
    assert out.shape == (100, 3)
    np.testing.assert_allclose(out[0], nodes[0])
    np.testing.assert_allclose(out[-1], nodes[-1])
    seg = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert seg.std() / seg.mean() < 0.02
    # every output point lies on the input polyline
    frac = arc_fraction(out)
    np.testing.assert_allclose(frac, np.linspace(0, 1, 100), atol=0.01)


def test_resample_straight_line_exact():
    nodes = np.array([[0.0, 0, 0], [0.3, 0, 0], [1.0, 0, 0]])
    out = resample(nodes, 11)
    np.testing.assert_allclose(out[:, 0], np.linspace(0, 1, 11))


def test_resample_rejects_bad_input():
    with pytest.raises(ValueError):
        resample(np.zeros((1, 3)), 10)
    with pytest.raises(ValueError):
        resample(np.zeros((5, 3)), 10)  # zero length


def test_point_fraction():
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    assert point_fraction(nodes, np.array([0.5, 0.1, 0])) == pytest.approx(0.25)
    assert point_fraction(nodes, np.array([1.2, 0.5, 0])) == pytest.approx(0.75)
