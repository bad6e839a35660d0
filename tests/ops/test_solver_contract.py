"""One solver contract for the C, numba and JAX backends of ``q_star``.

One :class:`SolverConfig` that every backend reads, one warm-start / statistics protocol
(:mod:`pymc_birl.ops.warm_start`), a gradient that starts from the forward's policy output
(never from a cache), and one rule for invalid runtime values.
"""

import dataclasses
import importlib.util
import threading

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.gradient import DisconnectedInputError

from pymc_birl import envs, q_star
from pymc_birl import planning as P
from pymc_birl.mdp.planning import ConvergenceError
from pymc_birl.ops import warm_start as W
from pymc_birl.ops.q_star_op import QStar, QStarGrad
from pymc_birl.ops.solver import SolverConfig, set_solver_config, solver_config


def _have(module):
    return importlib.util.find_spec(module) is not None


needs_numba = pytest.mark.skipif(not _have("numba"), reason="numba not installed")
needs_jax = pytest.mark.skipif(not _have("jax"), reason="jax not installed")
STATEFUL = [pytest.param(None, id="C"), pytest.param("NUMBA", id="NUMBA", marks=needs_numba)]
ALL = [*STATEFUL, pytest.param("JAX", id="JAX", marks=needs_jax)]


@pytest.fixture
def config():
    """Set a SolverConfig for one test and restore the default afterwards."""
    saved = solver_config()
    yield lambda **changes: set_solver_config(dataclasses.replace(saved, **changes))
    set_solver_config(saved)


def _greedy(q):
    return np.argmax(q, axis=1)


def _one_hot(actions, n_a):
    return np.eye(n_a)[actions]


def _two_policies(mdp, rng):
    """Two state rewards whose optimal policies differ, both with clear margins."""
    while True:
        r1, r2 = rng.normal(size=(2, mdp.n_states))
        q1, q2 = P.policy_iteration(mdp, r1), P.policy_iteration(mdp, r2)
        margins = [np.diff(np.sort(q, axis=1)[:, -2:], axis=1).min() for q in (q1, q2)]
        if min(margins) > 1e-3 and (_greedy(q1) != _greedy(q2)).sum() >= 2:
            return r1, r2, q1, q2


# ---------------------------------------------------------------------- SolverConfig
def test_solver_config_is_one_frozen_validated_object():
    cfg = SolverConfig()
    assert solver_config() == cfg  # the defaults the backends were tuned with
    assert (cfg.tie_slack, cfg.max_policy_iter, cfg.max_newton_iter, cfg.soft_tol) == (
        1e-12,
        1000,
        200,
        1e-13,
    )
    assert (cfg.numba_dense_max_states, cfg.numba_dense_max_states_soft) == (100, 64)
    assert (cfg.numba_loose_rtol, cfg.numba_adjoint_rtol, cfg.numba_tie_slack) == (
        1e-4,
        1e-10,
        1e-10,
    )
    assert cfg.jax_dense_max_states_cpu == 300
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tie_slack = 1.0
    with pytest.raises(ValueError, match="max_policy_iter"):
        SolverConfig(max_policy_iter=0)
    with pytest.raises(TypeError):
        set_solver_config({"tie_slack": 1e-12})


def test_c_solver_reads_the_config(config, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=21, sparse=False, discount=0.9)
    r1, _r2, _q1, _q2 = _two_policies(mdp, rng)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r))
    W.clear_warm_start()
    f(r1)
    assert W.last_solver_stats().iterations >= 2  # a cold solve needs rounds
    config(max_policy_iter=1)
    W.clear_warm_start()
    with pytest.raises(ConvergenceError, match="max_iter=1"):
        f(r1)


@needs_numba
def test_numba_reads_the_config_when_an_op_is_first_compiled(config, rng):
    from pymc_birl.ops.backends.numba import state as NS

    r = pt.vector("r")
    before = envs.random_mdp(9, 3, 3, rng=22, sparse=False, discount=0.9)
    f_before = pytensor.function([r], q_star(before, r), mode="NUMBA")
    config(max_policy_iter=1, numba_dense_max_states=5)
    # an MDP that no earlier test compiled, so its Op is compiled under the new config
    after = envs.random_mdp(9, 3, 3, rng=23, sparse=False, discount=0.9)
    f_after = pytensor.function([r], q_star(after, r), mode="NUMBA")
    W.clear_warm_start()
    x = _two_policies(after, rng)[0]
    with pytest.raises(ConvergenceError):
        f_after(x)
    # every tunable went into the Op's state, by its own name
    st = NS._this_threads_states()[NS._op_id(QStar(after))].state
    for name in NS.Tunables._fields:
        assert getattr(st.tunables, name) == getattr(solver_config(), name), name
    assert not st.meta[0]["dense_mode"]  # 9 states > numba_dense_max_states=5: ILU + GMRES
    # the Op compiled before keeps the values it was compiled with (documented)
    x = _two_policies(before, rng)[0]
    np.testing.assert_allclose(f_before(x), P.policy_iteration(before, x), atol=1e-10)


