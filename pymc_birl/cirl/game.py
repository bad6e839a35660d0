"""The CIRL game: a two-player cooperative game in which only the human knows the reward.

A CIRL game (Hadfield-Menell et al., NeurIPS 2016, Definition 1) is
``M = <S, {A_H, A_R}, T(s' | s, a_H, a_R), {Theta, R(s, a_H, a_R; theta)}, P0, gamma>``. Both
players observe the world state and each other's actions and receive the same reward; only
the human H observes the reward parameter ``theta``. The robot R holds a belief over
``theta``; because the world state is observed, that belief is over ``Theta`` alone.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any, SupportsInt, cast

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.mdp.tabular import read_only_copy

__all__ = ["CIRLGame", "discretize_prior", "random_game", "HUMAN", "ROBOT", "END"]

_SUM_TOL = 1e-8

#: Turn codes of a turn-based game (see :meth:`CIRLGame.turn_based`).
HUMAN, ROBOT, END = 0, 1, 2
_TURN_CODES = {"H": HUMAN, "R": ROBOT, "END": END, "human": HUMAN, "robot": ROBOT, "end": END}


class CIRLGame:
    """A finite CIRL game with a finite set of reward parameters.

    Parameters
    ----------
    transitions : array_like, shape (S, A_H, A_R, S)
        ``transitions[s, a_H, a_R, s'] = T(s' | s, a_H, a_R)``.
    rewards : array_like, shape (S, A_H, A_R, K)
        The shared reward ``R(s, a_H, a_R; theta_k)`` for each of the ``K`` parameters.
    prior : array_like, shape (K,), optional
        ``P0(theta)``; uniform by default. Continuous parameter spaces are handled by
        discretisation (see :func:`discretize_prior`).
    thetas : array_like, shape (K,) or (K, d), optional
        The parameter values (labels only; the solvers use ``rewards``). Default
        ``arange(K)``.
    discount : float
        ``gamma`` in ``[0, 1]`` (default 1). Must be below 1 when ``horizon`` is None.
    horizon : int, optional
        Number of time steps (each step: both players act once). None means an infinite
        horizon with ``discount < 1``.
    initial_state : int or array_like of shape (S,)
        The start state, or a start-state distribution independent of ``theta`` (the start
        state is observed by both players). Default state 0.
    human_action_mask, robot_action_mask : array_like of bool, shape (S, A_H) / (S, A_R)
        The actions available to each player in each state (default: all). Every row needs
        at least one available action. Solvers, belief updates and policies respect them.
    human_noop, robot_noop : int, optional
        The index of each player's no-op action, if it has one (turn-based games set both).
    turn : array_like of int, shape (S,), optional
        Whose turn each state is (:data:`HUMAN`, :data:`ROBOT` or :data:`END`); set by
        :meth:`turn_based`, None for simultaneous games.
    state_labels, human_action_labels, robot_action_labels : sequence, optional
        Labels for printing.

    Notes
    -----
    Instances are read-only: the arrays are copied and frozen.

    Examples
    --------
    A one-state game, two parameters: H's action 0 pays only under ``theta_0`` and R's action
    must match it.

    >>> import numpy as np
    >>> from pymc_birl.cirl import CIRLGame
    >>> T = np.ones((1, 2, 2, 1))
    >>> R = np.zeros((1, 2, 2, 2))
    >>> R[0, 0, 0, 0] = R[0, 1, 1, 1] = 1.0
    >>> game = CIRLGame(T, R, horizon=1)
    >>> game.n_states, game.n_human_actions, game.n_robot_actions, game.n_thetas
    (1, 2, 2, 2)
    >>> game.prior.tolist()
    [0.5, 0.5]
    """

    def __init__(
        self,
        transitions: ArrayLike,
        rewards: ArrayLike,
        *,
        prior: ArrayLike | None = None,
        thetas: ArrayLike | None = None,
        discount: float = 1.0,
        horizon: int | None = None,
        initial_state: int | ArrayLike = 0,
        human_action_mask: ArrayLike | None = None,
        robot_action_mask: ArrayLike | None = None,
        human_noop: int | None = None,
        robot_noop: int | None = None,
        turn: ArrayLike | None = None,
        state_labels: Sequence[Hashable] | None = None,
        human_action_labels: Sequence[Hashable] | None = None,
        robot_action_labels: Sequence[Hashable] | None = None,
    ) -> None:
        t = _check_transitions(transitions)
        n_s, n_h, n_r = t.shape[:3]
        r = np.asarray(rewards, dtype=float)
        if r.ndim != 4 or r.shape[:3] != (n_s, n_h, n_r):
            raise ValueError(
                f"rewards must have shape (S, A_H, A_R, K) = ({n_s}, {n_h}, {n_r}, K); "
                f"got {r.shape}"
            )
        if r.shape[3] < 1:
            raise ValueError("rewards must have at least one theta (K >= 1)")
        if not np.all(np.isfinite(r)):
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(r))[0])
            raise ValueError(f"rewards has a non-finite entry at (s, a_H, a_R, theta) = {idx}")
        n_k = r.shape[3]
        self._t = read_only_copy(t)
        self._r = read_only_copy(r)
        self._prior = read_only_copy(_check_distribution(prior, n_k, "prior"))
        self._thetas = read_only_copy(_check_thetas(thetas, n_k))

        try:
            discount = float(discount)
        except (TypeError, ValueError):
            raise TypeError(f"discount must be a float in [0, 1], got {discount!r}") from None
        if not 0.0 <= discount <= 1.0:
            raise ValueError(f"discount must lie in [0, 1], got {discount}")
        if horizon is None:
            if discount >= 1.0:
                raise ValueError("an infinite horizon (horizon=None) needs discount < 1")
        else:
            if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
                raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
            horizon = int(horizon)
        self._discount = discount
        self._horizon = horizon

        if np.ndim(initial_state) == 0:
            s0 = int(cast(SupportsInt, initial_state))  # 0-d: a Python or numpy scalar
            if not 0 <= s0 < n_s:
                raise ValueError(f"initial_state {s0} is outside [0, {n_s})")
            init = np.zeros(n_s)
            init[s0] = 1.0
        else:
            init = _check_distribution(initial_state, n_s, "initial_state")
        self._init = read_only_copy(init)

        self._mask_h = read_only_copy(_check_mask(human_action_mask, n_s, n_h, "human_action_mask"))
        self._mask_r = read_only_copy(_check_mask(robot_action_mask, n_s, n_r, "robot_action_mask"))
        self._noop_h = _check_index(human_noop, n_h, "human_noop")
        self._noop_r = _check_index(robot_noop, n_r, "robot_noop")
        if turn is None:
            self._turn = None
        else:
            turn_arr = np.asarray(turn)
            if turn_arr.shape != (n_s,) or not np.isin(turn_arr, (HUMAN, ROBOT, END)).all():
                raise ValueError(f"turn must be ({n_s},) codes HUMAN/ROBOT/END (0/1/2)")
            self._turn = read_only_copy(turn_arr.astype(np.int64))
        self._state_labels = _check_labels(state_labels, n_s, "state_labels")
        self._h_labels = _check_labels(human_action_labels, n_h, "human_action_labels")
        self._r_labels = _check_labels(robot_action_labels, n_r, "robot_action_labels")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def turn_based(
        cls,
        turn: Sequence[str | int],
        human_transitions: ArrayLike,
        robot_transitions: ArrayLike,
        human_rewards: ArrayLike,
        robot_rewards: ArrayLike,
        # forwarded to CIRLGame, whose keywords have different types
        **kwargs: Any,
    ) -> CIRLGame:
        """A turn-based game: in each state one player acts and the other plays a no-op.

        Parameters
        ----------
        turn : sequence of {"H", "R", "end"}, length S
            Whose move each state is; at ``"end"`` states nobody moves, the state stays and
            nothing is paid.
        human_transitions : array_like, shape (S, A_H, S)
            ``T(s' | s, a_H)`` on the human's turns (rows of other states are ignored).
        robot_transitions : array_like, shape (S, A_R, S)
            ``T(s' | s, a_R)`` on the robot's turns.
        human_rewards : array_like, shape (S, A_H, K)
            The reward of the human's move on her turns.
        robot_rewards : array_like, shape (S, A_R, K)
            The reward of the robot's move on its turns.
        **kwargs
            Passed to :class:`CIRLGame` (``prior``, ``horizon``, labels, ...).

        Returns
        -------
        CIRLGame
            With ``A_H + 1`` human and ``A_R + 1`` robot actions; the last of each is the
            no-op (``game.human_noop``, ``game.robot_noop``), the only action available to
            the player whose turn it is not.

        Examples
        --------
        >>> import numpy as np
        >>> from pymc_birl.cirl import CIRLGame
        >>> th = np.zeros((2, 2, 2)); th[0, :, 1] = 1.0   # H moves 0 -> 1
        >>> tr = np.zeros((2, 1, 2)); tr[1, :, 1] = 1.0   # R stays in 1
        >>> game = CIRLGame.turn_based(["H", "R"], th, tr, np.zeros((2, 2, 1)),
        ...                            np.zeros((2, 1, 1)), horizon=2)
        >>> game.n_human_actions, game.human_noop, game.robot_action_mask.tolist()
        (3, 2, [[False, True], [True, False]])
        """
        code_list: list[int] = []
        for i, v in enumerate(turn):
            key = v if isinstance(v, str) else None
            if key is None and int(v) in (HUMAN, ROBOT, END):
                code_list.append(int(v))
                continue
            if key not in _TURN_CODES:
                raise ValueError(f"turn[{i}] must be 'H', 'R' or 'end', got {v!r}")
            code_list.append(_TURN_CODES[key])
        codes = np.asarray(code_list, dtype=np.int64)
        n_s = codes.size
        th = np.asarray(human_transitions, dtype=float)
        tr = np.asarray(robot_transitions, dtype=float)
        rh = np.asarray(human_rewards, dtype=float)
        rr = np.asarray(robot_rewards, dtype=float)
        if th.ndim != 3 or th.shape[0] != n_s or th.shape[2] != n_s:
            raise ValueError(f"human_transitions must have shape (S, A_H, S) with S={n_s}")
        if tr.ndim != 3 or tr.shape[0] != n_s or tr.shape[2] != n_s:
            raise ValueError(f"robot_transitions must have shape (S, A_R, S) with S={n_s}")
        n_h, n_r = th.shape[1], tr.shape[1]
        if rh.ndim != 3 or rh.shape[:2] != (n_s, n_h):
            raise ValueError(f"human_rewards must have shape (S, A_H, K) = ({n_s}, {n_h}, K)")
        if rr.ndim != 3 or rr.shape[:2] != (n_s, n_r) or rr.shape[2] != rh.shape[2]:
            raise ValueError(
                f"robot_rewards must have shape (S, A_R, K) = ({n_s}, {n_r}, {rh.shape[2]})"
            )
        n_k = rh.shape[2]
        t = np.zeros((n_s, n_h + 1, n_r + 1, n_s))
        r = np.zeros((n_s, n_h + 1, n_r + 1, n_k))
        mask_h = np.zeros((n_s, n_h + 1), dtype=bool)
        mask_r = np.zeros((n_s, n_r + 1), dtype=bool)
        t[np.arange(n_s), :, :, np.arange(n_s)] = 1.0  # unavailable pairs: self-loops
        for s in range(n_s):
            if codes[s] == HUMAN:
                rows = th[s]
                _check_rows(rows, f"human_transitions[{s}]")
                t[s, :n_h, n_r] = rows
                r[s, :n_h, n_r] = rh[s]
                mask_h[s, :n_h] = True
                mask_r[s, n_r] = True
            elif codes[s] == ROBOT:
                rows = tr[s]
                _check_rows(rows, f"robot_transitions[{s}]")
                t[s, n_h, :n_r] = rows
                r[s, n_h, :n_r] = rr[s]
                mask_h[s, n_h] = True
                mask_r[s, :n_r] = True
            else:
                mask_h[s, n_h] = True
                mask_r[s, n_r] = True
        for key, n in (("human_action_labels", n_h), ("robot_action_labels", n_r)):
            if kwargs.get(key) is not None:
                labels = list(kwargs[key])
                if len(labels) == n:
                    kwargs[key] = labels + ["noop"]
        return cls(
            t,
            r,
            human_action_mask=mask_h,
            robot_action_mask=mask_r,
            human_noop=n_h,
            robot_noop=n_r,
            turn=codes,
            **kwargs,
        )

    @classmethod
    def from_reward_function(
        cls,
        transitions: ArrayLike,
        # theta is one row of the float grid: a scalar (K,) or an (d,) array (K, d)
        reward_fn: Callable[[Any], ArrayLike],
        thetas: ArrayLike,
        # forwarded to CIRLGame, whose keywords have different types
        **kwargs: Any,
    ) -> CIRLGame:
        """A game whose reward is given as a function of ``theta``.

        Parameters
        ----------
        transitions : array_like, shape (S, A_H, A_R, S)
            ``T(s' | s, a_H, a_R)``.
        reward_fn : callable
            ``reward_fn(theta)`` returns the ``(S, A_H, A_R)`` reward array for one value.
        thetas : array_like, shape (K,) or (K, d)
            The parameter grid (see :func:`discretize_prior` for continuous priors).
        **kwargs
            Passed to :class:`CIRLGame` (``prior``, ``horizon``, ...).

        Returns
        -------
        CIRLGame
            With ``rewards[..., k] = reward_fn(thetas[k])``.
        """
        grid = np.asarray(thetas, dtype=float)
        if grid.ndim not in (1, 2) or grid.shape[0] < 1:
            raise ValueError(f"thetas must have shape (K,) or (K, d), got {grid.shape}")
        r = np.stack([np.asarray(reward_fn(th), dtype=float) for th in grid], axis=-1)
        return cls(transitions, r, thetas=grid, **kwargs)

    # ------------------------------------------------------------------ properties
    @property
    def n_states(self) -> int:
        """Number of world states ``S``."""
        return self._t.shape[0]

    @property
    def n_human_actions(self) -> int:
        """Number of human actions ``A_H``."""
        return self._t.shape[1]

    @property
    def n_robot_actions(self) -> int:
        """Number of robot actions ``A_R``."""
        return self._t.shape[2]

    @property
    def n_thetas(self) -> int:
        """Number of reward parameters ``K = |Theta|``."""
        return self._r.shape[3]

    @property
    def transitions(self) -> np.ndarray:
        """``T[s, a_H, a_R, s']``, shape (S, A_H, A_R, S)."""
        return self._t

    @property
    def rewards(self) -> np.ndarray:
        """``R[s, a_H, a_R, k]``, shape (S, A_H, A_R, K)."""
        return self._r

    @property
    def prior(self) -> np.ndarray:
        """``P0(theta)``, shape (K,)."""
        return self._prior

    @property
    def thetas(self) -> np.ndarray:
        """The parameter values, shape (K,) or (K, d)."""
        return self._thetas

    @property
    def discount(self) -> float:
        """The discount factor gamma."""
        return self._discount

    @property
    def horizon(self) -> int | None:
        """Number of steps, or None for an infinite horizon."""
        return self._horizon

    @property
    def initial_state_dist(self) -> np.ndarray:
        """Start-state distribution, shape (S,)."""
        return self._init

    @property
    def human_action_mask(self) -> np.ndarray:
        """Available human actions, bool (S, A_H)."""
        return self._mask_h

    @property
    def robot_action_mask(self) -> np.ndarray:
        """Available robot actions, bool (S, A_R)."""
        return self._mask_r

    @property
    def human_noop(self) -> int | None:
        """Index of the human's no-op, if any."""
        return self._noop_h

    @property
    def robot_noop(self) -> int | None:
        """Index of the robot's no-op, if any."""
        return self._noop_r

    @property
    def turn(self) -> np.ndarray | None:
        """Turn codes per state for turn-based games, else None."""
        return self._turn

    @property
    def is_turn_based(self) -> bool:
        """Whether the game was built by :meth:`turn_based`."""
        return self._turn is not None

    @property
    def state_labels(self) -> list[Any]:
        """State labels (integers when none were given)."""
        return list(self._state_labels or range(self.n_states))

    @property
    def human_action_labels(self) -> list[Any]:
        """Human action labels (integers when none were given)."""
        return list(self._h_labels or range(self.n_human_actions))

    @property
    def robot_action_labels(self) -> list[Any]:
        """Robot action labels (integers when none were given)."""
        return list(self._r_labels or range(self.n_robot_actions))

    # ------------------------------------------------------------------ helpers
    def reachable_states(self, horizon: int | None = None) -> np.ndarray:
        """Which states can occur at each time step under some pair of policies.

        Parameters
        ----------
        horizon : int, optional
            Defaults to ``self.horizon`` (required for infinite-horizon games).

        Returns
        -------
        ndarray of bool, shape (horizon + 1, S)
            Row ``t`` marks the states reachable at time ``t`` with available actions.
        """
        horizon = self._resolve_horizon(horizon)
        out = np.zeros((horizon + 1, self.n_states), dtype=bool)
        out[0] = self._init > 0
        avail = self._mask_h[:, :, None] & self._mask_r[:, None, :]
        step = ((self._t > 0) & avail[..., None]).any(axis=(1, 2))  # (S, S')
        for k in range(horizon):
            out[k + 1] = step[out[k]].any(axis=0)
        return out

    def check_horizon(self, horizon: int | None) -> int:
        """The finite horizon to plan for: ``horizon`` or ``self.horizon``.

        Parameters
        ----------
        horizon : int, optional
            A positive number of steps; None means the game's own.

        Returns
        -------
        int
            The horizon.

        Raises
        ------
        ValueError
            If it is not a positive integer, or both are None (an infinite-horizon game).
        """
        return self._resolve_horizon(horizon)

    def _resolve_horizon(self, horizon: int | None) -> int:
        if horizon is None:
            horizon = self._horizon
        if horizon is None:
            raise ValueError("this game has an infinite horizon; pass horizon=<int>")
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        return int(horizon)

    def check_belief(self, belief: ArrayLike | None, name: str = "belief") -> np.ndarray:
        """Validate a belief over ``Theta`` (shape (K,), non-negative, sums to 1).

        Parameters
        ----------
        belief : array_like, shape (K,), optional
            The belief; None means uniform.
        name : str
            The argument's name in error messages.

        Returns
        -------
        ndarray, shape (K,)
            The belief as floats, renormalised.
        """
        return _check_distribution(belief, self.n_thetas, name)

    def check_state(self, s: int, name: str = "s") -> int:
        """Validate a state index.

        Parameters
        ----------
        s : int
            The index (an integral float or numpy integer is accepted).
        name : str
            The argument's name in error messages.

        Returns
        -------
        int
            ``s`` as an int in ``[0, S)``.
        """
        s_int = int(s)
        if s_int != s or not 0 <= s_int < self.n_states:
            raise ValueError(f"{name} must be a state index in [0, {self.n_states}), got {s!r}")
        return s_int

    def __repr__(self) -> str:
        kind = "turn-based" if self.is_turn_based else "simultaneous"
        return (
            f"CIRLGame(n_states={self.n_states}, n_human_actions={self.n_human_actions}, "
            f"n_robot_actions={self.n_robot_actions}, n_thetas={self.n_thetas}, "
            f"discount={self._discount}, horizon={self._horizon}, {kind})"
        )


# ---------------------------------------------------------------------- priors
def discretize_prior(
    pdf: Callable[[np.ndarray], Any] | None,
    bounds: Sequence[tuple[float, float]] | tuple[float, float],
    n: int | Sequence[int],
) -> tuple[np.ndarray, np.ndarray]:
    """A midpoint discretisation of a continuous prior on a box.

    Each axis ``[lo, hi]`` is cut into ``n`` equal cells; the grid points are the cell
    midpoints and each gets probability proportional to ``pdf(midpoint)`` (the midpoint rule
    for the cell's mass).

    Parameters
    ----------
    pdf : callable or None
        Density up to a constant, called on an ``(N, d)`` array of points (or ``(N,)`` in one
        dimension) and returning ``(N,)`` values. None means uniform.
    bounds : (lo, hi) or sequence of (lo, hi)
        The box.
    n : int or sequence of int
        Cells per axis.

    Returns
    -------
    thetas : ndarray, shape (N,) in one dimension, else (N, d)
    prior : ndarray, shape (N,)

    Examples
    --------
    >>> from pymc_birl.cirl import discretize_prior
    >>> thetas, prior = discretize_prior(None, (0.0, 1.0), 4)
    >>> thetas.tolist(), prior.tolist()
    ([0.125, 0.375, 0.625, 0.875], [0.25, 0.25, 0.25, 0.25])
    """
    bounds_arr = np.asarray(bounds, dtype=float)
    one_d = bounds_arr.ndim == 1
    bounds_arr = np.atleast_2d(bounds_arr)
    if bounds_arr.shape[1] != 2 or np.any(bounds_arr[:, 1] <= bounds_arr[:, 0]):
        raise ValueError("bounds must be (lo, hi) pairs with lo < hi")
    d = bounds_arr.shape[0]
    ns = np.broadcast_to(np.asarray(n, dtype=np.int64), (d,))
    if np.any(ns < 1):
        raise ValueError(f"n must be positive, got {n}")
    axes = [
        lo + (hi - lo) * (np.arange(k) + 0.5) / k
        for (lo, hi), k in zip(bounds_arr, ns, strict=True)
    ]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    points = grid[:, 0] if one_d else grid
    if pdf is None:
        w = np.ones(grid.shape[0])
    else:
        w = np.asarray(pdf(points), dtype=float).reshape(-1)
        if w.shape != (grid.shape[0],):
            raise ValueError(f"pdf must return {grid.shape[0]} values, got shape {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("pdf must return finite non-negative values")
        if w.sum() <= 0:
            raise ValueError("pdf is zero on every grid point")
    return points, w / w.sum()


# ---------------------------------------------------------------------- random games
def random_game(
    n_states: int,
    n_human_actions: int,
    n_robot_actions: int,
    n_thetas: int,
    *,
    horizon: int = 3,
    discount: float = 0.9,
    branching: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> CIRLGame:
    """A random simultaneous CIRL game, for tests and benchmarks.

    Transitions have ``branching`` random successors per ``(s, a_H, a_R)`` (default
    ``min(2, S)``) with flat-Dirichlet probabilities; rewards are standard normal; the
    prior is flat-Dirichlet; the start state is 0.

    Parameters
    ----------
    n_states, n_human_actions, n_robot_actions, n_thetas : int
        The sizes ``S``, ``A_H``, ``A_R`` and ``K``.
    horizon : int
        The number of steps.
    discount : float
        gamma.
    branching : int, optional
        Successors per ``(s, a_H, a_R)``, in ``[1, S]``.
    rng : numpy Generator or seed, optional
        The randomness of everything above.

    Returns
    -------
    CIRLGame
        A simultaneous game.

    Examples
    --------
    >>> from pymc_birl.cirl import random_game
    >>> random_game(2, 2, 2, 3, rng=0).n_thetas
    3
    """
    gen = np.random.default_rng(rng)
    n_s, n_h, n_r, n_k = (int(v) for v in (n_states, n_human_actions, n_robot_actions, n_thetas))
    if min(n_s, n_h, n_r, n_k) < 1:
        raise ValueError("all sizes must be positive")
    branching = min(2, n_s) if branching is None else int(branching)
    if not 1 <= branching <= n_s:
        raise ValueError(f"branching must lie in [1, {n_s}], got {branching}")
    t = np.zeros((n_s, n_h, n_r, n_s))
    for idx in np.ndindex(n_s, n_h, n_r):
        succ = gen.choice(n_s, size=branching, replace=False)
        t[idx][succ] = gen.dirichlet(np.ones(branching))
    r = gen.standard_normal((n_s, n_h, n_r, n_k))
    prior = gen.dirichlet(np.ones(n_k))
    return CIRLGame(t, r, prior=prior, horizon=horizon, discount=discount)


# ---------------------------------------------------------------------- validation
def _check_transitions(transitions: ArrayLike) -> np.ndarray:
    t = np.asarray(transitions, dtype=float)
    if t.ndim != 4 or t.shape[0] != t.shape[3]:
        raise ValueError(f"transitions must have shape (S, A_H, A_R, S); got {t.shape}")
    if min(t.shape) < 1:
        raise ValueError(f"transitions must be non-empty; got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(t))[0])
        raise ValueError(f"transitions has a non-finite entry at (s, a_H, a_R, s') = {idx}")
    if np.any(t < 0):
        idx = tuple(int(i) for i in np.argwhere(t < 0)[0])
        raise ValueError(
            f"transitions has a negative entry {t[idx]:.3g} at (s, a_H, a_R, s') = {idx}"
        )
    sums = t.sum(axis=3)
    off = np.abs(sums - 1.0) > _SUM_TOL
    if off.any():
        idx = tuple(int(i) for i in np.argwhere(off)[0])
        raise ValueError(
            f"transitions row (s, a_H, a_R) = {idx} sums to {sums[idx]:.12g}, not 1; "
            f"{int(off.sum())} row(s) are off"
        )
    return t


def _check_rows(rows: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(rows)) or np.any(rows < 0):
        raise ValueError(f"{name} must be finite and non-negative")
    sums = rows.sum(axis=-1)
    off = np.abs(sums - 1.0) > _SUM_TOL
    if off.any():
        a = int(np.flatnonzero(off)[0])
        raise ValueError(f"{name} row for action {a} sums to {sums[a]:.12g}, not 1")


def _check_distribution(dist: ArrayLike | None, n: int, name: str) -> np.ndarray:
    if dist is None:
        return np.full(n, 1.0 / n)
    p = np.asarray(dist, dtype=float)
    if p.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {p.shape}")
    bad = ~np.isfinite(p) | (p < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be finite and non-negative; entry {i} is {p[i]}")
    total = p.sum()
    if abs(total - 1.0) > _SUM_TOL:
        raise ValueError(f"{name} must sum to 1, it sums to {total:.12g}")
    return p / total


def _check_thetas(thetas: ArrayLike | None, n_k: int) -> np.ndarray:
    if thetas is None:
        return np.arange(n_k, dtype=float)
    th = np.asarray(thetas)
    if th.ndim not in (1, 2) or th.shape[0] != n_k:
        raise ValueError(f"thetas must have shape ({n_k},) or ({n_k}, d), got {th.shape}")
    return th


def _check_mask(mask: ArrayLike | None, n_s: int, n_a: int, name: str) -> np.ndarray:
    if mask is None:
        return np.ones((n_s, n_a), dtype=bool)
    m = np.asarray(mask)
    if m.shape != (n_s, n_a):
        raise ValueError(f"{name} must have shape ({n_s}, {n_a}), got {m.shape}")
    m = m.astype(bool)
    empty = ~m.any(axis=1)
    if empty.any():
        raise ValueError(f"{name} leaves state {int(np.flatnonzero(empty)[0])} without actions")
    return m


def _check_index(idx: int | None, n: int, name: str) -> int | None:
    if idx is None:
        return None
    i = int(idx)
    if i != idx or not 0 <= i < n:
        raise ValueError(f"{name} must be an action index in [0, {n}), got {idx!r}")
    return i


def _check_labels(labels: Sequence[Hashable] | None, n: int, name: str) -> tuple[Any, ...] | None:
    if labels is None:
        return None
    out = tuple(tuple(v) if isinstance(v, list) else v for v in labels)
    if len(out) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(out)}")
    return out
