"""CIRLGame: construction, validation, turn-based games, discretised priors."""

import numpy as np
import pytest

from pymc_birl.cirl import END, HUMAN, ROBOT, CIRLGame, discretize_prior, random_game


def _simple(n_s=2, n_h=2, n_r=2, n_k=2):
    t = np.zeros((n_s, n_h, n_r, n_s))
    t[..., 0] = 1.0
    r = np.zeros((n_s, n_h, n_r, n_k))
    return t, r


def test_shapes_and_defaults():
    t, r = _simple(3, 2, 4, 5)
    game = CIRLGame(t, r, horizon=2)
    assert (game.n_states, game.n_human_actions, game.n_robot_actions, game.n_thetas) == (
        3,
        2,
        4,
        5,
    )
    np.testing.assert_allclose(game.prior, np.full(5, 0.2))
    assert game.initial_state_dist.tolist() == [1.0, 0.0, 0.0]
    assert game.human_action_mask.all() and game.robot_action_mask.all()
    assert not game.is_turn_based
    assert game.thetas.tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError):
        game.transitions[0, 0, 0, 0] = 2.0  # read-only


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda t, r: (t[:, :, :, :1], r), r"shape \(S, A_H, A_R, S\)"),
        (lambda t, r: (t, r[..., :0]), "at least one theta"),
        (lambda t, r: (t, r[:, :1]), "rewards must have shape"),
    ],
)
def test_shape_errors(mutate, match):
    t, r = _simple()
    with pytest.raises(ValueError, match=match):
        CIRLGame(*mutate(t, r), horizon=1)


def test_transition_errors_name_the_row():
    t, r = _simple()
    t[1, 0, 1, 0] = 0.7
    with pytest.raises(ValueError, match=r"\(s, a_H, a_R\) = \(1, 0, 1\) sums to 0.7"):
        CIRLGame(t, r, horizon=1)
    t, r = _simple()
    t[0, 1, 0] = [1.5, -0.5]
    with pytest.raises(
        ValueError, match=r"negative entry -0.5 at \(s, a_H, a_R, s'\) = \(0, 1, 0, 1\)"
    ):
        CIRLGame(t, r, horizon=1)
    t, r = _simple()
    r[1, 1, 0, 1] = np.nan
    with pytest.raises(
        ValueError, match=r"non-finite entry at \(s, a_H, a_R, theta\) = \(1, 1, 0, 1\)"
    ):
        CIRLGame(t, r, horizon=1)


def test_prior_horizon_discount_errors():
    t, r = _simple()
    with pytest.raises(ValueError, match="prior must sum to 1"):
        CIRLGame(t, r, prior=[0.5, 0.6], horizon=1)
    with pytest.raises(ValueError, match="prior must be finite and non-negative; entry 1"):
        CIRLGame(t, r, prior=[1.5, -0.5], horizon=1)
    with pytest.raises(ValueError, match=r"prior must have shape \(2,\)"):
        CIRLGame(t, r, prior=[1.0], horizon=1)
    with pytest.raises(ValueError, match="needs discount < 1"):
        CIRLGame(t, r)
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        CIRLGame(t, r, horizon=0)
    with pytest.raises(ValueError, match="discount must lie in"):
        CIRLGame(t, r, discount=1.5, horizon=2)
    with pytest.raises(ValueError, match="initial_state 5 is outside"):
        CIRLGame(t, r, horizon=1, initial_state=5)
    with pytest.raises(ValueError, match="human_action_mask leaves state 1 without actions"):
        CIRLGame(t, r, horizon=1, human_action_mask=[[True, False], [False, False]])
    with pytest.raises(ValueError, match="robot_noop must be an action index"):
        CIRLGame(t, r, horizon=1, robot_noop=3)
    assert CIRLGame(t, r, discount=0.9).horizon is None


