"""Property-based tests of the mdp layer (hypothesis).

(a) Invalid input, generated, to every public constructor and planner of ``pymc_birl.mdp``
raises ``ValueError`` or ``TypeError`` whose message names the offending argument (issue #22:
no silent wrong answer).

(b) Valid small MDPs (2-5 states, 1-3 actions, stochastic rows with zeros, terminal states,
gamma in [0, 0.99)) satisfy the hard and the soft Bellman equations, checked against an
independent dense implementation, and the planners agree with each other.

Every test runs under one fixed profile: ``derandomize=True`` draws the same examples on
every run (reproducible in CI), no example database is written, no deadline (the first
call of a planner pays for imports).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pymc_birl import Demonstrations, TabularMDP, envs, simulate_demonstrations
from pymc_birl import planning as P

_PROFILE = {
    "deadline": None,
    "derandomize": True,
    "database": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.filter_too_much],
}
INVALID = settings(max_examples=100, **_PROFILE)
VALID = settings(max_examples=40, **_PROFILE)


def _raises_naming(name, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` raises ValueError or TypeError, and the message names ``name``."""
    with pytest.raises((ValueError, TypeError)) as info:
        fn(*args, **kwargs)
    assert name in str(info.value), f"the error does not name {name!r}: {info.value}"


# ---------------------------------------------------------------------- generated MDPs
@st.composite
def stochastic_rows(draw, n_states, n_actions):
    """A dense (S, A, S) stochastic array, with zeros (sparse rows) and one-hot rows."""
    shape = (n_states, n_actions, n_states)
    weights = draw(hnp.arrays(float, shape, elements=st.floats(0.01, 1.0)))
    keep = draw(hnp.arrays(bool, shape))
    fallback = draw(hnp.arrays(np.int64, shape[:2], elements=st.integers(0, n_states - 1)))
    t = np.where(keep, weights, 0.0)
    empty = ~keep.any(axis=2)
    s, a = np.nonzero(empty)
    t[s, a, fallback[s, a]] = 1.0
    return t / t.sum(axis=2, keepdims=True)


@st.composite
def mdps(draw, *, max_states=5, max_actions=3, terminal=True):
    """A valid TabularMDP (dense or sparse), with the dense T and terminal mask it came from."""
    n_s = draw(st.integers(2, max_states))
    n_a = draw(st.integers(1, max_actions))
    t = draw(stochastic_rows(n_s, n_a))
    gamma = draw(st.floats(0.0, 0.99, exclude_max=True))
    term = draw(hnp.arrays(bool, n_s)) if terminal else np.zeros(n_s, dtype=bool)
    if term.all():
        term[draw(st.integers(0, n_s - 1))] = False
    sparse = draw(st.booleans())
    t_in = sp.csr_matrix(t.reshape(n_s * n_a, n_s)) if sparse else t
    mdp = TabularMDP(t_in, gamma, terminal_states=np.flatnonzero(term))
    return mdp, t, term


rewards_for = lambda mdp: hnp.arrays(  # noqa: E731
    float, (mdp.n_states, mdp.n_actions), elements=st.floats(-10.0, 10.0)
)


def _reference_continuation(t, term):
    """The dense continuation dynamics, built without the library: terminal rows are zero."""
    t_cont = t.copy()
    t_cont[term] = 0.0
    return t_cont


def _hard_target(t_cont, gamma, r, q):
    return r + gamma * np.einsum("sat,t->sa", t_cont, q.max(axis=1))


def _soft_target(t_cont, gamma, r, q, beta):
    m = q.max(axis=1)
    v = m + np.log(np.exp(beta * (q - m[:, None])).sum(axis=1)) / beta
    return r + gamma * np.einsum("sat,t->sa", t_cont, v)


def _scale(r, gamma):
    return max(1.0, float(np.abs(r).max()) / (1.0 - gamma))


