"""Layer 2, ops: differentiable pytensor Ops over an MDP and their solvers.

``q_star`` (optimal Q-values, implicit-function gradients) and ``policy_logdet`` (the value
parametrisation's Jacobian term), the exact warm-started solver behind them
(:mod:`pymc_birl.ops.solver`) and their native numba and JAX implementations
(:mod:`pymc_birl.ops.backends`, registered when pytensor loads those backends).
"""

from pymc_birl.ops import backends  # noqa: F401  (installs the lazy numba / JAX registration)
from pymc_birl.ops.backends import clear_cache
from pymc_birl.ops.logdet_op import policy_logdet
from pymc_birl.ops.q_star_op import q_star

__all__ = ["q_star", "policy_logdet", "clear_cache"]
