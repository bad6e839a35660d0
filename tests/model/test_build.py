import arviz as az
import matplotlib
import numpy as np
import pymc as pm
import pytest
from reference_posteriors import batched_q, quadrature_posterior, tiny_problem

from pymc_birl import (
    Demonstrations,
    build_birl_model,
    envs,
    simulate_demonstrations,
)
from pymc_birl import planning as P
from pymc_birl.analysis.diagnostics import trajectory_log_likelihood
from pymc_birl.inference.sampling import pymc_compile_kwargs

matplotlib.use("Agg")

BETA = 2.0


@pytest.fixture(scope="module")
def tiny():
    return tiny_problem()


@pytest.fixture(scope="module")
def exact_hard(tiny):
    mdp, demos = tiny
    return quadrature_posterior(mdp, demos, beta=BETA, bellman="hard", n_grid=41, half_width=4.0)


@pytest.fixture(scope="module")
def nuts_hard(tiny):
    mdp, demos = tiny
    with build_birl_model(mdp, demos, beta=BETA):
        return pm.sample(
            1200,
            tune=800,
            chains=2,
            cores=1,
            random_seed=11,
            progressbar=False,
            idata_kwargs={"log_likelihood": True},
        )


@pytest.fixture(scope="module")
def nuts_small(tiny):
    """A few NUTS draws for the plumbing tests (layout, log likelihood, LOO): what they check
    holds draw by draw, so 2 x 60 draws do (the exact-posterior checks, in the slow pass,
    use nuts_hard)."""
    mdp, demos = tiny
    with build_birl_model(mdp, demos, beta=BETA):
        return pm.sample(
            60,
            tune=60,
            chains=2,
            cores=1,
            random_seed=11,
            progressbar=False,
            compute_convergence_checks=False,
            idata_kwargs={"log_likelihood": True},
        )


def _check_against_exact(idata, mean, sd, *, z_max=4.0, sd_rtol=0.1):
    summary = az.summary(idata, var_names=["reward"])
    z = (summary["mean"].to_numpy() - mean) / summary["mcse_mean"].to_numpy()
    assert np.abs(z).max() < z_max, z
    np.testing.assert_allclose(summary["sd"].to_numpy(), sd, rtol=sd_rtol)


# ---------------------------------------------------------------- exact posteriors
@pytest.mark.slow
def test_nuts_matches_quadrature_hard(nuts_hard, exact_hard):
    mean, sd = exact_hard
    _check_against_exact(nuts_hard, mean, sd)
    assert az.rhat(nuts_hard)["reward"].max() < 1.01


@pytest.mark.slow
def test_nuts_matches_quadrature_soft(tiny):
    mdp, demos = tiny
    mean, sd = quadrature_posterior(
        mdp, demos, beta=BETA, bellman="soft", n_grid=41, half_width=4.0
    )
    # On the native numba Op where it is installed (the C backend's soft solve runs in
    # Python, 5x slower per step; the hard test above keeps the C backend's sampling, and
    # the parity tests check that both backends give the same logp and gradient).
    with build_birl_model(mdp, demos, beta=BETA, bellman="soft"):
        idata = pm.sample(
            1200,
            tune=800,
            chains=2,
            cores=1,
            random_seed=12,
            progressbar=False,
            compile_kwargs=pymc_compile_kwargs(),
        )
    _check_against_exact(idata, mean, sd)


@pytest.mark.slow
def test_metropolis_matches_quadrature(tiny, exact_hard):
    # Metropolis is exact too: same z-score criterion, with its (smaller) ESS in the MCSE.
    mdp, demos = tiny
    mean, sd = exact_hard
    with build_birl_model(mdp, demos, beta=BETA):
        idata = pm.sample(
            3000,
            tune=1000,
            chains=2,
            cores=1,
            step=pm.Metropolis(),
            random_seed=5,
            progressbar=False,
        )
    _check_against_exact(idata, mean, sd, sd_rtol=0.15)


