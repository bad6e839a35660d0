"""pymc_birl: Bayesian inverse reinforcement learning as ordinary PyMC models.

The package is layered; each layer imports only the layers below it (``ARCHITECTURE.md``):

1. :mod:`pymc_birl.mdp`: MDPs, planners, demonstrations, environments (numpy and scipy);
2. :mod:`pymc_birl.ops`: the ``q_star`` and log-determinant Ops, their solvers and backends;
3. :mod:`pymc_birl.model`: BIRL models in PyMC;
4. :mod:`pymc_birl.inference` (sampling) and :mod:`pymc_birl.analysis` (posteriors,
   policies, metrics, plots), independent of each other;
5. :class:`pymc_birl.BIRL`, the estimator on top, and the command line.

:mod:`pymc_birl.cirl` builds on the MDP layer only.
"""

from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError, version

from pymc_birl import analysis, inference, mdp, model, ops
from pymc_birl.analysis import diagnostics, metrics, policy, posterior
from pymc_birl.estimator import BIRL
from pymc_birl.inference import PolicyWalk, sample
from pymc_birl.mdp import (
    ConvergenceError,
    Demonstrations,
    TabularMDP,
    envs,
    planning,
    simulate_demonstrations,
)
from pymc_birl.model import BoltzmannPolicy, build_birl_model
from pymc_birl.ops import q_star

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
    "sample",
    "mdp",
    "ops",
    "model",
    "inference",
    "analysis",
    "diagnostics",
    "metrics",
    "policy",
    "posterior",
    "envs",
    "planning",
]