@needs_jax
def test_jax_reads_the_config_when_a_graph_is_compiled(config, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=24, sparse=False, discount=0.9)
    x = _two_policies(mdp, rng)[0]
    r = pt.vector("r")
    exact = P.policy_iteration(mdp, x)
    f = pytensor.function([r], q_star(mdp, r), mode="JAX")
    np.testing.assert_allclose(np.asarray(f(x)), exact, atol=1e-10)
    config(max_policy_iter=1)
    g = pytensor.function([r], q_star(mdp, r), mode="JAX")
    # one evaluation of the reward's greedy policy: not the optimum (jitted code cannot
    # raise a ConvergenceError)
    assert np.abs(np.asarray(g(x)) - exact).max() > 1e-6


# ---------------------------------------------------------------------- warm-start protocol
@pytest.mark.parametrize("mode", STATEFUL)
def test_warm_start_tokens_restore_the_saved_policy(mode, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=25, sparse=False, discount=0.9)
    r1, r2, q1, q2 = _two_policies(mdp, rng)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r), mode=mode)
    W.clear_warm_start()
    assert W.last_solver_stats() is None
    f(r1)
    stats = W.last_solver_stats()
    assert stats.backend == ("numba" if mode else "c") and stats.bellman == "hard"
    assert not stats.warm and stats.iterations >= 2
    np.testing.assert_array_equal(_greedy(stats.policy), _greedy(q1))
    token = W.save_warm_start()
    (policy,) = token.policies
    np.testing.assert_array_equal(policy, _one_hot(_greedy(q1), mdp.n_actions))

    # without the token, a solve of r1 after one of r2 starts from r2's policy: rounds
    f(r2)
    assert W.last_solver_stats().warm
    np.testing.assert_array_equal(_greedy(W.last_solver_stats().policy), _greedy(q2))
    f(r1)
    assert W.last_solver_stats().iterations >= 2
    # with it, from r1's policy, which is optimal: one evaluation
    f(r2)
    for _ in range(2):  # a token can be restored any number of times
        W.restore_warm_start(token)
        calls = W.last_solver_stats().forward_calls
        np.testing.assert_allclose(f(r1), q1, atol=1e-10)
        stats = W.last_solver_stats()
        assert stats.warm and stats.iterations == 1
        assert stats.forward_calls == calls + 1
        f(r2)
    (policy,) = token.policies  # later solves did not change the token
    np.testing.assert_array_equal(policy, _one_hot(_greedy(q1), mdp.n_actions))

    # restoring None, or clearing, starts the next solve cold
    W.restore_warm_start(None)
    f(r1)
    assert not W.last_solver_stats().warm
    W.clear_warm_start()
    assert W.last_solver_stats() is None
    f(r1)
    assert not W.last_solver_stats().warm
    with pytest.raises(TypeError):
        W.restore_warm_start({})


@pytest.mark.parametrize("mode", STATEFUL)
def test_warm_starts_and_statistics_are_per_thread(mode, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=26, sparse=False, discount=0.9)
    r1, r2, _q1, q2 = _two_policies(mdp, rng)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r), mode=mode)
    W.clear_warm_start()
    f(r1)
    seen = {}

    def other_thread():
        seen["before"] = W.last_solver_stats()
        f(r2)
        seen["after"] = W.last_solver_stats()

    t = threading.Thread(target=other_thread)
    t.start()
    t.join()
    assert seen["before"] is None and not seen["after"].warm
    np.testing.assert_array_equal(_greedy(seen["after"].policy), _greedy(q2))
    # this thread's statistics are still its own solve's
    assert W.last_solver_stats().forward_calls == 1


@pytest.mark.parametrize("mode", STATEFUL)
def test_soft_statistics(mode, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=27, sparse=False, discount=0.9)
    x = rng.normal(size=mdp.n_states)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r, bellman="soft", beta=2.0), mode=mode)
    W.clear_warm_start()
    q = f(x)
    stats = W.last_solver_stats()
    assert stats.bellman == "soft" and stats.iterations >= 1
    ref = P.soft_policy_iteration(mdp, x, beta=2.0)
    np.testing.assert_allclose(q, ref, atol=1e-10)
    pi = np.exp(2.0 * (ref - ref.max(axis=1, keepdims=True)))
    np.testing.assert_allclose(stats.policy, pi / pi.sum(axis=1, keepdims=True), atol=1e-10)


