"""Policies from the posterior, checked against brute force over deterministic policies."""

from __future__ import annotations

import itertools

import arviz as az
import numpy as np
import pytest
import xarray as xr

from pymc_birl import TabularMDP, envs
from pymc_birl.analysis.policy import (
    bayes_optimal_policy,
    cvar_policy,
    cvar_tradeoff,
    mean_reward_policy,
    optimal_action_probabilities,
)

# ---------------------------------------------------------------------- independent references


def _tiny(seed, n_states=3, n_actions=2, terminal=(), mu=None, gamma=0.9, features=None):
    """A random dense MDP and, for the references, its raw continuation dynamics."""
    rng = np.random.default_rng(seed)
    t = rng.dirichlet(np.full(n_states, 0.7), size=(n_states, n_actions))
    mdp = TabularMDP(
        t,
        gamma,
        terminal_states=list(terminal) or None,
        initial_state_dist=mu,
        feature_matrix=features,
    )
    cont = t.copy()
    cont[list(terminal)] = 0.0  # the episode ends after a terminal state's reward
    return mdp, cont


def _values(cont, gamma, pi, rewards):
    """V^pi for each reward (n, S, A) by a dense solve: (n, S)."""
    n_s = cont.shape[0]
    p = np.einsum("sa,sat->st", pi, cont)
    r_pi = np.einsum("sa,nsa->ns", pi, rewards)
    return np.linalg.solve(np.eye(n_s) - gamma * p, r_pi.T).T


def _one_hot(actions, n_a):
    return np.eye(n_a)[list(actions)]


def _deterministic(n_s, n_a):
    return [_one_hot(acts, n_a) for acts in itertools.product(range(n_a), repeat=n_s)]


def _cvar(y, alpha):
    y = np.asarray(y, dtype=float)
    return float(np.max(y - np.maximum(y[:, None] - y[None], 0).mean(axis=1) / (1 - alpha)))


def _objective(values, alpha, lam):
    return lam * values.mean() + (1 - lam) * _cvar(values, alpha)


def _sa(draws, n_a):
    return np.repeat(np.asarray(draws)[:, :, None], n_a, axis=2)


# ---------------------------------------------------------------------- mean / Bayes-optimal


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bayes_optimal_is_best_by_brute_force(rng, seed):
    mu = np.array([0.7, 0.0, 0.3])
    mdp, cont = _tiny(seed, terminal=[1], mu=mu)
    draws = rng.normal(size=(40, 3, 2))
    best = max((mu @ _values(cont, 0.9, pi, draws).T).mean() for pi in _deterministic(3, 2))
    pi = bayes_optimal_policy(mdp, draws)
    assert pi.dims == ("state", "action")
    got = (mu @ _values(cont, 0.9, pi.values, draws).T).mean()
    assert got == pytest.approx(best, abs=1e-10)
    assert pi.attrs["expected_value"] == pytest.approx(best, abs=1e-10)
    # stochastic policies cannot do better: the objective is linear in the reward
    for probs in rng.dirichlet(np.ones(2), size=(20, 3)):
        assert (mu @ _values(cont, 0.9, probs, draws).T).mean() <= best + 1e-10


def test_posterior_expected_value_is_value_of_mean_reward(rng):
    """The linear-case statement of the docstrings, for random stochastic policies."""
    mdp, cont = _tiny(4, n_states=4, n_actions=3)
    draws = rng.normal(size=(30, 4, 3))
    for pi in rng.dirichlet(np.ones(3), size=(5, 4)):
        avg = _values(cont, 0.9, pi, draws).mean(axis=0)
        np.testing.assert_allclose(avg, _values(cont, 0.9, pi, draws.mean(0, keepdims=True))[0])


