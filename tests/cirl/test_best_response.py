"""DBE, best responses on the history tree, and iterated best response."""

import numpy as np
import pytest

from pymc_birl.cirl import (
    GameTree,
    dbe_policy,
    human_best_response,
    iterated_best_response,
    joint_value,
    random_game,
    robot_best_response,
    solve_exact,
)

from ._reference import brute_force_value, fixed_human_value


def _dbe_by_hand(game, robot_policy):
    """Backward induction in the human's MDP, written out per theta and state."""
    h, n_s, n_h, n_k = game.horizon, game.n_states, game.n_human_actions, game.n_thetas
    out = np.zeros((h, n_s, n_h, n_k))
    v = np.zeros((n_s, n_k))
    for t in reversed(range(h)):
        v_new = np.zeros_like(v)
        for s in range(n_s):
            for k in range(n_k):
                q = [
                    sum(
                        robot_policy[s, a_r]
                        * (
                            game.rewards[s, a_h, a_r, k]
                            + game.discount * game.transitions[s, a_h, a_r] @ v[:, k]
                        )
                        for a_r in range(game.n_robot_actions)
                    )
                    for a_h in range(n_h)
                ]
                best = np.flatnonzero(np.isclose(q, max(q), rtol=0, atol=1e-12))
                out[t, s, best, k] = 1.0 / best.size
                v_new[s, k] = max(q)
        v = v_new
    return out


def test_dbe_policy_matches_hand_backward_induction(rng):
    game = random_game(3, 3, 2, 2, horizon=3, rng=4)
    rho = rng.dirichlet(np.ones(2), size=3)
    np.testing.assert_allclose(dbe_policy(game, robot_policy=rho), _dbe_by_hand(game, rho))
    soft = dbe_policy(game, robot_policy=rho, beta=2.0)
    np.testing.assert_allclose(soft.sum(axis=2), 1.0)
    assert np.all(soft > 0)


def test_dbe_errors():
    game = random_game(2, 2, 2, 2, horizon=2, rng=0)
    with pytest.raises(ValueError, match="robot_policy must have shape"):
        dbe_policy(game, robot_policy=np.ones(2))
    with pytest.raises(ValueError, match="beta must be non-negative"):
        dbe_policy(game, beta=-1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tree_robot_best_response_equals_alpha_solver(seed):
    game = random_game(2, 2, 2, 2, horizon=3, rng=seed)
    rho0 = np.full((2, 2), 0.5)
    pi = dbe_policy(game, robot_policy=rho0, beta=1.5)
    tree = GameTree(game)
    rho, beliefs = robot_best_response(tree, tree.markov_human(pi))
    value = joint_value(tree, tree.markov_human(pi), rho)
    ref = fixed_human_value(game, pi)
    assert value == pytest.approx(ref, abs=1e-9)
    assert solve_exact(game, human_policy=pi).value == pytest.approx(ref, abs=1e-9)
    np.testing.assert_allclose(beliefs.sum(axis=1), 1.0)


def test_human_best_response_improves_and_iteration_is_monotone():
    for seed in range(4):
        game = random_game(2, 2, 2, 2, horizon=3, rng=seed)
        res = iterated_best_response(game, max_iter=10)
        flat = [v for row in res.values for v in (row["robot_br"], row["human_br"])]
        assert all(b >= a - 1e-12 for a, b in zip(flat, flat[1:], strict=False))
        assert res.converged
        assert res.value <= brute_force_value(game) + 1e-9
        # the final human is a best response to the final robot
        again = human_best_response(res.tree, res.robot_policy)
        assert joint_value(res.tree, again, res.robot_policy) == pytest.approx(res.value)


def test_tree_shape():
    game = random_game(2, 2, 3, 2, horizon=2, rng=0)
    tree = GameTree(game)
    assert tree.roots.tolist() == [0]
    # branching: every (a_H, a_R, s') with T > 0; random_game has 2 successors each
    assert (tree.t == 1).sum() == 2 * 3 * 2
    assert (tree.t == 2).sum() == (2 * 3 * 2) ** 2
    with pytest.raises(ValueError, match="max_nodes"):
        GameTree(game, max_nodes=10)
