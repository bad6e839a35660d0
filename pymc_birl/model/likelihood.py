"""The Boltzmann-rational likelihood of observed actions, as a PyMC distribution."""

from __future__ import annotations

from typing import Any

import pymc as pm
import pytensor.tensor as pt

__all__ = ["BoltzmannPolicy", "boltzmann_logits"]


def boltzmann_logits(q_values: Any, beta: Any, states: Any) -> pt.TensorVariable:
    """``beta * Q(s_i, .)`` for each observed step ``i``: the logits of ``p(a | s_i, R)``."""
    q_values = pt.as_tensor_variable(q_values)
    if q_values.ndim != 2:
        raise ValueError(f"q_values must be a (S, A) tensor, got {q_values.ndim} dimensions")
    states = pt.as_tensor_variable(states)
    return pt.as_tensor_variable(beta) * q_values[states]


class BoltzmannPolicy:
    """Observed actions of a Boltzmann-rational expert: ``a_i ~ softmax(beta Q(s_i, .))``.

    A thin, named wrapper around :class:`pymc.Categorical` with ``logit_p = beta * Q[states]``,
    so logp, ``log_likelihood``, prior and posterior predictive sampling all work as for any
    PyMC distribution.

    Parameters
    ----------
    name : str
    q_values : tensor (S, A)
        Usually :func:`pymc_birl.q_star` of the reward.
    beta : float or tensor
        Rationality (inverse temperature). ``beta`` and the reward's scale are not separately
        identified: fix one or give both informative priors.
    states : array_like or tensor of int, shape (N,)
        The state of each observed step (a ``pm.Data`` container lets you swap them).
    **kwargs
        Passed to :class:`pymc.Categorical` (``observed``, ``dims``, ...).

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl import BoltzmannPolicy
    >>> with pm.Model() as model:
    ...     q = pm.Normal("q", shape=(3, 2))
    ...     acts = BoltzmannPolicy("actions", q_values=q, beta=2.0,
    ...                            states=np.array([0, 2, 1]), observed=np.array([1, 0, 1]))
    >>> model.observed_RVs
    [actions]
    """

    def __new__(cls, name: str, *, q_values: Any, beta: Any, states: Any, **kwargs: Any):
        return pm.Categorical(name, logit_p=boltzmann_logits(q_values, beta, states), **kwargs)

    @classmethod
    def dist(cls, *, q_values: Any, beta: Any, states: Any, **kwargs: Any):
        """An unnamed distribution (for ``pm.logp``, ``pm.draw`` or ``register_rv``)."""
        return pm.Categorical.dist(logit_p=boltzmann_logits(q_values, beta, states), **kwargs)