def test_mean_reward_policy_for_feature_weights(rng):
    phi = rng.normal(size=(4, 2))
    mdp, cont = _tiny(5, n_states=4, features=phi)
    w = rng.normal(size=(2, 25, 2))
    idata = az.from_dict(posterior={"reward": w}, dims={"reward": ["feature"]})
    rewards = _sa(w.reshape(50, 2) @ phi.T, 2)
    mu = mdp.initial_state_dist
    best = max((mu @ _values(cont, 0.9, pi, rewards).T).mean() for pi in _deterministic(4, 2))
    mean_pi = mean_reward_policy(mdp, idata)
    bayes_pi = bayes_optimal_policy(mdp, idata)
    for pi in (mean_pi, bayes_pi):
        assert (mu @ _values(cont, 0.9, pi.values, rewards).T).mean() == pytest.approx(best)
    assert mean_pi.attrs["expected_value"] == pytest.approx(best)


def test_optimal_action_probabilities_count_draws(rng):
    mdp, cont = _tiny(6)
    draws = rng.normal(size=(25, 3, 2))
    policies = _deterministic(3, 2)
    votes = np.zeros((3, 2))
    for r in draws:
        vals = [_values(cont, 0.9, pi, r[None])[0] for pi in policies]
        votes += policies[int(np.argmax([v.sum() for v in vals]))]
    got = optimal_action_probabilities(mdp, draws)
    np.testing.assert_allclose(got.values, votes / 25)
    # ties split the vote: a reward that makes every action equally good
    tied = optimal_action_probabilities(mdp, np.zeros((2, 3)))
    np.testing.assert_allclose(tied.values, 0.5)


# ---------------------------------------------------------------------- CVaR LP


@pytest.mark.parametrize("alpha, lam", [(0.9, 0.0), (0.8, 0.5), (0.5, 0.2), (0.0, 0.0)])
@pytest.mark.parametrize("seed", [0, 3])
def test_cvar_policy_beats_every_deterministic_policy(rng, seed, alpha, lam):
    mdp, cont = _tiny(seed, terminal=[2])
    mu = mdp.initial_state_dist
    draws = rng.normal(size=(30, 3, 2))
    det = max(
        _objective(mu @ _values(cont, 0.9, pi, draws).T, alpha, lam) for pi in _deterministic(3, 2)
    )
    pi = cvar_policy(mdp, draws, alpha=alpha, lam=lam)
    np.testing.assert_allclose(pi.values.sum(axis=1), 1.0)
    values = mu @ _values(cont, 0.9, pi.values, draws).T
    got = _objective(values, alpha, lam)
    assert got >= det - 1e-8
    # the LP optimum is the objective of the returned policy, evaluated directly
    assert pi.attrs["lp_objective"] == pytest.approx(got, abs=1e-7)
    assert pi.attrs["objective"] == pytest.approx(got, abs=1e-10)
    assert pi.attrs["expected_value"] == pytest.approx(values.mean(), abs=1e-10)
    # convention: CVaR_alpha is the mean of the worst (1 - alpha) fraction (here integral)
    worst = np.sort(values)[: int(round((1 - alpha) * 30))]
    assert pi.attrs["cvar"] == pytest.approx(worst.mean(), abs=1e-10)


def test_randomising_helps_cvar():
    """One state, two actions, two equally likely rewards that disagree: mix 50/50."""
    t = np.ones((1, 2, 1))
    mdp = TabularMDP(t, 0.9)
    draws = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])
    pi = cvar_policy(mdp, draws, alpha=0.5, lam=0.0)
    np.testing.assert_allclose(pi.values, [[0.5, 0.5]], atol=1e-8)
    assert pi.attrs["cvar"] == pytest.approx(5.0)  # 0.5 / (1 - 0.9); deterministic gives 0


def test_lam_one_recovers_the_bayes_optimal_value(rng):
    mdp, cont = _tiny(7, n_states=4, n_actions=3, terminal=[0])
    draws = rng.normal(size=(20, 4, 3))
    mu = mdp.initial_state_dist
    best = max((mu @ _values(cont, 0.9, pi, draws).T).mean() for pi in _deterministic(4, 3))
    pi = cvar_policy(mdp, draws, alpha=0.95, lam=1.0)
    assert pi.attrs["expected_value"] == pytest.approx(best, abs=1e-9)
    assert pi.attrs["lp_objective"] == pytest.approx(best, abs=1e-7)