# ---------------------------------------------------------------------- (b) valid MDPs
@VALID
@given(data=st.data())
def test_policy_iteration_solves_the_hard_bellman_equation(data):
    mdp, t, term = data.draw(mdps())
    r = data.draw(rewards_for(mdp))
    q, actions = P.policy_iteration(mdp, r, return_policy=True)
    t_cont = _reference_continuation(t, term)
    scale = _scale(r, mdp.discount)
    np.testing.assert_allclose(q, _hard_target(t_cont, mdp.discount, r, q), atol=1e-10 * scale)
    # terminal states pay their reward once
    np.testing.assert_allclose(q[term], r[term], atol=1e-12 * scale)
    # the returned policy is greedy in Q, and its exact value is the optimum
    rows = np.arange(mdp.n_states)
    assert np.all(q[rows, actions] >= q.max(axis=1) - 1e-10 * scale)
    v_pi, q_pi = P.policy_evaluation(mdp, r, actions)
    np.testing.assert_allclose(v_pi, q.max(axis=1), atol=1e-9 * scale)
    np.testing.assert_allclose(q_pi, q, atol=1e-9 * scale)
    assert P.bellman_residual(mdp, r, q) <= 1e-10 * scale


@VALID
@given(data=st.data())
def test_value_iteration_agrees_with_policy_iteration(data):
    mdp, t, term = data.draw(mdps())
    r = data.draw(rewards_for(mdp))
    scale = _scale(r, mdp.discount)
    q_pi = P.policy_iteration(mdp, r)
    q_vi = P.value_iteration(mdp, r, tol=1e-11 * scale)
    np.testing.assert_allclose(q_vi, q_pi, atol=1e-9 * scale, rtol=0)
    t_cont = _reference_continuation(t, term)
    np.testing.assert_allclose(q_vi, _hard_target(t_cont, mdp.discount, r, q_vi), atol=1e-9 * scale)


@VALID
@given(data=st.data(), beta=st.floats(0.05, 20.0))
def test_soft_planners_solve_the_soft_bellman_equation_and_agree(data, beta):
    mdp, t, term = data.draw(mdps())
    r = data.draw(rewards_for(mdp))
    # the soft value adds up to log(A) / beta per step
    scale = _scale(r, mdp.discount) + np.log(mdp.n_actions) / (beta * (1 - mdp.discount))
    q_newton = P.soft_policy_iteration(mdp, r, beta=beta)
    t_cont = _reference_continuation(t, term)
    np.testing.assert_allclose(
        q_newton, _soft_target(t_cont, mdp.discount, r, q_newton, beta), atol=1e-10 * scale
    )
    q_vi = P.value_iteration(mdp, r, bellman="soft", beta=beta, tol=1e-11 * scale)
    np.testing.assert_allclose(q_vi, q_newton, atol=1e-9 * scale, rtol=0)
    assert P.bellman_residual(mdp, r, q_newton, bellman="soft", beta=beta) <= 1e-10 * scale
    # soft values lie between the hard optimum and the hard optimum plus the entropy bonus
    v_soft = P.soft_values(q_newton, beta)
    v_hard = P.policy_iteration(mdp, r).max(axis=1)
    bonus = np.log(mdp.n_actions) / (beta * (1 - mdp.discount))
    assert np.all(v_soft >= v_hard - 1e-9 * scale)
    assert np.all(v_soft <= v_hard + bonus + 1e-9 * scale)


@VALID
@given(data=st.data())
def test_dense_and_sparse_forms_plan_alike(data):
    mdp, t, term = data.draw(mdps())
    r = data.draw(rewards_for(mdp))
    n_s, n_a = mdp.n_states, mdp.n_actions
    dense = TabularMDP(t, mdp.discount, terminal_states=np.flatnonzero(term))
    sparse = TabularMDP(
        sp.csr_matrix(t.reshape(n_s * n_a, n_s)), mdp.discount, terminal_states=np.flatnonzero(term)
    )
    scale = _scale(r, mdp.discount)
    np.testing.assert_allclose(
        P.policy_iteration(dense, r), P.policy_iteration(sparse, r), atol=1e-10 * scale
    )
    np.testing.assert_allclose(
        P.soft_policy_iteration(dense, r, beta=2.0),
        P.soft_policy_iteration(sparse, r, beta=2.0),
        atol=1e-10 * scale,
    )


@settings(max_examples=20, **_PROFILE)
@given(data=st.data())
def test_policy_iteration_beats_every_deterministic_policy(data):
    mdp, _, _ = data.draw(mdps(max_states=4, max_actions=3))
    r = data.draw(rewards_for(mdp))
    scale = _scale(r, mdp.discount)
    v_star = P.policy_iteration(mdp, r).max(axis=1)
    best = np.full(mdp.n_states, -np.inf)
    for actions in itertools.product(range(mdp.n_actions), repeat=mdp.n_states):
        v, _ = P.policy_evaluation(mdp, r, np.array(actions))
        assert np.all(v <= v_star + 1e-9 * scale)
        best = np.maximum(best, v)
    np.testing.assert_allclose(best, v_star, atol=1e-9 * scale)


