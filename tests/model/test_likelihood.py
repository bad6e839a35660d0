"""BoltzmannPolicy: the Categorical it returns, and its logp against numpy."""

import numpy as np
import pymc as pm
import pytest
from pytensor.tensor.random.basic import CategoricalRV

from pymc_birl import BoltzmannPolicy
from pymc_birl.model.likelihood import boltzmann_logits


def _numpy_log_softmax(x):
    # independent of pytensor: the max-shifted log-sum-exp, row by row
    shifted = x - x.max(axis=1, keepdims=True)
    return shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))


def test_returns_the_categorical_registered_in_the_model():
    states, actions = np.array([0, 2, 1, 2]), np.array([1, 0, 1, 1])
    with pm.Model(coords={"step": range(4)}) as model:
        q = pm.Normal("q", shape=(3, 2))
        acts = BoltzmannPolicy(
            "actions", q_values=q, beta=2.0, states=states, observed=actions, dims="step"
        )
    assert model["actions"] is acts
    assert model.observed_RVs == [acts]
    assert isinstance(acts.owner.op, CategoricalRV)
    assert model.named_vars_to_dims["actions"] == ("step",)


@pytest.mark.parametrize("beta", [0.5, 1.5, 4.0])
def test_logp_matches_a_numpy_softmax(rng, beta):
    q_value = rng.normal(size=(3, 2))
    states, actions = np.array([0, 1, 1, 2, 0]), np.array([1, 0, 1, 1, 0])
    with pm.Model() as model:
        q = pm.Normal("q", shape=(3, 2))
        BoltzmannPolicy("actions", q_values=q, beta=beta, states=states, observed=actions)
    logp = model.compile_logp(vars=[model["actions"]], sum=False)({"q": q_value})[0]
    expected = _numpy_log_softmax(beta * q_value)[states, actions]
    np.testing.assert_allclose(logp, expected, rtol=1e-12)
    # the same logits, unnamed
    dist = pm.Categorical.dist(logit_p=boltzmann_logits(q_value, beta, states))
    np.testing.assert_allclose(pm.logp(dist, actions).eval(), expected, rtol=1e-12)


def test_q_values_must_be_a_matrix():
    with pm.Model(), pytest.raises(ValueError, match=r"q_values must be a \(S, A\) tensor"):
        BoltzmannPolicy("actions", q_values=np.zeros(3), beta=1.0, states=[0], observed=[0])


# --------------------------------------------------------------------------- issue #22, item 1
# pytensor wraps constant indices into a tensor of known shape (q_star's Q always has one),
# so states=[-1, 0] on a 2-state MDP used to read state 1 and give a finite logp.


def _q_model(states, actions, n_states=2, n_actions=3):
    with pm.Model() as model:
        q = pm.Normal("q", shape=(n_states, n_actions))
        BoltzmannPolicy("actions", q_values=q, beta=1.0, states=states, observed=actions)
    return model


@pytest.mark.parametrize("bad", [[-1, 0], [5, 0], [0, 2]])
def test_constant_states_out_of_range_are_refused(bad):
    position = next(i for i, s in enumerate(bad) if not 0 <= s < 2)
    with pytest.raises(ValueError, match=rf"2 states.*states\[{position}\] is {bad[position]}"):
        _q_model(np.array(bad), np.array([0, 1]))
    with pytest.raises(ValueError, match="states"):
        boltzmann_logits(np.zeros((2, 3)), 1.0, bad)


@pytest.mark.parametrize("bad", [[-1, 0], [0, 3]])
def test_constant_actions_out_of_range_are_refused(bad):
    position = next(i for i, a in enumerate(bad) if not 0 <= a < 3)
    with pytest.raises(ValueError, match=rf"3 actions.*actions\[{position}\] is {bad[position]}"):
        _q_model(np.array([0, 1]), np.array(bad))


def test_states_must_be_integers():
    with pytest.raises(TypeError, match="states must be integers"):
        _q_model(np.array([0.0, 1.0]), np.array([0, 1]))