def test_lazy_constraints_give_the_full_lp_optimum(rng):
    mdp = envs.gridworld(5, 6, slip=0.2, discount=0.9)
    draws = rng.normal(size=mdp.n_states) + rng.normal(size=(120, mdp.n_states))
    for alpha in (0.95, 0.7):
        lazy = cvar_policy(mdp, draws, alpha=alpha, lam=0.3)
        full = cvar_policy(mdp, draws, alpha=alpha, lam=0.3, lazy_constraints=False)
        assert lazy.attrs["objective"] == pytest.approx(full.attrs["objective"], abs=1e-8)
        assert full.attrs["n_draw_constraints"] == 120
        assert lazy.attrs["n_draw_constraints"] < 120
    ipm = cvar_policy(mdp, draws, alpha=0.7, lam=0.3, method="highs-ipm")
    assert ipm.attrs["objective"] == pytest.approx(full.attrs["objective"], abs=1e-8)


def test_state_action_rewards_and_start_distribution(rng):
    mdp, cont = _tiny(8, n_states=3, n_actions=3)
    draws = rng.normal(size=(25, 3, 3))
    mu = np.array([0.0, 1.0, 0.0])
    det = max(
        _objective(mu @ _values(cont, 0.9, pi, draws).T, 0.8, 0.4) for pi in _deterministic(3, 3)
    )
    pi = cvar_policy(mdp, draws, alpha=0.8, lam=0.4, initial_state_dist=mu)
    got = _objective(mu @ _values(cont, 0.9, pi.values, draws).T, 0.8, 0.4)
    assert got >= det - 1e-8
    assert pi.attrs["lp_objective"] == pytest.approx(got, abs=1e-7)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"alpha": 1.0, "lam": 0.5}, "alpha"),
        ({"alpha": -0.1, "lam": 0.5}, "alpha"),
        ({"alpha": 0.9, "lam": 1.5}, "lam"),
        ({"alpha": 0.9, "lam": 0.5, "method": "simplex"}, "method"),
    ],
)
def test_cvar_policy_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cvar_policy(envs.chain(2), np.zeros((3, 2)), **kwargs)


# ---------------------------------------------------------------------- robustness story


def risky_shortcut(n_draws=100, lava_fraction=0.1, seed=1):
    """A corridor that is a shortcut in 90 % of the draws and lava in the other 10 %.

    5 x 7 grid; the agent starts at (2, 0) and the terminal goal is (2, 6). Walls leave
    two ways: the middle row (5 cells, the uncertain region) or a 10-step detour along the
    top or bottom row. Every other cell costs about -0.05; the region costs -0.02 in the good
    draws and about -0.6 in the lava draws (the whole region at once).
    """
    walls = [(1, c) for c in range(1, 6)] + [(3, c) for c in range(1, 6)]
    cells = [(r, c) for r in range(5) for c in range(7) if (r, c) not in walls]
    mu = np.zeros(len(cells))
    mu[cells.index((2, 0))] = 1.0
    mdp = envs.gridworld(
        5, 7, slip=0.1, discount=0.95, walls=walls, terminal_cells=[(2, 6)], initial_state_dist=mu
    )
    region = [cells.index((2, c)) for c in range(1, 6)]
    rng = np.random.default_rng(seed)
    base = np.full(mdp.n_states, -0.05)
    base[cells.index((2, 6))] = 1.0
    draws = base + 0.01 * rng.standard_normal((n_draws, mdp.n_states))
    n_lava = int(round(lava_fraction * n_draws))
    lava = np.arange(n_draws) < n_lava
    draws[np.ix_(~lava, region)] = -0.02 + 0.01 * rng.standard_normal((n_draws - n_lava, 5))
    draws[np.ix_(lava, region)] = -0.6 + 0.05 * rng.standard_normal((n_lava, 5))
    idata = az.from_dict(
        posterior={"reward": draws[None]},
        dims={"reward": ["state"]},
        coords={"state": mdp.coords()["state"]},
    )
    return mdp, idata, draws, region