@VALID
@given(data=st.data(), beta=st.floats(0.1, 10.0))
def test_occupancy_gives_the_expected_return(data, beta):
    mdp, _, _ = data.draw(mdps())
    r = data.draw(rewards_for(mdp))
    pi = P.boltzmann_policy(P.soft_policy_iteration(mdp, r, beta=beta), beta)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0, atol=1e-12)
    v, _ = P.policy_evaluation(mdp, r, pi)
    d = P.state_action_occupancy(mdp, pi)
    assert np.all(d >= -1e-12)
    scale = _scale(r, mdp.discount)
    assert float((d * r).sum()) == pytest.approx(
        float(mdp.initial_state_dist @ v), abs=1e-9 * scale
    )


# ---------------------------------------------------------------------- (a) invalid input
def _valid_t(n_s=3, n_a=2):
    t = np.zeros((n_s, n_a, n_s))
    t[..., 0] = 0.5
    t[..., -1] += 0.5
    return t


@st.composite
def bad_transitions(draw):
    """A transition matrix that no TabularMDP may accept, dense or sparse."""
    t = _valid_t()
    s, a, s2 = draw(st.integers(0, 2)), draw(st.integers(0, 1)), draw(st.integers(0, 2))
    kind = draw(
        st.sampled_from(
            [
                "shape",
                "negative",
                "nonfinite",
                "row_sum",
                "complex",
                "strings",
                "float16",
                "object",
                "sparse_shape",
                "sparse_row_sum",
                "sparse_negative",
                "sparse_complex",
            ]
        )
    )
    if kind == "shape":
        shape = draw(hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4))
        assume(not (len(shape) == 3 and shape[0] == shape[2] and shape[0] and shape[1]))
        return np.full(shape, 0.5)
    if kind == "negative":
        x = draw(st.floats(1e-6, 5.0))
        t[s, a] = 0.0
        t[s, a, 0], t[s, a, 1], t[s, a, 2] = -x, 0.5 + x, 0.5
        return t
    if kind == "nonfinite":
        t[s, a, s2] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return t
    if kind == "row_sum":
        t[s, a] *= draw(st.one_of(st.floats(0.0, 0.999), st.floats(1.001, 100.0)))
        return t
    if kind == "complex":
        return t + 1j * draw(st.floats(0.0, 1.0))
    if kind == "strings":
        return t.astype(str)
    if kind == "float16":
        return t.astype(np.float16)
    if kind == "object":
        obj = t.astype(object)
        obj[s, a, s2] = None
        return obj
    t2 = sp.csr_matrix(t.reshape(6, 3))
    if kind == "sparse_shape":
        rows, cols = draw(st.integers(0, 7)), draw(st.integers(0, 4))
        assume(rows == 0 or cols == 0 or rows % cols)
        return sp.csr_matrix((rows, cols))
    if kind == "sparse_row_sum":
        return t2 * draw(st.floats(1.001, 10.0))
    if kind == "sparse_negative":
        return -t2
    return t2.astype(complex) * (1 + 0.5j)


def bad_reals(low=0.0, high=1.0, *, high_open=True):
    """Values that are not a real number in [low, high) (or [low, high])."""
    outside = st.one_of(
        st.floats(max_value=low, exclude_max=True),
        st.floats(min_value=high, exclude_min=not high_open),
        st.sampled_from([np.nan, np.inf, -np.inf]),
    )
    return st.one_of(
        outside,
        st.text(max_size=4),
        st.booleans(),
        st.complex_numbers(allow_nan=False, allow_infinity=False),
        st.none(),
        st.just(np.array([0.5, 0.5])),
    )


def bad_counts(minimum=1):
    """Values that are not an integer >= minimum."""
    return st.one_of(
        st.integers(max_value=minimum - 1),
        st.floats(allow_nan=True),
        st.booleans(),
        st.text(max_size=3),
        st.none(),
        st.just(np.array([2])),
        st.just(np.float64(3.0)),
    )


