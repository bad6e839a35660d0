"""Evaluation metrics, checked against brute force, closed forms and Monte Carlo."""

from __future__ import annotations

import itertools

import arviz as az
import numpy as np
import pytest
import xarray as xr
from scipy import optimize, stats

from pymc_birl import Demonstrations, TabularMDP, envs, simulate_demonstrations
from pymc_birl.analysis.metrics import (
    action_match_rate,
    conditional_value_at_risk,
    expected_value_difference,
    expected_value_difference_draws,
    normalized_reward_distance,
    policy_loss,
    policy_value_draws,
    reward_loss,
    value_at_risk_bound,
    value_variance_decomposition,
)
from pymc_birl.mdp.planning import policy_iteration

# ---------------------------------------------------------------------- independent references


def _tiny(seed, n_states=3, n_actions=2, terminal=(), mu=None, gamma=0.9):
    rng = np.random.default_rng(seed)
    t = rng.dirichlet(np.full(n_states, 0.7), size=(n_states, n_actions))
    mdp = TabularMDP(t, gamma, terminal_states=list(terminal) or None, initial_state_dist=mu)
    cont = t.copy()
    cont[list(terminal)] = 0.0
    return mdp, cont


def _v(cont, gamma, pi, r_sa):
    p = np.einsum("sa,sat->st", pi, cont)
    return np.linalg.solve(np.eye(cont.shape[0]) - gamma * p, (pi * r_sa).sum(axis=1))


def _all_deterministic(n_s, n_a):
    return [np.eye(n_a)[list(a)] for a in itertools.product(range(n_a), repeat=n_s)]


def _v_star(cont, gamma, r_sa):
    """Optimal values per state: the elementwise max over all deterministic policies."""
    n_s, n_a = r_sa.shape
    return np.max([_v(cont, gamma, pi, r_sa) for pi in _all_deterministic(n_s, n_a)], axis=0)


def _simulate_returns(t, terminal, pi, mu, rewards, gamma, n_episodes, rng, horizon=400):
    """Discounted returns of n_episodes under each reward (n, S, A): (n_episodes, n)."""
    n_s, n_a = pi.shape
    s = rng.choice(n_s, size=n_episodes, p=mu)
    alive = np.ones(n_episodes, dtype=bool)
    g = np.zeros((n_episodes, rewards.shape[0]))
    disc = 1.0
    for _ in range(horizon):
        a = (rng.random(n_episodes)[:, None] > np.cumsum(pi[s], axis=1)).sum(axis=1)
        a = np.minimum(a, n_a - 1)
        g[alive] += disc * rewards[:, s[alive], a[alive]].T
        alive &= ~terminal[s]
        cdf = np.cumsum(t[s, a], axis=1)
        s = np.minimum((rng.random(n_episodes)[:, None] > cdf).sum(axis=1), n_s - 1)
        disc *= gamma
        if not alive.any():
            break
    return g


# ---------------------------------------------------------------------- reward loss


def test_reward_loss_values():
    draws = np.array([[0.0, 2.0], [1.0, 2.0], [5.0, 5.0]])
    truth = np.array([1.0, 1.0])
    assert reward_loss(draws, truth) == pytest.approx((1.0 + 2.0) / 2)  # mean (2, 3)
    assert reward_loss(draws, truth, estimator="median") == pytest.approx((0.0 + 1.0) / 2)
    assert reward_loss(draws, truth, ord=2) == pytest.approx(np.sqrt((1.0 + 4.0) / 2))
    assert reward_loss(draws, truth, ord=np.inf) == pytest.approx(2.0)
    assert reward_loss(draws, truth, estimator=[1.0, 1.0]) == 0.0
    with pytest.raises(ValueError, match="shape of one draw"):
        reward_loss(draws, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="estimator"):
        reward_loss(draws, truth, estimator="mode")


def test_mean_minimises_squared_and_median_absolute_loss(rng):
    """Score each estimator against every draw as the truth: the posterior expected loss."""
    draws = rng.gamma(1.5, size=(301, 4))  # skewed: the mean and the median differ

    def expected_loss(estimate, power):
        return np.mean(np.abs(estimate[None] - draws) ** power)

    def library_expected(estimator, ord):
        return np.mean([reward_loss(draws, r, estimator=estimator, ord=ord) ** ord for r in draws])

    sq = optimize.minimize(lambda x: expected_loss(x, 2), np.zeros(4), method="BFGS")
    ab = [
        optimize.minimize_scalar(
            lambda x, j=j: np.mean(np.abs(x - draws[:, j])),
            bounds=(0, draws.max()),
            method="bounded",
            options={"xatol": 1e-10},
        ).x
        for j in range(4)
    ]
    assert library_expected("mean", 2) == pytest.approx(sq.fun, rel=1e-7)
    assert library_expected("mean", 2) < library_expected("median", 2)
    assert library_expected("median", 1) == pytest.approx(expected_loss(np.array(ab), 1), 1e-8)
    assert library_expected("median", 1) < library_expected("mean", 1)
    np.testing.assert_allclose(sq.x, draws.mean(axis=0), atol=1e-5)
    np.testing.assert_allclose(ab, np.median(draws, axis=0), atol=1e-6)


