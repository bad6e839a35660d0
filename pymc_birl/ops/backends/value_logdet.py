"""numba and JAX implementations of ValueWalk's log-determinant Ops.

The value parametrisation (:mod:`pymc_birl.ops.logdet_op`) adds
``log det(I - gamma P_pi)`` to the model, computed by
:class:`~pymc_birl.ops.logdet_op.PolicyLogDet` and differentiated by
``PolicyLogDetGrad``. Their ``perform`` methods use scipy (sparse LU); these
implementations let nutpie (numba) and numpyro / blackjax (JAX) run the same models natively.

numba uses the banded LU and selected inversion of ``pymc_birl.ops._band_logdet``
(``O(S b^2)`` for half-bandwidth ``b`` after a reverse Cuthill-McKee reordering; the Python
path uses it too when numba is installed); where the band would be too wide it forms
``I - gamma P_pi`` densely and calls LAPACK through ``np.linalg`` (``slogdet``, ``inv``). JAX
forms the matrix densely and differentiates ``jnp.linalg.slogdet`` (dense linear algebra is
what accelerators do well), so it has the dense path's limit of
``value_parametrization.MAX_LOGDET_GRAD_STATES`` states.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["register_numba", "register_jax"]

_NUMBA_REGISTERED = False
_JAX_REGISTERED = False
# Bumped whenever the numba code below changes (part of pytensor's cache key).
_NUMBA_VERSION = 2


def _csr_parts(op) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The continuation matrix ``T_c ((S*A) x S)`` of the Op's MDP as CSR arrays."""
    t = sp.csr_matrix(op.mdp.continuation_matrix)
    t.sum_duplicates()
    return t.indptr.astype(np.int64), t.indices.astype(np.int64), t.data.astype(np.float64)


def _check_size(op) -> None:
    from pymc_birl.ops.logdet_op import MAX_LOGDET_GRAD_STATES

    n_s = op.mdp.n_states
    if n_s > MAX_LOGDET_GRAD_STATES:
        raise ValueError(
            f"the value parametrisation's log-determinant is implemented for at most "
            f"{MAX_LOGDET_GRAD_STATES} states in the numba and JAX backends (this MDP has {n_s})"
        )


# ---------------------------------------------------------------------- numba
def register_numba() -> None:
    """Register the numba implementations of ``PolicyLogDet`` and ``PolicyLogDetGrad``."""
    global _NUMBA_REGISTERED
    if _NUMBA_REGISTERED:
        return
    from pytensor.link.numba.dispatch.basic import register_funcify_default_op_cache_key

    from pymc_birl.ops.logdet_op import PolicyLogDet, PolicyLogDetGrad

    @register_funcify_default_op_cache_key(PolicyLogDet)
    def numba_funcify_PolicyLogDet(op, node=None, **kwargs):
        return _numba_logdet(op), _NUMBA_VERSION

    @register_funcify_default_op_cache_key(PolicyLogDetGrad)
    def numba_funcify_PolicyLogDetGrad(op, node=None, **kwargs):
        return _numba_logdet_grad(op), _NUMBA_VERSION

    _NUMBA_REGISTERED = True


def _numba_policy_matrix(op):
    """A jitted ``policy (S, A) -> I - gamma P_pi (S, S)`` for the Op's MDP."""
    import numba

    _check_size(op)
    indptr, indices, data = _csr_parts(op)
    n_s, n_a, gamma = op.mdp.n_states, op.mdp.n_actions, float(op.mdp.discount)

    @numba.njit(cache=False)
    def policy_matrix(policy):
        m = np.zeros((n_s, n_s))
        for s in range(n_s):
            for a in range(n_a):
                p = policy[s, a]
                if p != 0.0:
                    r = s * n_a + a
                    for k in range(indptr[r], indptr[r + 1]):
                        m[s, indices[k]] -= gamma * p * data[k]
            m[s, s] += 1.0
        return m

    return policy_matrix


def _numba_banded(op):
    """The banded kernels' arguments for the Op's MDP, or ``None`` (band too wide)."""
    from pymc_birl.ops.logdet_op import _band_plan

    plan = _band_plan(op.mdp)
    if plan is None:
        return None
    return plan.kernel_args(op.mdp.discount)


