import arviz as az
import numpy as np
import pymc as pm
import pytest
from reference_posteriors import batched_q, quadrature_posterior, tiny_problem
from scipy import stats

from pymc_birl import Demonstrations, TabularMDP, build_birl_model
from pymc_birl.inference import PolicyWalk
from pymc_birl.inference.sampling import pymc_compile_kwargs


def _two_state_problem():
    t = np.zeros((2, 2, 2))
    t[:, 0, 0] = 0.9
    t[:, 0, 1] = 0.1
    t[:, 1, 1] = 0.9
    t[:, 1, 0] = 0.1
    mdp = TabularMDP(t, 0.8)
    demos = Demonstrations([0, 0, 1, 1, 1], [1, 1, 1, 0, 1])
    return mdp, demos


def _exact_grid_posterior(mdp, demos, grid_axis, beta, log_prior):
    grid = np.stack(np.meshgrid(*([grid_axis] * mdp.n_states), indexing="ij"), -1)
    grid = grid.reshape(-1, mdp.n_states)
    q = batched_q(mdp.transition_matrix, mdp.discount, grid, "hard", beta)
    logits = beta * q[:, demos.states, :]
    m = logits.max(axis=2, keepdims=True)
    lse = m[..., 0] + np.log(np.exp(logits - m).sum(axis=2))
    loglik = (logits[:, np.arange(demos.n_steps), demos.actions] - lse).sum(axis=1)
    logpost = loglik + log_prior(grid)
    p = np.exp(logpost - logpost.max())
    return grid, p / p.sum(), logpost


def test_policywalk_matches_quadrature_posterior():
    mdp, demos = tiny_problem()
    mean, sd = quadrature_posterior(mdp, demos, beta=2.0, n_grid=41, half_width=4.0)
    model = build_birl_model(mdp, demos, beta=2.0)
    with model:
        idata = pm.sample(
            15000,
            tune=1000,
            chains=2,
            cores=1,
            random_seed=3,
            progressbar=False,
            # the native numba Op where it is installed, as BIRL.fit runs PolicyWalk (its
            # steps on the C backend solve in Python, several times slower)
            step=PolicyWalk(
                [model["reward"]],
                delta=0.25,
                r_max=4.0,
                compile_kwargs=pymc_compile_kwargs(),
            ),
        )
    summary = az.summary(idata, var_names=["reward"])
    z = (summary["mean"].to_numpy() - mean) / summary["mcse_mean"].to_numpy()
    assert np.abs(z).max() < 4
    # the grid (step 0.25) discretises the posterior: sd within 10%
    np.testing.assert_allclose(summary["sd"].to_numpy(), sd, rtol=0.1)


def test_detailed_balance_on_a_tiny_grid():
    # The chain's empirical distribution over the 16 grid points equals the exact discrete
    # posterior: this fails if the acceptance used a ratio of log densities, or if rejected
    # proposals were dropped instead of repeated.
    mdp, demos = _two_state_problem()
    model = build_birl_model(mdp, demos, prior="uniform", prior_scale=1.0, beta=1.5)
    step_kwargs = {"delta": 0.5, "r_max": 1.0}
    with model:
        idata = pm.sample(
            40000,
            tune=0,
            chains=1,
            random_seed=7,
            progressbar=False,
            step=PolicyWalk([model["reward"]], **step_kwargs),
            compute_convergence_checks=False,
        )
    axis = np.array([-0.75, -0.25, 0.25, 0.75])
    grid, p, _ = _exact_grid_posterior(mdp, demos, axis, 1.5, lambda g: np.zeros(len(g)))
    draws = idata.posterior["reward"].to_numpy().reshape(-1, 2)[::20]  # thin: near-independent
    idx = np.array([np.flatnonzero(np.all(np.isclose(grid, d), axis=1))[0] for d in draws])
    counts = np.bincount(idx, minlength=16)
    result = stats.chisquare(counts, p * counts.sum())
    assert result.pvalue > 1e-3, (counts, np.round(p * counts.sum()))


def test_rejections_repeat_the_state_and_logp_uses_the_proposal():
    mdp, demos = _two_state_problem()
    model = build_birl_model(mdp, demos, beta=3.0)  # normal prior: MH ratio includes it
    with model:
        idata = pm.sample(
            600,
            tune=0,
            chains=1,
            random_seed=1,
            progressbar=False,
            step=PolicyWalk([model["reward"]], delta=0.2, r_max=2.0),
            compute_convergence_checks=False,
        )
    r = idata.posterior["reward"].to_numpy()[0]
    accepted = idata.sample_stats["accepted"].to_numpy()[0]
    moved = np.any(r[1:] != r[:-1], axis=1)
    np.testing.assert_array_equal(moved, accepted[1:])  # every rejection is a repeat
    assert 0.2 < accepted.mean() < 0.95
    # the recorded log density is the exact posterior at the recorded reward: Q was solved
    # for each accepted proposal's own reward (with an independent value iteration)
    _, _, logpost = _exact_grid_posterior(
        mdp, demos, np.array([0.0]), 3.0, lambda g: -0.5 * (g**2).sum(1)
    )
    logp = idata.sample_stats["logp"].to_numpy()[0]
    for k in (0, 100, 300, 599):
        q = batched_q(mdp.transition_matrix, 0.8, r[k][None, :], "hard", 3.0)[0]
        ll = 3.0 * q[demos.states, demos.actions] - np.log(
            np.exp(3.0 * q[demos.states]).sum(axis=1)
        )
        expected = ll.sum() - 0.5 * (r[k] ** 2).sum() - np.log(2 * np.pi)
        assert logp[k] == pytest.approx(expected, abs=1e-9)
    assert {"pi_iterations", "policy_changed", "accept"} <= set(idata.sample_stats)
    assert logpost.shape == (1,)


def test_policy_iteration_restarts_only_when_the_policy_changes():
    mdp, demos = tiny_problem()
    model = build_birl_model(mdp, demos, beta=2.0)
    with model:
        idata = pm.sample(
            400,
            tune=0,
            chains=1,
            random_seed=2,
            progressbar=False,
            step=PolicyWalk([model["reward"]], delta=0.25, r_max=4.0),
            compute_convergence_checks=False,
        )
    iters = idata.sample_stats["pi_iterations"].to_numpy()[0]
    changed = idata.sample_stats["policy_changed"].to_numpy()[0]
    evaluated = iters > 0
    # one evaluation when the current policy stays optimal, more only when it changed
    assert np.all(iters[evaluated & ~changed] == 1)
    assert np.all(iters[changed] >= 2)
    assert changed.any() and (~changed[evaluated]).any()


def test_bad_arguments():
    mdp, demos = _two_state_problem()
    model = build_birl_model(mdp, demos)
    with model, pytest.raises(ValueError, match="must be a positive integer"):
        PolicyWalk([model["reward"]], delta=0.3, r_max=1.0)
    with model, pytest.raises(ValueError, match="must be positive"):
        PolicyWalk([model["reward"]], delta=-0.1, r_max=1.0)
