"""The numba solver: warm calls give exact answers, the stale-factor rule keeps GMRES short,
and the kernels of the soft solves match their definitions."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import envs, q_star
from pymc_birl import planning as P
from pymc_birl.ops.solver import solver_config


def test_warm_hard_calls_patch_the_factor_where_actions_flipped(rng):
    """A NUTS-like random walk of state rewards flips a few dozen actions per step. The old
    policy's ILU factor would then cost many more GMRES iterations than a new one, and a
    new one costs a whole factorisation; the solver refactors only the rows near the flips
    instead. Each answer is still the exact Q*."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends import numba as NB

    mdp = envs.gridworld(100, 100, slip=0.1, discount=0.95)  # 10^4 states: ILU + GMRES
    assert mdp.n_states > solver_config().numba_dense_max_states
    r = pt.vector("r")
    q = q_star(mdp, r)
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([r], [q, pt.grad((q * w).sum(), r)], mode="NUMBA")
    x = rng.normal(scale=0.3, size=mdp.n_states)
    NB.clear_cache()
    f(x)
    for _ in range(3):  # into the warm regime
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
    (before,) = NB.solver_stats().values()
    n_calls, flips = 12, []
    last = np.argmax(got_q, axis=1)
    for _ in range(n_calls):
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
        assert P.bellman_residual(mdp, x, got_q) < 1e-9
        policy = np.argmax(got_q, axis=1)
        flips.append(int((policy != last).sum()))
        last = policy
    (after,) = NB.solver_stats().values()
    assert np.median(flips) >= 10  # the walk does flip actions: the rule is exercised
    per_solve = (after["krylov_iterations"] - before["krylov_iterations"]) / (
        after["solves"] - before["solves"]
    )
    # measured: 3.6 per solve (patched or renewed factors); 5.3 when the factor was renewed
    # only past 500 changed rows
    assert per_solve < 4.5
    assert after["patches"] - before["patches"] >= n_calls  # a patch or more per call
    assert after["factorizations"] - before["factorizations"] <= 1


def test_merged_policy_rows_match_the_policy_average_of_transitions(rng):
    """GMRES of a stochastic policy runs on P_pi's rows merged once per solve: they must be
    sum_a pi(a|s) T(s, a, .) (checked densely), with each successor stored once."""
    pytest.importorskip("numba")
    import scipy.sparse as sp

    from pymc_birl.ops.backends.numba import kernels as K

    mdp = envs.gridworld(6, 5, slip=0.2, discount=0.9, sparse=True)
    n_s, n_a = mdp.n_states, mdp.n_actions
    t = sp.csr_matrix(mdp.continuation_matrix)
    t.sort_indices()
    probs = rng.dirichlet(np.ones(n_a), size=n_s)
    probs[3] = np.eye(n_a)[1]  # a deterministic row: zero weights are skipped
    ip, ix, dx = (
        np.asarray(a, dtype=d)
        for a, d in ((t.indptr, np.int64), (t.indices, np.int64), (t.data, float))
    )
    pp, pi, px = K.policy_csr(ip, ix, dx, n_a, False, np.zeros(0, np.int64), probs.ravel(), n_s)
    merged = sp.csr_matrix((px, pi, pp), shape=(n_s, n_s))
    dense_t = t.toarray().reshape(n_s, n_a, n_s)
    expected = np.einsum("sa,sat->st", probs, dense_t)
    np.testing.assert_allclose(merged.toarray(), expected, rtol=0, atol=1e-15)
    for s in range(n_s):  # each successor once per row
        cols = pi[pp[s] : pp[s + 1]]
        assert len(set(cols.tolist())) == cols.size
        assert cols.size == np.count_nonzero(expected[s])


def test_soft_values_and_policy_match_logsumexp_and_softmax(rng):
    pytest.importorskip("numba")
    from scipy.special import logsumexp, softmax

    from pymc_birl.ops.backends.numba import kernels as K

    n_s, n_a, beta = 7, 3, 2.5
    q = rng.normal(scale=40.0, size=n_s * n_a)  # large: the max must be shifted out
    v, p = np.empty(n_s), np.empty(n_s * n_a)
    K.soft_values_and_policy(q, n_s, n_a, beta, v, p)
    qs = q.reshape(n_s, n_a)
    np.testing.assert_allclose(v, logsumexp(beta * qs, axis=1) / beta, rtol=1e-14)
    np.testing.assert_allclose(p.reshape(n_s, n_a), softmax(beta * qs, axis=1), rtol=1e-13)


