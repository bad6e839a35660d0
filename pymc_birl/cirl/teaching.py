"""Instructive demonstrations versus demonstration by expert in a gridworld.

The experiment of section 4 of the CIRL paper (Hadfield-Menell et al., NeurIPS 2016), with
the settings the paper does not publish made parameters. A 2-D grid with deterministic moves
N, S, E, W and a no-op; ``N_phi`` radial-basis features with known centres; a linear reward
``theta . phi(s)`` with ``theta ~ U([-1, 1]^N_phi)``. In the learning phase the human, who
knows ``theta``, gives one demonstration of ``horizon`` steps from the middle cell:

- DBE: the optimal trajectory, ``argmax_tau theta . phi(tau)``;
- instructive: ``argmax_tau theta . phi(tau) - eta ||phi_theta - phi(tau)||^2``, with
  ``phi_theta`` the feature counts the robot's model expects under ``theta``.

``phi(tau) = sum_{t=1}^{T} phi(s_t)`` counts the states entered. The robot's model of the
human is MaxEnt: ``P(tau | theta) ∝ exp(lambda theta . phi(tau))`` over the ``5^T`` action
sequences from the start, computed by finite-horizon soft value iteration and a forward pass.
The robot estimates ``theta`` by MaxEnt IRL (the MAP under the uniform prior: the maximum
likelihood on the box ``[-1, 1]^N_phi``) and, in deployment, plans exactly for its estimate.

Measures, per ``theta``: the regret of the robot's deployment trajectory (averaged over
uniformly random start states), the KL divergence ``KL(P_theta || P_theta_hat)`` between the
MaxEnt trajectory distributions from the start, and ``||theta - theta_hat||^2``.

This module holds the world, the two demonstration policies, the robot's IRL and the
measures; ``examples/cirl_teaching.py`` runs the paper's experiment with them and prints its
table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from pymc_birl.mdp.planning import soft_values

__all__ = [
    "TeachingWorld",
    "teaching_world",
    "maxent_statistics",
    "optimal_trajectory",
    "enumerate_feature_counts",
    "instructive_trajectory",
    "maxent_irl",
    "trajectory_kl",
    "deployment_regret",
]

#: Action order of the teaching gridworld: (row, column) moves.
MOVES = ((-1, 0), (1, 0), (0, 1), (0, -1), (0, 0))
MOVE_NAMES = ("N", "S", "E", "W", "noop")


@dataclass(frozen=True, eq=False)
class TeachingWorld:
    """A deterministic gridworld with RBF features (see :func:`teaching_world`).

    Attributes
    ----------
    grid_size : int
    horizon : int
    rbf_width : float
    centres : ndarray, shape (N_phi, 2)
        Feature centres as (row, column).
    features : ndarray, shape (S, N_phi)
        ``phi(s)``; states are cells in row-major order.
    next_state : ndarray of int, shape (S, 5)
        The cell each action leads to (moves off the grid stay put).
    start : int
        The demonstration's start cell (the middle).
    """

    grid_size: int
    horizon: int
    rbf_width: float
    centres: np.ndarray = field(repr=False)
    features: np.ndarray = field(repr=False)
    next_state: np.ndarray = field(repr=False)
    start: int

    @property
    def n_states(self) -> int:
        """Number of cells."""
        return self.grid_size**2

    @property
    def n_features(self) -> int:
        """``N_phi``."""
        return int(self.features.shape[1])

    def cell(self, s: int) -> tuple[int, int]:
        """``(row, column)`` of state ``s``.

        Parameters
        ----------
        s : int
            A state: a cell index in row-major order, ``0 <= s < n_states``.

        Returns
        -------
        tuple of int
            ``(row, column)``, i.e. ``divmod(s, grid_size)``.
        """
        return divmod(int(s), self.grid_size)


def teaching_world(
    *,
    grid_size: int = 5,
    n_features: int = 3,
    rbf_width: float = 1.0,
    horizon: int = 6,
    centres: ArrayLike | None = None,
    rng: np.random.Generator | int | None = 0,
) -> TeachingWorld:
    """The gridworld of the teaching experiment.

    Parameters
    ----------
    grid_size : int
        Cells per side (default 5; odd sizes have a middle cell).
    n_features : int
        ``N_phi``, the number of RBF features (default 3; the paper also uses 10).
    rbf_width : float
        ``phi_i(s) = exp(-||s - c_i||^2 / (2 rbf_width^2))`` in cell units (default 1).
    horizon : int
        Steps per demonstration and per deployment trajectory (default 6).
    centres : array_like, shape (n_features, 2), optional
        Feature centres (row, column); default: distinct cells drawn with ``rng``.
    rng : numpy Generator or seed
        For the default centres (default seed 0, so the world is fixed).

    Returns
    -------
    TeachingWorld

    Examples
    --------
    >>> from pymc_birl.cirl import teaching_world
    >>> w = teaching_world()
    >>> w.n_states, w.n_features, w.start, w.cell(w.start)
    (25, 3, 12, (2, 2))
    """
    n = int(grid_size)
    if n < 2 or n != grid_size:
        raise ValueError(f"grid_size must be an integer >= 2, got {grid_size!r}")
    if int(horizon) != horizon or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    if not rbf_width > 0:
        raise ValueError(f"rbf_width must be positive, got {rbf_width}")
    cells = np.array([(r, c) for r in range(n) for c in range(n)], dtype=float)
    if centres is None:
        k = int(n_features)
        if not 1 <= k <= n * n:
            raise ValueError(f"n_features must lie in [1, {n * n}], got {n_features}")
        idx = np.random.default_rng(rng).choice(n * n, size=k, replace=False)
        centres = cells[idx]
    centres = np.asarray(centres, dtype=float)
    if centres.ndim != 2 or centres.shape[1] != 2:
        raise ValueError(f"centres must have shape (n_features, 2), got {centres.shape}")
    d2 = ((cells[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    feats = np.exp(-d2 / (2.0 * rbf_width**2))
    nxt = np.zeros((n * n, len(MOVES)), dtype=np.int64)
    for s, (r, c) in enumerate(cells.astype(int)):
        for a, (dr, dc) in enumerate(MOVES):
            r2, c2 = r + dr, c + dc
            nxt[s, a] = r2 * n + c2 if 0 <= r2 < n and 0 <= c2 < n else s
    for arr in (centres, feats, nxt):
        arr.setflags(write=False)
    return TeachingWorld(
        n, int(horizon), float(rbf_width), centres, feats, nxt, (n // 2) * n + n // 2
    )


def _check_theta(world: TeachingWorld, theta: ArrayLike, name: str = "theta") -> np.ndarray:
    th = np.asarray(theta, dtype=float)
    if th.shape != (world.n_features,):
        raise ValueError(f"{name} must have shape ({world.n_features},), got {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ValueError(f"{name} must be finite")
    return th


# ---------------------------------------------------------------------- MaxEnt
def maxent_statistics(
    world: TeachingWorld, theta: ArrayLike, *, lam: float = 1.0, start: int | None = None
) -> tuple[float, np.ndarray]:
    """``log Z`` and expected feature counts of the MaxEnt trajectory distribution.

    ``P(tau) ∝ exp(lam theta . phi(tau))`` over the action sequences of ``world.horizon``
    steps from ``start`` (default ``world.start``): finite-horizon soft value iteration
    backwards, then a forward pass of the soft-optimal policy.

    Parameters
    ----------
    world : TeachingWorld
        The gridworld (from :func:`teaching_world`).
    theta : array_like, shape (N_phi,)
        The reward weights, ``R(s) = theta . phi(s)``; finite.
    lam : float
        ``lambda``, the rationality of the MaxEnt model (default 1; larger is closer to
        optimal).
    start : int, optional
        The start cell (default ``world.start``, the middle cell).

    Returns
    -------
    log_z : float
        ``log Z = log sum_tau exp(lam theta . phi(tau))`` over the ``5^T`` action sequences.
    expected_features : ndarray, shape (N_phi,)
        ``phi_theta = E[phi(tau)]``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import maxent_statistics, teaching_world
    >>> w = teaching_world(horizon=2)
    >>> log_z, phi = maxent_statistics(w, np.zeros(3))
    >>> bool(np.isclose(log_z, 2 * np.log(5)))        # theta = 0: all 25 sequences tie
    True
    """
    th = _check_theta(world, theta)
    lam = float(lam)
    start = world.start if start is None else int(start)
    r_next = lam * (world.features @ th)[world.next_state]  # (S, A): reward of entering
    v = np.zeros(world.n_states)
    policies = []
    for _ in range(world.horizon):
        q = r_next + v[world.next_state]
        v = soft_values(q, 1.0)
        policies.append(np.exp(q - v[:, None]))
    policies.reverse()
    d = np.zeros(world.n_states)
    d[start] = 1.0
    expected = np.zeros(world.n_features)
    flat_next = world.next_state.ravel()
    for pi in policies:
        weights = (d[:, None] * pi).ravel()
        d = np.bincount(flat_next, weights=weights, minlength=world.n_states).astype(
            float, copy=False
        )
        expected += d @ world.features
    return float(v[start]), expected


def _hard_values(world: TeachingWorld, reward: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Optimal finite-horizon values from every state and the greedy actions per step."""
    r_next = reward[world.next_state]
    v = np.zeros(world.n_states)
    greedy = []
    for _ in range(world.horizon):
        q = r_next + v[world.next_state]
        greedy.append(np.argmax(q, axis=1))  # ties: the first action in MOVES order
        v = q.max(axis=1)
    greedy.reverse()
    return v, greedy


