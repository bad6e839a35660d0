"""CIRL games as POMDPs: the coordination POMDP and the robot's POMDP against a fixed human.

Both reductions (Hadfield-Menell et al., NeurIPS 2016, supplement, Definition 2 and
Theorem 1) have the hidden state ``(s, theta)``, indexed ``s * K + k``, and the observation
``(a_H, s')``, indexed ``a_H * S + s'``. ``theta`` never changes.

- :func:`coordination_pomdp`: a coordinator picks a decision rule ``delta_H: Theta -> A_H``
  and a robot action; there are ``|A_R| |A_H|^|Theta|`` actions, indexed
  ``a_R * |A_H|^K + rule`` with the rules in ``pomdp.info["decision_rules"]``.
- :func:`robot_pomdp`: the human's policy ``pi_H(a_H | s, theta)`` is fixed (DBE, Boltzmann
  or any other) and folded into the dynamics; the actions are the robot's.

An action that is unavailable in a state (see ``CIRLGame.human_action_mask``) behaves there
like the first available one, so the action sets of the POMDP can be state-independent.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl.game import CIRLGame
from pymc_birl.cirl.pomdp import POMDP

__all__ = ["coordination_pomdp", "robot_pomdp", "check_human_policy"]


def _substitute(mask: np.ndarray) -> np.ndarray:
    """sub[s, a]: the action actually executed when ``a`` is chosen in ``s``."""
    first = np.argmax(mask, axis=1)
    n_s, n_a = mask.shape
    return np.where(mask, np.arange(n_a)[None, :], first[:, None])


def _hidden_initial(game: CIRLGame) -> np.ndarray:
    return np.outer(game.initial_state_dist, game.prior).ravel()


def coordination_pomdp(game: CIRLGame, *, max_actions: int = 100_000) -> POMDP:
    """The coordination POMDP of a CIRL game (actions: decision rule and robot action).

    Parameters
    ----------
    game : CIRLGame
    max_actions : int
        Refuse to build POMDPs with more than this many actions (``|A_R| |A_H|^K``).

    Returns
    -------
    POMDP
        ``info`` holds ``decision_rules`` (``(|A_H|^K, K)`` human actions per theta),
        ``n_thetas``, ``n_world_states`` and ``kind="coordination"``.

    Examples
    --------
    >>> from pymc_birl.cirl import coordination_pomdp, random_game
    >>> pomdp = coordination_pomdp(random_game(2, 2, 3, 2, rng=0))
    >>> pomdp.n_states, pomdp.n_actions, pomdp.n_observations   # 2*2, 3 * 2**2, 2*2
    (4, 12, 4)
    """
    n_s, n_h, n_r, n_k = game.n_states, game.n_human_actions, game.n_robot_actions, game.n_thetas
    n_rules = n_h**n_k
    if n_r * n_rules > max_actions:
        raise ValueError(
            f"the coordination POMDP would have |A_R| |A_H|^K = {n_r} * {n_h}^{n_k} actions, "
            f"more than max_actions={max_actions}"
        )
    rules = np.array(list(itertools.product(range(n_h), repeat=n_k)), dtype=np.int64)
    sub_h = _substitute(game.human_action_mask)
    sub_r = _substitute(game.robot_action_mask)
    n = n_s * n_k
    n_a = n_r * n_rules
    dyn = np.zeros((n, n_a, n, n_h * n_s))
    rew = np.zeros((n, n_a))
    t, r = game.transitions, game.rewards
    for s in range(n_s):
        for a_r in range(n_r):
            ar = sub_r[s, a_r]
            for j, rule in enumerate(rules):
                col = a_r * n_rules + j
                for k in range(n_k):
                    ah = sub_h[s, rule[k]]
                    row = s * n_k + k
                    rew[row, col] = r[s, ah, ar, k]
                    nxt = np.arange(n_s) * n_k + k
                    dyn[row, col, nxt, ah * n_s + np.arange(n_s)] = t[s, ah, ar]
    labels = [(a_r, tuple(rule)) for a_r in range(n_r) for rule in rules.tolist()]
    return POMDP(
        dyn,
        rew,
        discount=game.discount,
        horizon=game.horizon,
        initial_belief=_hidden_initial(game),
        state_labels=[(s, k) for s in range(n_s) for k in range(n_k)],
        action_labels=labels,
        observation_labels=[(a, s) for a in range(n_h) for s in range(n_s)],
        info={
            "kind": "coordination",
            "decision_rules": rules,
            "n_thetas": n_k,
            "n_world_states": n_s,
        },
    )


def check_human_policy(
    game: CIRLGame, human_policy: ArrayLike, *, horizon: int | None = None
) -> np.ndarray:
    """Validate a human policy ``pi_H(a_H | s, theta)``, stationary or time-indexed.

    Parameters
    ----------
    game : CIRLGame
    human_policy : array_like, shape (S, A_H, K) or (H, S, A_H, K)
        Probabilities over human actions (axis ``-2``) for each state and parameter; mass on
        unavailable actions is an error.
    horizon : int, optional
        Required length of a time-indexed policy (default: the game's horizon).

    Returns
    -------
    ndarray
        The policy as floats, same shape.
    """
    pi = np.asarray(human_policy, dtype=float)
    shape = (game.n_states, game.n_human_actions, game.n_thetas)
    time_indexed = pi.ndim == 4 and pi.shape[1:] == shape
    if time_indexed:
        h = horizon if horizon is not None else game.horizon
        if h is not None and pi.shape[0] < h:
            raise ValueError(
                f"a time-indexed human_policy needs at least {h} steps, got {pi.shape[0]}"
            )
    elif pi.shape != shape:
        raise ValueError(
            f"human_policy must have shape (S, A_H, K) = {shape} or (H, S, A_H, K); got {pi.shape}"
        )
    if not np.all(np.isfinite(pi)) or np.any(pi < 0):
        raise ValueError("human_policy must be finite and non-negative")
    sums = pi.sum(axis=-2)
    off = np.abs(sums - 1.0) > 1e-8
    if off.any():
        idx = tuple(int(i) for i in np.argwhere(off)[0])
        raise ValueError(
            f"human_policy probabilities at (..., s, theta) = {idx} sum to {sums[idx]:.12g}, not 1"
        )
    bad = (pi > 0) & ~game.human_action_mask[..., None]
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"human_policy puts mass on an unavailable action at {idx}")
    return pi


def robot_pomdp(game: CIRLGame, human_policy: ArrayLike) -> POMDP:
    """The robot's POMDP when the human follows a fixed policy.

    Parameters
    ----------
    game : CIRLGame
    human_policy : array_like, shape (S, A_H, K) or (H, S, A_H, K)
        ``pi_H(a_H | s, theta)``, for instance from :func:`~pymc_birl.cirl.dbe_policy`. A
        time-indexed policy gives a time-varying POMDP (finite horizons only).

    Returns
    -------
    POMDP
        Hidden state ``(s, theta)``, actions ``A_R``, observation ``(a_H, s')`` with
        ``P(s', (a_H, s') | (s, theta), a_R) = pi_H(a_H | s, theta) T(s' | s, a_H, a_R)`` and
        reward ``sum_a_H pi_H(a_H | s, theta) R(s, a_H, a_R; theta)``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import random_game, robot_pomdp
    >>> game = random_game(2, 2, 2, 2, rng=1)
    >>> pi = np.full((2, 2, 2), 0.5)                   # a uniformly random human
    >>> robot_pomdp(game, pi).n_actions
    2
    """
    pi = check_human_policy(game, human_policy)
    n_s, n_h, n_r, n_k = game.n_states, game.n_human_actions, game.n_robot_actions, game.n_thetas
    sub_r = _substitute(game.robot_action_mask)
    t_eff = game.transitions[np.arange(n_s)[:, None], :, sub_r]  # (S, A_R, A_H, S')
    t_eff = np.transpose(t_eff, (0, 2, 1, 3))  # (S, A_H, A_R, S')
    r_eff = game.rewards[np.arange(n_s)[:, None], :, sub_r]  # (S, A_R, A_H, K)
    r_eff = np.transpose(r_eff, (0, 2, 1, 3))

    def one(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # dyn[s, k, a_R, s', k', a_H, s''] with k' = k and s'' = s'
        dyn = np.zeros((n_s, n_k, n_r, n_s, n_k, n_h, n_s))
        w = np.einsum("shk,shrt->skrht", p, t_eff)  # (S, K, A_R, A_H, S')
        ks = np.arange(n_k)
        ss = np.arange(n_s)
        for k in ks:
            for s2 in ss:
                dyn[:, k, :, s2, k, :, s2] = w[:, k, :, :, s2]
        rew = np.einsum("shk,shrk->skr", p, r_eff)
        return (
            dyn.reshape(n_s * n_k, n_r, n_s * n_k, n_h * n_s),
            rew.reshape(n_s * n_k, n_r),
        )

    if pi.ndim == 3:
        dyn, rew = one(pi)
        horizon = game.horizon
    else:
        horizon = game.horizon if game.horizon is not None else pi.shape[0]
        parts = [one(pi[t]) for t in range(horizon)]
        dyn = np.stack([d for d, _ in parts])
        rew = np.stack([r for _, r in parts])
    return POMDP(
        dyn,
        rew,
        discount=game.discount,
        horizon=horizon,
        initial_belief=_hidden_initial(game),
        state_labels=[(s, k) for s in range(n_s) for k in range(n_k)],
        action_labels=list(range(n_r)),
        observation_labels=[(a, s) for a in range(n_h) for s in range(n_s)],
        info={"kind": "robot", "n_thetas": n_k, "n_world_states": n_s, "human_policy": pi},
    )
