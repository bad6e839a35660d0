"""The paperclip-staple game of the CIRL supplement: the game, exact intervals, solvers."""

from fractions import Fraction

import numpy as np
import pytest

from pymc_birl.cirl import (
    GameTree,
    dbe_policy,
    human_best_response,
    joint_value,
    paperclip_best_response_intervals,
    paperclip_game,
    robot_best_response,
    solve_exact,
)

from ._reference import brute_force_value

LO, HI = Fraction(41, 92), Fraction(51, 92)  # the paper's thresholds


def test_human_best_response_to_the_irl_robot_has_the_papers_thresholds():
    # the robot's best response to DBE, (0,2) -> (0,90), (1,1) -> (50,50), (2,0) -> (90,0)
    # (examples/cirl_paperclip.py derives it): H makes one of each on [41/92, 51/92]
    assert paperclip_best_response_intervals([0, 1, 2]) == {
        0: (Fraction(0), LO),
        1: (LO, HI),
        2: (HI, Fraction(1)),
    }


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