def _gridworld_csr(side, discount):
    import scipy.sparse as sp

    mdp = envs.gridworld(side, side, slip=0.1, discount=discount, sparse=True)
    t = sp.csr_matrix(mdp.continuation_matrix)
    t.sort_indices()
    return mdp, t.indptr.astype(np.int64), t.indices.astype(np.int64), t.data.astype(float)


def _pools(factor):
    """A fresh ILUT factor in the solver's pool layout: (starts, ends, pool) per triangle."""
    lp, li, lx, up, ui, ux, ud, _ = factor
    return [lp[:-1].copy(), lp[1:].copy(), li, lx, up[:-1].copy(), up[1:].copy(), ui, ux, ud]


def _triangles(ls, le, li, lx, us, ue, ui, ux, ud):
    import scipy.sparse as sp

    def rows(start, end, idx, val):
        n = start.size
        ptr = np.concatenate([[0], np.cumsum(end - start)])
        spans = list(zip(start, end, strict=True))
        cols = np.concatenate([idx[a:b] for a, b in spans])
        vals = np.concatenate([val[a:b] for a, b in spans])
        return sp.csr_matrix((vals, cols, ptr), shape=(n, n)).toarray()

    return rows(ls, le, li, lx), rows(us, ue, ui, ux), ud


def test_patching_every_row_reproduces_a_fresh_factor(rng):
    """Refactoring every row of an old policy's factor, in place, is the new policy's ILUT
    factor entry for entry (the pools grow and are compacted on the way: the old factor
    leaves little room)."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends.numba import kernels as K

    mdp, ip, ix, dx = _gridworld_csr(12, 0.95)
    n, n_a, gamma = mdp.n_states, mdp.n_actions, 0.95
    old = rng.integers(n_a, size=n)
    new = rng.integers(n_a, size=n)
    none = np.zeros(0)

    def fresh(actions):
        m = K.policy_matrix_csr(ip, ix, dx, n_a, True, actions, none, gamma, n)
        return K.ilut(*m, n, solver_config().numba_ilu_drop)

    f_old, f_new = fresh(old), fresh(new)
    state = _pools(f_old)
    used = np.array([f_old[0][-1], f_old[3][-1]], dtype=np.int64)
    li, lx, ui, ux, reallocated = K.ilut_patch_rows(
        *state, used, np.arange(n), 0, ip, ix, dx, n_a, new, gamma, solver_config().numba_ilu_drop
    )
    assert reallocated
    ls, le, _, _, us, ue, _, _, ud = state
    got = _triangles(ls, le, li, lx, us, ue, ui, ux, ud)
    want = _triangles(*_pools(f_new))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-15)
    # the pools' used parts hold every live row (and the dead rows since the last compaction)
    assert np.sum(le - ls) <= used[0] <= li.size and np.sum(ue - us) <= used[1] <= ui.size
    assert le.max() <= used[0] and ue.max() <= used[1]


@pytest.mark.parametrize("n_flips", [5, 40])
def test_a_patched_factor_preconditions_almost_like_a_fresh_one(rng, n_flips):
    """After random action flips, GMRES with the factor patched near the flipped rows needs
    at most one iteration more than with a fresh factor, and fewer than with the stale one
    (measured at 900 states: 5 flips 6 / 6 / 9 iterations fresh / patched / stale; 40 flips
    6 / 7 / 26)."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends.numba import kernels as K
    from pymc_birl.ops.backends.numba import state as NS

    gamma = 0.95
    mdp, ip, ix, dx = _gridworld_csr(30, gamma)
    n, n_a = mdp.n_states, mdp.n_actions
    reward = rng.normal(scale=0.3, size=(n, n_a))
    old = np.argmax(P.policy_iteration(mdp, reward), axis=1).astype(np.int64)
    new = old.copy()
    flipped = np.sort(rng.choice(n, size=n_flips, replace=False))
    new[flipped] = (new[flipped] + rng.integers(1, n_a, size=n_flips)) % n_a
    b = reward[np.arange(n), new].copy()
    none = np.zeros(0)

    def iterations(pools):
        x = np.zeros(n)
        tol = solver_config().solve_rtol * (1.0 - gamma) * max(1.0, np.abs(b).max())
        its, ok = K.gmres(
            ip, ix, dx, n_a, True, new, none, gamma, False, NS.IluFactor(*pools), b, x, tol,
            solver_config().numba_gmres_cycles, solver_config().numba_gmres_restart,
        )  # fmt: skip
        assert ok
        v = np.linalg.solve(
            np.eye(n)
            - gamma * mdp.continuation_matrix.toarray().reshape(n, n_a, n)[np.arange(n), new],
            b,
        )
        np.testing.assert_allclose(x, v, rtol=0, atol=1e-9)
        return its

    def fresh(actions):
        m = K.policy_matrix_csr(ip, ix, dx, n_a, True, actions, none, gamma, n)
        return K.ilut(*m, n, solver_config().numba_ilu_drop)

    f_old = fresh(old)
    stale = iterations(_pools(f_old))
    patched_state = _pools(f_old)
    used = np.array([f_old[0][-1], f_old[3][-1]], dtype=np.int64)
    li, lx, ui, ux, _ = K.ilut_patch_rows(
        *patched_state,
        used,
        flipped,
        solver_config().numba_patch_depth,
        ip,
        ix,
        dx,
        n_a,
        new,
        gamma,
        solver_config().numba_ilu_drop,
    )
    patched_state[2], patched_state[3], patched_state[6], patched_state[7] = li, lx, ui, ux
    patched = iterations(patched_state)
    new_factor = iterations(_pools(fresh(new)))
    assert patched <= new_factor + 1
    assert patched < stale


