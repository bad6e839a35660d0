"""Active-learning scores, checked against enumeration over finite sets of reward hypotheses.

The references below solve each hypothesis independently of the module under test: optimal
values by brute force over all deterministic policies, soft values by plain soft value
iteration, and the expectations over the posterior as explicit weighted sums.
"""

from __future__ import annotations

import itertools

import arviz as az
import numpy as np
import pytest
import xarray as xr

from pymc_birl import TabularMDP, envs
from pymc_birl.analysis import active
from pymc_birl.analysis.active import (
    action_entropy,
    action_information_gain,
    trajectory_information_gain,
    value_at_risk_scores,
)
from pymc_birl.mdp.planning import policy_iteration, soft_policy_iteration

# ---------------------------------------------------------------------- independent references


def _tiny(seed, n_states=3, n_actions=2, terminal=(), gamma=0.9):
    """A random dense MDP and, for the references, its raw and continuation dynamics."""
    rng = np.random.default_rng(seed)
    t = rng.dirichlet(np.full(n_states, 0.7), size=(n_states, n_actions))
    mdp = TabularMDP(t, gamma, terminal_states=list(terminal) or None)
    cont = t.copy()
    cont[list(terminal)] = 0.0  # the episode ends after a terminal state's reward
    return mdp, t, cont


def _v_pi(cont, gamma, pi, r_sa):
    n_s = cont.shape[0]
    p = np.einsum("sa,sat->st", pi, cont)
    return np.linalg.solve(np.eye(n_s) - gamma * p, (pi * r_sa).sum(axis=1))


def _q_star(cont, gamma, r_sa):
    """Q* by brute force: V* is the elementwise maximum of V^pi over deterministic policies."""
    n_s, n_a = r_sa.shape
    v = np.full(n_s, -np.inf)
    for acts in itertools.product(range(n_a), repeat=n_s):
        v = np.maximum(v, _v_pi(cont, gamma, np.eye(n_a)[list(acts)], r_sa))
    return r_sa + gamma * np.einsum("sat,t->sa", cont, v)


def _soft_q(cont, gamma, r_sa, beta):
    v = np.zeros(r_sa.shape[0])
    for _ in range(5000):
        q = r_sa + gamma * np.einsum("sat,t->sa", cont, v)
        m = q.max(axis=1)
        v_new = m + np.log(np.exp(beta * (q - m[:, None])).sum(axis=1)) / beta
        if np.abs(v_new - v).max() < 1e-15:
            break
        v = v_new
    return r_sa + gamma * np.einsum("sat,t->sa", cont, v_new)


def _softmax(z):
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _h(p):
    p = np.asarray(p, dtype=float)
    return float(-sum(x * np.log(x) for x in p.ravel() if x > 0))


def _hypotheses(seed, n_states, n_actions, k=4, state_action=False):
    rng = np.random.default_rng(seed)
    shape = (k, n_states, n_actions) if state_action else (k, n_states)
    rewards = rng.normal(size=shape)
    weights = rng.dirichlet(np.ones(k))
    sa = rewards if state_action else np.repeat(rewards[:, :, None], n_actions, axis=2)
    return rewards, sa, weights


# ---------------------------------------------------------------------- exact identities
@pytest.mark.parametrize("state_action", [False, True])
def test_action_entropy_equals_enumeration_with_ties(state_action):
    mdp, _, cont = _tiny(0, n_states=4, n_actions=3, terminal=(3,))
    rewards, sa, w = _hypotheses(1, 4, 3, state_action=state_action)
    # a constant reward ties every action in every state: its weight is split evenly
    rewards[0] = 1.0
    sa[0] = 1.0
    got = action_entropy(mdp, rewards, weights=w * 7.0)  # weights are normalised
    probs = np.zeros((4, 3))
    for r, wk in zip(sa, w, strict=True):
        q = _q_star(cont, mdp.discount, r)
        tied = q >= q.max(axis=1, keepdims=True) - 1e-9 * max(1.0, np.abs(q).max())
        probs += wk * tied / tied.sum(axis=1, keepdims=True)
    expected = [_h(probs[s]) for s in range(3)] + [0.0]  # the terminal state scores 0
    np.testing.assert_allclose(got.values, expected, rtol=0, atol=1e-10)
    assert got.dims == ("state",) and got.name == "action_entropy"