def test_reward_loss_with_features_uses_rewards(rng):
    phi = rng.normal(size=(3, 2))
    mdp = envs.chain(3)
    mdp = TabularMDP(mdp.transition_matrix, 0.9, feature_matrix=phi)
    w = rng.normal(size=(50, 2))
    truth = np.array([0.3, -0.2])
    est = phi @ w.mean(axis=0)
    assert reward_loss(w, truth, mdp=mdp) == pytest.approx(np.mean(np.abs(est - phi @ truth)))
    assert reward_loss(w, truth) == pytest.approx(np.mean(np.abs(w.mean(0) - truth)))


def test_normalized_distances_ignore_the_shift(rng):
    r = rng.normal(size=6)
    assert normalized_reward_distance(r + 3.0, r) == pytest.approx(0.0, abs=1e-12)
    centred = np.mean(np.abs((2 * r - (2 * r).mean()) - (r - r.mean())))
    assert normalized_reward_distance(2 * r, r) == pytest.approx(centred)
    for method in ("standardize", "pearson"):
        assert normalized_reward_distance(2 * r - 1, r, method=method) == pytest.approx(
            0.0, abs=1e-7
        )
    assert normalized_reward_distance(-r, r, method="pearson") == pytest.approx(1.0)
    other = rng.normal(size=6)
    rho = np.corrcoef(other, r)[0, 1]
    assert normalized_reward_distance(other, r, method="pearson") == pytest.approx(
        np.sqrt((1 - rho) / 2)
    )
    with pytest.raises(ValueError, match="constant"):
        normalized_reward_distance(np.ones(6), r, method="standardize")
    with pytest.raises(ValueError, match="method"):
        normalized_reward_distance(r, r, method="epic")


def test_normalized_distance_of_a_posterior(rng):
    mdp = envs.chain(3)
    draws = rng.normal(size=(2, 40, 3))
    idata = az.from_dict(posterior={"reward": draws}, dims={"reward": ["state"]})
    mean = draws.reshape(80, 3).mean(0)
    truth = np.array([0.0, 1.0, 2.0])
    expected = np.mean(np.abs((mean - mean.mean()) - (truth - truth.mean())))
    assert normalized_reward_distance(idata, truth) == pytest.approx(expected)
    # with mdp=, a state reward compares with a state-action one
    truth_sa = np.repeat(truth[:, None], 2, axis=1)
    assert normalized_reward_distance(idata, truth_sa, mdp=mdp) == pytest.approx(expected)


# ---------------------------------------------------------------------- EVD and policy loss


@pytest.mark.parametrize("seed", [0, 1])
def test_expected_value_difference_and_policy_loss(rng, seed):
    mu = np.array([0.5, 0.2, 0.0, 0.3])
    mdp, cont = _tiny(seed, n_states=4, n_actions=3, terminal=[2], mu=mu)
    truth = rng.normal(size=(4, 3))
    v_star = _v_star(cont, 0.9, truth)
    for pi in rng.dirichlet(np.ones(3), size=(6, 4)):
        gap = v_star - _v(cont, 0.9, pi, truth)
        evd = expected_value_difference(mdp, pi, truth)
        assert evd >= 0.0
        assert evd == pytest.approx(mu @ gap, abs=1e-10)
        for ord in (1, 2, np.inf):
            assert policy_loss(mdp, pi, truth, ord=ord) == pytest.approx(
                np.linalg.norm(gap, ord=ord), abs=1e-10
            )
    _, best = policy_iteration(mdp, truth, return_policy=True)
    assert expected_value_difference(mdp, best, truth) == 0.0
    assert policy_loss(mdp, best, truth) == 0.0


