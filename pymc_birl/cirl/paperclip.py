"""The paperclip-staple game of the CIRL paper's supplement.

At ``t = 0`` the human makes ``(0, 2)``, ``(1, 1)`` or ``(2, 0)`` (paperclips, staples); at
``t = 1`` the robot, having seen that, makes ``(0, 90)``, ``(50, 50)`` or ``(90, 0)``. Each
paperclip is worth ``theta`` and each staple ``1 - theta``, ``theta ~ U[0, 1]``.

The robot's best response to a demonstration by expert (the human makes the most of her own
move, so ``(0, 2)`` when ``theta < 1/2`` and ``(2, 0)`` when ``theta > 1/2``) maps
``(0, 2) -> (0, 90)``, ``(1, 1) -> (50, 50)``, ``(2, 0) -> (90, 0)``; the human's best response
to that robot makes ``(1, 1)`` for ``theta`` in ``[41/92, 51/92]``, which DBE never does.
``examples/cirl_paperclip.py`` reproduces the supplement's analysis, in exact rational
arithmetic and with the general solvers of :mod:`pymc_birl.cirl`.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl.game import CIRLGame

__all__ = [
    "HUMAN_OPTIONS",
    "ROBOT_OPTIONS",
    "paperclip_game",
    "paperclip_best_response_intervals",
]

#: The human's options ``(paperclips, staples)`` at ``t = 0``.
HUMAN_OPTIONS: tuple[tuple[int, int], ...] = ((0, 2), (1, 1), (2, 0))
#: The robot's options at ``t = 1``.
ROBOT_OPTIONS: tuple[tuple[int, int], ...] = ((0, 90), (50, 50), (90, 0))


def _grid(theta_grid: int | ArrayLike) -> np.ndarray:
    grid = np.asarray(theta_grid, dtype=float)
    if grid.ndim == 0:
        n = int(grid)
        if n < 1 or n != grid:
            raise ValueError(f"theta_grid must be a positive int or an array, got {theta_grid!r}")
        return (np.arange(n) + 0.5) / n
    if grid.ndim != 1 or grid.size < 1:
        raise ValueError("theta_grid must be a non-empty 1-D sequence")
    if np.any(grid < 0) or np.any(grid > 1):
        raise ValueError("theta_grid values must lie in [0, 1]")
    return grid


def paperclip_game(theta_grid: int | ArrayLike = 92, *, prior: ArrayLike | None = None) -> CIRLGame:
    """The paperclip-staple game on a grid of ``theta``.

    Parameters
    ----------
    theta_grid : int or sequence of float
        Grid values in ``[0, 1]``, or ``n`` for the midpoints ``(k + 1/2) / n`` of ``n`` equal
        cells (default 92, so that ``41/92`` and ``51/92`` are cell edges).
    prior : array_like, optional
        Probabilities of the grid values (default uniform: ``U[0, 1]`` discretised).

    Returns
    -------
    CIRLGame
        Turn-based, states ``"H"`` (t = 0), ``"R"`` (t = 1) and ``"end"``, horizon 2,
        undiscounted; human actions 0, 1, 2 are :data:`HUMAN_OPTIONS`, robot actions 0, 1,
        2 are :data:`ROBOT_OPTIONS` (index 3 is each player's no-op).

    Examples
    --------
    >>> from pymc_birl.cirl import paperclip_game, solve_exact
    >>> game = paperclip_game([0.25, 0.75])
    >>> game.n_states, game.n_human_actions, game.n_robot_actions
    (3, 4, 4)
    >>> solve_exact(game).value      # 92 * 3/4: H signals theta, R makes 90 of the right kind
    69.0
    """
    grid = _grid(theta_grid)
    n_k = grid.size
    th = np.zeros((3, 3, 3))
    th[0, :, 1] = 1.0
    tr = np.zeros((3, 3, 3))
    tr[1, :, 2] = 1.0
    rh = np.zeros((3, 3, n_k))
    rr = np.zeros((3, 3, n_k))
    for i, (p, q) in enumerate(HUMAN_OPTIONS):
        rh[0, i] = p * grid + q * (1 - grid)
    for j, (p, q) in enumerate(ROBOT_OPTIONS):
        rr[1, j] = p * grid + q * (1 - grid)
    return CIRLGame.turn_based(
        ["H", "R", "end"],
        th,
        tr,
        rh,
        rr,
        prior=prior,
        thetas=grid,
        horizon=2,
        discount=1.0,
        state_labels=["human", "robot", "end"],
        human_action_labels=[str(o) for o in HUMAN_OPTIONS],
        robot_action_labels=[str(o) for o in ROBOT_OPTIONS],
    )


def _line(h: int, r: int) -> tuple[Fraction, Fraction]:
    """Total reward of (human option h, robot option r) as a + b theta, exactly."""
    (p1, q1), (p2, q2) = HUMAN_OPTIONS[h], ROBOT_OPTIONS[r]
    a = Fraction(q1 + q2)
    return a, Fraction(p1 + p2) - a


def paperclip_best_response_intervals(
    robot_response: Sequence[int],
) -> dict[int, tuple[Fraction, Fraction] | None]:
    """Where each human option is a best response to a robot response, in exact arithmetic.

    Parameters
    ----------
    robot_response : sequence of 3 ints
        ``robot_response[h]``: the robot's option after the human's option ``h``.

    Returns
    -------
    dict
        ``{h: (lo, hi)}``: the closed interval of ``theta`` in ``[0, 1]`` on which option
        ``h`` maximises the total reward (None if it never does). Each total is linear in
        ``theta`` with integer coefficients, so the breakpoints are exact fractions.

    Examples
    --------
    >>> from pymc_birl.cirl import paperclip_best_response_intervals
    >>> paperclip_best_response_intervals([0, 1, 2])[1]
    (Fraction(41, 92), Fraction(51, 92))
    """
    resp = [int(r) for r in robot_response]
    if len(resp) != 3 or any(not 0 <= r < 3 for r in resp):
        raise ValueError("robot_response must give a robot option (0, 1 or 2) per human option")
    lines = [_line(h, resp[h]) for h in range(3)]
    # candidate breakpoints: 0, 1 and every pairwise intersection inside [0, 1]
    points = {Fraction(0), Fraction(1)}
    for i in range(3):
        for j in range(i + 1, 3):
            (a1, b1), (a2, b2) = lines[i], lines[j]
            if b1 != b2:
                x = (a2 - a1) / (b1 - b2)
                if 0 <= x <= 1:
                    points.add(x)
    pts = sorted(points)
    # a line is optimal on a closed interval; test at breakpoints and midpoints
    probes = sorted(set(pts) | {(u + v) / 2 for u, v in zip(pts, pts[1:], strict=False)})
    out: dict[int, tuple[Fraction, Fraction] | None] = {}
    for h in range(3):
        a, b = lines[h]
        best = [x for x in probes if a + b * x >= max(a2 + b2 * x for a2, b2 in lines)]
        out[h] = (min(best), max(best)) if best else None
    return out
