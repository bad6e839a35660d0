"""The exact and point-based CIRL solvers against independent references.

References (tests/cirl/_reference.py) never use alpha vectors: exact belief recursion over
every coordinator action (delta_H, a_R), and explicit enumeration of robot plans.
"""

import numpy as np
import pytest

from pymc_birl.cirl import (
    CIRLGame,
    GameTree,
    joint_value,
    random_game,
    solve_exact,
    solve_point_based,
)

from ._reference import brute_force_value, fixed_human_value, plan_enumeration_value

# (S, A_H, A_R, K, seed): tiny random games, horizon 3
GAMES = [
    (2, 2, 2, 2, 0),
    (2, 2, 3, 2, 1),
    (1, 3, 2, 3, 2),
    (3, 2, 2, 2, 3),
    (2, 3, 2, 2, 4),
    (2, 2, 2, 3, 5),
    (1, 2, 2, 4, 6),
]


def _game(spec, horizon=3):
    s, a_h, a_r, k, seed = spec
    return random_game(s, a_h, a_r, k, horizon=horizon, rng=seed)


@pytest.mark.parametrize("spec", GAMES)
def test_modified_update_equals_brute_force(spec):
    game = _game(spec)
    ref = brute_force_value(game)
    sol = solve_exact(game)
    assert sol.value == pytest.approx(ref, abs=1e-9)
    assert solve_exact(game, method="coordination").value == pytest.approx(ref, abs=1e-9)
    # the policies the vectors define achieve the value
    assert sol.policy_value() == pytest.approx(ref, abs=1e-9)
    tree = GameTree(game)
    assert joint_value(
        tree, tree.human_from_solution(sol), tree.robot_from_solution(sol)
    ) == pytest.approx(ref, abs=1e-9)


@pytest.mark.parametrize("spec", [GAMES[2], GAMES[3], GAMES[5]])
def test_vectors_per_backup_drop_by_AH_to_the_K(spec):
    game = _game(spec)
    mod = solve_exact(game, incremental=False)
    coord = solve_exact(game, method="coordination", incremental=False)
    factor = game.n_human_actions**game.n_thetas
    for t in range(game.horizon):
        # both enumerate plans on the same (pruned, hence identical) next-step sets
        assert mod.stats[t]["n_kept"] == coord.stats[t]["n_kept"]
        assert coord.stats[t]["n_generated"] == factor * mod.stats[t]["n_generated"]
        # and the modified count is |A_R| prod_o |Gamma(s'_o)| per state, counted here
        expected = 0
        for s, counts in mod.stats[t]["per_state"].items():
            per_state = 0
            for a_r in range(game.n_robot_actions):
                n = 1
                for a_h in range(game.n_human_actions):
                    for s2 in np.flatnonzero(game.transitions[s, a_h, a_r] > 0):
                        n *= 1 if t + 1 == game.horizon else len(mod.alphas[t + 1][s2])
                per_state += n
            assert counts["n_generated"] == per_state
            expected += per_state
        assert mod.stats[t]["n_generated"] == expected
    assert mod.value == pytest.approx(coord.value, abs=1e-9)


def test_incremental_pruning_builds_fewer_vectors():
    game = _game(GAMES[2])
    inc, full = solve_exact(game), solve_exact(game, incremental=False)
    assert inc.value == pytest.approx(full.value, abs=1e-10)
    assert sum(s["n_generated"] for s in inc.stats) < sum(s["n_generated"] for s in full.stats)


@pytest.mark.parametrize("beta", [0.5, 3.0])
@pytest.mark.parametrize("spec,horizon", [((2, 2, 2, 2, 7), 2), ((1, 2, 2, 3, 8), 3)])
def test_boltzmann_human_equals_plan_enumeration(spec, horizon, beta):
    game = _game(spec, horizon)
    ref = plan_enumeration_value(game, beta=beta)
    sol = solve_exact(game, beta=beta)
    assert sol.value == pytest.approx(ref, abs=1e-9)
    assert sol.policy_value() == pytest.approx(ref, abs=1e-9)
    # pruning to the envelope is a lower bound for a Boltzmann human
    assert solve_exact(game, beta=beta, boltzmann_pruning=True).value <= ref + 1e-9


def test_boltzmann_limits():
    game = _game(GAMES[0], 2)
    rational = brute_force_value(game)
    assert solve_exact(game, beta=200.0).value == pytest.approx(rational, abs=1e-6)
    # beta = 0: a uniformly random human, i.e. the robot's best response to that policy
    uniform = np.full((2, 2, 2), 0.5)
    assert solve_exact(game, beta=0.0).value == pytest.approx(
        fixed_human_value(game, uniform), abs=1e-9
    )


