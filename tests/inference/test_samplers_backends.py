"""Every sampler backend runs BIRL models, and agrees with PyMC's NUTS."""

import warnings

import numpy as np
import pymc as pm
import pytest
from _backend_helpers import assert_means_agree

from pymc_birl import build_birl_model, envs, simulate_demonstrations
from pymc_birl.inference.sampling import pymc_compile_kwargs


def _model(side, bellman, reward="state", *, deterministics=(), n_traj=10, horizon=6, seed=0):
    mdp = envs.gridworld(side, side, slip=0.1, discount=0.9)
    true = np.zeros(mdp.n_states)
    true[-1] = 1.0
    demos = simulate_demonstrations(
        mdp, true, beta=5.0, n_trajectories=n_traj, horizon=horizon, rng=seed
    )
    model = build_birl_model(
        mdp, demos, beta=5.0, bellman=bellman, reward_kind=reward, deterministics=deterministics
    )
    return mdp, model


def _reward_draws(idata):
    post = idata.posterior["reward"]
    return post.values.reshape(post.sizes["chain"] * post.sizes["draw"], -1)


# ---------------------------------------------------------------------- numba mode
def test_numba_mode_has_no_object_mode_fallback():
    """A whole BIRL model compiles natively under mode="NUMBA" (warnings are errors; the
    parity tests check the same for every Op variant)."""
    pytest.importorskip("numba")
    mdp, model = _model(3, "soft", "state_action")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fn = model.logp_dlogp_function(ravel_inputs=True, mode="NUMBA")
        fn.set_extra_values({})
        size = sum(v.size for v in model.initial_point().values())
        x = np.random.default_rng(0).normal(scale=0.3, size=size)
        logp_numba, grad_numba = fn(x)
    ref = model.logp_dlogp_function(ravel_inputs=True)
    ref.set_extra_values({})
    logp_c, grad_c = ref(x)
    np.testing.assert_allclose(logp_numba, logp_c, rtol=1e-10)
    np.testing.assert_allclose(grad_numba, grad_c, rtol=1e-8, atol=1e-8)


def test_nutpie_chains_as_threads_are_isolated():
    """3 chains on 3 threads: every stored gradient equals a single-threaded C evaluation.

    A warm-start cache shared between threads would race and return other chains' (or
    non-optimal) solutions; the per-thread state must not.
    """
    nutpie = pytest.importorskip("nutpie")
    from pymc_birl.ops.backends import numba_backend

    mdp, model = _model(12, "soft", n_traj=20, horizon=10)
    compiled = nutpie.compile_pymc_model(model)
    numba_backend.clear_cache()
    idata = nutpie.sample(
        compiled,
        draws=15,
        tune=15,
        chains=3,
        cores=3,
        seed=11,
        progress_bar=False,
        store_unconstrained=True,
        store_gradient=True,
    )
    stats = numba_backend.solver_stats()
    assert max(s["threads"] for s in stats.values()) >= 2
    ref = model.logp_dlogp_function(ravel_inputs=True)
    ref.set_extra_values({})
    points = idata.sample_stats["unconstrained_draw"].values.reshape(-1, mdp.n_states)
    grads = idata.sample_stats["gradient"].values.reshape(-1, mdp.n_states)
    for i in range(0, points.shape[0], 3):
        _, g = ref(points[i])
        np.testing.assert_allclose(grads[i], g, rtol=1e-8, atol=1e-8)


def test_nutpie_draws_repeat_with_the_same_seed():
    """Two runs with one seed in one process give the same draws: sampling.sample starts
    from fresh solver state (nutpie's new threads could otherwise reuse an earlier
    thread's id, and its warm starts, which change solutions in their last bits)."""
    pytest.importorskip("nutpie")
    from pymc_birl.inference import sampling

    _mdp, model = _model(10, "soft")
    runs = [
        sampling.sample(
            model, nuts_sampler="nutpie", draws=100, tune=150, chains=2, random_seed=3,
            progressbar=False,
        ).posterior["reward"].values
        for _ in range(2)
    ]  # fmt: skip
    np.testing.assert_array_equal(runs[0], runs[1])


# ---------------------------------------------------------------------- posterior agreement
@pytest.fixture(scope="module")
def tiny_reference():
    """PyMC NUTS on a 3x3 soft-Bellman model: the reference posterior (compiled with numba
    where it is installed, as ``BIRL.fit`` does: the C backend's soft solve runs in Python,
    several times slower per step, and its gradients are checked by the parity tests)."""
    _mdp, model = _model(3, "soft")
    with model:
        idata = pm.sample(
            draws=300,
            tune=200,
            chains=2,
            cores=1,
            random_seed=5,
            progressbar=False,
            compile_kwargs=pymc_compile_kwargs(),
        )
    return model, idata


