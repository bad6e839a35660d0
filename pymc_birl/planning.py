"""Planners for tabular MDPs: value iteration, policy iteration, evaluation, occupancy.

All planners take dense or sparse :class:`~pymc_birl.TabularMDP` alike and a reward of shape
``(S,)``, ``(S, A)`` or a feature-weight vector (see :func:`reward_matrix`).

Two Bellman operators are offered:

- ``bellman="hard"``: ``V(s) = max_a Q(s, a)``, the Bellman optimality equation.
- ``bellman="soft"``: ``V(s) = (1 / beta) log sum_a exp(beta Q(s, a))``, the MaxEnt (soft)
  Bellman equation; it tends to the hard one as ``beta`` grows.

In both, ``Q(s, a) = R(s, a) + gamma * sum_s' T(s, a, s') V(s')``, with terminal states paying
their own reward once (see :class:`~pymc_birl.TabularMDP`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from pymc_birl.linalg import MAX_LOW_RANK_ROWS, LowRankUpdatedFactor, PolicyFactor
from pymc_birl.mdp import TabularMDP

__all__ = [
    "ConvergenceError",
    "BellmanSolution",
    "reward_matrix",
    "reward_from_features",
    "value_iteration",
    "policy_iteration",
    "soft_policy_iteration",
    "policy_evaluation",
    "boltzmann_policy",
    "greedy_policy",
    "soft_values",
    "state_occupancy",
    "state_action_occupancy",
    "bellman_residual",
    "solve_bellman",
]

_log = logging.getLogger("pymc_birl")

Bellman = Literal["hard", "soft"]


class ConvergenceError(RuntimeError):
    """A planner did not reach its tolerance within ``max_iter`` iterations."""


# ---------------------------------------------------------------------- rewards
def reward_from_features(mdp: TabularMDP, weights: Any) -> np.ndarray:
    """``feature_matrix @ weights`` as an ``(S, A)`` reward matrix."""
    if mdp.feature_matrix is None:
        raise ValueError("reward_from_features: the MDP has no feature_matrix")
    weights = np.asarray(weights, dtype=float)
    if weights.shape != (mdp.n_features,):
        raise ValueError(
            f"weights must have shape ({mdp.n_features},) to match feature_matrix, "
            f"got {weights.shape}"
        )
    r = mdp.feature_matrix @ weights
    if r.ndim == 1:
        r = np.repeat(r[:, None], mdp.n_actions, axis=1)
    return r


def reward_matrix(mdp: TabularMDP, reward: Any) -> np.ndarray:
    """Turn a reward into the ``(S, A)`` matrix every planner uses.

    Parameters
    ----------
    mdp : TabularMDP
    reward : array_like
        ``(S,)``: a state reward, paid for every action in that state; ``(S, A)``: a
        state-action reward; ``(F,)`` with ``F != S``: weights for ``mdp.feature_matrix``.
        When ``F == S`` a length-``S`` vector is ambiguous: it is read as a state reward, and
        :func:`reward_from_features` must be called explicitly for weights.

    Returns
    -------
    ndarray of shape (S, A)
    """
    r = np.asarray(reward, dtype=float)
    n_s, n_a = mdp.n_states, mdp.n_actions
    if r.ndim == 1 and r.shape[0] == n_s:
        out = np.repeat(r[:, None], n_a, axis=1)
    elif r.shape == (n_s, n_a):
        out = np.array(r)
    elif r.ndim == 1 and mdp.feature_matrix is not None and r.shape[0] == mdp.n_features:
        out = reward_from_features(mdp, r)
    else:
        feat = f", or ({mdp.n_features},) feature weights" if mdp.n_features else ""
        raise ValueError(f"reward must have shape ({n_s},) or ({n_s}, {n_a}){feat}; got {r.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError("reward contains non-finite values")
    return out


# ---------------------------------------------------------------------- policies
def soft_values(q: np.ndarray, beta: float) -> np.ndarray:
    """``(1 / beta) logsumexp(beta * q)`` over actions, stable for large ``beta * q``."""
    m = q.max(axis=1)
    return m + np.log(np.exp(beta * (q - m[:, None])).sum(axis=1)) / beta


def boltzmann_policy(q: Any, beta: float) -> np.ndarray:
    """The Boltzmann (softmax) policy ``pi(a | s) ∝ exp(beta * q(s, a))``.

    ``beta = inf`` gives the greedy policy, uniform over tied maximisers; ``beta = 0`` the
    uniform policy.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.planning import boltzmann_policy
    >>> boltzmann_policy(np.array([[0.0, np.log(3.0)]]), 1.0).round(3)
    array([[0.25, 0.75]])
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise ValueError(f"q must have shape (S, A), got {q.shape}")
    beta = float(beta)
    if beta < 0 or np.isnan(beta):
        raise ValueError(f"beta must be non-negative, got {beta}")
    if np.isinf(beta):
        best = q >= q.max(axis=1, keepdims=True) - 1e-12 * np.maximum(
            1.0, np.abs(q).max(axis=1, keepdims=True)
        )
        return best / best.sum(axis=1, keepdims=True)
    z = beta * (q - q.max(axis=1, keepdims=True))
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def greedy_policy(q: Any) -> np.ndarray:
    """Deterministic greedy policy: for each state the first maximising action, shape (S,)."""
    q = np.asarray(q)
    if q.ndim != 2:
        raise ValueError(f"q must have shape (S, A), got {q.shape}")
    return np.argmax(q, axis=1)


