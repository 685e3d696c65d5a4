"""The grid k-nearest-neighbour search gives exactly what a k-d tree query gives."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from core.perception.neighbours import knn_distances


def _tree(P: np.ndarray, k: int) -> np.ndarray:
    return cKDTree(P).query(P, k=k + 1)[0][:, 1:]


def _rope_like(rng: np.random.Generator) -> np.ndarray:
    """A voxel-thinned tube surface (like the fused cloud) plus isolated flying points."""
    t = rng.uniform(0, 2 * np.pi, 6000)
    a = rng.uniform(0, np.pi, 6000)
    centre = np.column_stack([0.1 * np.cos(t), 0.06 * np.sin(2 * t), np.zeros_like(t)])
    P = centre + 0.005 * np.column_stack([np.cos(a), np.zeros_like(a), np.sin(a)])
    P = np.unique(np.round(P / 0.0015), axis=0) * 0.0015 + rng.normal(0, 2e-4, (1, 3))
    flying = rng.uniform(-0.15, 0.15, (25, 3))
    return np.concatenate([P, flying])


@pytest.mark.parametrize("cell", [0.0015, 0.003, 0.01])
@pytest.mark.parametrize("k", [1, 8, 12])  # k <= 8: the branch-free 8 minima; 12: insertion
def test_matches_kdtree_on_a_rope_cloud_with_outliers(cell, k):
    P = _rope_like(np.random.default_rng(3))
    got = knn_distances(P, k, cell)
    np.testing.assert_allclose(got, _tree(P, k), rtol=0, atol=1e-12)


def test_matches_kdtree_on_uniform_and_spread_out_points():
    rng = np.random.default_rng(5)
    P = rng.uniform(-1, 1, (3000, 3))
    np.testing.assert_allclose(knn_distances(P, 5, 0.05), _tree(P, 5), atol=1e-12)
    # two clusters 1 km apart with a tiny cell: the grid is coarsened, still exact
    Q = np.concatenate([rng.normal(0, 0.01, (300, 3)), rng.normal(1000, 0.01, (300, 3))])
    np.testing.assert_allclose(knn_distances(Q, 4, 1e-4), _tree(Q, 4), atol=1e-9)


def test_fewer_points_than_k_gives_inf():
    P = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    d = knn_distances(P, 3, 0.5)
    np.testing.assert_allclose(d[:, :2], _tree(P, 2))
    assert np.isinf(d[:, 2]).all()


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="n, 3"):
        knn_distances(np.zeros((4, 2)), 2, 0.1)
    with pytest.raises(ValueError, match="non-finite"):
        knn_distances(np.array([[0.0, 0, np.nan], [1, 1, 1]]), 1, 0.1)