def test_turn_based_layout():
    th = np.zeros((3, 2, 3))
    th[0, :, 1] = 1.0
    tr = np.zeros((3, 3, 3))
    tr[1, :, 2] = 1.0
    rh = np.arange(3 * 2 * 4, dtype=float).reshape(3, 2, 4)
    rr = -np.arange(3 * 3 * 4, dtype=float).reshape(3, 3, 4)
    game = CIRLGame.turn_based(
        ["H", "R", "end"], th, tr, rh, rr, horizon=2, human_action_labels=["x", "y"]
    )
    assert game.is_turn_based and game.turn.tolist() == [HUMAN, ROBOT, END]
    assert (game.human_noop, game.robot_noop) == (2, 3)
    assert game.human_action_labels == ["x", "y", "noop"]
    assert game.human_action_mask.tolist() == [
        [True, True, False],
        [False, False, True],
        [False, False, True],
    ]
    assert game.robot_action_mask.tolist() == [
        [False, False, False, True],
        [True, True, True, False],
        [False, False, False, True],
    ]
    # H's move at state 0 pays its own reward and leads to 1; R's move at 1 leads to 2
    np.testing.assert_array_equal(game.rewards[0, 1, 3], rh[0, 1])
    np.testing.assert_array_equal(game.rewards[1, 2, 0], rr[1, 0])
    assert game.transitions[0, 0, 3, 1] == 1.0 and game.transitions[1, 2, 2, 2] == 1.0
    assert game.transitions[2, 2, 3, 2] == 1.0 and not game.rewards[2].any()
    assert game.reachable_states().tolist() == [
        [True, False, False],
        [False, True, False],
        [False, False, True],
    ]


def test_turn_based_errors():
    th = np.zeros((2, 2, 2))
    th[0, 0, 1] = 1.0  # action 1 of state 0 does not sum to 1
    tr = np.zeros((2, 1, 2))
    tr[1, 0, 1] = 1.0
    with pytest.raises(ValueError, match=r"human_transitions\[0\] row for action 1"):
        CIRLGame.turn_based(["H", "R"], th, tr, np.zeros((2, 2, 1)), np.zeros((2, 1, 1)), horizon=2)
    with pytest.raises(ValueError, match=r"turn\[1\] must be"):
        CIRLGame.turn_based(["H", "X"], th, tr, np.zeros((2, 2, 1)), np.zeros((2, 1, 1)), horizon=2)


def test_from_reward_function():
    t = np.ones((1, 1, 2, 1))
    game = CIRLGame.from_reward_function(
        t, lambda th: np.array([[[th, 1 - th]]]), [0.0, 0.25, 1.0], horizon=1
    )
    np.testing.assert_allclose(game.rewards[0, 0, 0], [0.0, 0.25, 1.0])
    np.testing.assert_allclose(game.rewards[0, 0, 1], [1.0, 0.75, 0.0])


def test_discretize_prior_midpoint_rule():
    # a Beta(2, 1) density on [0, 1]: cell masses by the midpoint rule
    th, p = discretize_prior(lambda x: 2 * x, (0.0, 1.0), 4)
    np.testing.assert_allclose(th, [0.125, 0.375, 0.625, 0.875])
    np.testing.assert_allclose(p, th / th.sum())
    th2, p2 = discretize_prior(None, [(-1.0, 1.0), (0.0, 1.0)], (2, 3))
    assert th2.shape == (6, 2) and np.allclose(p2, 1 / 6)
    np.testing.assert_allclose(sorted(set(th2[:, 0])), [-0.5, 0.5])
    with pytest.raises(ValueError, match="lo < hi"):
        discretize_prior(None, (1.0, 0.0), 3)
    with pytest.raises(ValueError, match="pdf must return 3 values"):
        discretize_prior(lambda x: np.ones(2), (0.0, 1.0), 3)


def test_random_game_is_valid_and_seeded():
    a = random_game(3, 2, 2, 4, rng=7)
    b = random_game(3, 2, 2, 4, rng=7)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    np.testing.assert_allclose(a.transitions.sum(axis=3), 1.0)
    assert ((a.transitions > 0).sum(axis=3) == 2).all()