def test_warm_soft_calls_stay_exact_with_loose_newton_steps(rng):
    """Newton's inner solves are only as accurate as sqrt(residual), on a stale factor:
    along a NUTS-sized random walk every soft Q is still the fixed point of the soft
    Bellman equation, and the gradient matches central differences of the same function."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends import numba as NB

    mdp = envs.gridworld(15, 15, slip=0.1, discount=0.9)  # 225 states: ILU + GMRES
    assert mdp.n_states > solver_config().numba_dense_max_states_soft
    beta = 5.0
    r = pt.vector("r")
    q = q_star(mdp, r, bellman="soft", beta=beta)
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([r], [q, pt.grad((q * w).sum(), r)], mode="NUMBA")
    x = rng.normal(scale=0.3, size=mdp.n_states)
    NB.clear_cache()
    f(x)
    for _ in range(8):
        x = x + rng.normal(scale=3e-2, size=x.size)
        got_q, got_g = f(x)
        assert P.bellman_residual(mdp, x, got_q, bellman="soft", beta=beta) < 1e-10
    d = rng.normal(size=x.size)
    h = 1e-5
    fd = ((f(x + h * d)[0] - f(x - h * d)[0]) * w).sum() / (2 * h)
    assert abs(got_g @ d - fd) < 1e-6 * max(1.0, abs(fd))


@pytest.mark.parametrize(
    ("side", "bellman", "dense"),
    [(8, "soft", True), (9, "soft", False), (9, "hard", True), (11, "hard", False)],
)
def test_the_solver_is_dense_up_to_each_operators_threshold(rng, side, bellman, dense):
    """The soft operator refactors at every Newton step, so it leaves the dense LU for ILUT +
    GMRES at fewer states than the hard one; either way the answer is the exact Q*."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends import numba as NB
    from pymc_birl.ops.backends.numba import state as NS

    mdp = envs.gridworld(side, side, slip=0.1, discount=0.9)
    limit = NS._dense_max_states(bellman)
    assert (mdp.n_states <= limit) == dense  # the cases straddle the thresholds
    r = pt.vector("r")
    q = q_star(mdp, r, bellman=bellman, beta=5.0)
    f = pytensor.function([r], q, mode="NUMBA")
    NB.clear_cache()
    x = rng.normal(scale=0.3, size=mdp.n_states)
    for _ in range(3):
        x = x + rng.normal(scale=3e-2, size=x.size)
        got = f(x)
        assert P.bellman_residual(mdp, x, got, bellman=bellman, beta=5.0) < 1e-10
    key = f"{bellman}:{mdp.n_states}x"
    (stats,) = [s for k, s in NB.solver_stats().items() if key in k]
    assert (stats["krylov_iterations"] == 0) == dense


