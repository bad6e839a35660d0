"""The robot's belief over the reward parameter and its Bayesian update.

The robot observes the state, its own action and the human's action. The transition
``T(s' | s, a_H, a_R)`` does not depend on ``theta``, so only the human's action carries
information: ``b'(theta) ∝ P(a_H | s, theta, b) b(theta)``.

The human's action likelihood comes from her action values ``q[a_H, theta]`` (for instance
the bracketed term of the modified Bellman update): a rational human takes an argmax (ties
split evenly), a Boltzmann-rational human with inverse temperature ``beta`` takes ``a_H`` with
probability ``∝ exp(beta q[a_H, theta])``. Both come from
:func:`pymc_birl.mdp.planning.boltzmann_policy`.
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.mdp.planning import boltzmann_policy

__all__ = ["human_action_likelihood", "update_belief", "belief_update_from_values"]

_log = logging.getLogger("pymc_birl")

OnImpossible = Literal["keep", "raise"]


def _real_array(values: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if np.iscomplexobj(arr) or arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return arr


def _check_belief(belief: ArrayLike, name: str = "belief") -> np.ndarray:
    """A probability vector: finite, non-negative, summing to one up to rounding."""
    raw = _real_array(belief, name)
    b = raw.astype(float)
    if b.ndim != 1 or b.size == 0:
        raise ValueError(f"{name} must have shape (K,) with K >= 1, got {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b < 0):
        bad = int(np.flatnonzero(~np.isfinite(b) | (b < 0))[0])
        raise ValueError(
            f"{name} must be finite and non-negative; entry {bad} is {b[bad]} "
            "(a negative or NaN belief has no Bayesian update)"
        )
    # The rule of TabularMDP's rows: rounding of the input's dtype, K terms summed.
    eps = np.finfo(raw.dtype).eps if raw.dtype.kind == "f" else np.finfo(float).eps
    tol = max(1e-8, 256 * float(eps) * b.size)
    total = float(b.sum())
    if abs(total - 1.0) > tol:
        raise ValueError(f"{name} must sum to 1 (tolerance {tol:.3g}), it sums to {total:.12g}")
    return b


def human_action_likelihood(
    q_human: ArrayLike, *, beta: float = np.inf, available: ArrayLike | None = None
) -> np.ndarray:
    """``P(a_H | theta)`` of a rational or Boltzmann-rational human.

    Parameters
    ----------
    q_human : array_like, shape (A_H, K)
        The human's action values for each parameter (finite, real, non-empty).
    beta : float
        Inverse temperature: ``inf`` (default) is the rational (argmax) human, ties split
        evenly; ``0`` is uniformly random.
    available : array_like of bool, shape (A_H,), optional
        Available actions; the others get probability 0. A boolean mask (not 0/1 numbers).

    Returns
    -------
    ndarray, shape (A_H, K)
        Column ``k`` is the human's action distribution under ``theta_k``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import human_action_likelihood
    >>> q = np.array([[1.0, 0.0], [0.0, 0.0]])
    >>> human_action_likelihood(q).tolist()
    [[1.0, 0.5], [0.0, 0.5]]
    >>> human_action_likelihood(q, beta=np.log(3.0)).round(3).tolist()
    [[0.75, 0.5], [0.25, 0.5]]
    """
    q = _real_array(q_human, "q_human").astype(float)
    if q.ndim != 2 or q.size == 0:
        raise ValueError(f"q_human must have shape (A_H, K) with A_H, K >= 1, got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q_human contains non-finite values")
    if available is not None:
        avail = np.asarray(available)
        if avail.dtype.kind != "b":
            raise TypeError(f"available must be a boolean mask, got dtype {avail.dtype}")
        if avail.shape != (q.shape[0],):
            raise ValueError(f"available must have shape ({q.shape[0]},), got {avail.shape}")
        if not avail.any():
            raise ValueError("available must allow at least one action")
        full = np.zeros_like(q)
        full[avail] = boltzmann_policy(q[avail].T, beta).T
        return full
    return boltzmann_policy(q.T, beta).T


def update_belief(
    belief: ArrayLike, likelihood: ArrayLike, *, on_impossible: OnImpossible = "keep"
) -> np.ndarray:
    """Bayes' rule ``b'(theta) ∝ likelihood(theta) b(theta)``.

    Parameters
    ----------
    belief : array_like, shape (K,)
        The prior belief ``b``: finite, non-negative, summing to one (within
        ``max(1e-8, 256 * eps * K)``, ``eps`` the machine epsilon of its dtype).
    likelihood : array_like, shape (K,)
        ``P(observation | theta)``, for instance one row of :func:`human_action_likelihood`:
        finite and non-negative (it may be known up to a constant factor only).
    on_impossible : {"keep", "raise"}
        What to do when the observation has probability zero under ``belief`` (an
        off-path action, after which Bayes' rule is undefined): keep the belief unchanged
        (default; the convention of every solver in :mod:`pymc_birl.cirl`), or raise
        ``ValueError``.

    Returns
    -------
    ndarray, shape (K,)
        The posterior ``b'`` (a copy of ``b`` for an impossible observation kept).

    Raises
    ------
    ValueError
        If ``belief`` is not a probability vector, ``likelihood`` is negative, non-finite or
        of another shape, or the observation is impossible and ``on_impossible="raise"``.
    TypeError
        If ``belief`` or ``likelihood`` is not real (complex, strings).

    Examples
    --------
    >>> from pymc_birl.cirl import update_belief
    >>> update_belief([0.5, 0.5], [1.0, 0.5]).round(4).tolist()
    [0.6667, 0.3333]
    >>> update_belief([1.0, 0.0], [0.0, 1.0]).tolist()   # impossible: kept
    [1.0, 0.0]
    """
    if not isinstance(on_impossible, str):
        raise TypeError(f"on_impossible must be 'keep' or 'raise', got {on_impossible!r}")
    if on_impossible not in ("keep", "raise"):
        raise ValueError(f"on_impossible must be 'keep' or 'raise', got {on_impossible!r}")
    b = _check_belief(belief)
    lik = _real_array(likelihood, "likelihood").astype(float)
    if lik.shape != b.shape:
        raise ValueError(f"likelihood must have shape {b.shape}, got {lik.shape}")
    if np.any(lik < 0) or not np.all(np.isfinite(lik)):
        raise ValueError("likelihood must be finite and non-negative")
    post = b * lik
    total = post.sum()
    if not total > 0:
        if on_impossible == "raise":
            raise ValueError("the observation has probability zero under the belief")
        _log.debug("off-path observation: belief kept unchanged")
        return b.copy()
    return post / total


def belief_update_from_values(
    belief: ArrayLike,
    q_human: ArrayLike,
    human_action: int,
    *,
    beta: float = np.inf,
    available: ArrayLike | None = None,
    on_impossible: OnImpossible = "keep",
) -> np.ndarray:
    """The robot's posterior after seeing ``human_action`` from a (Boltzmann-)rational human.

    Parameters
    ----------
    belief : array_like, shape (K,)
        The prior belief.
    q_human : array_like, shape (A_H, K)
        The human's action values under each parameter.
    human_action : int
        The action seen.
    beta, available, on_impossible
        See :func:`human_action_likelihood` and :func:`update_belief`.

    Returns
    -------
    ndarray, shape (K,)
        The posterior belief.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import belief_update_from_values
    >>> q = np.array([[1.0, 0.0], [0.0, 1.0]])     # H prefers action k under theta_k
    >>> belief_update_from_values([0.5, 0.5], q, 1).tolist()
    [0.0, 1.0]
    """
    if isinstance(human_action, bool | np.bool_) or not isinstance(human_action, int | np.integer):
        raise TypeError(f"human_action must be an integer action index, got {human_action!r}")
    lik = human_action_likelihood(q_human, beta=beta, available=available)
    a = int(human_action)
    if not 0 <= a < lik.shape[0]:
        raise ValueError(f"human_action must be in [0, {lik.shape[0]}), got {human_action!r}")
    return update_belief(belief, lik[a], on_impossible=on_impossible)