def test_action_entropy_agrees_with_optimal_action_probabilities():
    from pymc_birl.analysis.policy import optimal_action_probabilities

    mdp = envs.gridworld(3, 3, slip=0.1)
    draws = np.random.default_rng(2).normal(size=(30, 9))
    p = optimal_action_probabilities(posterior=draws, mdp=mdp).values
    expected = [_h(row) for row in p]
    np.testing.assert_allclose(action_entropy(mdp, draws).values, expected, atol=1e-10)


@pytest.mark.parametrize("bellman", ["hard", "soft"])
@pytest.mark.parametrize("per_draw_beta", [False, True])
def test_action_information_gain_equals_enumeration(bellman, per_draw_beta):
    mdp, _, cont = _tiny(3, n_states=4, n_actions=3, terminal=(2,))
    rewards, sa, w = _hypotheses(4, 4, 3, state_action=True)
    beta = np.array([0.5, 2.0, 3.0, 1.5]) if per_draw_beta else 2.0
    got = action_information_gain(mdp, rewards, beta=beta, bellman=bellman, weights=w)
    betas = np.broadcast_to(beta, (4,))
    pis = []
    for r, b in zip(sa, betas, strict=True):
        q = _soft_q(cont, mdp.discount, r, b) if bellman == "soft" else _q_star(cont, 0.9, r)
        pis.append(_softmax(b * q))
    pis = np.array(pis)
    expected = []
    for s in range(4):
        mixture = np.einsum("k,ka->a", w, pis[:, s])
        expected.append(_h(mixture) - sum(wk * _h(p[s]) for wk, p in zip(w, pis, strict=True)))
    expected[2] = 0.0  # terminal
    np.testing.assert_allclose(got.values, expected, rtol=0, atol=1e-10)
    assert got.attrs["bellman"] == bellman


def test_beta_is_read_per_draw_from_the_posterior():
    mdp = envs.chain(3, slip=0.1)
    rng = np.random.default_rng(5)
    rewards = rng.normal(size=(2, 5, 3))
    beta = rng.gamma(2.0, 1.0, size=(2, 5)) + 0.1
    idata = az.from_dict(posterior={"reward": rewards, "beta": beta}, dims={"reward": ["state"]})
    got = action_information_gain(mdp, idata)
    expected = action_information_gain(mdp, rewards.reshape(10, 3), beta=beta.ravel())
    np.testing.assert_allclose(got.values, expected.values, atol=1e-12)
    # an explicit beta wins over the posterior's
    fixed = action_information_gain(mdp, idata, beta=2.0)
    np.testing.assert_allclose(
        fixed.values, action_information_gain(mdp, rewards.reshape(10, 3), beta=2.0).values
    )


def _weighted_quantile(values, weights, alpha):
    order = np.argsort(values)
    cum = 0.0
    for i in order:
        cum += weights[i]
        if cum >= alpha - 1e-12:
            return values[i]
    return values[order[-1]]


@pytest.mark.parametrize("alpha", [0.3, 0.6, 0.95])
def test_value_at_risk_equals_enumeration(alpha):
    mdp, _, cont = _tiny(6, n_states=4, n_actions=2)
    rewards, sa, w = _hypotheses(7, 4, 2, k=5, state_action=True)
    gamma = mdp.discount
    mean = np.einsum("k,ksa->sa", w, sa)
    q_mean = _q_star(cont, gamma, mean)
    pi_mean = np.eye(2)[q_mean.argmax(axis=1)]
    pi_other = np.full((4, 2), 0.5)
    for policy, pi in ((None, pi_mean), (pi_other, pi_other)):
        got = value_at_risk_scores(mdp, rewards, alpha=alpha, policy=policy, weights=w)
        losses = np.array(
            [_q_star(cont, gamma, r).max(axis=1) - _v_pi(cont, gamma, pi, r) for r in sa]
        )
        losses[np.abs(losses) < 1e-9] = 0.0
        expected = [_weighted_quantile(losses[:, s], w, alpha) for s in range(4)]
        np.testing.assert_allclose(got.values, expected, rtol=0, atol=1e-10)
        assert np.all(got.values >= 0)


