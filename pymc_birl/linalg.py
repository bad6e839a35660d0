"""Factorisations of ``I - gamma P`` shared by policy evaluation and the Op's adjoint."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["PolicyFactor", "DENSE_LU_MAX_STATES"]

# Below this many states a dense LAPACK LU beats SuperLU (the matrix is small and the
# sparse bookkeeping dominates); above it, dense memory and S^3 time take over.
DENSE_LU_MAX_STATES = 200


class PolicyFactor:
    """LU factorisation of ``M = I - gamma * P_pi`` for solves with ``M`` and ``M^T``.

    The forward solver evaluates a policy with ``M x = b``; the implicit-function gradient
    needs ``M^T y = c`` with the same policy, so one factorisation serves both.
    """

    __slots__ = ("_dense", "_lu", "n")

    def __init__(self, p_pi: np.ndarray | sp.spmatrix, discount: float) -> None:
        n = p_pi.shape[0]
        self.n = n
        if sp.issparse(p_pi) and n > DENSE_LU_MAX_STATES:
            m = sp.identity(n, format="csc") - discount * sp.csc_matrix(p_pi)
            self._dense = False
            self._lu = spla.splu(m, permc_spec="COLAMD")
        else:
            p = p_pi.toarray() if sp.issparse(p_pi) else np.asarray(p_pi)
            m = np.eye(n) - discount * p
            self._dense = True
            self._lu = sla.lu_factor(m, check_finite=False)

    def solve(self, rhs: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """Solve ``M x = rhs`` (or ``M^T x = rhs`` when ``transpose``)."""
        if self._dense:
            return sla.lu_solve(self._lu, rhs, trans=1 if transpose else 0, check_finite=False)
        return self._lu.solve(np.ascontiguousarray(rhs), trans="T" if transpose else "N")
