"""The optional pomdp-py adapter (its planning tests are skipped without pomdp-py)."""

import importlib
import sys

import numpy as np
import pytest

from pymc_birl.cirl import (
    dbe_policy,
    paperclip_game,
    pomdp_value_iteration,
    random_game,
    robot_pomdp,
)
from pymc_birl.cirl.pomdp_py_adapter import OnlineRobot, make_agent, plan_online

try:
    import pomdp_py  # noqa: F401

    HAVE_POMDP_PY = True
except ImportError:
    HAVE_POMDP_PY = False
needs_pomdp_py = pytest.mark.skipif(not HAVE_POMDP_PY, reason="pomdp-py is not installed")


def test_module_imports_without_pomdp_py_and_explains(monkeypatch):
    # a fresh import of the adapter with pomdp-py hidden (None in sys.modules makes
    # `import pomdp_py` raise ImportError); monkeypatch puts the real modules back afterwards
    import pymc_birl.cirl

    real = sys.modules["pymc_birl.cirl.pomdp_py_adapter"]
    monkeypatch.setattr(pymc_birl.cirl, "pomdp_py_adapter", real)
    monkeypatch.setitem(sys.modules, "pomdp_py", None)
    monkeypatch.delitem(sys.modules, "pymc_birl.cirl.pomdp_py_adapter")
    adapter = importlib.import_module("pymc_birl.cirl.pomdp_py_adapter")
    assert adapter.pomdp_py is None
    g = paperclip_game([0.5])
    with pytest.raises(ImportError, match="pip install pomdp-py"):
        adapter.plan_online(robot_pomdp(g, dbe_policy(g)))


@needs_pomdp_py
def test_pouct_picks_the_exact_best_action_when_the_gap_is_clear():
    # random games whose best first action wins by a clear margin (checked exactly)
    checked = 0
    for seed in range(6):
        game = random_game(2, 2, 3, 2, horizon=3, rng=seed)
        pomdp = robot_pomdp(game, dbe_policy(game, robot_policy=np.full((2, 3), 1 / 3)))
        sol = pomdp_value_iteration(pomdp)
        q = np.sort(sol.q_values(pomdp.initial_belief))
        if q[-1] - q[-2] < 0.2:
            continue
        a = plan_online(pomdp, num_sims=1500, rng=seed)
        assert a == sol.action(pomdp.initial_belief)
        checked += 1
        if checked == 2:
            break
    assert checked == 2


@needs_pomdp_py
@pytest.mark.parametrize("algorithm", ["pouct", "pomcp"])
def test_online_robot_in_the_paperclip_game(algorithm):
    game = paperclip_game([0.25, 0.75])
    robot = OnlineRobot(
        robot_pomdp(game, dbe_policy(game)), num_sims=400, algorithm=algorithm, rng=0
    )
    robot.observe(game.robot_noop, 2 * game.n_states + 1)  # H made (2, 0)
    np.testing.assert_allclose(robot.belief.reshape(3, 2).sum(axis=0), [0.0, 1.0])
    assert robot.t == 1
    assert robot.act() == 2  # R makes (90, 0)


@needs_pomdp_py
def test_agent_validation():
    game = paperclip_game([0.25, 0.75])
    pomdp = robot_pomdp(game, dbe_policy(game))
    assert make_agent(pomdp) is not None
    with pytest.raises(ValueError, match="algorithm"):
        make_agent(pomdp, algorithm="dqn")
    with pytest.raises(ValueError, match="belief must be a distribution"):
        make_agent(pomdp, np.ones(3))