def bad_choices(allowed):
    return st.one_of(
        st.text(max_size=8).filter(lambda v: v not in allowed), st.integers(), st.none()
    )


bad_flags = st.one_of(st.text(max_size=4), st.integers(), st.floats(), st.just(np.array([True])))
bad_rngs = st.one_of(st.floats(), st.booleans(), st.text(max_size=3), st.integers(max_value=-1))


@st.composite
def bad_arrays(draw, shape, *, allow_negative=True, names_shape=True):
    """Arrays of the wrong shape, with non-finite values, complex or non-numeric."""
    kinds = ["nonfinite", "complex", "strings"]
    if names_shape:
        kinds.append("shape")
    if not allow_negative:
        kinds.append("negative")
    kind = draw(st.sampled_from(kinds))
    base = np.full(shape, 1.0 / np.prod(shape))
    idx = tuple(draw(st.integers(0, n - 1)) for n in shape)
    if kind == "shape":
        other = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5))
        assume(tuple(other) != tuple(shape))
        return np.full(other, 0.1)
    if kind == "nonfinite":
        base[idx] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return base
    if kind == "negative":
        base[idx] = -draw(st.floats(1e-3, 10.0))
        return base
    if kind == "complex":
        return base + 1j
    return base.astype(str)


@INVALID
@given(t=bad_transitions())
def test_tabular_mdp_rejects_invalid_transitions(t):
    _raises_naming("transition_matrix", TabularMDP, t, 0.9)


@INVALID
@given(discount=bad_reals(0.0, 1.0))
def test_tabular_mdp_rejects_invalid_discounts(discount):
    _raises_naming("discount", TabularMDP, _valid_t(), discount)


@INVALID
@given(data=st.data())
def test_tabular_mdp_rejects_invalid_options(data):
    name = data.draw(
        st.sampled_from(
            [
                "initial_state_dist",
                "feature_matrix",
                "terminal_states",
                "state_labels",
                "action_labels",
            ]
        )
    )
    if name == "initial_state_dist":
        value = data.draw(
            st.one_of(
                bad_arrays((3,), allow_negative=False),
                st.floats(0.0, 0.99).map(lambda x: np.array([x, 0.0, 0.0])),
                st.floats(1.01, 10.0).map(lambda x: np.array([x, 0.0, 0.0])),
            )
        )
    elif name == "feature_matrix":
        value = data.draw(
            st.one_of(
                bad_arrays((3, 2)),
                st.sampled_from([np.zeros((3, 0)), np.zeros((3, 2, 0)), np.zeros((2, 2))]),
            )
        )
    elif name == "terminal_states":
        value = data.draw(
            st.one_of(
                st.lists(st.integers(3, 100) | st.integers(max_value=-1), min_size=1, max_size=3),
                st.lists(st.floats(0.1, 2.9), min_size=1, max_size=3),
                st.just([True, False]),
            )
        )
    else:
        n = 3 if name == "state_labels" else 2
        value = data.draw(
            st.one_of(
                st.lists(st.integers(), max_size=5, unique=True).filter(lambda v: len(v) != n),
                st.just(["a"] * n),
                st.just([{1}] * n),
                st.text(min_size=n, max_size=n),
            )
        )
    _raises_naming(name, TabularMDP, _valid_t(), 0.9, **{name: value})


_PLANNERS = {
    "value_iteration": P.value_iteration,
    "policy_iteration": P.policy_iteration,
    "soft_policy_iteration": P.soft_policy_iteration,
}


@INVALID
@given(data=st.data())
def test_planners_reject_invalid_input(data):
    mdp = envs.chain(3, discount=0.9)
    planner_name = data.draw(st.sampled_from(sorted(_PLANNERS)))
    planner = _PLANNERS[planner_name]
    options = {
        "value_iteration": ["reward", "tol", "max_iter", "q_init", "bellman", "beta"],
        "policy_iteration": ["reward", "max_iter", "q_init", "return_policy"],
        "soft_policy_iteration": ["reward", "tol", "max_iter", "q_init", "beta"],
    }[planner_name]
    name = data.draw(st.sampled_from(options))
    reward, kwargs = np.zeros(3), {}
    if planner_name == "value_iteration" and name == "beta":
        kwargs["bellman"] = "soft"  # beta is read by the soft operator only
    if name == "reward":
        reward = data.draw(bad_arrays((3, 2)).filter(lambda r: np.shape(r) != (3,)))
    elif name == "tol":
        kwargs["tol"] = data.draw(bad_reals(0.0, np.inf) | st.just(0.0))
    elif name == "max_iter":
        kwargs["max_iter"] = data.draw(bad_counts(1))
    elif name == "q_init":
        kwargs["q_init"] = data.draw(bad_arrays((3, 2)))
    elif name == "bellman":
        kwargs["bellman"] = data.draw(bad_choices(("hard", "soft")))
    elif name == "beta":
        kwargs["beta"] = data.draw(
            st.one_of(
                st.floats(max_value=0.0),
                st.sampled_from([np.nan, np.inf]),
                st.text(),
                st.booleans(),
            )
        )
    else:
        kwargs["return_policy"] = data.draw(bad_flags)
    _raises_naming(name, planner, mdp, reward, **kwargs)


