"""Banded LU and selected inversion for ``log det(I - gamma P_pi)`` and its policy gradient.

ValueWalk's log-Jacobian needs ``log det M`` with ``M = I - gamma P_pi`` and, for its gradient,
the entries ``(M^{-1})[s', s]`` where ``s'`` is a successor of ``s``. Forming ``M^{-1}`` densely
costs ``O(S^3)``. Here the states are reordered once per MDP (reverse Cuthill-McKee on the union
of the actions' transition patterns) so that ``M`` is banded with half-bandwidth ``b`` for *every*
policy; the LU without pivoting (``M`` is a nonsingular M-matrix: positive pivots, no growth)
stays inside the band, and the Takahashi recurrences give ``M^{-1}`` inside the band, which
contains every entry the gradient needs. Cost ``O(S b^2)`` time, ``O(S b)`` memory: for a
``k x k`` gridworld ``b`` is about ``k``.

Takahashi recurrences, with ``M = L D U`` (unit triangular ``L``, ``U``) and ``Z = M^{-1}``:
``U Z = D^{-1} L^{-1}`` and ``Z L = U^{-1} D^{-1}``; the right-hand sides vanish above
(resp. below) the diagonal, so for ``i`` from ``S - 1`` down to 0 and ``i < j <= i + b``:

    Z[i, j] = - sum_{k > i} U[i, k] Z[k, j]
    Z[j, i] = - sum_{k > i} Z[j, k] L[k, i]
    Z[i, i] = 1 / D[i] - sum_{k > i} U[i, k] Z[k, i]

with every ``Z`` on the right inside the band and already computed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

__all__ = ["BandPlan", "band_plan", "band_logdet", "band_logdet_and_grad"]


@dataclass(frozen=True)
class BandPlan:
    """The reordering of one MDP's states and the transitions in CSR form."""

    n_states: int
    n_actions: int
    bandwidth: int
    new_of_old: np.ndarray  # position of each state in the banded order
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray

    def kernel_args(self, gamma: float) -> tuple:
        """``(indptr, indices, data, new_of_old, n_s, n_a, b, gamma)``: the leading arguments of
        the jitted kernels, in their order."""
        return (
            self.indptr,
            self.indices,
            self.data,
            self.new_of_old,
            self.n_states,
            self.n_actions,
            self.bandwidth,
            float(gamma),
        )