def test_evd_draws_and_policy_values(rng):
    mdp, cont = _tiny(3)
    mu = mdp.initial_state_dist
    draws = rng.normal(size=(12, 3))
    pi = rng.dirichlet(np.ones(2), size=3)
    evd = expected_value_difference_draws(mdp, draws, pi)
    values = policy_value_draws(mdp, draws, pi)
    assert evd.dims == ("draw",) and values.dims == ("draw",)
    for k, r in enumerate(draws):
        r_sa = np.repeat(r[:, None], 2, axis=1)
        v_pi = mu @ _v(cont, 0.9, pi, r_sa)
        assert float(values[k]) == pytest.approx(v_pi)
        assert float(evd[k]) == pytest.approx(mu @ _v_star(cont, 0.9, r_sa) - v_pi, abs=1e-10)


def test_conditional_value_at_risk():
    assert conditional_value_at_risk([5.0, 1.0, 2.0, 10.0], alpha=0.75) == 1.0
    assert conditional_value_at_risk([5.0, 1.0, 2.0, 10.0], alpha=0.0) == 4.5


def test_conditional_value_at_risk_refuses_nan():
    # A NaN used to sort last and drop out of the tail: CVaR_0.5 of (1, nan, 3, 2) was 1.5.
    with pytest.raises(ValueError, match=r"conditional_value_at_risk: values contains 2 NaN"):
        conditional_value_at_risk([[1.0, np.nan], [3.0, np.nan]], alpha=0.5)
    with pytest.raises(ValueError, match="values contains 1 NaN value "):
        conditional_value_at_risk([1.0, np.nan, 3.0, 2.0], alpha=0.5)


def test_reward_distances_refuse_nan():
    draws = np.array([[0.0, 1.0], [np.nan, 1.0], [2.0, 1.0]])
    with pytest.raises(ValueError, match="reward_loss: posterior contains 1 NaN"):
        reward_loss(draws, [1.0, 1.0], estimator="median")
    with pytest.raises(ValueError, match="reward_loss: true_reward contains 1 NaN"):
        reward_loss(draws[[0, 2]], [np.nan, 1.0])
    with pytest.raises(ValueError, match="reward_loss: estimator contains 1 NaN"):
        reward_loss(draws[[0, 2]], [1.0, 1.0], estimator=[np.nan, 1.0])
    with pytest.raises(ValueError, match="normalized_reward_distance: reward contains 1 NaN"):
        normalized_reward_distance([0.0, np.nan, 2.0], [0.0, 1.0, 2.0], method="standardize")
    with pytest.raises(ValueError, match="normalized_reward_distance: true_reward contains"):
        normalized_reward_distance([0.0, 1.0, 2.0], [0.0, 1.0, np.nan], method="pearson")
    idata = az.from_dict(posterior={"reward": draws[None]})
    with pytest.raises(ValueError, match="normalized_reward_distance: reward contains 1 NaN"):
        normalized_reward_distance(idata, [0.0, 1.0])


# ---------------------------------------------------------------------- VaR bound coverage


def _evd_reference(mdp, cont, pi, rewards):
    """EVD for many state rewards (m, S) at once, by brute force over the 8 policies."""
    mu = mdp.initial_state_dist
    occupancies = []
    for p in [*_all_deterministic(3, 2), pi]:
        m = np.eye(3) - 0.9 * np.einsum("sa,sat->st", p, cont)
        occupancies.append(np.linalg.solve(m.T, mu))  # state occupancy
    occ = np.array(occupancies)  # (9, S); state rewards, so no action split is needed
    values = rewards @ occ.T
    return values[:, :-1].max(axis=1) - values[:, -1]


def test_value_at_risk_bound_coverage(rng):
    """True rewards and posterior draws from the same distribution: Bayesian coverage."""
    mdp, cont = _tiny(11)
    pi = np.full((3, 2), 0.5)  # a stochastic policy: the EVD has no atom at zero
    mean, sd = np.array([0.0, 0.5, 1.0]), 1.0
    alpha, delta, n_draws, n_trials = 0.9, 0.1, 39, 200
    pool = _evd_reference(mdp, cont, pi, mean + sd * rng.standard_normal((200_000, 3)))
    q_alpha = np.quantile(pool, alpha)
    hit, hit_delta = 0, 0
    for _ in range(n_trials):
        draws = mean + sd * rng.standard_normal((n_draws, 3))
        truth = mean + sd * rng.standard_normal((1, 3))
        bound = value_at_risk_bound(mdp, draws, pi, alpha=alpha)
        bound_delta = value_at_risk_bound(mdp, draws, pi, alpha=alpha, delta=delta)
        assert bound_delta >= bound
        hit += _evd_reference(mdp, cont, pi, truth)[0] <= bound
        hit_delta += bound_delta >= q_alpha
    # P(new sample <= order statistic k) = k / (n + 1), k = ceil(alpha n) = 36 of 39
    expected = np.ceil(alpha * n_draws) / (n_draws + 1)
    tol = 3.5 * np.sqrt(expected * (1 - expected) / n_trials)
    assert abs(hit / n_trials - expected) < tol
    # the delta bound exceeds the true quantile with probability P(Bin(n, alpha) < j) >= 1 - d
    j = next(j for j in range(1, n_draws + 1) if stats.binom.cdf(j - 1, n_draws, alpha) >= 0.9)
    p_cover = stats.binom.cdf(j - 1, n_draws, alpha)
    assert p_cover >= 1 - delta
    assert hit_delta / n_trials > p_cover - 3.5 * np.sqrt(p_cover * (1 - p_cover) / n_trials)


