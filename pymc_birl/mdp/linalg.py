"""Policy transition matrices and factorisations of ``I - gamma P_pi``.

Shared by the planners (policy evaluation, occupancies), the ``q_star`` Op's solver and its
adjoint, and the value parametrisation's log-determinant.
"""

from __future__ import annotations

from typing import Any, TypeAlias, cast

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike

__all__ = [
    "PolicyFactor",
    "LowRankUpdatedFactor",
    "DENSE_LU_MAX_STATES",
    "MAX_LOW_RANK_ROWS",
    "policy_matrix",
    "policy_matrix_of_actions",
]

# A dense ndarray or a scipy.sparse matrix (scipy ships no type hints, so the sparse half is Any
# to mypy; the alias still tells a reader what is accepted).
Matrix: TypeAlias = np.ndarray | sp.spmatrix | sp.sparray

# Below this many states a dense LAPACK LU beats SuperLU (the matrix is small and the
# sparse bookkeeping dominates); above it, dense memory and S^3 time take over.
DENSE_LU_MAX_STATES = 200


class PolicyFactor:
    """LU factorisation of ``M = I - gamma * P_pi`` for solves with ``M`` and ``M^T``.

    The forward solver evaluates a policy with ``M x = b``; the implicit-function gradient
    needs ``M^T y = c`` with the same policy, so one factorisation serves both.

    Parameters
    ----------
    p_pi : ndarray or scipy.sparse matrix, shape (S, S)
        The policy's state-to-state transitions (terminal rows zero).
    discount : float
        gamma. Sparse ``p_pi`` with more than ``DENSE_LU_MAX_STATES`` states gets a
        SuperLU factorisation, anything else a dense LAPACK LU.
    """

    __slots__ = ("_dense", "_lu", "n", "p_pi")

    def __init__(self, p_pi: Matrix, discount: float) -> None:
        n = p_pi.shape[0]
        self.n = n
        self.p_pi = p_pi
        if sp.issparse(p_pi) and n > DENSE_LU_MAX_STATES:
            m = sp.identity(n, format="csc") - discount * sp.csc_matrix(p_pi)
            self._dense = False
            self._lu = spla.splu(m, permc_spec="COLAMD")
        else:
            # issparse is no type guard: the cast tells mypy that this branch has a sparse matrix
            p = cast(Any, p_pi).toarray() if sp.issparse(p_pi) else np.asarray(p_pi)
            m = np.eye(n) - discount * p
            self._dense = True
            self._lu = sla.lu_factor(m, check_finite=False)

    def solve(self, rhs: ArrayLike, *, transpose: bool = False) -> np.ndarray:
        """Solve ``M x = rhs`` (or ``M^T x = rhs`` when ``transpose``).

        Parameters
        ----------
        rhs : array_like, shape (S,) or (S, k)
            Right-hand side(s).
        transpose : bool
            Solve with ``M^T`` instead of ``M``.

        Returns
        -------
        ndarray
            ``x``, shaped like ``rhs``.
        """
        if self._dense:
            return sla.lu_solve(self._lu, rhs, trans=1 if transpose else 0, check_finite=False)
        return self._lu.solve(np.ascontiguousarray(rhs), trans="T" if transpose else "N")

    @property
    def is_sparse(self) -> bool:
        """Whether the factorisation is SuperLU's (sparse) rather than LAPACK's."""
        return not self._dense


# A rank-k update costs k extra solves with the base factor; past this many changed rows a
# fresh factorisation is cheaper.
MAX_LOW_RANK_ROWS = 24


