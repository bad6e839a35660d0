"""Layer 3, model: BIRL models in PyMC (the Boltzmann likelihood, priors, parametrisations)."""

from pymc_birl.model.build import PRIORS, REWARD_KINDS, build_birl_model
from pymc_birl.model.likelihood import BoltzmannPolicy

__all__ = ["build_birl_model", "BoltzmannPolicy", "REWARD_KINDS", "PRIORS"]
