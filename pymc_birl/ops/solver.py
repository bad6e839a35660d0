"""The ``q_star`` Op's exact Bellman solver, warm-started from the previous solution.

Policy iteration (hard operator) and Newton's method (soft), each step one exact policy
evaluation with a factorisation of ``I - gamma P_pi`` that the gradient reuses. The public
planners of :mod:`pymc_birl.mdp.planning` solve the same equations from scratch; this module
adds what a sampler needs: warm starts from an earlier :class:`BellmanSolution`, reuse of its
LU factor while the policy is unchanged, low-rank updates when a few actions change, and the
implicit-function vector-Jacobian product.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from pymc_birl.mdp.linalg import (
    MAX_LOW_RANK_ROWS,
    LowRankUpdatedFactor,
    PolicyFactor,
    policy_matrix,
    policy_matrix_of_actions,
)
from pymc_birl.mdp.planning import ConvergenceError, boltzmann_policy, soft_values

__all__ = [
    "BellmanSolution",
    "hard_policy_iteration",
    "soft_newton_iteration",
    "solve_bellman",
    "implicit_vjp",
]

Bellman = Literal["hard", "soft"]


@dataclass
class BellmanSolution:
    """The fixed point of a Bellman equation and what its gradient needs.

    Attributes
    ----------
    q : ndarray (S, A)
    v : ndarray (S,)
    policy : ndarray (S, A)
        The greedy (hard: one-hot, first maximiser) or Boltzmann (soft) policy of ``q``.
    n_iter : int
        Policy-iteration / Newton iterations used.
    """

    q: np.ndarray
    v: np.ndarray
    policy: np.ndarray
    n_iter: int
    t_cont: Any = field(repr=False)
    discount: float = field(repr=False)
    _factor: PolicyFactor | LowRankUpdatedFactor | None = field(default=None, repr=False)
    base_actions: np.ndarray | None = field(default=None, repr=False)

    @property
    def factor(self) -> PolicyFactor:
        """LU factor of ``I - gamma P_pi`` for the solution's policy (computed on demand)."""
        if self._factor is None:
            self._factor = PolicyFactor(policy_matrix(self.t_cont, self.policy), self.discount)
        return self._factor


def _one_hot(actions: np.ndarray, n_a: int) -> np.ndarray:
    out = np.zeros((actions.size, n_a))
    out[np.arange(actions.size), actions] = 1.0
    return out


def _next_values(t_cont: Any, v: np.ndarray, n_s: int, n_a: int) -> np.ndarray:
    return np.asarray(t_cont @ v).reshape(n_s, n_a)


def hard_policy_iteration(
    t_cont: Any,
    discount: float,
    reward: np.ndarray,
    *,
    q_init: np.ndarray | None = None,
    previous: BellmanSolution | None = None,
    max_iter: int = 1000,
) -> BellmanSolution:
    """Howard's policy iteration on raw arrays (``t_cont`` is ``(S * A, S)``).

    ``previous`` (a solution for the same dynamics and discount) warm-starts from its policy
    and reuses its LU factor while the policy is unchanged: ``I - gamma P_pi`` depends on the
    policy only, not on the reward.
    """
    n_s, n_a = reward.shape
    base: PolicyFactor | None = None
    base_actions: np.ndarray | None = None
    if previous is not None:
        actions = np.argmax(previous.policy, axis=1)
        prev = previous._factor
        if prev is not None and previous.t_cont is t_cont and previous.discount == discount:
            base = prev.base if isinstance(prev, LowRankUpdatedFactor) else prev
            base_actions = previous.base_actions
    else:
        actions = np.argmax(reward if q_init is None else q_init, axis=1)
    rows_s = np.arange(n_s)
    for it in range(1, max_iter + 1):
        factor = None
        if base is not None:
            changed = np.flatnonzero(actions != base_actions)
            if changed.size == 0:
                factor = base
            elif base.is_sparse and changed.size <= MAX_LOW_RANK_ROWS:
                delta = discount * (
                    t_cont[changed * n_a + actions[changed]]
                    - t_cont[changed * n_a + base_actions[changed]]
                )
                factor = LowRankUpdatedFactor(base, changed, delta)
        if factor is None:
            factor = PolicyFactor(policy_matrix_of_actions(t_cont, actions, n_a), discount)
            base, base_actions = factor, actions.copy()
        v = factor.solve(reward[rows_s, actions])
        q = reward + discount * _next_values(t_cont, v, n_s, n_a)
        best = np.argmax(q, axis=1)
        # Keep the current action unless another is better by more than rounding: without
        # this, ties make the policy flip between equivalent actions forever.
        slack = 1e-12 * max(1.0, float(np.abs(q).max()))
        improve = q[rows_s, best] > q[rows_s, actions] + slack
        if not improve.any():
            return BellmanSolution(
                q=q,
                v=q[rows_s, actions],
                policy=_one_hot(actions, n_a),
                n_iter=it,
                t_cont=t_cont,
                discount=discount,
                _factor=factor,
                base_actions=base_actions,
            )
        actions = np.where(improve, best, actions)
    raise ConvergenceError(f"policy iteration did not converge in max_iter={max_iter} iterations")