def _numba_logdet(op):
    from pytensor.link.numba.dispatch import basic as numba_basic

    banded = _numba_banded(op)
    if banded is not None:
        from pymc_birl.ops import _band_logdet as BL

        indptr, indices, data, new_of_old, n_s, n_a, b, gamma = banded

        @numba_basic.numba_njit
        def policy_logdet_banded(policy):
            f, _ok = BL._band_factor(indptr, indices, data, new_of_old, n_s, n_a, b, gamma, policy)
            return np.array(BL._band_logdet(f, n_s, b), dtype=np.float64)

        return policy_logdet_banded

    policy_matrix = _numba_policy_matrix(op)

    @numba_basic.numba_njit
    def policy_logdet(policy):
        # I - gamma P_pi is a nonsingular M-matrix: det > 0, so sign is always +1
        sign, logdet = np.linalg.slogdet(policy_matrix(policy))
        return np.array(logdet, dtype=np.float64)

    return policy_logdet


def _numba_logdet_grad(op):
    from pytensor.link.numba.dispatch import basic as numba_basic

    banded = _numba_banded(op)
    if banded is not None:
        from pymc_birl.ops import _band_logdet as BL

        indptr, indices, data, new_of_old, n_s, n_a, b, gamma = banded

        @numba_basic.numba_njit
        def policy_logdet_grad_banded(policy):
            f, _ok = BL._band_factor(indptr, indices, data, new_of_old, n_s, n_a, b, gamma, policy)
            z = BL._band_inverse(f, n_s, b)
            return BL._band_gradient(z, indptr, indices, data, new_of_old, n_s, n_a, b, gamma)

        return policy_logdet_grad_banded

    policy_matrix = _numba_policy_matrix(op)
    indptr, indices, data = _csr_parts(op)
    n_s, n_a, gamma = op.mdp.n_states, op.mdp.n_actions, float(op.mdp.discount)

    @numba_basic.numba_njit
    def policy_logdet_grad(policy):
        # d log det M / d pi(s, a) = -gamma sum_s' T_c[(s, a), s'] (M^{-1})[s', s]
        m_inv = np.linalg.inv(policy_matrix(policy))
        out = np.zeros((n_s, n_a))
        for s in range(n_s):
            for a in range(n_a):
                r = s * n_a + a
                acc = 0.0
                for k in range(indptr[r], indptr[r + 1]):
                    acc += data[k] * m_inv[indices[k], s]
                out[s, a] = -gamma * acc
        return out

    return policy_logdet_grad


# ---------------------------------------------------------------------- JAX
def register_jax() -> None:
    """Register the JAX implementations of ``PolicyLogDet`` and ``PolicyLogDetGrad``."""
    global _JAX_REGISTERED
    if _JAX_REGISTERED:
        return
    from pytensor.link.jax.dispatch import jax_funcify

    from pymc_birl.ops.logdet_op import PolicyLogDet, PolicyLogDetGrad

    @jax_funcify.register(PolicyLogDet)
    def jax_funcify_PolicyLogDet(op, node=None, **kwargs):
        return _jax_logdet(op)

    @jax_funcify.register(PolicyLogDetGrad)
    def jax_funcify_PolicyLogDetGrad(op, node=None, **kwargs):
        import jax

        return jax.grad(_jax_logdet(op))

    _JAX_REGISTERED = True


def _jax_logdet(op):
    """A pure-JAX ``policy (S, A) -> log det(I - gamma P_pi)`` (static shapes, no callbacks)."""
    import jax.numpy as jnp

    _check_size(op)
    indptr, indices, data = _csr_parts(op)
    n_s, n_a, gamma = op.mdp.n_states, op.mdp.n_actions, float(op.mdp.discount)
    rows = np.repeat(np.arange(n_s * n_a), np.diff(indptr))
    row_state, row_action = rows // n_a, rows % n_a
    eye = np.eye(n_s)

    def policy_logdet(policy):
        weights = gamma * data * policy[row_state, row_action]
        m = jnp.asarray(eye).at[row_state, indices].add(-weights)
        _sign, logdet = jnp.linalg.slogdet(m)
        return logdet

    return policy_logdet
