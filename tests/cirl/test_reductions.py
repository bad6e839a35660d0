"""The two POMDP reductions, solved by the generic POMDP solver, against belief recursion."""

import numpy as np
import pytest

from pymc_birl.cirl import (
    CIRLGame,
    check_human_policy,
    coordination_pomdp,
    dbe_policy,
    pomdp_value_iteration,
    random_game,
    robot_pomdp,
    solve_exact,
)

from ._reference import brute_force_value, fixed_human_value


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coordination_pomdp_value_is_the_cirl_value(seed):
    game = random_game(2, 2, 2, 2, horizon=3, rng=seed)
    pomdp = coordination_pomdp(game)
    assert pomdp.n_actions == 2 * 2**2
    assert pomdp.n_states == 4 and pomdp.n_observations == 4
    rules = pomdp.info["decision_rules"]
    assert rules.shape == (4, 2) and len({tuple(r) for r in rules.tolist()}) == 4
    ref = brute_force_value(game)
    assert pomdp_value_iteration(pomdp).value == pytest.approx(ref, abs=1e-9)
    assert solve_exact(game).value == pytest.approx(ref, abs=1e-9)


def test_coordination_pomdp_dynamics_are_deterministic_in_theta():
    game = random_game(2, 3, 2, 2, horizon=2, rng=5)
    pomdp = coordination_pomdp(game)
    rules = pomdp.info["decision_rules"]
    j = 7
    rule = rules[j]
    col = 1 * len(rules) + j  # robot action 1, rule j
    for s in range(2):
        for k in range(2):
            row = pomdp.dynamics[s * 2 + k, col]  # (n, O)
            # all mass on theta' = theta and on the observation (delta(theta), s')
            for s2 in range(2):
                assert row[s2 * 2 + k, rule[k] * 2 + s2] == pytest.approx(
                    game.transitions[s, rule[k], 1, s2]
                )
            assert row.sum() == pytest.approx(1.0)
            assert pomdp.rewards[s * 2 + k, col] == game.rewards[s, rule[k], 1, k]


def test_coordination_pomdp_refuses_huge_action_sets():
    game = random_game(1, 3, 2, 12, horizon=1, rng=0)
    with pytest.raises(ValueError, match=r"\|A_R\| \|A_H\|\^K = 2 \* 3\^12"):
        coordination_pomdp(game)


@pytest.mark.parametrize("time_indexed", [False, True])
def test_robot_pomdp_against_fixed_human(rng, time_indexed):
    for seed in range(2):
        game = random_game(2, 2, 2, 2, horizon=2, rng=seed)
        shape = (2, 2, 2) if time_indexed else (2, 2)  # (H,) S, K
        pi = rng.dirichlet(np.ones(2), size=shape)  # (..., K, A_H)
        pi = np.moveaxis(pi, -1, -2)
        pomdp = robot_pomdp(game, pi)
        assert pomdp.time_varying == time_indexed
        ref = fixed_human_value(game, pi)
        assert pomdp_value_iteration(pomdp).value == pytest.approx(ref, abs=1e-9)
        assert solve_exact(game, human_policy=pi).value == pytest.approx(ref, abs=1e-9)


def test_masked_actions_are_substituted():
    # two states; in state 1 only human action 0 and robot action 1 are available
    game0 = random_game(2, 2, 2, 2, horizon=3, rng=11)
    mask_h = np.array([[True, True], [True, False]])
    mask_r = np.array([[True, True], [False, True]])
    game = CIRLGame(
        game0.transitions,
        game0.rewards,
        prior=game0.prior,
        horizon=3,
        discount=game0.discount,
        human_action_mask=mask_h,
        robot_action_mask=mask_r,
    )
    ref = brute_force_value(game)
    assert pomdp_value_iteration(coordination_pomdp(game)).value == pytest.approx(ref, abs=1e-9)
    assert solve_exact(game).value == pytest.approx(ref, abs=1e-9)
    pi = dbe_policy(game, robot_policy=mask_r / mask_r.sum(1, keepdims=True))
    assert not pi[:, 1, 1].any()  # no mass on the unavailable human action
    assert pomdp_value_iteration(robot_pomdp(game, pi)).value == pytest.approx(
        fixed_human_value(game, pi), abs=1e-9
    )


def test_check_human_policy_errors():
    game = random_game(2, 2, 2, 2, horizon=2, rng=0)
    with pytest.raises(ValueError, match=r"shape \(S, A_H, K\)"):
        check_human_policy(game, np.ones((2, 2)))
    bad = np.full((2, 2, 2), 0.5)
    bad[1, :, 0] = [0.9, 0.3]
    with pytest.raises(ValueError, match=r"\(\.\.\., s, theta\) = \(1, 0\) sum to 1.2"):
        check_human_policy(game, bad)
    with pytest.raises(ValueError, match="at least 2 steps"):
        check_human_policy(game, np.full((1, 2, 2, 2), 0.5))