@pytest.mark.slow
def test_advi_and_map_land_near_the_posterior_mean(tiny, exact_hard):
    # Neither is exact: ADVI's mean-field Gaussian and the mode of a slightly skewed posterior
    # are expected within a fraction of a posterior sd of the mean on this near-Gaussian
    # posterior (measured: ADVI within 0.14 sd, MAP within 0.17 sd); 0.35 sd leaves room for
    # the optimiser's noise while still catching a wrong gradient or likelihood.
    mdp, demos = tiny
    mean, sd = exact_hard
    with build_birl_model(mdp, demos, beta=BETA):
        approx = pm.fit(8000, method="advi", random_seed=2, progressbar=False)
        draws = approx.sample(3000, random_seed=2).posterior["reward"].to_numpy().reshape(-1, 3)
        map_point = pm.find_MAP(progressbar=False)
    assert np.abs((draws.mean(axis=0) - mean) / sd).max() < 0.35
    assert np.abs((map_point["reward"] - mean) / sd).max() < 0.35


# ---------------------------------------------------------------- InferenceData plumbing
def test_inference_data_groups_and_dims(nuts_small, tiny):
    mdp, demos = tiny
    assert {"posterior", "log_likelihood", "observed_data", "sample_stats"} <= set(
        nuts_small.groups()
    )
    assert nuts_small.posterior["reward"].dims == ("chain", "draw", "state")
    assert nuts_small.log_likelihood["actions"].dims == ("chain", "draw", "step")
    assert nuts_small.observed_data["actions"].dims == ("step",)
    np.testing.assert_array_equal(nuts_small.observed_data["actions"], demos.actions)
    assert nuts_small.posterior.coords["state"].values.tolist() == [0, 1, 2]
    # LOO from the stored log likelihood equals LOO from one computed here by independent
    # value iteration (reference_posteriors.batched_q) at every draw
    rewards = nuts_small.posterior["reward"].to_numpy()
    n_chain, n_draw = rewards.shape[:2]
    q = batched_q(mdp.transition_matrix, mdp.discount, rewards.reshape(-1, 3), "hard", BETA)
    logits = BETA * q[:, demos.states, :]
    ll = logits[:, np.arange(demos.n_steps), demos.actions] - np.log(np.exp(logits).sum(axis=2))
    by_hand = az.from_dict(
        posterior={"reward": rewards},
        log_likelihood={"actions": ll.reshape(n_chain, n_draw, demos.n_steps)},
    )
    loo = az.loo(nuts_small)
    np.testing.assert_allclose(loo.elpd_loo, az.loo(by_hand).elpd_loo, rtol=1e-8)
    np.testing.assert_allclose(loo.p_loo, az.loo(by_hand).p_loo, rtol=1e-6, atol=1e-8)
    axes = az.plot_trace(nuts_small, var_names=["reward"])
    assert axes.shape == (1, 2)


def test_log_likelihood_matches_direct_computation(nuts_small, tiny):
    mdp, demos = tiny
    r = nuts_small.posterior["reward"].isel(chain=0, draw=7).to_numpy()
    q = P.value_iteration(mdp, r)
    logp = BETA * q - np.log(np.exp(BETA * q).sum(axis=1, keepdims=True))
    expected = logp[demos.states, demos.actions]
    got = nuts_small.log_likelihood["actions"].isel(chain=0, draw=7).to_numpy()
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_trajectory_loo(nuts_small):
    by_traj = trajectory_log_likelihood(nuts_small)
    ll = by_traj.log_likelihood["actions"]
    assert ll.dims == ("chain", "draw", "trajectory") and ll.sizes["trajectory"] == 1
    np.testing.assert_allclose(
        ll.sum("trajectory"), nuts_small.log_likelihood["actions"].sum("step")
    )


