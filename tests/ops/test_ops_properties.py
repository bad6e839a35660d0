"""Property-based tests of the ops and model layer's contracts (hypothesis).

Generated invalid inputs to ``q_star``, ``BoltzmannPolicy`` and ``build_birl_model`` raise
``ValueError`` or ``TypeError`` naming the argument; generated small valid MDPs give a
``q_star`` that satisfies the Bellman optimality equation, on the C backend and under JAX
alike. Derandomized (the same examples on every run, for CI) and without deadlines (the
first examples compile).

numba is left out: it compiles each new graph for seconds, and its parity with C is
``tests/ops/backends/test_parity.py``'s.
"""

from __future__ import annotations

import functools

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.special import logsumexp

from pymc_birl import BoltzmannPolicy, Demonstrations, TabularMDP, build_birl_model, q_star

SETTINGS = settings(
    deadline=None,
    derandomize=True,
    database=None,
    max_examples=25,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

sizes = st.tuples(st.integers(2, 4), st.integers(1, 3))


@st.composite
def stochastic_t(draw, n_s, n_a):
    """A random row-stochastic (S, A, S) matrix: positive weights, normalised."""
    weights = draw(
        hnp.arrays(
            np.float64,
            (n_s, n_a, n_s),
            elements=st.floats(0.0, 1.0, allow_nan=False, allow_infinity=False),
        )
    )
    weights = weights + 1e-3  # no all-zero row
    return weights / weights.sum(axis=2, keepdims=True)


@st.composite
def mdps(draw):
    n_s, n_a = draw(sizes)
    return TabularMDP(draw(stochastic_t(n_s, n_a)), draw(st.floats(0.0, 0.95)))


finite = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
non_finite = st.sampled_from([np.nan, np.inf, -np.inf])


# ---------------------------------------------------------------------- invalid inputs
@SETTINGS
@given(mdp=mdps(), data=st.data())
def test_q_star_refuses_rewards_of_the_wrong_shape(mdp, data):
    n_s, n_a = mdp.n_states, mdp.n_actions
    shape = data.draw(
        st.one_of(
            st.tuples(st.integers(0, 6).filter(lambda k: k != n_s)),
            st.tuples(st.integers(0, 6), st.integers(0, 4)).filter(lambda s: s != (n_s, n_a)),
            st.tuples(st.just(n_s), st.just(n_a), st.integers(1, 3)),
        )
    )
    with pytest.raises(ValueError, match="reward must have shape"):
        q_star(mdp, np.zeros(shape))


@SETTINGS
@given(mdp=mdps(), data=st.data())
def test_q_star_refuses_transitions_of_the_wrong_shape(mdp, data):
    n_s, n_a = mdp.n_states, mdp.n_actions
    shape = data.draw(
        st.one_of(
            st.tuples(st.integers(0, 5), st.integers(0, 4), st.integers(0, 5)),
            st.tuples(st.integers(1, 5), st.integers(1, 5)),
        ).filter(lambda s: s != (n_s, n_a, n_s))
    )
    with pytest.raises(ValueError, match="transition_matrix must have shape"):
        q_star(mdp, np.zeros(n_s), transition_matrix=np.full(shape, 0.5))


@SETTINGS
@given(mdp=mdps(), data=st.data())
def test_q_star_refuses_transitions_that_are_not_distributions(mdp, data):
    n_s, n_a = mdp.n_states, mdp.n_actions
    t = data.draw(stochastic_t(n_s, n_a))
    s = data.draw(st.integers(0, n_s - 1))
    a = data.draw(st.integers(0, n_a - 1))
    kind = data.draw(st.sampled_from(["scale", "negative", "non_finite"]))
    if kind == "scale":
        t[s, a] *= data.draw(
            st.one_of(st.floats(0.0, 0.99), st.floats(1.01, 10.0)).filter(lambda x: x != 1)
        )
        match = rf"row \(s={s}, a={a}\) sums to"
    elif kind == "negative":
        t[s, a, data.draw(st.integers(0, n_s - 1))] = -data.draw(st.floats(1e-6, 2.0))
        match = "negative entry"
    else:
        t[s, a, data.draw(st.integers(0, n_s - 1))] = data.draw(non_finite)
        match = "non-finite entry"
    with pytest.raises(ValueError, match="transition_matrix.*" + match):
        q_star(mdp, np.zeros(n_s), transition_matrix=t)


@SETTINGS
@given(mdp=mdps(), data=st.data())
def test_q_star_refuses_bad_discounts_betas_and_dtypes(mdp, data):
    n_s = mdp.n_states
    bad_discount = data.draw(st.one_of(st.floats(1.0, 10.0), st.floats(-10.0, -1e-9), non_finite))
    with pytest.raises(ValueError, match="discount"):
        q_star(mdp, np.zeros(n_s), discount=bad_discount)
    bad_beta = data.draw(st.one_of(st.floats(-10.0, 0.0), st.just(np.nan)))
    with pytest.raises(ValueError, match="beta"):
        q_star(mdp, np.zeros(n_s), bellman="soft", beta=bad_beta)
    with pytest.raises(TypeError, match="reward"):
        q_star(mdp, np.zeros(n_s, dtype=complex))
    t = np.full((n_s, mdp.n_actions, n_s), 1.0 / n_s, dtype=complex)
    with pytest.raises(TypeError, match="transition_matrix"):
        q_star(mdp, np.zeros(n_s), transition_matrix=t)
    with pytest.raises(ValueError, match="bellman"):
        q_star(
            mdp,
            np.zeros(n_s),
            bellman=data.draw(st.text().filter(lambda b: b not in ("hard", "soft"))),
        )


def _policy(q, states, actions):
    with pm.Model():
        BoltzmannPolicy("a", q_values=q, beta=1.0, states=states, observed=actions)


@SETTINGS
@given(sizes=sizes, data=st.data())
def test_boltzmann_policy_refuses_bad_indices(sizes, data):
    n_s, n_a = sizes
    q = np.zeros((n_s, n_a))
    n = data.draw(st.integers(1, 6))
    states = data.draw(hnp.arrays(np.int64, n, elements=st.integers(0, n_s - 1)))
    actions = data.draw(hnp.arrays(np.int64, n, elements=st.integers(0, n_a - 1)))
    _policy(q, states, actions)  # the valid ones pass
    i = data.draw(st.integers(0, n - 1))
    out = data.draw(st.one_of(st.integers(-100, -1), st.integers(n_s, 100)))
    bad = states.copy()
    bad[i] = out
    first = int(np.flatnonzero((bad < 0) | (bad >= n_s))[0])
    with pytest.raises(ValueError, match=rf"states.*{n_s} states.*states\[{first}\] is {out}"):
        _policy(q, bad, actions)
    out = data.draw(st.one_of(st.integers(-100, -1), st.integers(n_a, 100)))
    bad = actions.copy()
    bad[i] = out
    with pytest.raises(ValueError, match=rf"actions.*{n_a} actions.*actions\[{i}\] is {out}"):
        _policy(q, states, bad)


@SETTINGS
@given(sizes=sizes, data=st.data())
def test_boltzmann_policy_refuses_bad_shapes_and_dtypes(sizes, data):
    n_s, n_a = sizes
    q = np.zeros((n_s, n_a))
    n = data.draw(st.integers(1, 6))
    states = np.zeros(n, dtype=np.int64)
    with pytest.raises(TypeError, match="states must be integers"):
        _policy(q, states.astype(data.draw(st.sampled_from([np.float64, np.float32]))), states)
    with pytest.raises(ValueError, match="states is empty"):
        _policy(q, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    with pytest.raises(ValueError, match="states must be a vector"):
        _policy(q, np.zeros((n, 2), dtype=np.int64), states)
    m = data.draw(st.integers(1, 6).filter(lambda k: k != n))
    with pytest.raises(ValueError, match=r"actions \(observed\) must have one entry per state"):
        _policy(q, states, np.zeros(m, dtype=np.int64))
    with pytest.raises(ValueError, match="q_values must be a"):
        _policy(np.zeros(data.draw(st.sampled_from([(n_s,), (n_s, n_a, 1)]))), states, states)


@SETTINGS
@given(mdp=mdps(), data=st.data())
def test_build_birl_model_refuses_bad_inputs(mdp, data):
    n_s, n_a = mdp.n_states, mdp.n_actions
    n = data.draw(st.integers(1, 5))
    states = data.draw(hnp.arrays(np.int64, n, elements=st.integers(0, n_s - 1)))
    actions = data.draw(hnp.arrays(np.int64, n, elements=st.integers(0, n_a - 1)))
    i = data.draw(st.integers(0, n - 1))
    bad = states.copy()
    bad[i] = data.draw(st.integers(n_s, 50))
    with pytest.raises(ValueError, match=rf"states\[{int(np.flatnonzero(bad >= n_s)[0])}\]"):
        build_birl_model(mdp, Demonstrations(bad, actions))
    bad = actions.copy()
    bad[i] = data.draw(st.integers(n_a, 50))
    with pytest.raises(ValueError, match=rf"actions\[{int(np.flatnonzero(bad >= n_a)[0])}\]"):
        build_birl_model(mdp, Demonstrations(states, bad))
    demos = Demonstrations(states, actions)
    with pytest.raises(TypeError, match="demonstrations"):
        build_birl_model(mdp, list(zip(states, actions, strict=True)))
    with pytest.raises(TypeError, match="mdp"):
        build_birl_model(np.asarray(mdp.transition_matrix), demos)
    bad_scale = data.draw(st.one_of(st.floats(-10.0, 0.0), non_finite))
    with pytest.raises(ValueError, match="prior_scale"):
        build_birl_model(mdp, demos, prior_scale=bad_scale)
    bad_beta = data.draw(st.one_of(st.floats(-10.0, 0.0), non_finite))
    with pytest.raises(ValueError, match="beta"):
        build_birl_model(mdp, demos, beta=bad_beta)
    ref = data.draw(st.one_of(st.integers(-20, -1), st.integers(n_s, 20)))
    with pytest.raises(ValueError, match="reference_state"):
        build_birl_model(mdp, demos, identification="reference", reference_state=ref)


# ---------------------------------------------------------------------- valid MDPs
@functools.cache
def _compiled(n_s: int, n_a: int, mode: str | None):
    """Q* of both operators for any (S, A, S) dynamics: one compiled function per size, the
    dynamics, reward, discount and beta being its inputs."""
    base = TabularMDP(np.full((n_s, n_a, n_s), 1.0 / n_s), 0.5)
    r, t = pt.matrix("r"), pt.tensor3("t")
    gamma, beta = pt.scalar("gamma"), pt.scalar("beta")
    hard = q_star(base, r, discount=gamma, transition_matrix=t)
    soft = q_star(base, r, bellman="soft", beta=beta, discount=gamma, transition_matrix=t)
    return pytensor.function([r, t, gamma, beta], [hard, soft], mode=mode)


@st.composite
def problems(draw):
    n_s, n_a = draw(sizes)
    t = draw(stochastic_t(n_s, n_a))
    reward = draw(hnp.arrays(np.float64, (n_s, n_a), elements=finite))
    return reward, t, draw(st.floats(0.0, 0.95)), draw(st.floats(0.2, 5.0))


def _bellman_residuals(q_hard, q_soft, reward, t, gamma, beta):
    v_hard = q_hard.max(axis=1)
    v_soft = logsumexp(beta * q_soft, axis=1) / beta
    return (
        np.abs(q_hard - (reward + gamma * t @ v_hard)).max(),
        np.abs(q_soft - (reward + gamma * t @ v_soft)).max(),
    )


@SETTINGS
@given(problem=problems())
def test_q_star_satisfies_the_bellman_optimality_equation(problem):
    reward, t, gamma, beta = problem
    n_s, n_a = reward.shape
    q_hard, q_soft = _compiled(n_s, n_a, None)(reward, t, gamma, beta)
    scale = max(1.0, np.abs(reward).max() / (1.0 - gamma))
    hard, soft = _bellman_residuals(q_hard, q_soft, reward, t, gamma, beta)
    assert hard <= 1e-9 * scale and soft <= 1e-9 * scale
    # and it is the fixed point of TabularMDP's own dynamics, too (the Op's MDP, not an input)
    mdp = TabularMDP(t, gamma)
    q_mdp = pytensor.function([], q_star(mdp, reward))()
    np.testing.assert_allclose(q_mdp, q_hard, rtol=0, atol=1e-9 * scale)


@SETTINGS
@given(problem=problems())
def test_q_star_agrees_between_c_and_jax(problem):
    pytest.importorskip("jax")
    reward, t, gamma, beta = problem
    n_s, n_a = reward.shape
    c = _compiled(n_s, n_a, None)(reward, t, gamma, beta)
    jax = _compiled(n_s, n_a, "JAX")(reward, t, gamma, beta)
    scale = max(1.0, np.abs(reward).max() / (1.0 - gamma))
    for got, ref in zip(jax, c, strict=True):
        np.testing.assert_allclose(np.asarray(got), ref, rtol=0, atol=1e-8 * scale)
