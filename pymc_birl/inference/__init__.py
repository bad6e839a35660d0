"""Layer 4, inference: fitting a BIRL model (:func:`fit`, sampler choice, PolicyWalk)."""

from pymc_birl.inference.policywalk import PolicyWalk
from pymc_birl.inference.sampling import (
    FIT_METHOD_ATTR,
    FIT_METHODS,
    LOW_RANK_MAX_DIM,
    PYMC_NUTS_MIN_STATES,
    available_samplers,
    default_chain_method,
    default_sampler,
    fit,
    pymc_compile_kwargs,
    sample,
)

__all__ = [
    "fit",
    "sample",
    "FIT_METHODS",
    "FIT_METHOD_ATTR",
    "default_sampler",
    "available_samplers",
    "default_chain_method",
    "pymc_compile_kwargs",
    "PolicyWalk",
    "LOW_RANK_MAX_DIM",
    "PYMC_NUTS_MIN_STATES",
]
