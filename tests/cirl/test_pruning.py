"""Alpha-vector pruning keeps the upper envelope and only what it needs."""

import numpy as np
import pytest

from pymc_birl.cirl import pointwise_dominance_filter, prune_vectors, upper_envelope


def _grid_beliefs(d, n):
    """A dense grid of the simplex (an independent check of the envelope)."""
    if d == 2:
        x = np.linspace(0, 1, n)
        return np.stack([1 - x, x], axis=1)
    pts = [(i / n, j / n, 1 - (i + j) / n) for i in range(n + 1) for j in range(n + 1 - i)]
    return np.asarray(pts)


@pytest.mark.parametrize("d", [2, 3])
def test_envelope_is_preserved_and_minimal(d, rng):
    grid = _grid_beliefs(d, 4000 if d == 2 else 120)
    for _ in range(20):
        v = rng.normal(size=(int(rng.integers(2, 30)), d))
        v = np.vstack([v, v[:2]])  # duplicates
        keep = prune_vectors(v)
        np.testing.assert_allclose(
            upper_envelope(v[keep], grid), upper_envelope(v, grid), atol=1e-12
        )
        # every kept vector is the unique best somewhere on the grid
        best = np.argmax(grid @ v[keep].T, axis=1)
        assert set(best.tolist()) == set(range(keep.size))


def test_dominated_by_a_mixture_is_dropped():
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.3, 0.3, 0.3]])
    assert prune_vectors(v).tolist() == [0, 1, 2]
    v[3] = 0.34
    assert prune_vectors(v).tolist() == [0, 1, 2, 3]


def test_pointwise_filter_keeps_first_duplicate():
    v = np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 2.0], [0.0, 1.0]])
    assert pointwise_dominance_filter(v).tolist() == [0, 2]


def test_single_theta_and_errors():
    assert prune_vectors(np.array([[1.0], [3.0], [2.0]])).tolist() == [1]
    with pytest.raises(ValueError, match="shape"):
        prune_vectors(np.zeros(3))
