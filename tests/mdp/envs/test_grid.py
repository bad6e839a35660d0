import numpy as np
import pytest

from pymc_birl import envs


def test_gridworld_transitions():
    mdp = envs.gridworld(3, 3, slip=0.2, sparse=False)
    t = mdp.transition_matrix
    labels = mdp.state_labels
    centre = labels.index((1, 1))
    up = 0
    # intended move up with 0.8, left/right 0.1 each
    assert t[centre, up, labels.index((0, 1))] == pytest.approx(0.8)
    assert t[centre, up, labels.index((1, 0))] == pytest.approx(0.1)
    assert t[centre, up, labels.index((1, 2))] == pytest.approx(0.1)
    corner = labels.index((0, 0))
    # up from the corner hits the border (stay, 0.8) and slips left (stay, 0.1) or right
    assert t[corner, up, corner] == pytest.approx(0.9)
    assert t[corner, up, labels.index((0, 1))] == pytest.approx(0.1)


def test_walls_block_and_are_not_states():
    mdp = envs.gridworld(2, 3, slip=0.0, walls=[(0, 1)])
    assert mdp.n_states == 5 and (0, 1) not in mdp.state_labels
    t = mdp.transition_matrix
    s = mdp.state_labels.index((0, 0))
    right = 3
    assert t[s, right, s] == 1.0  # bumped into the wall


def test_auto_sparse_and_errors():
    assert envs.gridworld(20, 20).is_sparse
    assert not envs.gridworld(5, 5).is_sparse
    with pytest.raises(ValueError, match="slip must lie"):
        envs.gridworld(3, 3, slip=1.5)
    with pytest.raises(ValueError, match="walls: cell"):
        envs.gridworld(3, 3, walls=[(5, 5)])
    with pytest.raises(ValueError, match="terminal_cells"):
        envs.gridworld(3, 3, walls=[(1, 1)], terminal_cells=[(1, 1)])


def test_large_sparse_gridworld_is_linear_in_memory():
    mdp = envs.gridworld(100, 100)
    assert mdp.n_states == 10_000
    assert mdp.n_transitions <= 3 * 4 * 10_000


def test_chain_and_random_mdp():
    mdp = envs.chain(4, slip=0.25)
    np.testing.assert_allclose(mdp.transition_matrix[1, 1], [0.25, 0, 0.75, 0])
    rmdp = envs.random_mdp(30, 2, 5, rng=np.random.default_rng(0))
    assert rmdp.n_transitions == 30 * 2 * 5
    with pytest.raises(ValueError, match="branching"):
        envs.random_mdp(3, 2, 5)


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "name"),
    [
        ((2.5, 3), {}, TypeError, "n_rows"),
        ((3, True), {}, TypeError, "n_cols"),
        ((3, -1), {}, ValueError, "n_cols"),
        ((3, 3), {"sparse": "yes"}, TypeError, "sparse"),
        ((3, 3), {"slip": "0.2"}, TypeError, "slip"),
        ((3, 3), {"walls": [(0.5, 1)]}, TypeError, "walls"),
        ((3, 3), {"walls": [(0, 1, 2)]}, ValueError, "walls"),
        ((3, 3), {"terminal_cells": [(2.0, 2.5)]}, TypeError, "terminal_cells"),
        ((3, 3), {"terminal_cells": [2]}, TypeError, "terminal_cells"),
    ],
)
def test_gridworld_rejects_bad_options(args, kwargs, error, name):
    with pytest.raises(error, match=name):
        envs.gridworld(*args, **kwargs)


def test_gridworld_accepts_numpy_integers():
    mdp = envs.gridworld(np.int64(2), np.int32(3), walls=[(np.int64(0), 1)])
    assert mdp.n_states == 5