def optimal_trajectory(
    world: TeachingWorld, theta: ArrayLike, *, start: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The expert's (DBE) demonstration: an optimal trajectory for ``theta``.

    Finite-horizon value iteration over ``world.horizon`` steps; ties between actions go to
    the first action.

    Parameters
    ----------
    world : TeachingWorld
        The gridworld (from :func:`teaching_world`).
    theta : array_like, shape (N_phi,)
        The reward weights, ``R(s) = theta . phi(s)``; finite.
    start : int, optional
        The start cell (default ``world.start``, the middle cell).

    Returns
    -------
    states : ndarray of int, shape (T + 1,)
        The visited cells, ``start`` first (``T = world.horizon``).
    feature_counts : ndarray, shape (N_phi,)
        ``phi(tau)``, the features summed over the ``T`` cells entered (not the start).
    """
    th = _check_theta(world, theta)
    _, greedy = _hard_values(world, world.features @ th)
    s = world.start if start is None else int(start)
    states = [s]
    for act in greedy:
        s = int(world.next_state[s, act[s]])
        states.append(s)
    states_arr = np.asarray(states)
    return states_arr, world.features[states_arr[1:]].sum(axis=0)


def enumerate_feature_counts(
    world: TeachingWorld, *, start: int | None = None, max_paths: int = 2_000_000
) -> tuple[np.ndarray, np.ndarray]:
    """Feature counts of every distinct trajectory of ``world.horizon`` steps.

    Trajectories are grown one step at a time; those that reach the same cell with the
    same feature counts so far are merged (they are interchangeable from then on), so the
    work is far below ``5^T``.

    Parameters
    ----------
    world : TeachingWorld
        The gridworld (from :func:`teaching_world`).
    start : int, optional
        The start cell (default ``world.start``, the middle cell).
    max_paths : int
        Limit on the number of distinct partial trajectories kept after any step (default
        2,000,000); more raise ``ValueError``, which bounds the memory used.

    Returns
    -------
    feature_counts : ndarray, shape (M, N_phi)
        One row per distinct ``(end cell, phi(tau))``.
    end_states : ndarray of int, shape (M,)
        The end cell of each row.

    Raises
    ------
    ValueError
        If more than ``max_paths`` distinct trajectories remain after a step.
    """
    s0 = world.start if start is None else int(start)
    states = np.array([s0])
    feats = np.zeros((1, world.n_features))
    n_a = world.next_state.shape[1]
    for _ in range(world.horizon):
        states2 = world.next_state[states].ravel()
        feats2 = np.repeat(feats, n_a, axis=0) + world.features[states2]
        key = np.column_stack([states2, np.round(feats2, 10)])
        _, idx = np.unique(key, axis=0, return_index=True)
        states, feats = states2[idx], feats2[idx]
        if states.size > max_paths:
            raise ValueError(f"more than max_paths={max_paths} distinct trajectories")
    return feats, states


def instructive_trajectory(
    world: TeachingWorld,
    theta: ArrayLike,
    *,
    eta: float = 1.0,
    lam: float = 1.0,
    candidates: np.ndarray | None = None,
) -> np.ndarray:
    """Feature counts of the instructive demonstration for ``theta``.

    ``argmax_tau theta . phi(tau) - eta ||phi_theta - phi(tau)||^2`` over all trajectories
    from the start, with ``phi_theta`` from :func:`maxent_statistics` at rationality ``lam``.

    Parameters
    ----------
    world : TeachingWorld
    theta : array_like, shape (N_phi,)
    eta : float
        Weight of the feature-matching term (default 1).
    lam : float
        The robot's MaxEnt rationality (default 1).
    candidates : ndarray, shape (M, N_phi), optional
        Precomputed :func:`enumerate_feature_counts` (reused across ``theta``).

    Returns
    -------
    ndarray, shape (N_phi,)
    """
    th = _check_theta(world, theta)
    if candidates is None:
        candidates, _ = enumerate_feature_counts(world)
    _, target = maxent_statistics(world, th, lam=lam)
    score = candidates @ th - float(eta) * ((candidates - target) ** 2).sum(axis=1)
    return candidates[int(np.argmax(score))].copy()


def maxent_irl(
    world: TeachingWorld,
    demo_features: ArrayLike,
    *,
    lam: float = 1.0,
    bound: float = 1.0,
    l2: float = 0.0,
    x0: ArrayLike | None = None,
) -> np.ndarray:
    """MaxEnt IRL: the MAP of ``theta`` from one demonstration under a uniform box prior.

    Maximises ``lam theta . phi(tau) - log Z(theta) - l2 ||theta||^2`` over
    ``[-bound, bound]^N_phi`` (L-BFGS-B; gradient ``lam (phi(tau) - E_theta phi)``).

    Parameters
    ----------
    world : TeachingWorld
    demo_features : array_like, shape (N_phi,)
        ``phi(tau)`` of the demonstration.
    lam : float
        The robot's model of the human's rationality (default 1).
    bound : float
        The prior box half-width (default 1, the prior ``U([-1, 1]^N_phi)``).
    l2 : float
        Optional ridge penalty (default 0).
    x0 : array_like, optional
        Starting point (default zeros).

    Returns
    -------
    ndarray, shape (N_phi,)
    """
    phi = np.asarray(demo_features, dtype=float)
    if phi.shape != (world.n_features,):
        raise ValueError(f"demo_features must have shape ({world.n_features},), got {phi.shape}")
    lam = float(lam)

    def objective(th: np.ndarray) -> tuple[float, np.ndarray]:
        log_z, expected = maxent_statistics(world, th, lam=lam)
        f = -(lam * th @ phi - log_z - l2 * th @ th)
        g = -(lam * (phi - expected) - 2 * l2 * th)
        return f, g

    start = np.zeros(world.n_features) if x0 is None else np.asarray(x0, dtype=float)
    res = optimize.minimize(
        objective,
        start,
        jac=True,
        method="L-BFGS-B",
        bounds=[(-bound, bound)] * world.n_features,
        options={"maxiter": 500, "gtol": 1e-9},
    )
    return res.x


def trajectory_kl(
    world: TeachingWorld, theta: ArrayLike, theta_hat: ArrayLike, *, lam: float = 1.0
) -> float:
    """``KL(P_theta || P_theta_hat)`` between MaxEnt trajectory distributions from the start.

    ``= lam (theta - theta_hat) . phi_theta - log Z(theta) + log Z(theta_hat)``, both
    distributions over the ``world.horizon``-step action sequences from ``world.start``
    (see :func:`maxent_statistics`).

    Parameters
    ----------
    world : TeachingWorld
        The gridworld (from :func:`teaching_world`).
    theta : array_like, shape (N_phi,)
        The true reward weights (the distribution the expectation is under).
    theta_hat : array_like, shape (N_phi,)
        The estimated reward weights.
    lam : float
        ``lambda``, the rationality of the MaxEnt model (default 1).

    Returns
    -------
    float
        The KL divergence in nats; clipped at 0 against rounding.
    """
    th = _check_theta(world, theta)
    th_hat = _check_theta(world, theta_hat, "theta_hat")
    log_z, phi = maxent_statistics(world, th, lam=lam)
    log_z_hat, _ = maxent_statistics(world, th_hat, lam=lam)
    return max(0.0, float(lam * (th - th_hat) @ phi - log_z + log_z_hat))


def deployment_regret(
    world: TeachingWorld,
    theta: ArrayLike,
    theta_hat: ArrayLike,
    *,
    starts: Literal["all"] | ArrayLike = "all",
) -> float:
    """Regret of the robot that plans exactly for ``theta_hat`` when the reward is ``theta``.

    ``V*_theta(s) - V^{pi_hat}_theta(s)`` with ``pi_hat`` optimal (ties: the first action) for
    ``theta_hat``, over ``world.horizon`` steps, averaged over ``starts``: ``"all"`` (every cell
    equally likely, default) or an array of start cells. Never negative.

    Parameters
    ----------
    world : TeachingWorld
        The gridworld (from :func:`teaching_world`).
    theta : array_like, shape (N_phi,)
        The true reward weights, under which both policies are evaluated.
    theta_hat : array_like, shape (N_phi,)
        The robot's estimate, for which it plans.
    starts : "all" or array_like of int
        The start cells averaged over: ``"all"`` (every cell, default) or given cells.

    Returns
    -------
    float
        The mean regret over ``starts``, in units of the reward ``theta . phi`` summed over
        the ``world.horizon`` steps.
    """
    th = _check_theta(world, theta)
    th_hat = _check_theta(world, theta_hat, "theta_hat")
    reward = world.features @ th
    v_star, _ = _hard_values(world, reward)
    _, greedy = _hard_values(world, world.features @ th_hat)
    # evaluate the theta_hat-greedy policy under theta, backwards
    v = np.zeros(world.n_states)
    for act in reversed(greedy):
        s2 = world.next_state[np.arange(world.n_states), act]
        v = reward[s2] + v[s2]
    if isinstance(starts, str):
        if starts != "all":
            raise ValueError(f"starts must be 'all' or an array of cells, got {starts!r}")
        s = np.arange(world.n_states)
    else:
        s = np.asarray(starts, dtype=np.int64).ravel()
        if s.size == 0 or s.min() < 0 or s.max() >= world.n_states:
            raise ValueError(f"starts must be cells in [0, {world.n_states})")
    return float(np.mean(v_star[s] - v[s]))