@pytest.mark.slow
def test_posterior_predictive_simulates_expert_actions(nuts_hard, tiny):
    mdp, demos = tiny
    model = build_birl_model(mdp, demos, beta=BETA)
    with model:
        pp = pm.sample_posterior_predictive(
            nuts_hard, var_names=["actions"], random_seed=1, progressbar=False
        )
    sim = pp.posterior_predictive["actions"]
    assert sim.dims == ("chain", "draw", "step")
    # frequency of "right" at each demonstrated step equals the posterior mean policy there
    rewards = nuts_hard.posterior["reward"].to_numpy().reshape(-1, 3)[::20]
    pol = np.mean([P.boltzmann_policy(P.policy_iteration(mdp, r), BETA) for r in rewards], axis=0)
    freq = sim.to_numpy().reshape(-1, demos.n_steps).mean(axis=0)
    np.testing.assert_allclose(freq, pol[demos.states, 1], atol=0.05)


# ---------------------------------------------------------------- model options
def test_model_names_and_deterministics(tiny):
    mdp, demos = tiny
    model = build_birl_model(
        mdp, demos, reward_kind="state_action", deterministics=("q_values", "policy")
    )
    assert model.named_vars_to_dims["reward"] == ("state", "action")
    assert model.named_vars_to_dims["actions"] == ("step",)
    assert model.named_vars_to_dims["q_values"] == ("state", "action")
    point = {"reward": np.arange(6.0).reshape(3, 2) / 6}
    q = model.compile_fn(model["q_values"], inputs=[model["reward"]])(point)
    np.testing.assert_allclose(q, P.policy_iteration(mdp, point["reward"]), atol=1e-10)
    pol = model.compile_fn(model["policy"], inputs=[model["reward"]])(point)
    np.testing.assert_allclose(pol.sum(axis=1), 1.0)


@pytest.mark.parametrize(
    ("prior", "dist"), [("normal", "Normal"), ("laplace", "Laplace"), ("uniform", "Uniform")]
)
def test_priors(tiny, prior, dist):
    mdp, demos = tiny
    model = build_birl_model(mdp, demos, prior=prior, prior_scale=2.0)
    assert model["reward"].owner.op.name.lower() == dist.lower()
    logp = model.compile_logp(vars=[model["reward"]], jacobian=False)
    value = {"reward": np.array([0.5, -1.0, 0.2])}
    if prior == "uniform":
        value = {"reward_interval__": np.zeros(3)}
    assert np.isfinite(logp(value))


def test_callable_prior_and_inferred_beta(tiny):
    mdp, demos = tiny
    model = build_birl_model(
        mdp,
        demos,
        prior=lambda name, dims: pm.StudentT(name, nu=3, sigma=1.0, dims=dims),
        beta=pm.Gamma.dist(alpha=4.0, beta=2.0),
        bellman="soft",
    )
    assert {v.name for v in model.free_RVs} == {"reward", "beta"}
    with model:
        idata = pm.sample(
            60,
            tune=60,
            chains=1,
            random_seed=1,
            progressbar=False,
            compute_convergence_checks=False,
        )
    assert idata.posterior["beta"].dims == ("chain", "draw")
    assert (idata.posterior["beta"] > 0).all()


def test_identification_removes_shift(tiny):
    mdp, demos = tiny
    zs = build_birl_model(mdp, demos, identification="zero_sum")
    r = pm.draw(zs["reward"], random_seed=1)
    assert abs(r.sum()) < 1e-12 and np.abs(r).max() > 0.01
    ref = build_birl_model(mdp, demos, identification="reference", reference_state=1)
    r = ref.compile_fn(ref["reward"], inputs=[ref["reward_free"]])(
        {"reward_free": np.array([0.3, -0.4])}
    )
    np.testing.assert_allclose(r, [0.3, 0.0, -0.4])
    lap = build_birl_model(mdp, demos, prior="laplace", identification="zero_sum")
    r = lap.compile_fn(lap["reward"], inputs=[lap["reward_raw"]])(
        {"reward_raw": np.array([1.0, 2.0, 6.0])}
    )
    np.testing.assert_allclose(r, [-2.0, -1.0, 3.0])


