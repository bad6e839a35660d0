"""Apprenticeship CIRL: a learning phase in which the human acts, then deployment.

The apprenticeship game (Hadfield-Menell et al., NeurIPS 2016, section 3.3) is a turn-based
CIRL game on a world MDP with two phases: in the learning phase the human acts (optionally
alternating with the robot) while the robot watches; in the deployment phase the robot acts
alone. In deployment nothing more is learned, so the optimal robot maximises the reward
under the mean of its belief (exact here, since the reward is linear in the belief).
"""

from __future__ import annotations

from typing import SupportsInt, cast

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl.game import CIRLGame

__all__ = ["apprenticeship_game", "apprenticeship_state"]


def apprenticeship_state(step: int, world_state: int, n_world_states: int) -> int:
    """The game-state index of ``(step, world_state)`` in :func:`apprenticeship_game`.

    Parameters
    ----------
    step : int
        The time step.
    world_state : int
        The world MDP's state.
    n_world_states : int
        The number of world states ``S``.

    Returns
    -------
    int
        ``step * S + world_state``.

    Examples
    --------
    >>> from pymc_birl.cirl import apprenticeship_state
    >>> apprenticeship_state(2, 1, 3)
    7
    """
    return int(step) * int(n_world_states) + int(world_state)


def apprenticeship_game(
    transitions: ArrayLike,
    rewards: ArrayLike,
    *,
    n_learning: int,
    n_deployment: int,
    prior: ArrayLike | None = None,
    thetas: ArrayLike | None = None,
    learning_start: int | ArrayLike = 0,
    deployment_start: int | ArrayLike | None = None,
    discount: float = 1.0,
    alternate: bool = False,
) -> CIRLGame:
    """Build the two-phase apprenticeship game on a world MDP.

    Parameters
    ----------
    transitions : array_like, shape (S, A, S)
        The world's ``T(s' | s, a)``, the same for either player's moves.
    rewards : array_like, shape (S, A, K) or (S, K)
        The world reward per parameter (a state reward is paid for every action).
    n_learning, n_deployment : int
        Steps in each phase (``n_learning >= 1``, ``n_deployment >= 1``).
    prior, thetas
        As in :class:`~pymc_birl.cirl.CIRLGame`.
    learning_start : int or array_like (S,)
        The world state (distribution) at the start.
    deployment_start : int or array_like (S,), optional
        Where the world is reset when deployment starts; None (default) continues from the
        state the learning phase ended in.
    discount : float
        Per step, across both phases (default 1).
    alternate : bool
        If true, H and R alternate in the learning phase (H first); otherwise only H acts.

    Returns
    -------
    CIRLGame
        Turn-based; game state ``step * S + s`` (:func:`apprenticeship_state`) for
        ``step < n_learning + n_deployment``, then one ``end`` state; horizon
        ``n_learning + n_deployment``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import apprenticeship_game
    >>> T = np.stack([np.eye(2)[[0, 0]], np.eye(2)[[1, 1]]], axis=1)   # action a goes to a
    >>> R = np.array([[1.0, 0.0], [0.0, 1.0]])                        # theta_k likes state k
    >>> game = apprenticeship_game(T, R, n_learning=1, n_deployment=1)
    >>> game.n_states, game.horizon
    (5, 2)
    """
    t = np.asarray(transitions, dtype=float)
    if t.ndim != 3 or t.shape[0] != t.shape[2]:
        raise ValueError(f"transitions must have shape (S, A, S), got {t.shape}")
    n_s, n_a = t.shape[:2]
    r = np.asarray(rewards, dtype=float)
    if r.ndim == 2 and r.shape[0] == n_s:
        r = np.repeat(r[:, None, :], n_a, axis=1)
    if r.ndim != 3 or r.shape[:2] != (n_s, n_a):
        raise ValueError(f"rewards must have shape (S, A, K) or (S, K) with S={n_s}, A={n_a}")
    for name, v in (("n_learning", n_learning), ("n_deployment", n_deployment)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    n_l, n_d = int(n_learning), int(n_deployment)
    n_steps = n_l + n_d
    n_game = n_steps * n_s + 1
    end = n_game - 1

    def dist(x: int | ArrayLike | None, name: str) -> np.ndarray | None:
        if x is None:
            return None
        if np.ndim(x) == 0:
            d = np.zeros(n_s)
            s = int(cast(SupportsInt, x))  # 0-d: a Python or numpy scalar
            if not 0 <= s < n_s:
                raise ValueError(f"{name} {x} is outside [0, {n_s})")
            d[s] = 1.0
            return d
        d = np.asarray(x, dtype=float)
        if d.shape != (n_s,) or np.any(d < 0) or abs(d.sum() - 1) > 1e-8:
            raise ValueError(f"{name} must be a state or a distribution of shape ({n_s},)")
        return d

    start = dist(learning_start, "learning_start")
    reset = dist(deployment_start, "deployment_start")
    n_k = r.shape[2]
    turn = []
    th = np.zeros((n_game, n_a, n_game))
    tr = np.zeros((n_game, n_a, n_game))
    rh = np.zeros((n_game, n_a, n_k))
    rr = np.zeros((n_game, n_a, n_k))
    for step in range(n_steps):
        learning = step < n_l
        human_turn = learning and (not alternate or step % 2 == 0)
        turn_code = "H" if human_turn else "R"
        for s in range(n_s):
            g = step * n_s + s
            turn.append(turn_code)
            if step == n_steps - 1:
                nxt = np.zeros((n_a, n_game))
                nxt[:, end] = 1.0
            else:
                world = t[s]  # (A, S')
                if step == n_l - 1 and reset is not None:
                    world = np.repeat(reset[None, :], n_a, axis=0)
                nxt = np.zeros((n_a, n_game))
                nxt[:, (step + 1) * n_s : (step + 2) * n_s] = world
            if human_turn:
                th[g], rh[g] = nxt, r[s]
            else:
                tr[g], rr[g] = nxt, r[s]
    turn.append("end")
    init = np.zeros(n_game)
    init[:n_s] = start
    labels = [(step, s) for step in range(n_steps) for s in range(n_s)] + ["end"]
    return CIRLGame.turn_based(
        turn,
        th,
        tr,
        rh,
        rr,
        prior=prior,
        thetas=thetas,
        horizon=n_steps,
        discount=discount,
        initial_state=init,
        state_labels=labels,
    )