class LowRankUpdatedFactor:
    """Solves with ``M' = M - gamma (P' - P)`` where ``P'`` and ``P`` differ in a few rows.

    A policy-iteration step changes the action in a handful of states; instead of a new LU,
    the Woodbury identity corrects solves with the base factor of ``M``:
    ``M' = M + U W`` with ``U = I[:, rows]`` and ``W = -gamma (P' - P)[rows]``, so
    ``M'^{-1} b = x - Z (I + W Z)^{-1} W x`` with ``x = M^{-1} b`` and ``Z = M^{-1} U``.
    The transposed solve uses ``Y = M^{-T} W^T`` in the same way. Exact up to rounding.

    Parameters
    ----------
    base : PolicyFactor
        The factorisation of ``M``.
    rows : ndarray of int, shape (k,)
        The states whose rows of ``P`` changed.
    delta_rows : array_like or scipy.sparse matrix, shape (k, S)
        ``gamma (P' - P)[rows]``, already scaled by gamma.
    """

    __slots__ = ("base", "rows", "_w", "_z", "_c", "_y", "_ct", "n")

    def __init__(
        self, base: PolicyFactor, rows: np.ndarray, delta_rows: ArrayLike | sp.spmatrix
    ) -> None:
        self.base = base
        self.n = base.n
        self.rows = rows
        self._w = -sp.csr_matrix(delta_rows)  # already scaled by gamma by the caller
        k = rows.size
        unit = np.zeros((base.n, k))
        unit[rows, np.arange(k)] = 1.0
        self._z = base.solve(unit)
        self._c = sla.lu_factor(np.eye(k) + self._w @ self._z, check_finite=False)
        # the transposed solve's terms, built on its first use
        self._y: np.ndarray | None = None
        self._ct: Any = None

    def solve(self, rhs: ArrayLike, *, transpose: bool = False) -> np.ndarray:
        """Solve ``M' x = rhs`` (or ``M'^T x = rhs`` when ``transpose``).

        Parameters
        ----------
        rhs : array_like, shape (S,) or (S, k)
            Right-hand side(s).
        transpose : bool
            Solve with ``M'^T`` instead of ``M'``.

        Returns
        -------
        ndarray
            ``x``, shaped like ``rhs``.
        """
        if not transpose:
            x = self.base.solve(rhs)
            corr = sla.lu_solve(self._c, self._w @ x, check_finite=False)
            return x - self._z @ corr
        if self._y is None:
            self._y = self.base.solve(self._w.T.toarray(), transpose=True)
            k = self.rows.size
            self._ct = sla.lu_factor(np.eye(k) + self._y[self.rows], check_finite=False)
        y = self.base.solve(rhs, transpose=True)
        corr = sla.lu_solve(self._ct, y[self.rows], check_finite=False)
        return y - self._y @ corr


def policy_matrix(t_cont: Matrix, policy: np.ndarray) -> Matrix:
    """``P_pi(s, s') = sum_a pi(a | s) T(s, a, s')`` from ``(S * A, S)`` dynamics.

    Parameters
    ----------
    t_cont : ndarray or scipy.sparse matrix of shape (S * A, S)
        Continuation dynamics (terminal rows zero).
    policy : ndarray of shape (S, A)
        Action probabilities.

    Returns
    -------
    ndarray or scipy.sparse matrix of shape (S, S)
        Sparse when ``t_cont`` is.
    """
    n_s, n_a = policy.shape
    if sp.issparse(t_cont):
        weights = sp.csr_matrix(
            (policy.ravel(), np.arange(n_s * n_a), np.arange(0, n_s * n_a + 1, n_a)),
            shape=(n_s, n_s * n_a),
        )
        return weights @ t_cont
    return np.einsum("sa,sat->st", policy, t_cont.reshape(n_s, n_a, -1))


def policy_matrix_of_actions(t_cont: Matrix, actions: np.ndarray, n_actions: int) -> Matrix:
    """``P_pi`` of a deterministic policy: the rows ``(s, actions[s])`` of ``t_cont``.

    Parameters
    ----------
    t_cont : ndarray or scipy.sparse matrix of shape (S * A, S)
        Continuation dynamics (terminal rows zero).
    actions : ndarray of shape (S,)
        Integer actions.
    n_actions : int
        ``A``, the row stride of ``t_cont``.

    Returns
    -------
    ndarray or scipy.sparse matrix of shape (S, S)
        Sparse when ``t_cont`` is.
    """
    rows = np.arange(actions.size) * n_actions + actions
    return t_cont[rows]