def band_plan(continuation_matrix, n_states: int, n_actions: int) -> BandPlan:
    """Reorder the states (RCM) so that ``I - gamma P_pi`` is banded for every policy."""
    t = sp.csr_matrix(continuation_matrix)
    t.sum_duplicates()
    rows = np.repeat(np.arange(t.shape[0]) // n_actions, np.diff(t.indptr))
    pattern = sp.csr_matrix((np.ones(rows.size), (rows, t.indices)), shape=(n_states, n_states))
    pattern = (pattern + pattern.T + sp.identity(n_states, format="csr")).tocsr()
    order = reverse_cuthill_mckee(pattern, symmetric_mode=True)
    new_of_old = np.empty(n_states, dtype=np.int64)
    new_of_old[order] = np.arange(n_states)
    width = int(np.abs(new_of_old[rows] - new_of_old[t.indices]).max(initial=0))
    return BandPlan(
        n_states,
        n_actions,
        width,
        new_of_old,
        t.indptr.astype(np.int64),
        t.indices.astype(np.int64),
        t.data.astype(np.float64),
    )


@numba.njit(cache=True)
def _band_factor(indptr, indices, data, new_of_old, n_s, n_a, b, gamma, policy):
    """LU (no pivoting) of ``I - gamma P_pi`` in band storage ``f[i, b + j - i]``; L is
    unit lower (stored below the diagonal), U upper with the pivots on the diagonal."""
    w = 2 * b + 1
    f = np.zeros((n_s, w))
    for s in range(n_s):
        i = new_of_old[s]
        f[i, b] += 1.0
        for a in range(n_a):
            p = policy[s, a]
            if p != 0.0:
                r = s * n_a + a
                for k in range(indptr[r], indptr[r + 1]):
                    j = new_of_old[indices[k]]
                    f[i, b + j - i] -= gamma * p * data[k]
    for k in range(n_s):
        pivot = f[k, b]
        if not pivot > 0.0:
            return f, False
        last = min(k + b, n_s - 1)
        for i in range(k + 1, last + 1):
            lik = f[i, b + k - i] / pivot
            f[i, b + k - i] = lik
            if lik != 0.0:
                for j in range(k + 1, last + 1):
                    f[i, b + j - i] -= lik * f[k, b + j - k]
    return f, True


@numba.njit(cache=True)
def _band_logdet(f, n_s, b):
    out = 0.0
    for i in range(n_s):
        out += np.log(f[i, b])
    return out


@numba.njit(cache=True)
def _band_inverse(f, n_s, b):
    """``M^{-1}`` inside the band, from the band LU ``f`` (Takahashi recurrences)."""
    z = np.zeros((n_s, 2 * b + 1))
    for i in range(n_s - 1, -1, -1):
        d = f[i, b]
        last = min(i + b, n_s - 1)
        for j in range(last, i, -1):
            acc = 0.0  # Z[i, j] = -sum_k (U[i, k] / D[i]) Z[k, j]
            for k in range(i + 1, last + 1):
                if abs(k - j) <= b:
                    acc += f[i, b + k - i] * z[k, b + j - k]
            z[i, b + j - i] = -acc / d
            acc = 0.0  # Z[j, i] = -sum_k Z[j, k] L[k, i]
            for k in range(i + 1, last + 1):
                if abs(j - k) <= b:
                    acc += z[j, b + k - j] * f[k, b + i - k]
            z[j, b + i - j] = -acc
        acc = 0.0
        for k in range(i + 1, last + 1):
            acc += f[i, b + k - i] * z[k, b + i - k]
        z[i, b] = 1.0 / d - acc / d
    return z


@numba.njit(cache=True)
def _band_gradient(z, indptr, indices, data, new_of_old, n_s, n_a, b, gamma):
    """``d log det M / d pi(s, a) = -gamma sum_s' T_c[(s, a), s'] (M^{-1})[s', s]``."""
    g = np.zeros((n_s, n_a))
    for s in range(n_s):
        i = new_of_old[s]
        for a in range(n_a):
            r = s * n_a + a
            acc = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                j = new_of_old[indices[k]]
                acc += data[k] * z[j, b + i - j]
            g[s, a] = -gamma * acc
    return g


def _factor(plan: BandPlan, gamma: float, policy: np.ndarray):
    policy = np.ascontiguousarray(policy, dtype=np.float64)
    if policy.shape != (plan.n_states, plan.n_actions):
        raise ValueError(
            f"policy must have shape {(plan.n_states, plan.n_actions)}, got {policy.shape}"
        )
    return _band_factor(*plan.kernel_args(gamma), policy)


def band_logdet(plan: BandPlan, gamma: float, policy: np.ndarray) -> float:
    """``log det(I - gamma P_pi)``."""
    f, ok = _factor(plan, gamma, policy)
    if not ok:
        raise FloatingPointError("I - gamma P_pi has a nonpositive pivot (is T stochastic?)")
    return float(_band_logdet(f, plan.n_states, plan.bandwidth))


def band_logdet_and_grad(
    plan: BandPlan, gamma: float, policy: np.ndarray
) -> tuple[float, np.ndarray]:
    """``log det(I - gamma P_pi)`` and its gradient with respect to ``policy (S, A)``."""
    n_s, n_a, b = plan.n_states, plan.n_actions, plan.bandwidth
    f, ok = _factor(plan, gamma, policy)
    if not ok:
        raise FloatingPointError("I - gamma P_pi has a nonpositive pivot (is T stochastic?)")
    z = _band_inverse(f, n_s, b)
    g = _band_gradient(
        z, plan.indptr, plan.indices, plan.data, plan.new_of_old, n_s, n_a, b, float(gamma)
    )
    return float(_band_logdet(f, n_s, b)), g