def soft_newton_iteration(
    t_cont: Any,
    discount: float,
    reward: np.ndarray,
    beta: float,
    *,
    q_init: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 200,
) -> BellmanSolution:
    """Newton's method on the soft Bellman equation (soft policy iteration).

    Each step evaluates the Boltzmann policy of the current values exactly, which is the
    Newton step for ``V = (1/beta) logsumexp(beta (R + gamma T V))``; it converges
    monotonically and then quadratically. ``tol`` bounds the sup-norm Bellman residual,
    relative to ``max(1, |V|)``.
    """
    n_s, n_a = reward.shape
    if q_init is None:
        v = np.zeros(n_s)
    else:
        v = soft_values(q_init, beta)
    last = np.inf
    for it in range(1, max_iter + 1):
        q = reward + discount * _next_values(t_cont, v, n_s, n_a)
        v_new = soft_values(q, beta)
        scale = max(1.0, float(np.abs(v_new).max()))
        residual = np.abs(v_new - v).max() / scale
        # Quadratic convergence makes a tight tolerance cheap (one more step at most); stop
        # early only when rounding keeps the residual from shrinking any further.
        stalled = residual < 1e-9 and residual > 0.5 * last
        last = residual
        if residual <= tol or stalled:
            # The factor for this final policy is built only if a gradient asks for it.
            return BellmanSolution(
                q=q,
                v=v_new,
                policy=boltzmann_policy(q, beta),
                n_iter=it - 1,
                t_cont=t_cont,
                discount=discount,
            )
        pi = boltzmann_policy(q, beta)
        p_pi = policy_matrix(t_cont, pi)
        factor = PolicyFactor(p_pi, discount)
        v = factor.solve(v_new - discount * np.asarray(p_pi @ v).ravel())
    raise ConvergenceError(
        f"soft Newton iteration did not converge in max_iter={max_iter} iterations"
    )


def solve_bellman(
    t_cont: Any,
    discount: float,
    reward: np.ndarray,
    *,
    bellman: Bellman = "hard",
    beta: float = 1.0,
    q_init: np.ndarray | None = None,
    previous: BellmanSolution | None = None,
    tol: float = 1e-13,
    max_iter: int | None = None,
) -> BellmanSolution:
    """Exact fixed point of the hard or soft Bellman equation on raw arrays.

    This is the solver behind :func:`policy_iteration`, :func:`soft_policy_iteration` and the
    ``q_star`` Op: policy iteration (hard) or Newton's method (soft), each step one exact
    policy evaluation by LU; ``q_init`` or ``previous`` (an earlier solution) warm-starts it.
    """
    if bellman == "hard":
        return hard_policy_iteration(
            t_cont, discount, reward, q_init=q_init, previous=previous, max_iter=max_iter or 1000
        )
    if previous is not None and q_init is None:
        q_init = previous.q
    if bellman == "soft":
        return soft_newton_iteration(
            t_cont, discount, reward, beta, q_init=q_init, tol=tol, max_iter=max_iter or 200
        )
    raise ValueError(f"bellman must be 'hard' or 'soft', got {bellman!r}")


def implicit_vjp(
    sol: BellmanSolution,
    g_q: np.ndarray,
    t_cont: Any,
    discount: float,
    beta: float,
    bellman: str,
) -> tuple[np.ndarray, float, float]:
    """Cotangents of reward, discount and beta for the cotangent ``g_q`` of Q.

    Returns ``(lambda, g_discount, g_beta)``: ``lambda`` (S, A), the adjoint of the
    fixed-point equation, is the reward's cotangent and also gives the transitions'.
    """
    n_s, n_a = g_q.shape
    g = np.asarray(g_q, dtype=float)
    rhs = discount * np.asarray(t_cont.T @ g.ravel()).ravel()
    y = sol.factor.solve(rhs, transpose=True)
    lam = g + sol.policy * y[:, None]
    tv = np.asarray(t_cont @ sol.v).reshape(n_s, n_a)
    g_gamma = float((lam * tv).sum())
    g_beta = 0.0
    if bellman == "soft":
        with np.errstate(divide="ignore", invalid="ignore"):
            logp = np.where(sol.policy > 0, np.log(sol.policy), 0.0)
        entropy = -(sol.policy * logp).sum(axis=1)
        dv_dbeta = -entropy / beta**2
        g_beta = float(discount * (lam.ravel() @ np.asarray(t_cont @ dv_dbeta).ravel()))
    return lam, g_gamma, g_beta
