"""pymc_birl: Bayesian inverse reinforcement learning as ordinary PyMC models."""

from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError, version

from pymc_birl import envs, planning
from pymc_birl.demonstrations import Demonstrations, simulate_demonstrations
from pymc_birl.mdp import TabularMDP
from pymc_birl.planning import ConvergenceError

try:
    __version__ = version("pymc-birl")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

logging.getLogger("pymc_birl").addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    "TabularMDP",
    "Demonstrations",
    "simulate_demonstrations",
    "ConvergenceError",
    "envs",
    "planning",
]