def test_value_at_risk_agrees_with_the_bound_from_each_start_state():
    from pymc_birl.analysis.metrics import value_at_risk_bound

    mdp = envs.gridworld(3, 3, slip=0.2)
    draws = np.random.default_rng(8).normal(size=(40, 9))
    policy = np.random.default_rng(9).integers(0, mdp.n_actions, size=9)
    got = value_at_risk_scores(mdp, draws, alpha=0.9, policy=policy)
    for s in range(9):
        mu = np.eye(9)[s]
        bound = value_at_risk_bound(
            posterior=draws, mdp=mdp, policy=policy, alpha=0.9, initial_state_dist=mu
        )
        assert got.values[s] == pytest.approx(bound, abs=1e-9)


def _exact_trajectory_eig(t, cont, terminal, pis, w, s0, horizon):
    """Sum over every trajectory of ``horizon`` steps from ``s0`` of p(tau) log-ratio."""
    n_s, n_a = pis.shape[1:]
    total = 0.0

    def walk(s, depth, log_pol, p_dyn):
        nonlocal total
        if depth == horizon or terminal[s]:
            # p(tau | k) = p_dyn * exp(log_pol[k]); the dynamics cancel in the log-ratio
            lik = np.exp(log_pol)
            marginal = w @ lik
            for k in range(len(w)):
                if w[k] > 0 and lik[k] > 0:
                    total += w[k] * p_dyn * lik[k] * (log_pol[k] - np.log(marginal))
            return
        for a in range(n_a):
            for s_next in range(n_s):
                if t[s, a, s_next] > 0:
                    walk(
                        s_next,
                        depth + 1,
                        log_pol + np.log(pis[:, s, a]),
                        p_dyn * t[s, a, s_next],
                    )

    walk(s0, 0, np.zeros(len(w)), 1.0)
    return total


def test_trajectory_information_gain_is_unbiased_for_the_enumerated_eig():
    mdp, t, cont = _tiny(10, n_states=3, n_actions=2, terminal=(2,))
    rewards, sa, w = _hypotheses(11, 3, 2, k=3, state_action=True)
    beta = 3.0
    pis = np.array([_softmax(beta * _q_star(cont, mdp.discount, r)) for r in sa])
    out = trajectory_information_gain(
        mdp, rewards, [0, 1, 2], horizon=2, beta=beta, weights=w, n_outer=4000, rng=0
    )
    for i, s in enumerate([0, 1, 2]):
        exact = _exact_trajectory_eig(t, cont, mdp.terminal_mask, pis, w, s, 2)
        est, se = float(out["information_gain"][i]), float(out["standard_error"][i])
        assert abs(est - exact) <= 4 * se + 1e-12, (s, est, exact, se)
    # a start at the terminal state records nothing: no information, no error
    assert float(out["information_gain"][2]) == 0.0 and float(out["standard_error"][2]) == 0.0


def test_information_gain_is_zero_when_every_draw_agrees():
    mdp = envs.gridworld(3, 3, slip=0.2)
    one = np.random.default_rng(12).normal(size=9)
    draws = np.tile(one, (6, 1))
    assert np.abs(action_information_gain(mdp, draws, beta=2.0).values).max() < 1e-12
    assert np.abs(action_entropy(mdp, draws).values).max() < 1e-12
    assert np.all(value_at_risk_scores(mdp, draws, alpha=0.9).values == 0.0)
    out = trajectory_information_gain(mdp, draws, range(9), horizon=4, beta=2.0, rng=1)
    assert np.abs(out["information_gain"].values).max() < 1e-12
    assert np.abs(out["standard_error"].values).max() < 1e-12