@needs_jax
def test_jax_side_of_the_protocol_is_a_no_op(rng):
    mdp = envs.random_mdp(9, 3, 3, rng=28, sparse=False, discount=0.9)
    x = rng.normal(size=mdp.n_states)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r), mode="JAX")
    W.clear_warm_start()
    np.testing.assert_allclose(np.asarray(f(x)), P.policy_iteration(mdp, x), atol=1e-10)
    assert W.last_solver_stats() is None
    token = W.save_warm_start()
    assert token.parts["jax"] is None and token.policies == ()
    W.restore_warm_start(token)


def test_clear_cache_is_the_protocols_clear():
    from pymc_birl.ops import backends, clear_cache

    assert clear_cache is backends.clear_cache
    mdp = envs.chain(4)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r))
    f(np.arange(4.0))
    assert W.last_solver_stats() is not None
    clear_cache()
    assert W.last_solver_stats() is None


# ---------------------------------------------------------------------- the policy output
def _grad_at(mdp, mode, bellman="hard", beta=1.0):
    """QStarGrad at a given (Q, policy) and cotangent, for a state-action reward."""
    r, q, pi, g = pt.matrix("r"), pt.matrix("q"), pt.matrix("pi"), pt.matrix("g")
    inputs = [r, pt.constant(mdp.discount)]
    if bellman == "soft":
        inputs.append(pt.constant(beta))
    out = QStarGrad(mdp, bellman, False)(*inputs, q, pi, g)
    return pytensor.function([r, q, pi, g], out[0], mode=mode)


def _exact_vjp(mdp, actions_or_pi, g):
    """``g + pi * y`` with ``(I - gamma P_pi)^T y = gamma T^T g``, densely."""
    n_s, n_a = mdp.n_states, mdp.n_actions
    t = mdp.continuation_matrix
    t = t.toarray() if hasattr(t, "toarray") else np.asarray(t)
    pi = actions_or_pi if actions_or_pi.ndim == 2 else _one_hot(actions_or_pi, n_a)
    p_pi = np.einsum("sa,sat->st", pi, t.reshape(n_s, n_a, n_s))
    y = np.linalg.solve((np.eye(n_s) - mdp.discount * p_pi).T, mdp.discount * t.T @ g.ravel())
    return g + pi * y[:, None]


@pytest.mark.parametrize("mode", ALL)
def test_q_star_op_outputs_q_and_its_policy(mode, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=29, sparse=False, discount=0.9)
    x = rng.normal(size=(mdp.n_states, mdp.n_actions))
    r = pt.matrix("r")
    q = q_star(mdp, r)
    node = q.owner
    assert isinstance(node.op, QStar) and len(node.outputs) == 2 and q is node.outputs[0]
    f = pytensor.function([r], node.outputs, mode=mode)
    got_q, got_pi = (np.asarray(v) for v in f(x))
    ref = P.policy_iteration(mdp, x)
    np.testing.assert_allclose(got_q, ref, atol=1e-10)
    np.testing.assert_array_equal(got_pi, _one_hot(_greedy(ref), mdp.n_actions))
    qs = q_star(mdp, r, bellman="soft", beta=1.5)
    f = pytensor.function([r], qs.owner.outputs, mode=mode)
    got_q, got_pi = (np.asarray(v) for v in f(x))
    pi = np.exp(1.5 * (got_q - got_q.max(axis=1, keepdims=True)))
    np.testing.assert_allclose(got_pi, pi / pi.sum(axis=1, keepdims=True), atol=1e-12)
    # the policy is not differentiable
    with pytest.raises(DisconnectedInputError):
        pt.grad(node.outputs[1].sum(), r)


