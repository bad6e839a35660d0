"""Layer 1, MDPs: tabular MDPs, planners, demonstrations and environments.

Plain numpy and scipy; nothing here knows about pytensor or PyMC.
"""

from pymc_birl.mdp import envs, planning
from pymc_birl.mdp.demonstrations import Demonstrations, simulate_demonstrations
from pymc_birl.mdp.planning import ConvergenceError
from pymc_birl.mdp.tabular import TabularMDP

__all__ = [
    "TabularMDP",
    "Demonstrations",
    "simulate_demonstrations",
    "ConvergenceError",
    "envs",
    "planning",
]