def test_trajectory_gain_is_at_least_the_action_gain():
    mdp = envs.gridworld(3, 3, slip=0.2)
    draws = np.random.default_rng(13).normal(size=(40, 9))
    single = action_information_gain(mdp, draws, beta=2.0).values
    long = trajectory_information_gain(mdp, draws, range(9), horizon=4, beta=2.0, rng=2)
    eig, se = long["information_gain"].values, long["standard_error"].values
    assert np.all(eig + 4 * se >= single)  # data processing, within Monte Carlo error
    assert np.mean(eig) > np.mean(single)
    one = trajectory_information_gain(
        mdp, draws, range(9), horizon=1, beta=2.0, n_outer=2000, rng=3
    )
    diff = one["information_gain"].values - single
    assert np.all(np.abs(diff) <= 4 * one["standard_error"].values)  # horizon 1: one action


def test_every_score_is_invariant_to_a_constant_reward_shift():
    mdp = envs.gridworld(3, 4, slip=0.2)  # no terminal states
    draws = np.random.default_rng(14).normal(size=(25, 12))
    shifted = draws + 5.0
    pairs = [
        (action_entropy(mdp, draws), action_entropy(mdp, shifted)),
        (
            action_information_gain(mdp, draws, beta=2.0),
            action_information_gain(mdp, shifted, beta=2.0),
        ),
        (
            action_information_gain(mdp, draws, beta=2.0, bellman="soft"),
            action_information_gain(mdp, shifted, beta=2.0, bellman="soft"),
        ),
        (value_at_risk_scores(mdp, draws), value_at_risk_scores(mdp, shifted)),
    ]
    for a, b in pairs:
        np.testing.assert_allclose(a.values, b.values, atol=1e-8)
    t_a = trajectory_information_gain(mdp, draws, [0, 5], horizon=3, beta=2.0, rng=4)
    t_b = trajectory_information_gain(mdp, shifted, [0, 5], horizon=3, beta=2.0, rng=4)
    np.testing.assert_allclose(t_a["information_gain"], t_b["information_gain"], atol=1e-8)


# ---------------------------------------------------------------------- solvers and inputs
def test_batched_solves_match_the_planners(monkeypatch):
    mdp = envs.gridworld(4, 4, slip=0.2, sparse=True)
    r = np.random.default_rng(15).normal(size=(7, 16, 4))
    beta = np.linspace(0.5, 3.0, 7)
    hard = np.stack([policy_iteration(mdp, x) for x in r])
    soft = np.stack([soft_policy_iteration(mdp, x, beta=b) for x, b in zip(r, beta, strict=True)])
    monkeypatch.setattr(active, "_BLOCK_BYTES", 3 * 8 * 16 * 16)  # chunks of 3 draws
    np.testing.assert_allclose(active._q_star_draws(mdp, r), hard, atol=1e-10)
    np.testing.assert_allclose(active._soft_q_draws(mdp, r, beta), soft, atol=1e-10)
    monkeypatch.setattr(active, "_BATCH_MAX_STATES", 0)  # the per-draw sparse path
    np.testing.assert_allclose(active._q_star_draws(mdp, r), hard, atol=1e-10)
    np.testing.assert_allclose(active._soft_q_draws(mdp, r, beta), soft, atol=1e-10)


def test_inputs_from_inference_data_features_and_coords():
    phi = np.random.default_rng(16).normal(size=(9, 3))
    mdp = envs.gridworld(3, 3, slip=0.1, feature_matrix=phi)
    w_draws = np.random.default_rng(17).normal(size=(2, 4, 3))
    idata = az.from_dict(posterior={"reward": w_draws}, dims={"reward": ["feature"]})
    flat = w_draws.reshape(8, 3) @ phi.T
    weights = np.arange(1.0, 9.0)
    got = action_entropy(mdp, idata, weights=weights)
    np.testing.assert_allclose(got.values, action_entropy(mdp, flat, weights=weights).values)
    assert got.coords["state"].values.tolist() == mdp.coords()["state"]
    thinned = value_at_risk_scores(mdp, idata, max_draws=4)
    assert thinned.attrs["n_draws"] == 4
    out = trajectory_information_gain(mdp, idata, [4, 0], horizon=2, beta=1.0, rng=0)
    assert isinstance(out, xr.Dataset) and out["state_index"].values.tolist() == [4, 0]
    labels = mdp.coords()["state"]
    assert out.coords["state"].values.tolist() == [labels[4], labels[0]]


