"""Argument checks shared by the analysis modules."""

from __future__ import annotations

from typing import Any

from pymc_birl.mdp import TabularMDP


def check_mdp(mdp: Any) -> TabularMDP:
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    return mdp


def check_alpha(alpha: Any) -> float:
    try:
        alpha = float(alpha)
    except (TypeError, ValueError):
        raise TypeError(f"alpha must be a float in [0, 1), got {alpha!r}") from None
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"alpha must lie in [0, 1), got {alpha}")
    return alpha
