"""The paperclip-staple game of the CIRL supplement, checked in exact arithmetic."""

from fractions import Fraction

import numpy as np
import pytest

from pymc_birl.cirl import (
    GameTree,
    dbe_policy,
    human_best_response,
    joint_value,
    paperclip_analysis,
    paperclip_best_response_intervals,
    paperclip_exact,
    paperclip_game,
    robot_best_response,
    solve_exact,
)

from ._reference import brute_force_value

LO, HI = Fraction(41, 92), Fraction(51, 92)  # the paper's thresholds
MIDPOINTS = [Fraction(2 * k + 1, 184) for k in range(92)]


def _exact_value(choice):
    """Mean over the grid of H's plus R's reward, with R's paper response, in Fractions."""
    resp = {0: (0, 90), 1: (50, 50), 2: (90, 0)}
    own = {0: (0, 2), 1: (1, 1), 2: (2, 0)}
    total = Fraction(0)
    for th, c in zip(MIDPOINTS, choice, strict=True):
        (p1, q1), (p2, q2) = own[c], resp[c]
        total += (p1 + p2) * th + (q1 + q2) * (1 - th)
    return total / len(MIDPOINTS)


def test_robot_best_response_to_dbe_and_human_thresholds():
    ana = paperclip_analysis(92)
    # (0,2) -> (0,90), (1,1) -> (50,50), (2,0) -> (90,0)
    assert ana.robot_response == [0, 1, 2]
    expected = [1 if LO <= th <= HI else (0 if th < LO else 2) for th in MIDPOINTS]
    assert ana.human_choice.tolist() == expected
    assert ana.human_choice.tolist().count(1) == 10  # (2k+1)/184 in [82/184, 102/184]


def test_exact_arithmetic_agrees_with_the_paper():
    ex = paperclip_exact(92)
    assert ex.robot_response == [0, 1, 2]
    assert ex.intervals == {0: (Fraction(0), LO), 1: (LO, HI), 2: (HI, Fraction(1))}
    assert ex.dbe_choice == [0 if th < Fraction(1, 2) else 2 for th in MIDPOINTS]
    # posterior means after (0,2) and (2,0): E[theta | theta < 1/2] = 1/4 on the midpoints
    assert ex.posterior_means[0] == Fraction(1, 4) and ex.posterior_means[2] == Fraction(3, 4)
    assert ex.posterior_means[1] is None  # DBE never makes one of each
    assert ex.dbe_value == _exact_value(ex.dbe_choice) == 69
    human = [1 if LO <= th <= HI else (0 if th < LO else 2) for th in MIDPOINTS]
    assert ex.human_choice == human
    assert ex.best_response_value == _exact_value(human) > ex.dbe_value


def test_intervals_for_other_robot_responses():
    # a robot that always makes (50, 50): H makes the most of her own move
    iv = paperclip_best_response_intervals([1, 1, 1])
    assert iv == {
        0: (Fraction(0), Fraction(1, 2)),
        1: (Fraction(1, 2), Fraction(1, 2)),
        2: (Fraction(1, 2), Fraction(1)),
    }
    with pytest.raises(ValueError, match="robot option"):
        paperclip_best_response_intervals([0, 1, 5])


def test_float_solvers_match_the_exact_values():
    ana = paperclip_analysis(92)
    ex = paperclip_exact(92)
    assert ana.dbe_value == pytest.approx(float(ex.dbe_value), abs=1e-9)
    assert ana.best_response_value == pytest.approx(float(ex.best_response_value), abs=1e-9)
    assert ana.best_response_value > ana.dbe_value
    # the optimum is at least the new pair; on this grid the new pair is optimal
    assert ana.optimal_value >= ana.best_response_value - 1e-9
    assert ana.optimal_value == pytest.approx(float(ex.best_response_value), abs=1e-9)
    lo, hi = ana.one_of_each_interval()
    assert float(LO) <= lo and hi <= float(HI)


def test_optimum_on_a_coarse_grid_equals_brute_force():
    grid = [0.05, 0.25, 0.45, 0.5, 0.55, 0.9]
    game = paperclip_game(grid)
    assert solve_exact(game).value == pytest.approx(brute_force_value(game), abs=1e-9)


def test_alpha_solver_best_response_matches_tree():
    game = paperclip_game(20)
    pi = dbe_policy(game)
    tree = GameTree(game)
    rho, _ = robot_best_response(tree, tree.markov_human(pi))
    sol = solve_exact(game, human_policy=pi)
    assert sol.value == pytest.approx(joint_value(tree, tree.markov_human(pi), rho), abs=1e-9)
    # the alpha-vector robot, tracked on the tree, invites the same human best response
    rho_alpha = tree.robot_from_solution(sol)
    np.testing.assert_array_equal(
        human_best_response(tree, rho_alpha)[tree.roots[0]],
        human_best_response(tree, rho)[tree.roots[0]],
    )


def test_game_layout():
    game = paperclip_game([0.0, 1.0])
    assert game.horizon == 2 and game.discount == 1.0
    np.testing.assert_allclose(game.rewards[0, :3, game.robot_noop], [[2, 0], [1, 1], [0, 2]])
    np.testing.assert_allclose(game.rewards[1, game.human_noop, :3], [[90, 0], [50, 50], [0, 90]])
    with pytest.raises(ValueError, match="lie in"):
        paperclip_game([1.5])