@INVALID
@given(data=st.data())
def test_simulate_demonstrations_rejects_invalid_input(data):
    mdp = envs.chain(3, discount=0.9)
    name = data.draw(
        st.sampled_from(["mdp", "reward", "beta", "n_trajectories", "horizon", "rng", "bellman"])
    )
    args = [mdp, np.arange(3.0)]
    kwargs = {"beta": 2.0, "n_trajectories": 2, "horizon": 3, "rng": 0, "bellman": "hard"}
    if name == "mdp":
        args[0] = data.draw(st.one_of(st.none(), st.just(_valid_t()), st.text()))
    elif name == "reward":
        args[1] = data.draw(bad_arrays((3, 2)).filter(lambda r: np.shape(r) != (3,)))
    elif name == "beta":
        kwargs["beta"] = data.draw(
            st.one_of(
                st.floats(max_value=0.0, exclude_max=True),
                st.just(np.nan),
                st.text(),
                st.booleans(),
                st.complex_numbers(min_magnitude=1e-3),
            )
        )
    elif name in ("n_trajectories", "horizon"):
        kwargs[name] = data.draw(bad_counts(1))
    elif name == "rng":
        kwargs["rng"] = data.draw(bad_rngs)
    else:
        kwargs["bellman"] = data.draw(bad_choices(("hard", "soft")))
    _raises_naming(name, simulate_demonstrations, *args, **kwargs)


@INVALID
@given(data=st.data())
def test_demonstrations_reject_invalid_indices(data):
    name = data.draw(st.sampled_from(["states", "actions", "trajectory"]))
    arrays = {"states": np.array([0, 1, 2]), "actions": np.array([1, 0, 1]), "trajectory": None}
    bad = data.draw(
        st.one_of(
            st.lists(st.floats(0.1, 5.0).filter(lambda v: v != round(v)), min_size=1, max_size=3),
            st.just([np.inf, 0.0, 1.0]),
            st.just([np.nan, 0.0, 1.0]),
            st.just([True, False, True]),
            st.just(["a", "b", "c"]),
            st.just([[0, 1, 2]]),
            st.lists(st.integers(0, 3), max_size=5).filter(lambda v: len(v) != 3),
            st.just([1j, 0, 0]),
        )
    )
    if name != "trajectory" and data.draw(st.booleans()):
        bad = [0, -data.draw(st.integers(1, 10)), 1]  # negative indices
    arrays[name] = np.asarray(bad)
    _raises_naming(name, Demonstrations, arrays["states"], arrays["actions"], arrays["trajectory"])


@INVALID
@given(state=st.integers(3, 50), action=st.integers(2, 50), which=st.booleans())
def test_demonstrations_out_of_range_for_the_mdp(state, action, which):
    demos = Demonstrations([0, state], [1, 0]) if which else Demonstrations([0, 1], [action, 0])
    _raises_naming("states" if which else "actions", demos.validate, envs.chain(3))