def test_fixed_human_best_response(rng):
    for spec in GAMES[:3]:
        game = _game(spec)
        pi = rng.dirichlet(np.ones(game.n_human_actions), size=(3, game.n_states, game.n_thetas))
        pi = np.moveaxis(pi, -1, -2)
        sol = solve_exact(game, human_policy=pi)
        assert sol.human_model == "fixed"
        assert sol.value == pytest.approx(fixed_human_value(game, pi), abs=1e-9)
        assert sol.policy_value() == pytest.approx(sol.value, abs=1e-9)


@pytest.mark.parametrize("spec", GAMES[:5])
def test_point_based_is_a_tight_lower_bound(spec):
    game = _game(spec)
    exact = brute_force_value(game)
    pb = solve_point_based(game, rng=0)
    assert pb.value <= exact + 1e-9
    assert pb.value == pytest.approx(exact, abs=1e-6)
    assert pb.policy_value() == pytest.approx(pb.value, abs=1e-9)


def test_point_based_boltzmann_and_fixed_are_lower_bounds(rng):
    game = _game((2, 2, 2, 2, 7), 2)
    ref = plan_enumeration_value(game, beta=1.0)
    assert solve_point_based(game, beta=1.0, rng=0).value <= ref + 1e-9
    pi = np.moveaxis(rng.dirichlet(np.ones(2), size=(2, 2)), -1, -2)
    assert solve_point_based(game, human_policy=pi, rng=0).value == pytest.approx(
        fixed_human_value(game, pi), abs=1e-9
    )


def test_infinite_horizon():
    game = random_game(1, 2, 2, 2, horizon=3, discount=0.5, rng=9)
    inf = CIRLGame(game.transitions, game.rewards, prior=game.prior, discount=0.5)
    sol = solve_exact(inf, tol=1e-9)
    assert sol.stationary
    assert sol.value == pytest.approx(brute_force_value(inf, horizon=40), abs=1e-8)
    for sweep in ("perseus", "pbvi"):
        pb = solve_point_based(inf, sweep=sweep, rng=0, tol=1e-10)
        assert pb.value == pytest.approx(sol.value, abs=1e-6)
        assert pb.value <= sol.value + 1e-8


def test_signalling_policies_fall_out_of_the_vectors():
    th = np.zeros((3, 2, 3))
    th[0, :, 1] = 1.0
    tr = np.zeros((3, 2, 3))
    tr[1, :, 2] = 1.0
    rr = np.zeros((3, 2, 2))
    rr[1, 0, 0] = rr[1, 1, 1] = 1.0
    game = CIRLGame.turn_based(
        ["H", "R", "end"], th, tr, np.zeros((3, 2, 2)), rr, prior=[0.3, 0.7], horizon=2
    )
    sol = solve_exact(game)
    assert sol.value == pytest.approx(1.0)
    rule = sol.human_policy(0, 0, game.prior)
    k_to_action = np.argmax(rule, axis=0)
    assert sorted(k_to_action.tolist()) == [0, 1]  # a separating (teaching) rule
    for k in range(2):
        post = sol.update_belief(0, 0, game.prior, k_to_action[k])
        np.testing.assert_allclose(post, np.eye(2)[k])
        assert sol.robot_action(1, 1, post) == k
    traj = sol.simulate(1, rng=0)
    assert traj.discounted_return == 1.0 and traj.robot_actions[1] == 1


def test_simulation_averages_to_the_value():
    game = _game((2, 2, 2, 2, 7), 2)
    for beta in (np.inf, 1.0):
        sol = solve_exact(game, beta=beta)
        rng = np.random.default_rng(1)
        rets = []
        for _ in range(3000):
            k = int(rng.choice(game.n_thetas, p=game.prior))
            rets.append(sol.simulate(k, rng=rng).discounted_return)
        se = np.std(rets) / np.sqrt(len(rets))
        assert abs(np.mean(rets) - sol.value) < 4 * se + 1e-9


def test_solver_errors():
    game = _game(GAMES[0])
    with pytest.raises(ValueError, match="method='coordination' needs the rational human"):
        solve_exact(game, beta=1.0, method="coordination")
    with pytest.raises(ValueError, match="beta must be non-negative"):
        solve_exact(game, beta=-1.0)
    with pytest.raises(ValueError, match="human_policy must have shape"):
        solve_exact(game, human_policy=np.ones(3))
    sol = solve_exact(game)
    with pytest.raises(ValueError, match="belief must sum to 1"):
        sol.value_at(0, 0, [0.5, 0.6])
    with pytest.raises(ValueError, match="t must lie in"):
        sol.value_at(5, 0, game.prior)
