"""``log det(I - gamma P_pi)`` as a differentiable Op: the Jacobian term of ValueWalk.

ValueWalk (Bajgar et al. 2024, :mod:`pymc_birl.model.value_parametrization`) samples the
value function and reads the reward back from the Bellman equation; the change of variables
adds ``log det(I - gamma P_pi)`` to the log-density, with ``pi`` the Boltzmann (soft) or
greedy (hard) policy. This module is that determinant and its gradient.
"""

from __future__ import annotations

import functools
import importlib.util
from typing import cast

import numpy as np
import pytensor.tensor as pt
import scipy.sparse as sp
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op
from pytensor.tensor import TensorLike

from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.linalg import PolicyFactor, policy_matrix
from pymc_birl.mdp.tabular import TabularMDP

__all__ = ["PolicyLogDet", "PolicyLogDetGrad", "policy_logdet", "MAX_LOGDET_GRAD_STATES"]

# The gradient of log det needs entries of M^{-1}. With numba installed they come from a
# banded LU and selected inversion (_band_plan below), in time and memory linear in S for a
# fixed bandwidth. Otherwise (and in JAX) M^{-1} is formed densely, up to this size; beyond it
# memory would be quadratic in S.
MAX_LOGDET_GRAD_STATES = 4000


class PolicyLogDet(Op):
    """``log det(I - gamma P_pi)`` for a policy ``pi (S, A)`` of a fixed MDP.

    The value uses the LU factor (sparse for sparse MDPs). The gradient is
    ``d/d pi(s, a) = -gamma sum_s' (M^{-1})[s', s] T_c[(s, a), s']``, formed from ``M^{-1}``.

    Use :func:`policy_logdet` rather than this class. The input is ``policy (S, A)``; the
    output is a float64 scalar.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP, which fixes ``gamma`` (its discount) and ``P_pi`` (from its continuation
        matrix ``T_c``, so terminal states' rows of ``P_pi`` are zero).
    """

    __props__ = ("mdp",)

    def __init__(self, mdp: TabularMDP) -> None:
        self.mdp = mdp

    def make_node(self, *inputs: TensorLike) -> Apply:
        (policy_in,) = inputs
        policy = pt.as_tensor_variable(policy_in).astype("float64")
        return Apply(self, [policy], [pt.scalar(dtype="float64")])

    def infer_shape(self, fgraph, node, input_shapes):
        return [()]

    def perform(self, node, inputs, output_storage):
        (policy,) = inputs
        plan = _band_plan(self.mdp)
        if plan is not None:
            from pymc_birl.ops._band_logdet import band_logdet

            output_storage[0][0] = np.asarray(band_logdet(plan, self.mdp.discount, policy))
            return
        output_storage[0][0] = np.asarray(_logdet(self.mdp, policy))

    def grad(self, inputs, output_grads):
        (policy,) = inputs
        (g,) = output_grads
        return [g * PolicyLogDetGrad(self.mdp)(policy)]


