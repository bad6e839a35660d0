"""Layer 2, ops: differentiable pytensor Ops over an MDP and their solvers.

``q_star`` (optimal Q-values, implicit-function gradients) and ``policy_logdet`` (the value
parametrisation's Jacobian term), the exact warm-started solver behind them
(:mod:`pymc_birl.ops.solver`, configured by one :class:`SolverConfig`), their native numba
and JAX implementations (:mod:`pymc_birl.ops.backends`, registered when pytensor loads those
backends) and one protocol for every backend's warm starts and solver statistics
(:mod:`pymc_birl.ops.warm_start`).
"""

from pymc_birl.ops import backends  # noqa: F401  (installs the lazy numba / JAX registration)
from pymc_birl.ops.backends import clear_cache
from pymc_birl.ops.logdet_op import policy_logdet
from pymc_birl.ops.q_star_op import q_star
from pymc_birl.ops.solver import SolverConfig, set_solver_config, solver_config
from pymc_birl.ops.warm_start import (
    SolverStats,
    WarmStartToken,
    clear_warm_start,
    last_solver_stats,
    restore_warm_start,
    save_warm_start,
)

__all__ = [
    "q_star",
    "policy_logdet",
    "clear_cache",
    "SolverConfig",
    "solver_config",
    "set_solver_config",
    "SolverStats",
    "WarmStartToken",
    "save_warm_start",
    "restore_warm_start",
    "clear_warm_start",
    "last_solver_stats",
]
