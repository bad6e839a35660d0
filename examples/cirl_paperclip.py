"""The paperclip-staple game of the CIRL supplement: DBE, best responses, the optimum.

Prints the robot's best response to a demonstration by expert (DBE), the human's best
response to that robot (exact thresholds, in rational arithmetic), and the joint values of
the DBE pair, of the new pair and of the CIRL optimum (modified Bellman update).

The game is :func:`pymc_birl.cirl.paperclip_game`; this script reproduces the supplement's
analysis of it: :func:`paperclip_exact` in rational arithmetic, :func:`paperclip_analysis`
with the library's general solvers (which the tests check against each other).

Usage: python examples/cirl_paperclip.py [N_CELLS]   (default 92 cells of theta ~ U[0, 1])
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl import (
    HUMAN_OPTIONS,
    ROBOT_OPTIONS,
    CIRLGame,
    GameTree,
    dbe_policy,
    human_best_response,
    iterated_best_response,
    joint_value,
    paperclip_best_response_intervals,
    paperclip_game,
    robot_best_response,
    solve_exact,
)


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


def paperclip_analysis(theta_grid: int | ArrayLike = 92) -> PaperclipAnalysis:
    """DBE, the robot's best response, the human's best response and the optimum.

    The robot's best response to DBE is computed on the game's history tree (exact
    posteriors); the human's best response to it likewise; the optimum with the modified
    Bellman update.

    Parameters
    ----------
    theta_grid : int or sequence of float
        As in :func:`pymc_birl.cirl.paperclip_game`.

    Returns
    -------
    PaperclipAnalysis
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


def main(n_cells: int = 92) -> None:
    """Print the analysis for ``theta`` on ``n_cells`` cell midpoints."""
    start = time.perf_counter()
    exact = paperclip_exact(n_cells)
    ana = paperclip_analysis(n_cells)
    ibr = iterated_best_response(paperclip_game(n_cells))
    print(f"Paperclip-staple game, theta on the {n_cells} cell midpoints of [0, 1]\n")

    print("Robot's best response to DBE (posterior mean of theta after each human option)")
    print(
        f"  {'H makes':<10} {'E[theta | H]':>14}  {'R makes (exact)':>16}  {'R makes (solver)':>17}"
    )
    for h in range(3):
        mean = exact.posterior_means[h]
        mean_s = "off-path" if mean is None else f"{mean} = {float(mean):.4f}"
        print(
            f"  {str(HUMAN_OPTIONS[h]):<10} {mean_s:>14}  "
            f"{str(ROBOT_OPTIONS[exact.robot_response[h]]):>16}  "
            f"{str(ROBOT_OPTIONS[ana.robot_response[h]]):>17}"
        )

    print("\nHuman's best response to that robot (exact intervals of theta)")
    for h in range(3):
        iv = exact.intervals[h]
        text = (
            "never"
            if iv is None
            else f"[{iv[0]}, {iv[1]}] = [{float(iv[0]):.4f}, {float(iv[1]):.4f}]"
        )
        print(f"  {str(HUMAN_OPTIONS[h]):<10} {text}")
    lo, hi = ana.one_of_each_interval()
    print(f"  on the grid, (1, 1) for theta from {lo:.4f} to {hi:.4f}")

    print("\nJoint value E[reward of H + reward of R]")
    rows = [
        ("DBE + robot best response", float(exact.dbe_value), ana.dbe_value, str(exact.dbe_value)),
        (
            "human BR + robot BR",
            float(exact.best_response_value),
            ana.best_response_value,
            str(exact.best_response_value),
        ),
        ("CIRL optimum (solve_exact)", float("nan"), ana.optimal_value, ""),
        ("iterated best response", float("nan"), ibr.value, ""),
    ]
    print(f"  {'pair':<28} {'exact':>10} {'fraction':>10} {'solver':>10}")
    for name, ex, fl, frac in rows:
        ex_s = "" if ex != ex else f"{ex:.6f}"
        print(f"  {name:<28} {ex_s:>10} {frac:>10} {fl:>10.6f}")
    print(
        f"\nIBR rounds: {[(round(v['robot_br'], 4), round(v['human_br'], 4)) for v in ibr.values]}"
    )
    print(f"({time.perf_counter() - start:.2f} s)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 92)
