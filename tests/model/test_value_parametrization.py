import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import build_birl_model, envs
from pymc_birl import planning as P
from pymc_birl.ops.logdet_op import policy_logdet


@pytest.mark.parametrize("sparse", [False, True])
def test_logdet_value_and_gradient(sparse, rng):
    n = 250 if sparse else 12  # sparse LU path above 200 states
    mdp = envs.random_mdp(n, 3, 3, rng=rng, sparse=sparse, discount=0.9)
    pi = pt.matrix("pi")
    out = policy_logdet(mdp, pi)
    f = pytensor.function([pi], out)
    x = rng.dirichlet(np.ones(3), size=n)
    t = mdp.transition_matrix
    t = t.toarray().reshape(n, 3, n) if sparse else t
    m = np.eye(n) - 0.9 * np.einsum("sa,sat->st", x, t)
    assert f(x) == pytest.approx(np.linalg.slogdet(m)[1], abs=1e-9)
    if not sparse:
        w = rng.normal(size=(n, 3))
        g = pytensor.function([pi], pt.grad(out, pi))(x)
        eps = 1e-6
        num = np.zeros_like(x)
        for idx in np.ndindex(x.shape):
            d = np.zeros_like(x)
            d[idx] = eps
            num[idx] = (f(x + d) - f(x - d)) / (2 * eps)
        np.testing.assert_allclose(g, num, atol=1e-7)
        del w


@pytest.mark.parametrize("bellman", ["soft", "hard"])
def test_state_value_map_is_the_inverse_of_the_planner(bellman, rng):
    # V -> R by the model's Bellman read-back; then the planner's Q*(R) must give back V
    mdp = envs.gridworld(3, 3, discount=0.9, terminal_cells=[(2, 2)])
    from pymc_birl import Demonstrations

    demos = Demonstrations([0, 1], [1, 3])
    model = build_birl_model(mdp, demos, beta=1.5, bellman=bellman, parametrization="value")
    v = rng.normal(size=9)
    reward = model.compile_fn(model["reward"], inputs=[model["value"]])({"value": v})
    if bellman == "soft":
        q = P.soft_policy_iteration(mdp, reward, beta=1.5)
        v_back = P.soft_values(q, 1.5)
    else:
        v_back = P.policy_iteration(mdp, reward).max(axis=1)
    np.testing.assert_allclose(v_back, v, atol=1e-9)


def test_state_action_value_map_is_the_inverse_of_the_planner(rng):
    mdp = envs.random_mdp(6, 2, 3, rng=rng, sparse=False)
    from pymc_birl import Demonstrations

    model = build_birl_model(
        mdp,
        Demonstrations([0], [1]),
        reward_kind="state_action",
        beta=2.0,
        bellman="soft",
        parametrization="value",
    )
    q = rng.normal(size=(6, 2))
    reward = model.compile_fn(model["reward"], inputs=[model["value"]])({"value": q})
    np.testing.assert_allclose(P.soft_policy_iteration(mdp, reward, beta=2.0), q, atol=1e-9)


def test_value_and_reward_models_have_the_same_posterior_density(rng):
    # log p_V(V) = log p_R(R(V)) + log|det dR/dV|: check with a numerical Jacobian
    from reference_posteriors import tiny_problem

    mdp, demos = tiny_problem()
    vm = build_birl_model(mdp, demos, beta=2.0, bellman="soft", parametrization="value")
    rm = build_birl_model(mdp, demos, beta=2.0, bellman="soft")
    logp_v = vm.compile_logp()
    logp_r = rm.compile_logp()
    to_r = vm.compile_fn(vm["reward"], inputs=[vm["value"]])
    v = rng.normal(size=3)
    r = to_r({"value": v})
    eps = 1e-6
    jac = np.stack(
        [
            (to_r({"value": v + eps * e}) - to_r({"value": v - eps * e})) / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    expected = logp_r({"reward": r}) + np.linalg.slogdet(jac)[1]
    assert logp_v({"value": v}) == pytest.approx(expected, abs=1e-6)


def test_value_parametrization_errors():
    from reference_posteriors import tiny_problem

    mdp, demos = tiny_problem()
    with pytest.raises(ValueError, match="parametrization must be"):
        build_birl_model(mdp, demos, parametrization="q")
    with pytest.raises(ValueError, match="needs a built-in prior"):
        build_birl_model(
            mdp, demos, parametrization="value", prior=lambda n, d: pm.Normal(n, dims=d)
        )


@pytest.mark.slow
def test_valuewalk_nuts_matches_quadrature_posterior():
    import arviz as az
    from reference_posteriors import quadrature_posterior, tiny_problem

    mdp, demos = tiny_problem()
    mean, sd = quadrature_posterior(mdp, demos, beta=2.0, bellman="soft", n_grid=41, half_width=4.0)
    with build_birl_model(mdp, demos, beta=2.0, bellman="soft", parametrization="value"):
        # V = (I - gamma P)^-1 R-like values are strongly correlated: a full mass matrix
        # keeps the trees shallow (diagonal adaptation needed ~10x the gradients)
        idata = pm.sample(
            800,
            tune=600,
            chains=2,
            cores=1,
            random_seed=8,
            progressbar=False,
            init="jitter+adapt_full",
        )
    summary = az.summary(idata, var_names=["reward"])
    z = (summary["mean"].to_numpy() - mean) / summary["mcse_mean"].to_numpy()
    assert np.abs(z).max() < 4
    np.testing.assert_allclose(summary["sd"].to_numpy(), sd, rtol=0.1)


def test_value_model_runs_with_the_other_samplers():
    from reference_posteriors import batched_q, tiny_problem

    mdp, demos = tiny_problem()
    model = build_birl_model(mdp, demos, beta=2.0, bellman="soft", parametrization="value")
    with model:
        map_point = pm.find_MAP(progressbar=False)
        metro = pm.sample(
            200,
            tune=100,
            chains=1,
            step=pm.Metropolis(),
            random_seed=1,
            progressbar=False,
            compute_convergence_checks=False,
        )
        approx = pm.fit(500, method="advi", random_seed=1, progressbar=False)
    reward_model = build_birl_model(mdp, demos, beta=2.0, bellman="soft")
    with reward_model:
        map_reward = pm.find_MAP(progressbar=False)
    # The mode in V-space is not the mode in R-space (the Jacobian moves it), so compare the
    # V-space MAP's reward with the R-space MAP only loosely.
    assert np.abs(map_point["reward"] - map_reward["reward"]).max() < 0.5
    # Every Metropolis and ADVI draw is a consistent (value, reward) pair: soft value
    # iteration of the drawn reward, written independently in tests/reference_posteriors.py,
    # gives back the drawn values.
    for post in (metro.posterior, approx.sample(10, random_seed=1).posterior):
        values = post["value"].to_numpy().reshape(-1, mdp.n_states)
        rewards = post["reward"].to_numpy().reshape(-1, mdp.n_states)
        q = batched_q(mdp.transition_matrix, mdp.discount, rewards, "soft", 2.0)
        m = q.max(axis=2)
        v_back = m + np.log(np.exp(2.0 * (q - m[..., None])).sum(axis=2)) / 2.0
        np.testing.assert_allclose(v_back, values, atol=1e-8)
