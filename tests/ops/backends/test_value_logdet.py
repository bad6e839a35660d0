"""ValueWalk (value parametrisation) in the numba and JAX backends, and under their samplers."""

import warnings

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest
import scipy.sparse as sp
from _backend_helpers import assert_means_agree

from pymc_birl import TabularMDP, build_birl_model, envs, simulate_demonstrations
from pymc_birl.model.value_parametrization import expected_next_values


def _value_model(sparse, reward="state", bellman="soft", side=3):
    mdp = envs.gridworld(side, side, slip=0.1, discount=0.9, sparse=sparse)
    true = np.zeros(mdp.n_states)
    true[-1] = 1.0
    demos = simulate_demonstrations(mdp, true, beta=2.0, n_trajectories=6, horizon=5, rng=0)
    model = build_birl_model(
        mdp, demos, beta=2.0, bellman=bellman, reward_kind=reward, parametrization="value"
    )
    return mdp, model


def _logp_dlogp(model, mode, x):
    fn = model.logp_dlogp_function(ravel_inputs=True, mode=mode)
    fn.set_extra_values({})
    return fn(x)


@pytest.mark.parametrize(
    ("sparse", "reward", "bellman"),
    [
        # each case compiles a whole model per backend (15-30 s under numba): one in the
        # default run, the rest with the slow ones
        (True, "state", "soft"),
        pytest.param(False, "state", "soft", marks=pytest.mark.slow),
        pytest.param(True, "state_action", "soft", marks=pytest.mark.slow),
        pytest.param(True, "state", "hard", marks=pytest.mark.slow),
    ],
)
@pytest.mark.parametrize("mode", ["NUMBA", "JAX"])
def test_value_model_logp_and_gradient_match_the_c_backend(sparse, reward, bellman, mode):
    pytest.importorskip("numba" if mode == "NUMBA" else "jax")
    mdp, model = _value_model(sparse, reward, bellman)
    size = sum(v.size for v in model.initial_point().values())
    x = np.random.default_rng(1).normal(scale=0.5, size=size)
    logp_c, grad_c = _logp_dlogp(model, None, x)
    with warnings.catch_warnings():
        # no object-mode fallback (numba warns when it uses one) and nothing else either
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*BLAS.*")
        logp_b, grad_b = _logp_dlogp(model, mode, x)
    np.testing.assert_allclose(logp_b, logp_c, rtol=1e-10)
    np.testing.assert_allclose(grad_b, grad_c, rtol=1e-8, atol=1e-8)
    assert np.any(grad_c != 0.0)


@pytest.mark.parametrize("mode", ["NUMBA", "JAX"])
def test_logdet_gradient_matches_central_differences(mode):
    """The backends' own log-det gradient (not only parity): central differences in pi."""
    pytest.importorskip("numba" if mode == "NUMBA" else "jax")
    from pymc_birl.ops.logdet_op import policy_logdet

    rng = np.random.default_rng(2)
    mdp = envs.random_mdp(7, 3, 3, rng=rng, sparse=True, discount=0.9)
    pi = pt.matrix("pi")
    out = policy_logdet(mdp, pi)
    f = pytensor.function([pi], [out, pt.grad(out, pi)], mode=mode)
    x = rng.dirichlet(np.ones(3), size=7)
    value, grad = f(x)
    t = mdp.transition_matrix.toarray().reshape(7, 3, 7)
    ref = lambda p: np.linalg.slogdet(np.eye(7) - 0.9 * np.einsum("sa,sat->st", p, t))[1]  # noqa: E731
    assert value == pytest.approx(ref(x), abs=1e-10)
    num = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        d = np.zeros_like(x)
        d[idx] = 1e-6
        num[idx] = (ref(x + d) - ref(x - d)) / 2e-6
    np.testing.assert_allclose(grad, num, atol=1e-7)


def _ragged_mdp():
    """A sparse MDP where one (state, action) row reaches every state: the padded gather
    would waste space, so expected_next_values scatter-adds instead."""
    rng = np.random.default_rng(3)
    n_s, n_a = 30, 2
    t = np.zeros((n_s * n_a, n_s))
    for row in range(n_s * n_a):
        t[row, rng.choice(n_s, size=2, replace=False)] = [0.7, 0.3]
    t[0] = 1.0 / n_s
    return TabularMDP(sp.csr_matrix(t), 0.9)


@pytest.mark.parametrize("which", ["padded", "ragged", "dense"])
@pytest.mark.parametrize("mode", [None, "NUMBA", "JAX"])
def test_expected_next_values_matches_scipy(which, mode):
    if mode is not None:
        pytest.importorskip("numba" if mode == "NUMBA" else "jax")
    if which == "ragged":
        mdp = _ragged_mdp()
    else:
        mdp = envs.gridworld(4, 4, slip=0.1, discount=0.9, sparse=which == "padded")
    v = pt.vector("v")
    out = expected_next_values(mdp, v)
    w = np.random.default_rng(4).normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([v], [out, pt.grad((out * w).sum(), v)], mode=mode)
    x = np.random.default_rng(5).normal(size=mdp.n_states)
    got, grad = f(x)
    t = mdp.continuation_matrix
    np.testing.assert_allclose(got, (t @ x).reshape(mdp.n_states, mdp.n_actions), atol=1e-12)
    np.testing.assert_allclose(grad, t.T @ w.ravel(), atol=1e-12)


@pytest.fixture(scope="module")
def value_reference():
    """Reward-space PyMC NUTS (C backend) on a 3x3 soft model, and the same model in value
    space: the samplers below must recover the reward-space posterior."""
    mdp = envs.gridworld(3, 3, slip=0.1, discount=0.9)
    true = np.zeros(9)
    true[-1] = 1.0
    demos = simulate_demonstrations(mdp, true, beta=5.0, n_trajectories=10, horizon=6, rng=0)
    opts = {"beta": 5.0, "bellman": "soft"}
    with build_birl_model(mdp, demos, **opts):
        ref = pm.sample(draws=400, tune=300, chains=2, cores=1, random_seed=5, progressbar=False)
    return build_birl_model(mdp, demos, parametrization="value", **opts), ref


@pytest.mark.slow
@pytest.mark.parametrize("sampler", ["nutpie", "numpyro", "blackjax"])
def test_valuewalk_under_external_samplers_matches_reward_space_nuts(sampler, value_reference):
    pytest.importorskip(sampler)
    model, ref = value_reference
    # JAX samplers: vectorised chains. Their default ("parallel", pmap) needs one device
    # per chain, which pymc arranges only if it is imported before JAX starts; the parity
    # tests above start JAX first.
    kwargs = {} if sampler == "nutpie" else {"nuts_sampler_kwargs": {"chain_method": "vectorized"}}
    with model:
        idata = pm.sample(
            draws=400,
            tune=400,
            chains=2,
            nuts_sampler=sampler,
            random_seed=6,
            progressbar=False,
            **kwargs,
        )
    assert_means_agree(idata, ref, sampler)