@INVALID
@given(data=st.data())
def test_env_constructors_reject_invalid_options(data):
    env = data.draw(st.sampled_from(["random_mdp", "chain", "gridworld"]))
    if env == "random_mdp":
        name = data.draw(
            st.sampled_from(["n_states", "n_actions", "branching", "discount", "sparse", "rng"])
        )
        args = {"n_states": 4, "n_actions": 2, "branching": 2}
        kwargs = {"rng": 0, "discount": 0.9, "sparse": True}
        if name in args:
            args[name] = data.draw(
                bad_counts(1) | st.integers(5, 20) if name == "branching" else bad_counts(1)
            )
        elif name == "discount":
            kwargs["discount"] = data.draw(bad_reals(0.0, 1.0))
        elif name == "sparse":
            kwargs["sparse"] = data.draw(bad_flags)
        else:
            kwargs["rng"] = data.draw(bad_rngs)
        _raises_naming(name, envs.random_mdp, *args.values(), **kwargs)
    elif env == "chain":
        name = data.draw(st.sampled_from(["n_states", "slip", "discount"]))
        n_states, kwargs = 3, {}
        if name == "n_states":
            n_states = data.draw(bad_counts(1))
        else:
            kwargs[name] = data.draw(bad_reals(0.0, 1.0, high_open=name == "discount"))
        _raises_naming(name, envs.chain, n_states, **kwargs)
    else:
        name = data.draw(
            st.sampled_from(
                ["n_rows", "n_cols", "slip", "discount", "walls", "terminal_cells", "sparse"]
            )
        )
        shape, kwargs = {"n_rows": 2, "n_cols": 3}, {}
        if name in shape:
            shape[name] = data.draw(bad_counts(1))
        elif name in ("slip", "discount"):
            kwargs[name] = data.draw(bad_reals(0.0, 1.0, high_open=name == "discount"))
        elif name == "sparse":
            kwargs["sparse"] = data.draw(bad_flags)
        else:
            kwargs[name] = data.draw(
                st.one_of(
                    st.just([(0.5, 1)]),
                    st.just([(0, 1, 2)]),
                    st.just([1]),
                    st.just(["ab"]),
                    st.tuples(st.integers(2, 9), st.integers(3, 9)).map(lambda c: [c]),
                    st.tuples(st.integers(max_value=-1), st.integers(0, 2)).map(lambda c: [c]),
                )
            )
        _raises_naming(name, envs.gridworld, shape["n_rows"], shape["n_cols"], **kwargs)


def test_gridworld_walls_that_cover_everything_are_named():
    _raises_naming("walls", envs.gridworld, 1, 2, walls=[(0, 0), (0, 1)])
    _raises_naming("terminal_cells", envs.gridworld, 2, 2, walls=[(0, 0)], terminal_cells=[(0, 0)])


@st.composite
def bad_policies(draw, n_s=3, n_a=2):
    """Neither (S,) integer actions in range nor (S, A) probabilities."""
    kind = draw(
        st.sampled_from(
            [
                "float_actions",
                "range",
                "shape",
                "row_sum",
                "negative",
                "nonfinite",
                "complex",
                "strings",
            ]
        )
    )
    if kind == "float_actions":
        return draw(hnp.arrays(float, n_s, elements=st.floats(0.0, n_a - 1)))
    if kind == "range":
        acts = np.zeros(n_s, dtype=np.int64)
        acts[draw(st.integers(0, n_s - 1))] = draw(st.integers(n_a, 10) | st.integers(-10, -1))
        return acts
    if kind == "shape":
        shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4))
        assume(tuple(shape) not in ((n_s,), (n_s, n_a)))
        return np.full(shape, 0.5)
    pi = np.full((n_s, n_a), 1.0 / n_a)
    s = draw(st.integers(0, n_s - 1))
    if kind == "row_sum":
        pi[s] *= draw(st.floats(0.0, 0.99) | st.floats(1.01, 10.0))
    elif kind == "negative":
        pi[s] = [-0.5, 1.5]
    elif kind == "nonfinite":
        pi[s, 0] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == "complex":
        return pi + 1j
    else:
        return pi.astype(str)
    return pi


def _valid_q(v, allow_inf):
    v = np.asarray(v)
    if v.dtype.kind not in "iuf" or v.ndim != 2 or v.shape[1] == 0:
        return False
    return not np.isnan(v).any() if allow_inf else bool(np.isfinite(v).all())


