"""ValueWalk's value-space parametrisation of the BIRL posterior (Bajgar et al. 2024).

Instead of the reward, the sampler moves the value function and the reward is read back
from the Bellman equation, so no MDP is solved inside the loop.

State rewards, free ``V (S,)``
    ``Q(s, a) = R(s) + gamma (T V)(s, a)`` and ``V(s) = softmax-value_a Q(s, a)`` give
    ``R(s) = V(s) - (1 / beta) logsumexp_a(beta gamma (T V)(s, a))`` (soft) or
    ``R(s) = V(s) - gamma max_a (T V)(s, a)`` (hard). The map ``V -> R`` is a bijection of
    ``R^S``; the likelihood needs only ``Q - R(s)``, i.e. ``beta gamma (T V)(s, .)``.
State-action rewards, free ``Q (S, A)``
    ``R = Q - gamma T V(Q)``, a bijection of ``R^{S x A}``.

In both cases the Jacobian is ``I - gamma T_c E_pi`` (or ``I - gamma E_pi T_c``) whose
determinant equals ``det(I - gamma P_pi)`` (Sylvester's identity), an ``S x S`` matrix with
``pi`` the Boltzmann (soft) or greedy (hard) policy. The model adds ``log det`` so that the
posterior over ``R`` is exactly the reward-space posterior under the same prior. With the
hard operator the log-determinant is piecewise constant in the values (the greedy policy
jumps); the soft operator's is smooth, which NUTS needs.
"""

from __future__ import annotations

import numpy as np
import pytensor.tensor as pt
import scipy.sparse as sp
from pytensor.tensor.variable import TensorVariable

from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.tabular import TabularMDP

__all__ = ["expected_next_values", "soft_or_hard_values"]


def expected_next_values(mdp: TabularMDP, values: TensorVariable) -> pt.TensorVariable:
    """``(T_c V)(s, a)`` as an ``(S, A)`` tensor.

    For sparse MDPs a gather over the stored transitions rather than a ``pytensor.sparse``
    product, so that every backend (C, numba, JAX) compiles it: the transitions are padded
    to a fixed number per row (``(S*A) x k`` indices, ``k`` the largest row count), or, when
    a few long rows would make that padding wasteful, scatter-added row by row.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP whose continuation matrix ``T_c`` (``(S * A, S)``, dense or sparse) is used.
    values : TensorVariable, shape (S,)
        A state-value function ``V``. (The old order ``expected_next_values(values, mdp)``
        still works, with a ``FutureWarning``.)

    Returns
    -------
    TensorVariable, shape (S, A)
        ``sum_s' T_c[(s, a), s'] V(s')``, the expected value of the next state (``T_c``'s
        rows of terminal states are zero, so those states' entries are 0).
    """
    mdp, values = mdp_first("expected_next_values", mdp, values, "values")
    t = mdp.continuation_matrix
    n_sa = mdp.n_states * mdp.n_actions
    if not sp.issparse(t):
        flat = pt.dot(pt.as_tensor_variable(np.asarray(t)), values)
        return flat.reshape((mdp.n_states, mdp.n_actions))
    t = sp.csr_matrix(t)
    t.sum_duplicates()
    counts = np.diff(t.indptr)
    width = int(counts.max(initial=0))
    rows = np.repeat(np.arange(n_sa), counts)
    if width * n_sa <= 2 * t.nnz + n_sa:
        slot = np.arange(t.nnz) - np.repeat(t.indptr[:-1], counts)
        cols = np.zeros((n_sa, max(width, 1)), dtype=np.int64)
        weights = np.zeros((n_sa, max(width, 1)))
        cols[rows, slot] = t.indices
        weights[rows, slot] = t.data
        flat = (pt.as_tensor_variable(weights) * values[pt.as_tensor_variable(cols)]).sum(axis=1)
    else:
        contrib = pt.as_tensor_variable(t.data) * values[pt.as_tensor_variable(t.indices)]
        flat = pt.inc_subtensor(pt.zeros(n_sa)[pt.as_tensor_variable(rows)], contrib)
    return flat.reshape((mdp.n_states, mdp.n_actions))


def soft_or_hard_values(
    q: TensorVariable, bellman: str, beta: float | TensorVariable
) -> pt.TensorVariable:
    """``V(s)`` from ``Q(s, .)``: max (hard) or ``(1/beta) logsumexp(beta Q)`` (soft).

    Parameters
    ----------
    q : TensorVariable, shape (S, A)
        Q-values.
    bellman : {"hard", "soft"}
        The Bellman operator: ``"hard"`` takes the max over actions; anything else is
        treated as ``"soft"``.
    beta : float or TensorVariable
        Inverse temperature of the soft operator (positive; unused by the hard one).

    Returns
    -------
    TensorVariable, shape (S,)
        ``V(s)``.
    """
    if bellman == "hard":
        return q.max(axis=1)
    return pt.logsumexp(beta * q, axis=1) / beta
