"""Standard tabular environments, each returned as a :class:`~pymc_birl.TabularMDP`."""

from pymc_birl.mdp.envs.grid import GRID_ACTIONS, gridworld
from pymc_birl.mdp.envs.gym import from_gymnasium
from pymc_birl.mdp.envs.synthetic import chain, random_mdp

__all__ = ["GRID_ACTIONS", "gridworld", "chain", "random_mdp", "from_gymnasium"]