def test_value_at_risk_bound_needs_enough_draws(rng):
    mdp, _ = _tiny(1)
    with pytest.raises(ValueError, match="at least 44"):
        value_at_risk_bound(
            mdp, rng.normal(size=(5, 3)), np.array([0, 1, 0]), delta=0.01, alpha=0.9
        )
    with pytest.raises(ValueError, match="delta"):
        value_at_risk_bound(mdp, rng.normal(size=(5, 3)), np.array([0, 1, 0]), delta=1.5)


# ---------------------------------------------------------------------- variance decomposition


def test_exact_return_variance_matches_monte_carlo(rng):
    mu = np.array([0.6, 0.4, 0.0])
    mdp, cont = _tiny(5, terminal=[2], mu=mu, gamma=0.8)
    t = np.asarray(mdp.transition_matrix)
    pi = np.array([[0.3, 0.7], [0.5, 0.5], [1.0, 0.0]])
    draws = rng.normal(size=(3, 3, 2))  # state-action rewards
    out = value_variance_decomposition(mdp, draws, pi)
    g = _simulate_returns(t, mdp.terminal_mask, pi, mu, draws, 0.8, 200_000, rng)
    mc_mean, mc_var = g.mean(axis=0), g.var(axis=0)
    se_mean = np.sqrt(mc_var / g.shape[0])
    se_var = np.sqrt(((g - mc_mean) ** 4).mean(axis=0) / g.shape[0])
    assert np.all(np.abs(out["value"].values - mc_mean) < 4 * se_mean)
    assert np.all(np.abs(out["return_variance"].values - mc_var) < 4 * se_var)
    # law of total variance over the draws: the pooled returns' variance
    pooled = g.ravel(order="F")
    assert float(out["total"]) == pytest.approx(pooled.var(), rel=0.02)
    assert float(out["epistemic"]) == pytest.approx(out["value"].values.var())


def test_rollouts_agree_with_the_exact_variance(rng):
    mdp = envs.gridworld(3, 3, slip=0.3, discount=0.9, terminal_cells=[(2, 2)])
    pi = np.full((9, 4), 0.25)
    draws = rng.normal(size=(4, 9))
    exact = value_variance_decomposition(mdp, draws, pi)
    mc = value_variance_decomposition(mdp, draws, pi, method="rollout", n_rollouts=20_000, rng=1)
    assert mc.attrs["horizon"] == int(np.ceil(np.log(1e-6) / np.log(0.9)))
    np.testing.assert_allclose(mc["value"], exact["value"])  # E[G | R] is exact in both
    np.testing.assert_allclose(mc["return_variance"], exact["return_variance"], rtol=0.06)
    assert float(mc["aleatoric"]) == pytest.approx(float(exact["aleatoric"]), rel=0.05)
    again = value_variance_decomposition(mdp, draws, pi, method="rollout", n_rollouts=500, rng=7)
    same = value_variance_decomposition(mdp, draws, pi, method="rollout", n_rollouts=500, rng=7)
    assert float(again["aleatoric"]) == float(same["aleatoric"])
    with pytest.raises(ValueError, match="method"):
        value_variance_decomposition(mdp, draws, pi, method="bootstrap")
    with pytest.raises(ValueError, match="n_rollouts"):
        value_variance_decomposition(mdp, draws, pi, n_rollouts=100)


def _exact_posterior_draws(mdp, demos, hypotheses, beta, n_draws, rng):
    """Draws from the exact posterior over a finite set of rewards (uniform prior)."""
    counts = demos.action_counts(mdp)
    loglik = []
    for r in hypotheses:
        q = policy_iteration(mdp, r)
        z = beta * q
        logp = z - np.logaddexp.reduce(z, axis=1, keepdims=True)
        loglik.append((counts * logp).sum())
    loglik = np.array(loglik)
    w = np.exp(loglik - loglik.max())
    return hypotheses[rng.choice(len(hypotheses), size=n_draws, p=w / w.sum())]


