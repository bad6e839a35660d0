"""The numba solver: warm calls give exact answers, the stale-factor rule keeps GMRES short,
and the kernels of the soft solves match their definitions."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import envs, q_star
from pymc_birl import planning as P


def test_warm_hard_calls_renew_a_stale_factor(rng):
    """A NUTS-like random walk of state rewards flips a few dozen actions per step. The old
    policy's ILU factor would then cost many more GMRES iterations than a new one (measured:
    3 -> 11 iterations for 70 flipped rows at 10^4 states), so the solver renews it; each
    answer is still the exact Q*."""
    pytest.importorskip("numba")
    from pymc_birl.backends import numba_backend

    mdp = envs.gridworld(100, 100, slip=0.1, discount=0.95)  # 10^4 states: ILU + GMRES
    assert mdp.n_states > numba_backend.DENSE_MAX_STATES
    r = pt.vector("r")
    q = q_star(r, mdp)
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([r], [q, pt.grad((q * w).sum(), r)], mode="NUMBA")
    x = rng.normal(scale=0.3, size=mdp.n_states)
    numba_backend.clear_cache()
    f(x)
    for _ in range(3):  # into the warm regime
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
    (before,) = numba_backend.solver_stats().values()
    n_calls, flips = 12, []
    last = np.argmax(got_q, axis=1)
    for _ in range(n_calls):
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
        assert P.bellman_residual(mdp, x, got_q) < 1e-9
        policy = np.argmax(got_q, axis=1)
        flips.append(int((policy != last).sum()))
        last = policy
    (after,) = numba_backend.solver_stats().values()
    assert np.median(flips) >= 10  # the walk does flip actions: the rule is exercised
    per_solve = (after["krylov_iterations"] - before["krylov_iterations"]) / (
        after["solves"] - before["solves"]
    )
    # measured: 3.6 per solve; 5.3 with the old rule (renew only past 500 changed rows)
    assert per_solve < 4.5


def test_merged_policy_rows_match_the_policy_average_of_transitions(rng):
    """GMRES of a stochastic policy runs on P_pi's rows merged once per solve: they must be
    sum_a pi(a|s) T(s, a, .) (checked densely), with each successor stored once."""
    pytest.importorskip("numba")
    import scipy.sparse as sp

    from pymc_birl.backends import _numba_kernels as K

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

    from pymc_birl.backends import _numba_kernels as K

    n_s, n_a, beta = 7, 3, 2.5
    q = rng.normal(scale=40.0, size=n_s * n_a)  # large: the max must be shifted out
    v, p = np.empty(n_s), np.empty(n_s * n_a)
    K.soft_values_and_policy(q, n_s, n_a, beta, v, p)
    qs = q.reshape(n_s, n_a)
    np.testing.assert_allclose(v, logsumexp(beta * qs, axis=1) / beta, rtol=1e-14)
    np.testing.assert_allclose(p.reshape(n_s, n_a), softmax(beta * qs, axis=1), rtol=1e-13)