class PolicyLogDetGrad(Op):
    """Gradient of :class:`PolicyLogDet` with respect to the policy.

    The input is ``policy (S, A)``; the output, of the same shape, is
    ``d log det(I - gamma P_pi) / d pi(s, a) = -gamma sum_s' (M^{-1})[s', s] T_c[(s, a), s']``
    with ``M = I - gamma P_pi``. Without numba (or when the band is too wide) ``M^{-1}`` is
    formed densely, which is refused above :data:`MAX_LOGDET_GRAD_STATES` states.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP, as for :class:`PolicyLogDet`.
    """

    __props__ = ("mdp",)

    def __init__(self, mdp: TabularMDP) -> None:
        self.mdp = mdp

    def make_node(self, *inputs: TensorLike) -> Apply:
        (policy_in,) = inputs
        policy = pt.as_tensor_variable(policy_in).astype("float64")
        return Apply(self, [policy], [policy.type()])

    def infer_shape(self, fgraph, node, input_shapes):
        return [input_shapes[0]]

    def perform(self, node, inputs, output_storage):
        (policy,) = inputs
        mdp = self.mdp
        plan = _band_plan(mdp)
        if plan is not None:
            from pymc_birl.ops._band_logdet import band_logdet_and_grad

            output_storage[0][0] = band_logdet_and_grad(plan, mdp.discount, policy)[1]
            return
        n_s, n_a = mdp.n_states, mdp.n_actions
        if n_s > MAX_LOGDET_GRAD_STATES:
            raise ValueError(
                f"the value parametrisation's log-determinant gradient is implemented for at "
                f"most {MAX_LOGDET_GRAD_STATES} states (this MDP has {n_s})"
            )
        gamma = mdp.discount
        factor = PolicyFactor(policy_matrix(mdp.continuation_matrix, policy), gamma)
        m_inv = factor.solve(np.eye(n_s))  # M^{-1}
        t = mdp.continuation_matrix
        if sp.issparse(t):
            # entry (row=(s, a), col=s') of T_c times M^{-1}[s', s], summed over s'
            coo = t.tocoo()
            vals = coo.data * m_inv[coo.col, coo.row // n_a]
            out = np.bincount(coo.row, weights=vals, minlength=n_s * n_a)
        else:
            t3 = t.reshape(n_s, n_a, n_s)
            out = np.einsum("sat,ts->sa", t3, m_inv).ravel()
        output_storage[0][0] = (-gamma * out).reshape(n_s, n_a)


# The banded path (numba) is used while its band storage, S x (2b + 1) numbers for
# half-bandwidth b after reordering, stays below this many entries (400 MB).
MAX_BAND_ENTRIES = 50_000_000


@functools.lru_cache(maxsize=32)
def _band_plan(mdp: TabularMDP):
    """The banded-LU plan of ``mdp`` (see ``pymc_birl.ops._band_logdet``), or ``None``
    without numba or when the band would be too large; then the scipy path is used."""
    if importlib.util.find_spec("numba") is None:
        return None
    from pymc_birl.ops._band_logdet import band_plan

    plan = band_plan(mdp.continuation_matrix, mdp.n_states, mdp.n_actions)
    if mdp.n_states * (2 * plan.bandwidth + 1) > MAX_BAND_ENTRIES:
        return None
    return plan


def _logdet(mdp: TabularMDP, policy: np.ndarray) -> float:
    p = policy_matrix(mdp.continuation_matrix, policy)
    n = mdp.n_states
    if sp.issparse(p) and n > 200:
        import scipy.sparse.linalg as spla

        lu = spla.splu(sp.identity(n, format="csc") - mdp.discount * sp.csc_matrix(p))
        # I - gamma P is an M-matrix (strictly diagonally dominant): det > 0
        return float(np.log(np.abs(lu.U.diagonal())).sum() + np.log(np.abs(lu.L.diagonal())).sum())
    dense = p if isinstance(p, np.ndarray) else p.toarray()
    sign, logdet = np.linalg.slogdet(np.eye(n) - mdp.discount * dense)
    return float(logdet)


def policy_logdet(mdp: TabularMDP, policy: TensorLike) -> pt.TensorVariable:
    """``log det(I - gamma P_pi)`` as a differentiable pytensor expression.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP: ``gamma`` is its discount and ``P_pi[s, s'] = sum_a pi(s, a) T_c[(s, a), s']``
        with ``T_c`` its continuation matrix.
    policy : TensorLike, shape (S, A)
        A policy ``pi`` (rows are action probabilities), cast to float64. (The old order
        ``policy_logdet(policy, mdp)`` still works, with a ``FutureWarning``.)

    Returns
    -------
    TensorVariable
        A float64 scalar, differentiable with respect to ``policy``.
    """
    mdp, policy = mdp_first("policy_logdet", mdp, policy, "policy")
    return cast(pt.TensorVariable, PolicyLogDet(mdp)(policy))
