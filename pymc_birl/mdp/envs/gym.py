"""Conversion of gymnasium's toy-text environments into a TabularMDP."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from pymc_birl.mdp.tabular import TabularMDP, _check_bool

if TYPE_CHECKING:  # gymnasium is optional: an env is only read, never imported at run time
    import gymnasium

__all__ = ["from_gymnasium"]

_log = logging.getLogger("pymc_birl")


def from_gymnasium(
    env: gymnasium.Env, *, discount: float = 0.99, sparse: bool | None = None
) -> tuple[TabularMDP, np.ndarray]:
    """Convert a gymnasium toy-text environment (one with ``env.unwrapped.P``).

    ``P[s][a]`` is a list of ``(prob, next_state, reward, terminated)`` tuples. Duplicate
    transitions to the same next state are summed. Every state that a transition enters with
    ``terminated=True`` becomes a terminal state of the MDP (absorbing, no further reward);
    the reward of entering it stays on the transition that leads there.

    Parameters
    ----------
    env : gymnasium.Env
        For example ``gymnasium.make("FrozenLake-v1")``, ``"CliffWalking-v1"``, ``"Taxi-v3"``.
    discount : float
        gymnasium environments carry no discount; choose one.
    sparse : bool, optional
        Store transitions sparse (default: sparse above 100 states).

    Returns
    -------
    mdp : TabularMDP
        The dynamics, with the terminal states found in ``P``.
    reward : ndarray (S, A)
        The expected immediate reward ``sum_s' P(s' | s, a) r(s, a, s')``; zero at terminal
        states.

    Examples
    --------
    >>> import gymnasium as gym  # doctest: +SKIP
    >>> mdp, reward = from_gymnasium(gym.make("FrozenLake-v1"))  # doctest: +SKIP
    >>> mdp.n_states, mdp.n_actions  # doctest: +SKIP
    (16, 4)
    """
    if sparse is not None:
        sparse = _check_bool(sparse, "sparse")
    # Any: the toy-text attributes read here (P, Discrete spaces' n) are not on gymnasium.Env
    base: Any = getattr(env, "unwrapped", env)
    table = getattr(base, "P", None)
    if table is None:
        raise TypeError(
            "from_gymnasium needs a toy-text environment with a transition table "
            "env.unwrapped.P (FrozenLake, CliffWalking, Taxi, ...)"
        )
    n_states = int(base.observation_space.n)
    n_actions = int(base.action_space.n)
    probs: dict[tuple[int, int], float] = {}
    reward = np.zeros((n_states, n_actions))
    terminal = np.zeros(n_states, dtype=bool)
    for s in range(n_states):
        for a in range(n_actions):
            for entry in table[s][a]:
                p, s_next, r, done = entry[:4]
                key = (s * n_actions + a, int(s_next))
                probs[key] = probs.get(key, 0.0) + float(p)
                reward[s, a] += float(p) * float(r)
                if done:
                    terminal[int(s_next)] = True
    rows, cols = (np.array(x, dtype=np.int64) for x in zip(*probs.keys(), strict=True))
    t = sp.csr_matrix(
        (np.fromiter(probs.values(), dtype=float), (rows, cols)),
        shape=(n_states * n_actions, n_states),
    )
    # gymnasium stores probabilities such as 1/3 in single precision arithmetic at times;
    # renormalise rows that are off by rounding only.
    sums = np.asarray(t.sum(axis=1)).ravel()
    if np.any(np.abs(sums - 1.0) > 1e-6):
        bad = int(np.flatnonzero(np.abs(sums - 1.0) > 1e-6)[0])
        raise ValueError(
            f"env.unwrapped.P[{bad // n_actions}][{bad % n_actions}] has probabilities that sum "
            f"to {sums[bad]}, not 1"
        )
    t = sp.diags(1.0 / sums) @ t
    reward[terminal] = 0.0
    if sparse is None:
        sparse = n_states > 100
    transitions = sp.csr_matrix(t) if sparse else t.toarray().reshape(n_states, n_actions, n_states)
    _log.debug("from_gymnasium: %d states, %d terminal", n_states, int(terminal.sum()))
    mdp = TabularMDP(
        transitions,
        discount,
        initial_state_dist=_initial_distribution(base, n_states),
        terminal_states=np.flatnonzero(terminal),
    )
    return mdp, reward


def _initial_distribution(base: Any, n_states: int) -> np.ndarray | None:
    isd = getattr(base, "initial_state_distrib", None)
    if isd is None:
        return None
    isd = np.asarray(isd, dtype=float).ravel()
    if isd.shape != (n_states,) or isd.sum() <= 0:
        return None
    return isd / isd.sum()
