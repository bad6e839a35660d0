"""The paperclip-staple game of the CIRL paper's supplement.

At ``t = 0`` the human makes ``(0, 2)``, ``(1, 1)`` or ``(2, 0)`` (paperclips, staples); at
``t = 1`` the robot, having seen that, makes ``(0, 90)``, ``(50, 50)`` or ``(90, 0)``. Each
paperclip is worth ``theta`` and each staple ``1 - theta``, ``theta ~ U[0, 1]``.

The robot's best response to a demonstration by expert (the human makes the most of her own
move, so ``(0, 2)`` when ``theta < 1/2`` and ``(2, 0)`` when ``theta > 1/2``) maps
``(0, 2) -> (0, 90)``, ``(1, 1) -> (50, 50)``, ``(2, 0) -> (90, 0)``; the human's best response
to that robot makes ``(1, 1)`` for ``theta`` in ``[41/92, 51/92]``, which DBE never does.
:func:`paperclip_exact` redoes the whole argument in exact rational arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from pymc_birl.cirl.alpha import solve_exact
from pymc_birl.cirl.best_response import (
    GameTree,
    dbe_policy,
    human_best_response,
    joint_value,
    robot_best_response,
)
from pymc_birl.cirl.game import CIRLGame

__all__ = [
    "HUMAN_OPTIONS",
    "ROBOT_OPTIONS",
    "paperclip_game",
    "paperclip_best_response_intervals",
    "paperclip_exact",
    "PaperclipExact",
    "paperclip_analysis",
    "PaperclipAnalysis",
]

#: The human's options ``(paperclips, staples)`` at ``t = 0``.
HUMAN_OPTIONS: tuple[tuple[int, int], ...] = ((0, 2), (1, 1), (2, 0))
#: The robot's options at ``t = 1``.
ROBOT_OPTIONS: tuple[tuple[int, int], ...] = ((0, 90), (50, 50), (90, 0))


def _grid(theta_grid: Any) -> np.ndarray:
    if np.ndim(theta_grid) == 0:
        n = int(theta_grid)
        if n < 1 or n != theta_grid:
            raise ValueError(f"theta_grid must be a positive int or an array, got {theta_grid!r}")
        return (np.arange(n) + 0.5) / n
    grid = np.asarray([float(v) for v in theta_grid], dtype=float)
    if grid.ndim != 1 or grid.size < 1:
        raise ValueError("theta_grid must be a non-empty 1-D sequence")
    if np.any(grid < 0) or np.any(grid > 1):
        raise ValueError("theta_grid values must lie in [0, 1]")
    return grid


def paperclip_game(theta_grid: Any = 92, *, prior: Any = None) -> CIRLGame:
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


@dataclass
class PaperclipExact:
    """Exact results of :func:`paperclip_exact` (all :class:`~fractions.Fraction`)."""

    thetas: list[Fraction]
    dbe_choice: list[int]
    robot_response: list[int]
    posterior_means: list[Fraction | None]
    human_choice: list[int]
    intervals: dict[int, tuple[Fraction, Fraction] | None]
    dbe_value: Fraction
    best_response_value: Fraction


def paperclip_exact(thetas: Sequence[Fraction | int | str] | int = 92) -> PaperclipExact:
    """The DBE analysis of the paperclip game in exact rational arithmetic.

    DBE: the human maximises her own move (ties: the lowest option). The robot's best
    response to each observed option maximises the reward under the exact posterior mean of
    ``theta`` (its reward is linear in ``theta``); an option DBE never produces leaves the
    prior. The human then best-responds to that robot, per ``theta``.

    Parameters
    ----------
    thetas : int or sequence of rationals
        A uniform prior on these values, or ``n`` for the cell midpoints ``(2k + 1) / (2n)``.

    Returns
    -------
    PaperclipExact

    Examples
    --------
    >>> from pymc_birl.cirl import paperclip_exact
    >>> ex = paperclip_exact(92)
    >>> ex.robot_response, ex.dbe_value
    ([0, 1, 2], Fraction(69, 1))
    """
    if isinstance(thetas, int):
        grid = [Fraction(2 * k + 1, 2 * thetas) for k in range(thetas)]
    else:
        grid = [Fraction(v) for v in thetas]
    if not grid:
        raise ValueError("thetas must be non-empty")
    n = len(grid)

    def own(h: int, th: Fraction) -> Fraction:
        p, q = HUMAN_OPTIONS[h]
        return p * th + q * (1 - th)

    def robot(r: int, th: Fraction) -> Fraction:
        p, q = ROBOT_OPTIONS[r]
        return p * th + q * (1 - th)

    dbe = [max(range(3), key=lambda h, th=th: (own(h, th), -h)) for th in grid]
    prior_mean = sum(grid, Fraction(0)) / n
    means: list[Fraction | None] = []
    response = []
    for h in range(3):
        sel = [th for th, c in zip(grid, dbe, strict=True) if c == h]
        m = sum(sel, Fraction(0)) / len(sel) if sel else None
        means.append(m)
        use = prior_mean if m is None else m
        response.append(max(range(3), key=lambda r, use=use: (robot(r, use), -r)))
    human = [
        max(range(3), key=lambda h, th=th: (own(h, th) + robot(response[h], th), -h)) for th in grid
    ]
    dbe_value = (
        sum(
            (own(c, th) + robot(response[c], th) for th, c in zip(grid, dbe, strict=True)),
            Fraction(0),
        )
        / n
    )
    br_value = (
        sum(
            (own(c, th) + robot(response[c], th) for th, c in zip(grid, human, strict=True)),
            Fraction(0),
        )
        / n
    )
    return PaperclipExact(
        grid,
        dbe,
        response,
        means,
        human,
        paperclip_best_response_intervals(response),
        dbe_value,
        br_value,
    )


@dataclass
class PaperclipAnalysis:
    """The paperclip game solved with the general CIRL machinery (floats).

    Attributes
    ----------
    game : CIRLGame
    robot_response : list of int
        The robot's option after each human option, best response to DBE.
    human_choice : ndarray of int, shape (K,)
        The human's best response to that robot, per grid value.
    dbe_value, best_response_value, optimal_value : float
        Joint values of (DBE, robot BR), of (human BR, robot BR), and the CIRL optimum
        from :func:`~pymc_birl.cirl.solve_exact`.
    """

    game: CIRLGame
    robot_response: list[int]
    human_choice: np.ndarray
    dbe_value: float
    best_response_value: float
    optimal_value: float

    def one_of_each_interval(self) -> tuple[float, float] | None:
        """The smallest and largest grid ``theta`` at which the human makes ``(1, 1)``."""
        th = self.game.thetas[self.human_choice == 1]
        return (float(th.min()), float(th.max())) if th.size else None


def paperclip_analysis(theta_grid: Any = 92) -> PaperclipAnalysis:
    """DBE, the robot's best response, the human's best response and the optimum.

    The robot's best response to DBE is computed on the game's history tree (exact
    posteriors); the human's best response to it likewise; the optimum with the modified
    Bellman update.

    Parameters
    ----------
    theta_grid : int or sequence of float
        As in :func:`paperclip_game`.
    """
    game = paperclip_game(theta_grid)
    tree = GameTree(game)
    pi_dbe = tree.markov_human(dbe_policy(game))
    rho, _ = robot_best_response(tree, pi_dbe)
    root = tree.roots[0]
    noop_r = game.robot_noop
    response = []
    for h in range(3):
        child = tree.children[root, h, noop_r, 1]
        response.append(int(np.argmax(rho[child])))
    pi_br = human_best_response(tree, rho)
    return PaperclipAnalysis(
        game,
        response,
        np.argmax(pi_br[root], axis=0),
        joint_value(tree, pi_dbe, rho),
        joint_value(tree, pi_br, rho),
        solve_exact(game).value,
    )
