"""The Boltzmann-rational likelihood of observed actions, as a PyMC model variable."""

from __future__ import annotations

from typing import Any

import pymc as pm
import pytensor.tensor as pt
from pytensor.tensor.variable import TensorVariable

__all__ = ["BoltzmannPolicy", "boltzmann_logits"]


def boltzmann_logits(
    q_values: pt.TensorLike, beta: float | pt.TensorLike, states: pt.TensorLike
) -> TensorVariable:
    """``beta * Q(s_i, .)`` for each observed step ``i``: the logits of ``p(a | s_i, R)``.

    Parameters
    ----------
    q_values : tensor or array_like, shape (S, A)
        Usually :func:`pymc_birl.q_star` of the reward.
    beta : float or scalar tensor
        Rationality (inverse temperature).
    states : tensor or array_like of int, shape (N,)
        The state of each observed step.

    Returns
    -------
    TensorVariable, shape (N, A)

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.model.likelihood import boltzmann_logits
    >>> boltzmann_logits(np.array([[0.0, 1.0], [2.0, 3.0]]), 2.0, [1, 1, 0]).eval().tolist()
    [[4.0, 6.0], [4.0, 6.0], [0.0, 2.0]]
    """
    q_values = pt.as_tensor_variable(q_values)
    if q_values.ndim != 2:
        raise ValueError(f"q_values must be a (S, A) tensor, got {q_values.ndim} dimensions")
    states = pt.as_tensor_variable(states)
    return pt.as_tensor_variable(beta) * q_values[states]


def BoltzmannPolicy(  # noqa: N802  (named like the PyMC distributions it stands beside)
    name: str,
    *,
    q_values: pt.TensorLike,
    beta: float | pt.TensorLike,
    states: pt.TensorLike,
    **kwargs: Any,
) -> TensorVariable:
    """Observed actions of a Boltzmann-rational expert: ``a_i ~ softmax(beta Q(s_i, .))``.

    A function, not a distribution class: it creates and returns the
    :class:`pymc.Categorical` variable with ``logit_p = beta * Q[states]``
    (:func:`boltzmann_logits`), registered in the model on the context stack. The variable
    is an ordinary Categorical, so logp, ``log_likelihood``, prior and posterior predictive
    sampling, and every sampler backend treat it as one. It is named like a PyMC
    distribution because it is used like one, ``BoltzmannPolicy("actions", ...,
    observed=...)`` inside a ``with pm.Model()`` block. For an unnamed variable (``pm.logp``,
    ``pm.draw``) use ``pm.Categorical.dist(logit_p=boltzmann_logits(q, beta, states))``.

    Parameters
    ----------
    name : str
        The variable's name in the model.
    q_values : tensor or array_like, shape (S, A)
        Usually :func:`pymc_birl.q_star` of the reward.
    beta : float or scalar tensor
        Rationality (inverse temperature). ``beta`` and the reward's scale are not separately
        identified: fix one or give both informative priors.
    states : tensor or array_like of int, shape (N,)
        The state of each observed step (a ``pm.Data`` container lets you swap them).
    **kwargs
        Passed to :class:`pymc.Categorical` (``observed``, ``dims``, ...).

    Returns
    -------
    TensorVariable
        The Categorical variable, shape (N,), as ``pm.Categorical`` returns it.

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl import BoltzmannPolicy
    >>> with pm.Model() as model:
    ...     q = pm.Normal("q", shape=(3, 2))
    ...     acts = BoltzmannPolicy("actions", q_values=q, beta=2.0,
    ...                            states=np.array([0, 2, 1]), observed=np.array([1, 0, 1]))
    >>> model.observed_RVs == [acts], acts.owner.op.name
    (True, 'categorical')
    """
    return pm.Categorical(name, logit_p=boltzmann_logits(q_values, beta, states), **kwargs)
