"""The "mdp first" rule of CONTRIBUTING.md, with a transition period for the old order.

Until 0.2 a few functions took the MDP second (``q_star(reward, mdp)``,
``reward_draws(posterior, mdp)``, ...). They now take it first; a call in the old order still
works, with a ``FutureWarning`` that names the new call, because the two orders can be told
apart without guessing: exactly one of the two arguments is a :class:`TabularMDP`.
"""

from __future__ import annotations

import warnings
from typing import Any

from pymc_birl.mdp.tabular import TabularMDP


def mdp_first(function: str, mdp: Any, other: Any, other_name: str) -> tuple[TabularMDP, Any]:
    """Return ``(mdp, other)`` for a call ``function(mdp, other)`` or the old ``(other, mdp)``.

    Parameters
    ----------
    function : str
        The public function's name, for the messages.
    mdp, other : object
        The first two positional arguments as received.
    other_name : str
        The name of the second parameter (``"reward"``, ``"posterior"``, ...).

    Returns
    -------
    tuple
        The MDP and the other argument, in the new order.

    Raises
    ------
    TypeError
        If neither argument is a :class:`TabularMDP`.
    """
    if isinstance(mdp, TabularMDP):
        return mdp, other
    if isinstance(other, TabularMDP):
        warnings.warn(
            f"{function}({other_name}, mdp) is deprecated: the MDP comes first, "
            f"call {function}(mdp, {other_name}, ...). The old order will stop working "
            "in a future release.",
            FutureWarning,
            stacklevel=3,
        )
        return other, mdp
    raise TypeError(f"{function}: mdp must be a TabularMDP, got {type(mdp).__name__}")