def _occupancy(mdp, pi):
    t = np.asarray(mdp.transition_matrix, dtype=float).copy()
    t[mdp.terminal_states] = 0.0
    p = np.einsum("sa,sat->st", pi, t)
    return np.linalg.solve((np.eye(mdp.n_states) - mdp.discount * p).T, mdp.initial_state_dist)


def test_cvar_policy_goes_around_the_uncertain_region():
    mdp, idata, draws, region = risky_shortcut()
    mean_pi = mean_reward_policy(mdp, idata)
    robust = cvar_policy(mdp, idata, alpha=0.9, lam=0.0)
    mean_occ = _occupancy(mdp, mean_pi.values)[region].sum()
    robust_occ = _occupancy(mdp, robust.values)[region].sum()
    assert mean_occ > 3.0  # the mean-reward policy takes the shortcut...
    assert robust_occ < 0.05 * mean_occ  # ...the CVaR policy goes around
    rewards = _sa(draws, 4)
    cont = np.asarray(mdp.transition_matrix).copy()
    cont[mdp.terminal_states] = 0
    start = mdp.state_labels.index((2, 0))
    v_mean = _values(cont, 0.95, mean_pi.values, rewards)[:, start]
    v_rob = _values(cont, 0.95, robust.values, rewards)[:, start]
    assert v_mean.mean() > v_rob.mean()  # it pays in expectation...
    assert _cvar(v_rob, 0.9) > _cvar(v_mean, 0.9) + 1.0  # ...for a much better worst case


def test_tradeoff_curve_is_monotone():
    mdp, idata, draws, _ = risky_shortcut()
    lams = np.linspace(0.0, 1.0, 6)
    curve = cvar_tradeoff(mdp, idata, alpha=0.9, lams=lams)
    assert curve["policy"].dims == ("lam", "state", "action")
    ev, cv = curve["expected_value"].values, curve["cvar"].values
    assert np.all(np.diff(ev) >= -1e-9) and np.all(np.diff(cv) <= 1e-9)
    assert ev[-1] > ev[0] and cv[0] > cv[-1]
    for lam in (0.0, 1.0):  # each point is the cvar_policy of its lam
        single = cvar_policy(mdp, idata, alpha=0.9, lam=lam)
        got = curve.sel(lam=lam)
        assert float(got["objective"]) == pytest.approx(single.attrs["objective"], abs=1e-8)


@pytest.mark.parametrize(
    "name, kwargs",
    [
        ("mean_reward_policy", {}),
        ("bayes_optimal_policy", {"max_draws": 5}),
        ("optimal_action_probabilities", {}),
        ("cvar_policy", {"alpha": 0.8, "lam": 0.5}),
        ("cvar_tradeoff", {"alpha": 0.8, "lams": [0.0, 1.0]}),
    ],
)
def test_old_argument_order_warns_and_gives_the_same_result(rng, name, kwargs):
    mdp = envs.chain(3)
    draws = rng.normal(size=(10, 3))
    function = globals()[name]
    new = function(mdp, draws, **kwargs)
    with pytest.warns(FutureWarning, match=rf"call {name}\(mdp, posterior") as record:
        old = function(draws, mdp, **kwargs)
    assert [w.filename for w in record if w.category is FutureWarning] == [__file__]
    timings = ("build_time", "solve_time")
    for out in (new, old):
        out.attrs = {k: v for k, v in out.attrs.items() if k not in timings}
        if "solve_time" in getattr(out, "data_vars", ()):
            out["solve_time"] = out["solve_time"] * 0.0
    xr.testing.assert_identical(new, old)
    with pytest.raises(TypeError, match="TabularMDP"):
        function(draws, draws, **kwargs)