def test_epistemic_part_shrinks_with_demonstrations_aleatoric_does_not(rng):
    mdp = envs.chain(4, slip=0.2, discount=0.9)
    grid = np.linspace(-1.0, 1.0, 9)
    hypotheses = np.array([[0.0, x, 0.0, y] for x in grid for y in grid])
    truth = np.array([0.0, 0.0, 0.0, 1.0])
    pi = np.full((4, 2), 0.5)  # evaluate a fixed stochastic policy
    aleatoric, epistemic = [], []
    for n_traj in (1, 8, 64):
        demos = simulate_demonstrations(
            mdp, truth, beta=3.0, n_trajectories=n_traj, horizon=10, rng=rng
        )
        draws = _exact_posterior_draws(mdp, demos, hypotheses, 3.0, 400, rng)
        out = value_variance_decomposition(mdp, draws, pi)
        aleatoric.append(float(out["aleatoric"]))
        epistemic.append(float(out["epistemic"]))
    assert epistemic[0] > epistemic[1] > epistemic[2]
    assert epistemic[2] < 0.1 * epistemic[0]
    true_var = float(value_variance_decomposition(mdp, truth[None], pi)["aleatoric"])
    assert true_var > 0
    assert aleatoric[2] == pytest.approx(true_var, rel=0.25)  # it tends to Var(G | R_true)
    assert min(aleatoric) > 0.3 * true_var


# ---------------------------------------------------------------------- action match rate


def _predictive_idata(demos, pp):
    return az.from_dict(
        posterior={"reward": np.zeros((pp.shape[0], pp.shape[1], 3))},
        posterior_predictive={"actions": pp},
        observed_data={"actions": demos.actions},
        constant_data={"states": demos.states},
        dims={"actions": ["step"], "states": ["step"], "reward": ["state"]},
    )


def test_action_match_rate(rng):
    mdp = envs.chain(3)
    demos = Demonstrations([0, 0, 1, 0, 1], [1, 0, 1, 1, 0])
    pp = rng.integers(0, 2, size=(2, 30, 5))
    idata = _predictive_idata(demos, pp)
    rate = action_match_rate(mdp, idata)
    flat = pp.reshape(60, 5)
    for s in range(3):
        steps = [i for i in range(5) if demos.states[i] == s]
        if not steps:
            assert np.isnan(rate.values[s]) and rate["n_steps"].values[s] == 0
            continue
        ref = np.mean([np.mean(flat[:, i] == demos.actions[i]) for i in steps])
        assert rate.values[s] == pytest.approx(ref)
        assert rate["n_steps"].values[s] == len(steps)
    from_demos = action_match_rate(mdp, idata, demos)
    np.testing.assert_array_equal(from_demos.values, rate.values)
    with pytest.raises(ValueError, match="steps"):
        action_match_rate(mdp, idata, Demonstrations([0, 1], [0, 1]))
    with pytest.raises(ValueError, match="posterior_predictive"):
        action_match_rate(mdp, az.from_dict(posterior={"reward": np.zeros((1, 2, 3))}))


@pytest.mark.parametrize(
    "name",
    [
        "expected_value_difference",
        "policy_loss",
        "expected_value_difference_draws",
        "value_at_risk_bound",
        "policy_value_draws",
        "value_variance_decomposition",
        "action_match_rate",
    ],
)
def test_old_argument_order_warns_and_gives_the_same_result(rng, name):
    mdp = envs.chain(3)
    draws = rng.normal(size=(8, 3))
    pi = np.array([1, 1, 0])
    demos = Demonstrations([0, 0, 1, 2], [1, 0, 1, 1])
    data, rest = {
        "expected_value_difference": (pi, ([0.0, 0.0, 1.0],)),
        "policy_loss": (pi, ([0.0, 0.0, 1.0],)),
        "action_match_rate": (_predictive_idata(demos, rng.integers(0, 2, size=(1, 6, 4))), ()),
    }.get(name, (draws, (pi,)))
    function = globals()[name]
    new = function(mdp, data, *rest)
    with pytest.warns(FutureWarning, match=rf"call {name}\(mdp, ") as record:
        old = function(data, mdp, *rest)
    assert [w.filename for w in record if w.category is FutureWarning] == [__file__]
    if isinstance(new, float):
        assert new == old
    else:
        xr.testing.assert_identical(new, old)
    with pytest.raises(TypeError, match="TabularMDP"):
        function(data, data, *rest)