def test_trajectory_information_gain_is_reproducible():
    mdp = envs.chain(4, slip=0.2)
    draws = np.random.default_rng(18).normal(size=(10, 4))
    a = trajectory_information_gain(mdp, draws, [0, 3], horizon=3, beta=1.0, rng=7)
    b = trajectory_information_gain(mdp, draws, [0, 3], horizon=3, beta=1.0, rng=7)
    xr.testing.assert_identical(a, b)


_MDP = envs.chain(3)
_DRAWS = np.random.default_rng(19).normal(size=(5, 3))


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: value_at_risk_scores(_MDP, _DRAWS, alpha=0.0), "alpha"),
        (lambda: value_at_risk_scores(_MDP, _DRAWS, alpha=1.0), "alpha"),
        (lambda: value_at_risk_scores(_MDP, _DRAWS, alpha=1.5), "alpha"),
        (lambda: trajectory_information_gain(_MDP, _DRAWS, [0], horizon=0, beta=1.0), "horizon"),
        (
            lambda: trajectory_information_gain(_MDP, _DRAWS, [0], horizon=2, n_outer=1, beta=1),
            "n_outer",
        ),
        (lambda: trajectory_information_gain(_MDP, _DRAWS, [3], horizon=2, beta=1.0), "start_st"),
        (lambda: trajectory_information_gain(_MDP, _DRAWS, [-1], horizon=2, beta=1.0), "start_s"),
        (lambda: trajectory_information_gain(_MDP, _DRAWS, [1, 1], horizon=2, beta=1.0), "start"),
        (lambda: action_entropy(_MDP, np.zeros((5, 4))), "posterior"),
        (lambda: action_information_gain(_MDP, np.zeros((5, 3, 3)), beta=1.0), "posterior"),
        (lambda: value_at_risk_scores(_MDP, _DRAWS[0]), "posterior"),
        (lambda: action_entropy(_MDP, _DRAWS, weights=[1, 1, -1, 1, 1]), "weights"),
        (lambda: action_entropy(_MDP, _DRAWS, weights=[1, 1]), "weights"),
        (lambda: action_entropy(_MDP, _DRAWS, weights=np.zeros(5)), "weights"),
        (lambda: action_information_gain(_MDP, _DRAWS), "beta"),
        (lambda: action_information_gain(_MDP, _DRAWS, beta=-1.0), "beta"),
        (lambda: action_information_gain(_MDP, _DRAWS, beta=[1.0, 2.0]), "beta"),
        (lambda: action_information_gain(_MDP, _DRAWS, beta=1.0, bellman="max"), "bellman"),
        (lambda: action_entropy(_MDP, _DRAWS, tie_tol=-1.0), "tie_tol"),
        (lambda: value_at_risk_scores(_MDP, _DRAWS, policy=np.zeros((3, 3))), "policy"),
    ],
)
def test_bad_inputs_raise_value_errors_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_non_integer_options_raise_type_errors():
    with pytest.raises(TypeError, match="horizon"):
        trajectory_information_gain(_MDP, _DRAWS, [0], horizon=2.5, beta=1.0)
    with pytest.raises(TypeError, match="start_states"):
        trajectory_information_gain(_MDP, _DRAWS, [0.5], horizon=2, beta=1.0)
    with pytest.raises(TypeError, match="mdp"):
        action_entropy(_DRAWS, _MDP)


