"""pymc_birl: Bayesian inverse reinforcement learning as ordinary PyMC models."""

from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError, version

from pymc_birl import backends, diagnostics, envs, metrics, planning, policy, posterior
from pymc_birl.demonstrations import Demonstrations, simulate_demonstrations
from pymc_birl.estimator import BIRL
from pymc_birl.likelihood import BoltzmannPolicy
from pymc_birl.mdp import TabularMDP
from pymc_birl.model import build_birl_model
from pymc_birl.op import q_star
from pymc_birl.planning import ConvergenceError
from pymc_birl.samplers import PolicyWalk

try:
    __version__ = version("pymc-birl")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

logging.getLogger("pymc_birl").addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    "TabularMDP",
    "BIRL",
    "Demonstrations",
    "simulate_demonstrations",
    "ConvergenceError",
    "q_star",
    "BoltzmannPolicy",
    "build_birl_model",
    "PolicyWalk",
    "backends",
    "diagnostics",
    "metrics",
    "policy",
    "posterior",
    "envs",
    "planning",
]
