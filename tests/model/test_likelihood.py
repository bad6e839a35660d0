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