def test_feature_reward(rng):
    feats = rng.normal(size=(9, 2))
    base = envs.gridworld(3, 3)
    mdp = type(base)(base.transition_matrix, 0.9, feature_matrix=feats)
    demos = simulate_demonstrations(
        mdp, feats @ [1.0, -1.0], beta=3, n_trajectories=5, horizon=5, rng=0
    )
    model = build_birl_model(mdp, demos, reward_kind="feature", beta=3.0)
    assert model.named_vars_to_dims["reward"] == ("feature",)
    with model:
        mp = pm.find_MAP(progressbar=False)
    assert mp["reward"].shape == (2,)


# ---------------------------------------------------------------- recovery
@pytest.mark.slow
def test_reward_recovery_gridworld():
    # 400 demonstrations of a soft-Boltzmann expert (beta 5) for a random N(0, 1) state
    # reward; the soft model is the matching (well-specified) posterior.
    mdp = envs.gridworld(5, 5, slip=0.1, discount=0.9)
    true = np.random.default_rng(1).normal(size=25)
    demos = simulate_demonstrations(
        mdp, true, beta=5.0, n_trajectories=80, horizon=5, rng=1, bellman="soft"
    )
    assert demos.n_steps >= 200
    with build_birl_model(mdp, demos, beta=5.0, bellman="soft"):
        idata = pm.sample(300, tune=300, chains=2, cores=1, random_seed=4, progressbar=False)
    r_mean = idata.posterior["reward"].mean(("chain", "draw")).to_numpy()
    q_true = P.policy_iteration(mdp, true)
    optimal = q_true >= q_true.max(axis=1, keepdims=True) - 1e-9
    chosen = P.greedy_policy(P.policy_iteration(mdp, r_mean))
    assert optimal[np.arange(25), chosen].mean() >= 0.9


# ---------------------------------------------------------------- bad input
def test_bad_inputs(tiny):
    mdp, demos = tiny
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        build_birl_model(np.eye(3), demos)
    with pytest.raises(TypeError, match="demonstrations must be"):
        build_birl_model(mdp, [(0, 1)])
    with pytest.raises(ValueError, match=r"states\[0\] = 7 is out of range"):
        build_birl_model(mdp, Demonstrations([7], [0]))
    with pytest.raises(ValueError, match=r"actions\[0\] = 2 is out of range"):
        build_birl_model(mdp, Demonstrations([0], [2]))
    with pytest.raises(ValueError, match="beta must be a positive"):
        build_birl_model(mdp, demos, beta=-1.0)
    with pytest.raises(ValueError, match="reward_kind must be one of"):
        build_birl_model(mdp, demos, reward_kind="trajectory")
    with pytest.raises(ValueError, match="prior must be one of"):
        build_birl_model(mdp, demos, prior="cauchy")
    with pytest.raises(ValueError, match=r"must return a reward of shape \(3,\)"):
        build_birl_model(mdp, demos, prior=lambda name, dims: pm.Normal(name, shape=4))
    with pytest.raises(ValueError, match="reward_kind='feature' needs"):
        build_birl_model(mdp, demos, reward_kind="feature")
    with pytest.raises(ValueError, match="prior_scale must be"):
        build_birl_model(mdp, demos, prior_scale=0.0)
    with pytest.raises(ValueError, match="deterministics must be among"):
        build_birl_model(mdp, demos, deterministics=("value",))


@pytest.mark.parametrize("mode", [None, "NUMBA"], ids=["C", "NUMBA"])
def test_set_data_out_of_range_states_raise_at_logp(tiny, mode):
    # issue #22: pm.set_data(states=[-1, ...]) used to wrap to the last state silently
    mdp, demos = tiny
    model = build_birl_model(mdp, demos, beta=BETA)
    logp = model.compile_logp(mode=mode)
    point = model.initial_point()
    assert np.isfinite(logp(point))
    bad = np.array(demos.states)
    bad[-1] = -1
    with model:
        pm.set_data({"states": bad})
    with pytest.raises(ValueError, match=rf"states must lie in \[0, {mdp.n_states}\)"):
        logp(point)
    bad[-1] = mdp.n_states
    with model:
        pm.set_data({"states": bad})
    with pytest.raises(ValueError, match=rf"states must lie in \[0, {mdp.n_states}\)"):
        logp(point)
