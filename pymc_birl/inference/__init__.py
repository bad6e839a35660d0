"""Layer 4, inference: sampling a BIRL model (sampler choice, PolicyWalk)."""

from pymc_birl.inference.policywalk import PolicyWalk
from pymc_birl.inference.sampling import (
    LOW_RANK_MAX_DIM,
    PYMC_NUTS_MIN_STATES,
    available_samplers,
    default_chain_method,
    default_sampler,
    pymc_compile_kwargs,
    sample,
)

__all__ = [
    "sample",
    "default_sampler",
    "available_samplers",
    "default_chain_method",
    "pymc_compile_kwargs",
    "PolicyWalk",
    "LOW_RANK_MAX_DIM",
    "PYMC_NUTS_MIN_STATES",
]