def _as_policy_matrix(mdp: TabularMDP, policy: Any) -> np.ndarray:
    policy = np.asarray(policy)
    n_s, n_a = mdp.n_states, mdp.n_actions
    if policy.ndim == 1:
        if policy.shape != (n_s,) or not np.issubdtype(policy.dtype, np.integer):
            raise ValueError(
                f"a deterministic policy must be ({n_s},) integer actions, got "
                f"{policy.shape} {policy.dtype}"
            )
        if policy.min() < 0 or policy.max() >= n_a:
            raise ValueError(f"policy actions must lie in [0, {n_a})")
        out = np.zeros((n_s, n_a))
        out[np.arange(n_s), policy] = 1.0
        return out
    if policy.shape != (n_s, n_a):
        raise ValueError(f"policy must have shape ({n_s},) or ({n_s}, {n_a}), got {policy.shape}")
    policy = policy.astype(float)
    if np.any(policy < 0) or np.any(np.abs(policy.sum(axis=1) - 1) > 1e-8):
        raise ValueError("policy rows must be probabilities that sum to 1")
    return policy


# ---------------------------------------------------------------------- the core solvers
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
            self._factor = PolicyFactor(
                _policy_matrix_from_probs(self.t_cont, self.policy), self.discount
            )
        return self._factor


def _policy_matrix_from_probs(t_cont: Any, policy: np.ndarray) -> Any:
    n_s, n_a = policy.shape
    if sp.issparse(t_cont):
        weights = sp.csr_matrix(
            (policy.ravel(), np.arange(n_s * n_a), np.arange(0, n_s * n_a + 1, n_a)),
            shape=(n_s, n_s * n_a),
        )
        return weights @ t_cont
    return np.einsum("sa,sat->st", policy, t_cont.reshape(n_s, n_a, -1))


def _policy_matrix_from_actions(t_cont: Any, actions: np.ndarray, n_a: int) -> Any:
    rows = np.arange(actions.size) * n_a + actions
    return t_cont[rows]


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
            factor = PolicyFactor(_policy_matrix_from_actions(t_cont, actions, n_a), discount)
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
        p_pi = _policy_matrix_from_probs(t_cont, pi)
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


# ---------------------------------------------------------------------- public planners
def _check_bellman(bellman: str, beta: float) -> float:
    if bellman not in ("hard", "soft"):
        raise ValueError(f"bellman must be 'hard' or 'soft', got {bellman!r}")
    beta = float(beta)
    if bellman == "soft" and not (beta > 0 and np.isfinite(beta)):
        raise ValueError(f"beta must be a positive finite number for bellman='soft', got {beta}")
    return beta