# ---------------------------------------------------------------------- start distributions, BO
def test_start_distribution_gain_is_the_mu_average():
    from pymc_birl.analysis.active import start_distribution_information_gain

    mdp = envs.chain(4, slip=0.1)
    draws = np.eye(4)
    mu = np.array([0.1, 0.2, 0.0, 0.7])
    got = start_distribution_information_gain(mdp, draws, mu, horizon=3, beta=3.0, rng=5)
    per_state = trajectory_information_gain(mdp, draws, [0, 1, 3], horizon=3, beta=3.0, rng=5)
    w = mu[[0, 1, 3]]
    np.testing.assert_allclose(
        float(got["information_gain"]), w @ per_state["information_gain"].values
    )
    np.testing.assert_allclose(
        float(got["standard_error"]), np.sqrt(np.sum((w * per_state["standard_error"].values) ** 2))
    )
    for bad in ([0.5, 0.5], [0.5, 0.6, 0.0, -0.1], [0.2, 0.2, 0.2, 0.2], [np.nan, 1, 0, 0]):
        with pytest.raises(ValueError, match="start_dist"):
            start_distribution_information_gain(mdp, draws, bad, horizon=2, beta=1.0)


def _two_bumps(x):
    x = float(np.asarray(x).ravel()[0])
    return np.exp(-((x - 0.62) ** 2) / 0.02) + 0.3 * np.exp(-((x - 0.2) ** 2) / 0.005)


def test_bayesian_optimization_finds_a_known_maximum_in_few_evaluations():
    from pymc_birl.analysis.active import bayesian_optimization

    res = bayesian_optimization(_two_bumps, [0.0, 1.0], n_init=4, n_iter=11, rng=1)
    assert res.sizes["evaluation"] == 15
    x_best = float(res["x_best"][0])
    # within 0.01 of the maximiser: a grid needs 50 points for that, BO used 15
    assert abs(x_best - 0.62) < 0.01
    assert float(res["value_best"]) == pytest.approx(1.0, abs=0.01)
    assert (res["x"] >= 0).all() and (res["x"] <= 1).all()


def test_bayesian_optimization_two_dimensions_and_noise():
    from pymc_birl.analysis.active import bayesian_optimization

    noise = np.random.default_rng(0)

    def f(x):
        value = -((x[0] - 1.0) ** 2) - 0.5 * (x[1] + 2.0) ** 2
        return value + 0.01 * noise.normal(), 0.01

    res = bayesian_optimization(f, [[-3.0, 3.0], [-4.0, 0.0]], n_init=6, n_iter=14, rng=0)
    np.testing.assert_allclose(res["x_best"].values, [1.0, -2.0], atol=0.25)
    assert (res["standard_error"] == 0.01).all()


def test_bayesian_optimization_over_start_distributions_matches_brute_force():
    """Trajectory EIG of a start distribution centred at xi, maximised over xi in [0, S-1]."""
    from pymc_birl.analysis.active import (
        bayesian_optimization,
        start_distribution_information_gain,
    )

    mdp = envs.chain(6, slip=0.1)
    rng = np.random.default_rng(3)
    draws = rng.normal(size=(40, 6)) * np.linspace(0.2, 2.0, 6)
    states = np.arange(6)

    def eig(xi):
        mu = np.exp(-0.5 * ((states - float(np.ravel(xi)[0])) / 0.6) ** 2)
        return start_distribution_information_gain(
            mdp, draws, mu / mu.sum(), horizon=3, n_outer=64, beta=2.0, rng=11
        )

    grid = np.linspace(0.0, 5.0, 101)
    brute = np.array([float(eig(x)["information_gain"]) for x in grid])
    res = bayesian_optimization(eig, [0.0, 5.0], n_init=4, n_iter=8, rng=2)
    assert res.sizes["evaluation"] == 12  # against 101 for the grid
    found = float(eig(res["x_best"].values)["information_gain"])
    assert found >= brute.max() - 0.02 * (brute.max() - brute.min())


