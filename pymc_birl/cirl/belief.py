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


def human_action_likelihood(
    q_human: ArrayLike, *, beta: float = np.inf, available: ArrayLike | None = None
) -> np.ndarray:
    """``P(a_H | theta)`` of a rational or Boltzmann-rational human.

    Parameters
    ----------
    q_human : array_like, shape (A_H, K)
        The human's action values for each parameter.
    beta : float
        Inverse temperature: ``inf`` (default) is the rational (argmax) human, ties split
        evenly; ``0`` is uniformly random.
    available : array_like of bool, shape (A_H,), optional
        Available actions; the others get probability 0.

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
    q = np.asarray(q_human, dtype=float)
    if q.ndim != 2:
        raise ValueError(f"q_human must have shape (A_H, K), got {q.shape}")
    if available is not None:
        avail = np.asarray(available, dtype=bool)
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
        The prior belief ``b``.
    likelihood : array_like, shape (K,)
        ``P(observation | theta)``, for instance one row of :func:`human_action_likelihood`.
    on_impossible : {"keep", "raise"}
        What to do when the observation has probability zero under ``belief`` (an
        off-path action, after which Bayes' rule is undefined): keep the belief unchanged
        (default; the convention of every solver in :mod:`pymc_birl.cirl`), or raise
        ``ValueError``.

    Returns
    -------
    ndarray, shape (K,)
        The posterior ``b'`` (a copy of ``b`` for an impossible observation kept).

    Examples
    --------
    >>> from pymc_birl.cirl import update_belief
    >>> update_belief([0.5, 0.5], [1.0, 0.5]).round(4).tolist()
    [0.6667, 0.3333]
    >>> update_belief([1.0, 0.0], [0.0, 1.0]).tolist()   # impossible: kept
    [1.0, 0.0]
    """
    b = np.asarray(belief, dtype=float)
    lik = np.asarray(likelihood, dtype=float)
    if b.ndim != 1:
        raise ValueError(f"belief must have shape (K,), got {b.shape}")
    if lik.shape != b.shape:
        raise ValueError(f"likelihood must have shape {b.shape}, got {lik.shape}")
    if np.any(lik < 0) or not np.all(np.isfinite(lik)):
        raise ValueError("likelihood must be finite and non-negative")
    if on_impossible not in ("keep", "raise"):
        raise ValueError(f"on_impossible must be 'keep' or 'raise', got {on_impossible!r}")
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
    lik = human_action_likelihood(q_human, beta=beta, available=available)
    a = int(human_action)
    if a != human_action or not 0 <= a < lik.shape[0]:
        raise ValueError(f"human_action must be in [0, {lik.shape[0]}), got {human_action!r}")
    return update_belief(belief, lik[a], on_impossible=on_impossible)
