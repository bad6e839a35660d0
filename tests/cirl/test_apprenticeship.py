"""The two-phase apprenticeship game."""

import numpy as np
import pytest

from pymc_birl.cirl import (
    apprenticeship_game,
    apprenticeship_state,
    dbe_policy,
    iterated_best_response,
    solve_exact,
)

from ._reference import brute_force_value


def _chain(n=3):
    """Deterministic chain: action 0 left, 1 right, 2 stay."""
    t = np.zeros((n, 3, n))
    for s in range(n):
        t[s, 0, max(s - 1, 0)] = 1.0
        t[s, 1, min(s + 1, n - 1)] = 1.0
        t[s, 2, s] = 1.0
    return t


def _deployment_plan_values(t, reward_mean, n_steps):
    """Finite-horizon optimal Q of the world MDP for a state reward, by hand."""
    n_s, n_a = t.shape[:2]
    v = np.zeros(n_s)
    qs = []
    for _ in range(n_steps):
        q = np.repeat(reward_mean[:, None], n_a, axis=1) + np.einsum("sat,t->sa", t, v)
        qs.append(q)
        v = q.max(axis=1)
    return qs[::-1]


def test_layout_and_value():
    t = _chain()
    rewards = np.array([[1.0, 0.0, -0.5], [0.0, 0.2, 0.0], [-0.5, 0.0, 1.0]])
    game = apprenticeship_game(
        t, rewards, n_learning=2, n_deployment=2, learning_start=1, prior=[0.3, 0.3, 0.4]
    )
    assert game.horizon == 4 and game.n_states == 4 * 3 + 1
    assert game.initial_state_dist[apprenticeship_state(0, 1, 3)] == 1.0
    assert (
        game.turn[apprenticeship_state(0, 1, 3)] == 0
        and game.turn[apprenticeship_state(2, 1, 3)] == 1
    )
    assert solve_exact(game).value == pytest.approx(brute_force_value(game), abs=1e-9)


def test_deployment_robot_plans_for_the_posterior_mean():
    t = _chain()
    rewards = np.array([[1.0, 0.0, -0.5], [0.0, 0.2, 0.0], [-0.5, 0.0, 1.0]])
    n_l, n_d = 1, 3
    game = apprenticeship_game(
        t, rewards, n_learning=n_l, n_deployment=n_d, learning_start=1, deployment_start=1
    )
    sol = solve_exact(game)
    rng = np.random.default_rng(0)
    for _ in range(10):
        b = rng.dirichlet(np.ones(3))
        qs = _deployment_plan_values(t, rewards @ b, n_d)
        for step in range(n_d):
            for s in range(3):
                g = apprenticeship_state(n_l + step, s, 3)
                if sol.alphas[n_l + step][g] is None:
                    continue
                a = sol.robot_action(n_l + step, g, b)
                assert qs[step][s, a] == pytest.approx(qs[step][s].max(), abs=1e-12)


def test_teaching_beats_dbe_in_the_learning_phase():
    # Staying pays a bonus of 0.3; the middle pays 0.4 and each theta's end 1.0. In a one-step
    # learning phase from the middle, DBE stays for both thetas (0.7 > 0.4) and teaches
    # nothing; knowing theta is worth 3.0 - 2.1 in a three-step deployment from the middle,
    # more than the 0.3 a revealing move costs.
    t = _chain()
    state_reward = np.array([[1.0, 0.0], [0.4, 0.4], [0.0, 1.0]])
    rewards = np.repeat(state_reward[:, None, :], 3, axis=1)
    rewards[:, 2] += 0.3
    game = apprenticeship_game(
        t, rewards, n_learning=1, n_deployment=3, learning_start=1, deployment_start=1
    )
    pi = dbe_policy(game)
    s0 = apprenticeship_state(0, 1, 3)
    assert pi[0, s0, 2].tolist() == [1.0, 1.0]
    # IRL against DBE keeps the prior after any move, so the human gains nothing by moving:
    # iterated best response stops at the pooling pair
    res = iterated_best_response(game)
    assert res.converged and len(res.values) == 1
    assert res.value == pytest.approx(0.7 + 2.1)
    # the CIRL optimum teaches: one theta stays, the other moves (towards its end), which
    # reveals theta at a cost of 0.3 for only one of them; R then walks to the right end
    sol = solve_exact(game)
    assert sol.value == pytest.approx(0.5 * (0.7 + 3.0) + 0.5 * (0.4 + 3.0))
    actions = np.argmax(sol.human_policy(0, s0, game.prior), axis=0)
    assert actions[0] != actions[1]