def _data_model(n_states=2, n_actions=3):
    with pm.Model() as model:
        states = pm.Data("states", np.array([0, 1]))
        actions = pm.Data("acts", np.array([0, 2]))
        q = pm.Normal("q", shape=(n_states, n_actions))
        BoltzmannPolicy("actions", q_values=q, beta=1.0, states=states, observed=actions)
    return model


MODES = [
    pytest.param(None, id="C"),
    pytest.param("NUMBA", id="NUMBA"),
]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    ("name", "bad", "match"),
    [
        ("states", [-1, 0], r"states.*\[0, 2\)"),
        ("states", [5, 0], r"states.*\[0, 2\)"),
        ("acts", [0, 3], r"actions.*\[0, 3\)"),
        ("acts", [-1, 0], r"actions.*\[0, 3\)"),
    ],
)
def test_data_out_of_range_raises_at_run_time(mode, name, bad, match):
    model = _data_model()
    logp = model.compile_logp(mode=mode)
    point = {"q": np.zeros((2, 3))}
    assert np.isfinite(logp(point))
    with model:
        pm.set_data({name: np.array(bad)})
    with pytest.raises(ValueError, match=match):
        logp(point)
    with model:
        pm.set_data({name: np.array([1, 0])})
    assert np.isfinite(logp(point))  # and valid data work again


def test_data_out_of_range_under_jax_is_not_finite():
    pytest.importorskip("jax")
    model = _data_model()
    # mode="JAX" keeps shared data as inputs of the jitted function, which cannot raise: Q
    # becomes NaN, and PyMC's Categorical turns NaN probabilities into a logp of -inf
    logp = model.compile_logp(mode="JAX")
    point = {"q": np.zeros((2, 3))}
    assert np.isfinite(logp(point))
    with model:
        pm.set_data({"states": np.array([-1, 0])})
    assert not np.isfinite(logp(point))
    with model:
        pm.set_data({"states": np.array([0, 1]), "acts": np.array([0, 3])})
    assert not np.isfinite(logp(point))


def test_data_out_of_range_under_pymc_jax_samplers_raises():
    # numpyro and blackjax replace shared data by constants before jaxifying: refused then
    pytest.importorskip("jax")
    from pymc.sampling.jax import get_jaxified_logp

    model = _data_model()
    with model:
        pm.set_data({"states": np.array([5, 0])})
    with pytest.raises(ValueError, match=r"states.*\[0, 2\)"):
        get_jaxified_logp(model)


def test_sampling_from_bad_data_gives_a_readable_error():
    model = _data_model()
    with model:
        pm.set_data({"states": np.array([0, -1])})
        with pytest.raises(ValueError, match=r"states.*\[0, 2\)"):
            pm.sample(
                draws=5, tune=5, chains=1, progressbar=False, compute_convergence_checks=False
            )


@pytest.mark.parametrize("n_steps", [1, 2])
def test_gradient_of_a_single_demonstrated_step(n_steps):
    # pytensor 2.38 raised "Runtime broadcasting not allowed" for the gradient of a one-row
    # gather; the gradient must match central differences of the log-probability
    import pytensor
    import pytensor.tensor as pt

    q = pt.matrix("q", shape=(3, 2))
    states = pytensor.shared(np.arange(n_steps, dtype="int64"), name="states")
    actions = np.ones(n_steps, dtype="int64")
    with pm.Model() as model:
        BoltzmannPolicy("a", q_values=q, beta=2.0, states=states, observed=actions)
    logp = model.logp()
    f = pytensor.function([q], logp)
    g = pytensor.function([q], pt.grad(logp, q))
    q0 = np.array([[0.3, -0.2], [1.0, 0.5], [0.0, 0.0]])
    numeric = np.zeros_like(q0)
    for idx in np.ndindex(q0.shape):
        step = np.zeros_like(q0)
        step[idx] = 1e-6
        numeric[idx] = (f(q0 + step) - f(q0 - step)) / 2e-6
    np.testing.assert_allclose(g(q0), numeric, atol=1e-6)