@pytest.mark.parametrize("mode", ALL)
def test_gradient_starts_from_the_policy_it_is_given_not_a_cache(mode, rng):
    """The gradient of the solution (Q, policy) of one reward, evaluated after the
    backend's state moved on to another reward's solution, is still that solution's exact
    vector-Jacobian product; with a tie in Q, each optimal policy gives its own."""
    mdp = envs.random_mdp(9, 3, 3, rng=30, sparse=False, discount=0.9)
    r1, r2, _q1, _q2 = _two_policies(mdp, rng)
    r = pt.vector("r")
    node = q_star(mdp, r).owner
    fwd = pytensor.function([r], node.outputs, mode=mode)
    grad = _grad_at(mdp, mode)
    g = rng.normal(size=(mdp.n_states, mdp.n_actions))
    q1, pi1 = (np.asarray(v) for v in fwd(r1))
    fwd(r2)  # the state now holds another solution
    W.clear_warm_start()
    r1_sa = np.repeat(r1[:, None], mdp.n_actions, axis=1)
    got = np.asarray(grad(r1_sa, q1, pi1, g))
    np.testing.assert_allclose(got, _exact_vjp(mdp, _greedy(q1), g), rtol=1e-8, atol=1e-10)
    # a tie: a state-action reward that makes two actions of state 0 equal
    pi_b = pi1.copy()
    other = (_greedy(q1)[0] + 1) % mdp.n_actions
    pi_b[0] = 0.0
    pi_b[0, other] = 1.0
    q_tie = q1.copy()
    q_tie[0, other] = q_tie[0, _greedy(q1)[0]]
    for pi in (pi1, pi_b):
        got = np.asarray(grad(r1_sa, q_tie, pi, g))
        want = _exact_vjp(mdp, _greedy(pi), g)
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("mode", ALL)
def test_soft_gradient_matches_central_differences_after_the_state_moved(mode, rng):
    mdp = envs.random_mdp(9, 3, 3, rng=31, sparse=False, discount=0.9)
    x, y = rng.normal(size=(2, mdp.n_states))
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    r = pt.vector("r")
    q = q_star(mdp, r, bellman="soft", beta=1.5)
    loss = (q * w).sum()
    f = pytensor.function([r], loss, mode=mode)
    fg = pytensor.function([r], pt.grad(loss, r), mode=mode)
    f(y)
    got = np.asarray(fg(x))
    h = 1e-5
    eye = np.eye(mdp.n_states)

    def exact(z):  # an independent solver for the differences
        return float((P.soft_policy_iteration(mdp, z, beta=1.5) * w).sum())

    want = np.array([(exact(x + h * e) - exact(x - h * e)) / (2 * h) for e in eye])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)


# ---------------------------------------------------------------------- invalid values
@pytest.mark.parametrize("mode", ALL)
def test_invalid_runtime_values_follow_one_rule(mode):
    """A non-finite reward or beta: a NaN Q everywhere. A discount outside [0, 1) or a
    non-positive beta: ValueError where the backend can raise (C, numba), NaN inside
    jitted JAX code."""
    mdp = envs.gridworld(3, 3, slip=0.1)
    r, gamma, beta = pt.vector("r"), pt.scalar("gamma"), pt.scalar("beta")
    f_hard = pytensor.function([r, gamma], q_star(mdp, r, discount=gamma), mode=mode)
    f_soft = pytensor.function([r, beta], q_star(mdp, r, bellman="soft", beta=beta), mode=mode)
    x = np.zeros(mdp.n_states)
    bad = x.copy()
    bad[0] = np.inf
    assert np.all(np.isnan(np.asarray(f_hard(bad, 0.9))))
    assert np.all(np.isnan(np.asarray(f_soft(bad, 1.0))))
    assert np.all(np.isnan(np.asarray(f_soft(x, np.nan))))
    for call, match in (
        (lambda: f_hard(x, 1.0), "discount"),
        (lambda: f_hard(x, -0.1), "discount"),
        (lambda: f_hard(x, np.nan), "discount"),
        (lambda: f_soft(x, 0.0), "beta"),
        (lambda: f_soft(x, -1.0), "beta"),
    ):
        if mode == "JAX":
            assert np.all(np.isnan(np.asarray(call())))
        else:
            with pytest.raises(ValueError, match=match):
                call()
    # after the refusals, valid values give the independent planners' Q
    y = np.linspace(-0.5, 0.5, mdp.n_states)
    np.testing.assert_allclose(
        np.asarray(f_hard(y, mdp.discount)), P.policy_iteration(mdp, y), rtol=1e-8, atol=1e-8
    )
    np.testing.assert_allclose(
        np.asarray(f_soft(y, 1.5)),
        P.soft_policy_iteration(mdp, y, beta=1.5),
        rtol=1e-8,
        atol=1e-8,
    )
    # constants are refused when the graph is built, on every backend
    with pytest.raises(ValueError, match="discount"):
        q_star(mdp, r, discount=1.0)
    with pytest.raises(ValueError, match="beta"):
        q_star(mdp, r, bellman="soft", beta=0.0)


def test_the_c_backends_former_warm_start_functions_still_work():
    from pymc_birl.ops import q_star_op

    mdp = envs.chain(4)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r))
    q_star_op.clear_cache()
    assert q_star_op.last_solution() is None
    f(np.arange(4.0))
    sol = q_star_op.last_solution()
    np.testing.assert_allclose(sol.q, P.policy_iteration(mdp, np.arange(4.0)), atol=1e-10)
    saved = q_star_op.warm_start_state()
    q_star_op.clear_cache()
    q_star_op.set_warm_start_state(saved)
    f(np.arange(4.0))
    assert W.last_solver_stats().warm and W.last_solver_stats().iterations == 1