@pytest.mark.parametrize("hard", [True, False])
@pytest.mark.parametrize("transpose", [False, True])
def test_the_residual_and_its_rounding_floor_match_their_definitions(rng, hard, transpose):
    """GMRES's convergence test reads ``r = b - M x`` and the floor
    ``16 eps max(|b| + |x| + gamma |P| |x|)`` from one pass over ``P``; both against dense
    products, for deterministic and stochastic policies and for ``M`` and ``M^T``."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends.numba import kernels as K

    gamma = 0.95
    mdp, ip, ix, dx = _gridworld_csr(6, gamma)
    n, n_a = mdp.n_states, mdp.n_actions
    t = mdp.continuation_matrix.toarray().reshape(n, n_a, n)
    if hard:
        actions = rng.integers(n_a, size=n).astype(np.int64)
        probs = np.zeros(0)
        p = t[np.arange(n), actions]
    else:
        actions = np.zeros(0, dtype=np.int64)
        probs = rng.dirichlet(np.ones(n_a), size=n)
        probs[rng.random(n) < 0.3, 0] = 0.0  # zero-probability actions are skipped
        probs /= probs.sum(axis=1, keepdims=True)
        p = np.einsum("sa,sat->st", probs, t)
        probs = probs.ravel()
    if transpose:
        p = p.T
    b, x = rng.normal(size=n), rng.normal(size=n)
    r, w = np.empty(2 * n), np.empty(n)
    rnorm, floor = K._residual(
        ip, ix, dx, n_a, hard, actions, probs, gamma, transpose, b, x, 0.0, r, w
    )  # fmt: skip
    want_r = b - (x - gamma * p @ x)
    np.testing.assert_allclose(r[:n], want_r, rtol=0, atol=1e-13)
    assert rnorm == pytest.approx(np.abs(want_r).max(), rel=1e-12)
    want_floor = (
        16 * np.finfo(float).eps * np.max(np.abs(b) + np.abs(x) + gamma * np.abs(p) @ np.abs(x))
    )
    assert floor == pytest.approx(want_floor, rel=1e-12)
    # within tol the floor is not needed and reported as 0
    assert (
        K._residual(ip, ix, dx, n_a, hard, actions, probs, gamma, transpose, b, x, 1e9, r, w)[1]
        == 0.0
    )


@pytest.mark.parametrize("bellman", ["hard", "soft"])
@pytest.mark.parametrize("side", [5, 15])  # dense LU, and ILU + GMRES
def test_the_next_forward_starts_from_the_gradients_product_with_t(rng, bellman, side):
    """The gradient computes T V of the forward's V (for d/d gamma); the state keeps it, and
    the next forward starts from it instead of multiplying again. It must be exactly T V,
    be dropped once V changes, and leave every answer the exact fixed point."""
    pytest.importorskip("numba")
    from pymc_birl.ops.backends import numba as NB
    from pymc_birl.ops.backends.numba import state as NS

    mdp = envs.gridworld(side, side, slip=0.1, discount=0.95)
    beta = 5.0
    r = pt.vector("r")
    q = q_star(mdp, r, bellman=bellman, beta=beta)
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    with_grad = pytensor.function([r], [q, pt.grad((q * w).sum(), r)], mode="NUMBA")
    forward_only = pytensor.function([r], q, mode="NUMBA")
    NB.clear_cache()
    import scipy.sparse as sp

    t = sp.csr_matrix(mdp.continuation_matrix).reshape(-1, mdp.n_states)

    def state():
        (states,) = NS._STATES.values()
        (entry,) = states.values()
        return entry.state

    x = rng.normal(scale=0.3, size=mdp.n_states)
    for step, fn in enumerate([with_grad, forward_only, forward_only, with_grad, with_grad]):
        x = x + rng.normal(scale=1e-2, size=x.size)
        out = fn(x)
        got_q = out[0] if fn is with_grad else out
        assert P.bellman_residual(mdp, x, got_q, bellman=bellman, beta=beta) < 1e-10, step
        st = state()
        if fn is with_grad:
            assert st.meta[0]["tv_valid"]
            np.testing.assert_allclose(st.tv, t @ st.v, rtol=0, atol=1e-12)
        else:
            assert not st.meta[0]["tv_valid"]
