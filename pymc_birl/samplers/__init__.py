"""Step methods from the BIRL literature, as PyMC step methods."""

from pymc_birl.samplers.policywalk import PolicyWalk

__all__ = ["PolicyWalk"]