@INVALID
@given(data=st.data())
def test_planning_helpers_reject_invalid_input(data):
    mdp = envs.chain(3, discount=0.9)
    q_ok, r_ok, pi_ok = np.zeros((3, 2)), np.zeros(3), np.array([0, 1, 0])
    which = data.draw(
        st.sampled_from(
            [
                "reward_matrix",
                "policy_evaluation",
                "state_occupancy",
                "state_action_occupancy",
                "as_policy_matrix",
                "bellman_residual",
                "boltzmann_policy",
                "greedy_policy",
                "soft_values",
                "improved_actions",
                "reward_from_features",
            ]
        )
    )
    if which == "reward_matrix":
        r = data.draw(bad_arrays((3, 2)).filter(lambda v: np.shape(v) != (3,)))
        _raises_naming("reward", P.reward_matrix, mdp, r)
    elif which == "reward_from_features":
        feats = TabularMDP(_valid_t(), 0.9, feature_matrix=np.eye(3)[:, :2])
        _raises_naming("weights", P.reward_from_features, feats, data.draw(bad_arrays((2,))))
    elif which in (
        "policy_evaluation",
        "state_occupancy",
        "state_action_occupancy",
        "as_policy_matrix",
    ):
        name = data.draw(st.sampled_from(["policy", "initial_state_dist"]))
        if which in ("policy_evaluation", "as_policy_matrix"):
            name = "policy"
        args = [mdp, r_ok, pi_ok] if which == "policy_evaluation" else [mdp, pi_ok]
        kwargs = {}
        if name == "policy":
            args[-1] = data.draw(bad_policies())
        else:
            kwargs["initial_state_dist"] = data.draw(bad_arrays((3,)))
        _raises_naming(name, getattr(P, which), *args, **kwargs)
    elif which == "bellman_residual":
        name = data.draw(st.sampled_from(["q", "bellman", "beta"]))
        kwargs = {}
        q = q_ok
        if name == "q":
            q = data.draw(bad_arrays((3, 2)))
        elif name == "bellman":
            kwargs["bellman"] = data.draw(bad_choices(("hard", "soft")))
        else:
            kwargs = {
                "bellman": "soft",
                "beta": data.draw(
                    st.one_of(
                        st.floats(max_value=0.0), st.sampled_from([np.nan, np.inf]), st.text()
                    )
                ),
            }
        _raises_naming(name, P.bellman_residual, mdp, r_ok, q, **kwargs)
    else:
        arguments = {
            "boltzmann_policy": ["q", "beta"],
            "soft_values": ["q", "beta"],
            "improved_actions": ["q", "actions", "tie_slack"],
            "greedy_policy": ["q"],
        }[which]
        name = data.draw(st.sampled_from(arguments))
        q = q_ok
        extra = {
            "boltzmann_policy": (2.0,),
            "soft_values": (2.0,),
            "improved_actions": (pi_ok,),
            "greedy_policy": (),
        }[which]
        kwargs = {}
        if name == "q":
            # any real (S, A) with A >= 1 is valid Q here; greedy_policy also takes -inf
            q = data.draw(
                bad_arrays((3, 2)).filter(lambda v: not _valid_q(v, which == "greedy_policy"))
                | st.sampled_from([np.zeros((3, 0)), np.zeros(3)])
            )
        elif name == "beta":
            low = (
                st.floats(max_value=0.0)
                if which == "soft_values"
                else st.floats(max_value=0.0, exclude_max=True)
            )
            extra = (data.draw(st.one_of(low, st.just(np.nan), st.text(), st.booleans())),)
        elif name == "actions":
            extra = (data.draw(bad_policies().filter(lambda v: np.ndim(v) != 2)),)
        else:
            kwargs["tie_slack"] = data.draw(
                st.one_of(
                    st.floats(max_value=0.0, exclude_max=True),
                    st.just(np.nan),
                    st.just(np.inf),
                    st.text(),
                )
            )
        _raises_naming(name, getattr(P, which), q, *extra, **kwargs)


@INVALID
@given(
    pairs=st.one_of(
        st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3), st.integers(0, 3)), min_size=1),
        st.lists(st.tuples(st.floats(0.1, 0.9), st.integers(0, 3)), min_size=1),
        st.lists(st.tuples(st.integers(0, 3), st.integers(-5, -1)), min_size=1),
    )
)
def test_demonstration_constructors_reject_invalid_pairs(pairs):
    name = (
        "from_pairs"
        if len(pairs[0]) == 3
        else "states"
        if isinstance(pairs[0][0], float)
        else "actions"
    )
    _raises_naming(name, Demonstrations.from_pairs, pairs)
    name = "from_trajectories" if name == "from_pairs" else name
    _raises_naming(name, Demonstrations.from_trajectories, [pairs])