def value_iteration(
    mdp: TabularMDP,
    reward: Any,
    *,
    bellman: Bellman = "hard",
    beta: float = 1.0,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    q_init: Any = None,
) -> np.ndarray:
    """Q-values by value iteration (successive Bellman sweeps).

    Parameters
    ----------
    mdp : TabularMDP
    reward : array_like
        See :func:`reward_matrix`.
    bellman : {"hard", "soft"}
    beta : float
        Inverse temperature of the soft operator (ignored for ``"hard"``).
    tol : float
        Stop once the sup-norm distance of Q to the fixed point is provably below ``tol``
        (from the contraction bound on successive iterates; at least 64 ulps of ``|Q|``).
    max_iter : int
        Raise :class:`ConvergenceError` if the tolerance is not reached by then.
    q_init : array_like (S, A), optional
        Starting Q (zeros by default).

    Returns
    -------
    ndarray of shape (S, A)

    Examples
    --------
    >>> from pymc_birl import envs
    >>> from pymc_birl.planning import value_iteration, policy_iteration
    >>> import numpy as np
    >>> mdp = envs.chain(4, discount=0.9)
    >>> q = value_iteration(mdp, [0.0, 0.0, 0.0, 1.0])
    >>> bool(np.allclose(q, policy_iteration(mdp, [0.0, 0.0, 0.0, 1.0]), atol=1e-8))
    True
    """
    beta = _check_bellman(bellman, beta)
    r = reward_matrix(mdp, reward)
    n_s, n_a = r.shape
    q = np.zeros_like(r) if q_init is None else np.array(q_init, dtype=float)
    if q.shape != r.shape:
        raise ValueError(f"q_init must have shape {r.shape}, got {q.shape}")
    t_cont, gamma = mdp.continuation_matrix, mdp.discount
    # ||Q_{k+1} - Q*|| <= gamma / (1 - gamma) ||Q_{k+1} - Q_k|| (contraction), so this stop
    # bounds the distance to the fixed point by tol; the floor keeps huge Q (|Q| ~ 1e5) from
    # chasing rounding noise.
    ratio = gamma / (1.0 - gamma)
    for it in range(1, max_iter + 1):
        v = q.max(axis=1) if bellman == "hard" else soft_values(q, beta)
        q_new = r + gamma * _next_values(t_cont, v, n_s, n_a)
        delta = np.abs(q_new - q).max()
        q = q_new
        floor = 64 * np.finfo(float).eps * float(np.abs(q).max())
        if ratio * delta <= max(tol, floor):
            _log.debug("value iteration converged in %d sweeps", it)
            return q
    raise ConvergenceError(
        f"value iteration did not reach tol={tol} in max_iter={max_iter} sweeps "
        f"(last change {delta:.3g})"
    )


