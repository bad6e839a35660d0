"""Argument checks shared by the analysis modules."""

from __future__ import annotations

import numpy as np

from pymc_birl.mdp import TabularMDP


# The arguments are typed as what they should be; the checks are for callers without a type
# checker, who may pass anything.
def check_mdp(mdp: TabularMDP) -> TabularMDP:
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    return mdp


def check_alpha(alpha: float) -> float:
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise TypeError(f"alpha must be a float in [0, 1), got {alpha!r}") from None
    if not 0.0 <= value < 1.0:
        raise ValueError(f"alpha must lie in [0, 1), got {value}")
    return value


def check_no_nan(values: np.ndarray, name: str, caller: str) -> np.ndarray:
    """``values`` unchanged, or a ValueError that says how many of them are NaN.

    A NaN is never dropped or averaged over silently: it means something upstream failed
    (a diverged chain, a planner that did not converge), and the caller should see it.
    """
    n_nan = int(np.count_nonzero(np.isnan(values)))
    if n_nan:
        raise ValueError(
            f"{caller}: {name} contains {n_nan} NaN value{'s' if n_nan > 1 else ''} "
            f"(of {values.size}); remove them or fix what produced them"
        )
    return values