def test_bayesian_optimization_bad_input():
    from pymc_birl.analysis.active import bayesian_optimization

    with pytest.raises(ValueError, match="bounds"):
        bayesian_optimization(_two_bumps, [1.0, 0.0])
    with pytest.raises(ValueError, match="bounds"):
        bayesian_optimization(_two_bumps, [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match="n_init"):
        bayesian_optimization(_two_bumps, [0.0, 1.0], n_init=1)
    with pytest.raises(ValueError, match="objective"):
        bayesian_optimization(lambda x: np.nan, [0.0, 1.0], n_init=2, n_iter=0)
    with pytest.raises(TypeError, match="objective"):
        bayesian_optimization("f", [0.0, 1.0])


# ---------------------------------------------------------------------- comparisons (#28)
@pytest.mark.parametrize("ties", [False, True])
def test_comparison_information_gain_equals_enumeration(ties):
    from pymc_birl.analysis.active import comparison_information_gain
    from pymc_birl.mdp.preferences import Preferences

    mdp, _, _ = _tiny(5, n_states=4, n_actions=3)
    rewards, sa, w = _hypotheses(6, 4, 3, state_action=True)
    trajectories = [[(0, 1), (2, 0), (3, 2)], [(1, 1), (1, 2)], [(3, 0)], [(2, 2), (0, 0)]]
    # ids 10, 11, ... (as Demonstrations' trajectory ids would be)
    from pymc_birl import Demonstrations

    steps = [(s, a, 10 + t) for t, traj in enumerate(trajectories) for s, a in traj]
    demos = Demonstrations(*map(list, zip(*steps, strict=True)))
    prefs = Preferences(demos)
    candidates = [(10, 11), (12, 13), (13, 10), (11, 12)]
    beta = np.array([0.5, 2.0, 3.0, 1.5])
    nu = 0.7 if ties else None
    got = comparison_information_gain(
        mdp, rewards, prefs, candidates, beta=beta, tie_strength=nu, weights=w
    )
    gamma = mdp.discount
    returns = np.array(
        [
            [sum(gamma**t * r[s, a] for t, (s, a) in enumerate(traj)) for traj in trajectories]
            for r in sa
        ]
    )
    expected = []
    for i, j in candidates:
        ps = []
        for k in range(len(w)):
            u = [beta[k] * returns[k, i - 10], beta[k] * returns[k, j - 10]]
            if ties:
                u.append(np.log(nu) + (u[0] + u[1]) / 2)
            ps.append(_softmax(np.array(u)))
        mixture = sum(wk * p for wk, p in zip(w, ps, strict=True))
        expected.append(_h(mixture) - sum(wk * _h(p) for wk, p in zip(w, ps, strict=True)))
    np.testing.assert_allclose(got.values, expected, rtol=0, atol=1e-10)
    assert got["first"].values.tolist() == [10, 12, 13, 11]
    # the same from the counts, by row
    counts = prefs.counts(mdp, reward_kind="state_action")
    rows = [(i - 10, j - 10) for i, j in candidates]
    again = comparison_information_gain(
        mdp, rewards, counts, rows, beta=beta, tie_strength=nu, weights=w
    )
    np.testing.assert_allclose(again.values, got.values, rtol=0, atol=1e-12)


def test_comparison_information_gain_checks_its_inputs():
    from pymc_birl.analysis.active import comparison_information_gain

    mdp, _, _ = _tiny(5, n_states=4, n_actions=3)
    rewards, sa, _ = _hypotheses(6, 4, 3, state_action=True)
    counts = np.eye(4)
    with pytest.raises(ValueError, match="depends on the action"):
        comparison_information_gain(mdp, rewards, counts, [(0, 1)], beta=1.0)
    state_draws = np.ones((2, 4))
    assert comparison_information_gain(mdp, state_draws, counts, [(0, 1)], beta=1.0).item() == 0
    with pytest.raises(ValueError, match="itself"):
        comparison_information_gain(mdp, state_draws, counts, [(1, 1)], beta=1.0)
    with pytest.raises(ValueError, match="outside"):
        comparison_information_gain(mdp, state_draws, counts, [(0, 4)], beta=1.0)
    with pytest.raises(ValueError, match="shape"):
        comparison_information_gain(mdp, state_draws, np.eye(3), [(0, 1)], beta=1.0)
    with pytest.raises(ValueError, match="beta"):
        comparison_information_gain(mdp, state_draws, counts, [(0, 1)])