def policy_iteration(
    mdp: TabularMDP,
    reward: Any,
    *,
    q_init: Any = None,
    max_iter: int = 1000,
    return_policy: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Optimal Q-values (hard Bellman operator) by Howard's policy iteration.

    Each iteration evaluates the current deterministic policy exactly with one LU solve
    (sparse for sparse MDPs), so the result satisfies the Bellman optimality equation to
    rounding error.

    Parameters
    ----------
    mdp : TabularMDP
    reward : array_like
        See :func:`reward_matrix`.
    q_init : array_like (S, A), optional
        Warm start: the first policy is greedy in ``q_init`` (else in the reward).
    max_iter : int
    return_policy : bool
        Also return the optimal deterministic policy, shape (S,).

    Returns
    -------
    q : ndarray (S, A)
    policy : ndarray (S,), only if ``return_policy``
    """
    r = reward_matrix(mdp, reward)
    sol = hard_policy_iteration(
        mdp.continuation_matrix,
        mdp.discount,
        r,
        q_init=None if q_init is None else np.asarray(q_init, dtype=float),
        max_iter=max_iter,
    )
    if return_policy:
        return sol.q, np.argmax(sol.policy, axis=1)
    return sol.q


def soft_policy_iteration(
    mdp: TabularMDP,
    reward: Any,
    *,
    beta: float = 1.0,
    tol: float = 1e-13,
    max_iter: int = 200,
    q_init: Any = None,
) -> np.ndarray:
    """Soft (MaxEnt) Q-values by Newton's method / soft policy iteration.

    Converges in a handful of exact policy evaluations where soft value iteration needs
    hundreds of sweeps; the result is the same fixed point.
    """
    beta = _check_bellman("soft", beta)
    r = reward_matrix(mdp, reward)
    return soft_newton_iteration(
        mdp.continuation_matrix,
        mdp.discount,
        r,
        beta,
        q_init=None if q_init is None else np.asarray(q_init, dtype=float),
        tol=tol,
        max_iter=max_iter,
    ).q


def policy_evaluation(mdp: TabularMDP, reward: Any, policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """Exact value of a policy: ``V^pi = (I - gamma P_pi)^{-1} r_pi`` and ``Q^pi``.

    Parameters
    ----------
    mdp : TabularMDP
    reward : array_like
        See :func:`reward_matrix`.
    policy : array_like
        ``(S,)`` integer actions or ``(S, A)`` action probabilities.

    Returns
    -------
    v : ndarray (S,)
    q : ndarray (S, A)
    """
    r = reward_matrix(mdp, reward)
    pi = _as_policy_matrix(mdp, policy)
    t_cont = mdp.continuation_matrix
    factor = PolicyFactor(_policy_matrix_from_probs(t_cont, pi), mdp.discount)
    v = factor.solve((pi * r).sum(axis=1))
    q = r + mdp.discount * _next_values(t_cont, v, mdp.n_states, mdp.n_actions)
    return v, q


def state_occupancy(mdp: TabularMDP, policy: Any, *, initial_state_dist: Any = None) -> np.ndarray:
    """Discounted state occupancy ``d(s) = sum_t gamma^t P(s_t = s)`` under ``policy``.

    ``d^T = mu^T (I - gamma P_pi)^{-1}`` with the start distribution ``mu``. Without terminal
    states it sums to ``mass(mu) / (1 - gamma)``; a terminal state is counted once per visit
    (the episode ends there), so with terminal states the sum is smaller. In every case the
    expected discounted return is ``sum_s d(s) sum_a pi(a | s) R(s, a)``, which equals
    ``mu @ V^pi``.

    Parameters
    ----------
    mdp : TabularMDP
    policy : array_like
        ``(S,)`` integer actions or ``(S, A)`` probabilities.
    initial_state_dist : array_like (S,), optional
        Defaults to ``mdp.initial_state_dist``.
    """
    pi = _as_policy_matrix(mdp, policy)
    mu = (
        mdp.initial_state_dist
        if initial_state_dist is None
        else np.asarray(initial_state_dist, dtype=float)
    )
    if mu.shape != (mdp.n_states,):
        raise ValueError(f"initial_state_dist must have shape ({mdp.n_states},), got {mu.shape}")
    factor = PolicyFactor(_policy_matrix_from_probs(mdp.continuation_matrix, pi), mdp.discount)
    return factor.solve(mu, transpose=True)


def state_action_occupancy(
    mdp: TabularMDP, policy: Any, *, initial_state_dist: Any = None
) -> np.ndarray:
    """Discounted state-action occupancy ``d(s, a) = d(s) pi(a | s)``, shape (S, A)."""
    pi = _as_policy_matrix(mdp, policy)
    return state_occupancy(mdp, pi, initial_state_dist=initial_state_dist)[:, None] * pi


def bellman_residual(
    mdp: TabularMDP, reward: Any, q: Any, *, bellman: Bellman = "hard", beta: float = 1.0
) -> float:
    """Sup-norm of ``Q - (R + gamma T V(Q))``: zero exactly at the fixed point."""
    beta = _check_bellman(bellman, beta)
    r = reward_matrix(mdp, reward)
    q = np.asarray(q, dtype=float)
    v = q.max(axis=1) if bellman == "hard" else soft_values(q, beta)
    target = r + mdp.discount * mdp.expected_next(v)
    return float(np.abs(q - target).max())