def test_numpyro_vectorized_matches_pymc(tiny_reference):
    pytest.importorskip("numpyro")
    model, ref = tiny_reference
    with model:
        idata = pm.sample(
            draws=300,
            tune=200,
            chains=2,
            nuts_sampler="numpyro",
            nuts_sampler_kwargs={"chain_method": "vectorized"},
            random_seed=6,
            progressbar=False,
        )
    assert_means_agree(idata, ref, "numpyro")


def test_nutpie_matches_pymc(tiny_reference):
    pytest.importorskip("nutpie")
    model, ref = tiny_reference
    with model:
        idata = pm.sample(
            draws=300,
            tune=200,
            chains=2,
            nuts_sampler="nutpie",
            random_seed=7,
            progressbar=False,
        )
    assert_means_agree(idata, ref, "nutpie")


def test_blackjax_runs_hard_state_action():
    pytest.importorskip("blackjax")
    _mdp, model = _model(3, "hard", "state_action")
    with model:
        idata = pm.sample(
            draws=60,
            tune=60,
            chains=1,
            nuts_sampler="blackjax",
            random_seed=8,
            progressbar=False,
        )
    assert np.all(np.isfinite(_reward_draws(idata)))


def test_jax_logp_vmaps_over_chains():
    """The jaxified logp and its gradient vectorise over a batch of points (vmap through the
    custom_vjp'd while loop), with the values of one-at-a-time evaluation."""
    jax = pytest.importorskip("jax")
    from pymc.sampling.jax import get_jaxified_logp

    mdp, model = _model(4, "hard")
    logp = get_jaxified_logp(model)
    rng = np.random.default_rng(3)
    xs = rng.normal(scale=0.5, size=(5, mdp.n_states))
    batched = jax.vmap(jax.value_and_grad(lambda x: logp([x])))(xs)
    ref = model.logp_dlogp_function(ravel_inputs=True)
    ref.set_extra_values({})
    for i in range(xs.shape[0]):
        lp, g = ref(xs[i])
        np.testing.assert_allclose(np.asarray(batched[0][i]), lp, rtol=1e-10)
        np.testing.assert_allclose(np.asarray(batched[1][i]), g, rtol=1e-8, atol=1e-8)


# ---------------------------------------------------------------------- the full matrix
@pytest.mark.slow
@pytest.mark.parametrize("sampler", ["nutpie", "numpyro", "blackjax"])
@pytest.mark.parametrize("bellman", ["hard", "soft"])
@pytest.mark.parametrize("reward", ["state", "state_action"])
def test_every_sampler_runs(sampler, bellman, reward):
    pytest.importorskip(sampler)
    _mdp, model = _model(4, bellman, reward)
    with model:
        idata = pm.sample(
            draws=100,
            tune=100,
            chains=2,
            nuts_sampler=sampler,
            random_seed=9,
            progressbar=False,
        )
    assert np.all(np.isfinite(_reward_draws(idata)))


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numba", "jax"])
def test_nutpie_compile_pymc_model_backends(backend):
    nutpie = pytest.importorskip("nutpie")
    if backend == "jax":
        pytest.importorskip("jax")
    _mdp, model = _model(4, "soft", "state_action")
    compiled = nutpie.compile_pymc_model(model, backend=backend)
    idata = nutpie.sample(compiled, draws=100, tune=100, chains=2, seed=3, progress_bar=False)
    assert np.all(np.isfinite(_reward_draws(idata)))


def test_default_chain_method():
    from pymc_birl.inference.sampling import default_chain_method

    assert default_chain_method("nutpie", 4) is None
    assert default_chain_method("pymc", 4) is None
    jax = pytest.importorskip("jax")
    too_many = jax.local_device_count() + 1
    assert default_chain_method("blackjax", too_many) == "vectorized"
    assert default_chain_method("numpyro", too_many) == "vectorized"


@pytest.mark.slow
def test_blackjax_chains_after_jax_has_started():
    """Once JAX has started with one CPU device, pmap'd chains fail in blackjax;
    pymc_birl.inference.sample (and BIRL.fit) vectorise them instead. In a fresh process,
    since this process's JAX may already have PyMC's virtual devices."""
    pytest.importorskip("blackjax")
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        """
        import warnings
        warnings.simplefilter("ignore")
        import jax, numpy as np
        jax.numpy.ones(1).block_until_ready()  # JAX starts: one CPU device
        from pymc_birl import BIRL, envs, simulate_demonstrations
        mdp = envs.gridworld(2, 2, slip=0.1, discount=0.9)
        demos = simulate_demonstrations(mdp, np.arange(4.0), beta=2.0, n_trajectories=3,
                                        horizon=3, rng=0)
        idata = BIRL(mdp, demos, beta=2.0).fit(method="blackjax", chains=2, draws=10,
                                               tune=10, random_seed=1, progressbar=False)
        assert idata.posterior.sizes["chain"] == 2
        print("ok")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-3000:]
