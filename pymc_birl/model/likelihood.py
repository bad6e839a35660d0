"""The Boltzmann-rational likelihood of observed actions, as a PyMC model variable."""

from __future__ import annotations

from typing import Any

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.tensor.type import float_dtypes
from pytensor.tensor.variable import TensorVariable

from pymc_birl.ops._checks import check_or_nan, checked_indices, constant_data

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

    Raises
    ------
    TypeError
        If ``states`` are not integers.
    ValueError
        If ``q_values`` is not a matrix, ``states`` not a vector, or constant ``states`` are
        empty or outside ``[0, S)`` (the message names the first bad entry and its
        position). Variable ``states`` (``pm.Data``) are checked when the graph runs; see
        :func:`BoltzmannPolicy`.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.model.likelihood import boltzmann_logits
    >>> boltzmann_logits(np.array([[0.0, 1.0], [2.0, 3.0]]), 2.0, [1, 1, 0]).eval().tolist()
    [[4.0, 6.0], [4.0, 6.0], [0.0, 2.0]]
    """
    return _logits(q_values, beta, states, None)


def _logits(
    q_values: pt.TensorLike, beta: float | pt.TensorLike, states: pt.TensorLike, observed: Any
) -> TensorVariable:
    """The logits, ``states`` and then the observed actions (unless None) checked."""
    q = _q_matrix(q_values)
    n_states = _static_or_symbolic(q, 0)
    index, conditions = checked_indices(states, n_states, "states", "states")
    if index.ndim != 1:
        raise ValueError(f"states must be a vector (N,), got {index.ndim} dimensions")
    if conditions:
        # pytensor wraps out-of-range indices into a tensor of known shape (negative ones
        # always): without this check states=[-1] silently reads the last state. The check
        # is on Q, ahead of the indexing, so that it runs first.
        q = check_or_nan(
            q,
            conditions,
            f"states must lie in {_range(n_states, 'states')}: a value of the data or "
            "variable given as states does not (were they recorded on another MDP?)",
        )
    if observed is not None:
        n_actions = _static_or_symbolic(q, 1)
        steps = index.type.shape[0]
        conditions = _checked_observed_actions(observed, n_actions, steps)
        if conditions:
            # PyMC's Categorical gives such an action -inf: sampling would stop on "initial
            # evaluation failed" without saying which data are wrong
            q = check_or_nan(
                q,
                conditions,
                f"actions (observed) must lie in {_range(n_actions, 'actions')}: a value of "
                "the data or variable given as observed does not",
            )
    # One row more, dropped after the gather: the gradient of q[index] is an
    # AdvancedIncSubtensor1 whose run-time broadcast check (pytensor 2.38) compares the
    # gathered rows with Q's rows, so a single demonstrated step (one row) raised "Runtime
    # broadcasting not allowed" when the gradient was evaluated.
    padded = pt.concatenate([index, pt.zeros((1,), dtype=index.dtype)])
    return pt.as_tensor_variable(beta) * q[padded][:-1]


def _q_matrix(q_values: pt.TensorLike) -> TensorVariable:
    q = pt.as_tensor_variable(q_values)
    if q.ndim != 2:
        raise ValueError(f"q_values must be a (S, A) tensor, got {q.ndim} dimensions")
    # a float Q, so that the run-time checks can make it NaN under JAX
    return q if q.dtype in float_dtypes else q.astype("float64")


def _static_or_symbolic(q: TensorVariable, axis: int) -> int | TensorVariable:
    n = q.type.shape[axis]
    return int(n) if n is not None else q.shape[axis]


def _range(n: int | TensorVariable, what: str) -> str:
    if isinstance(n, int):
        return f"[0, {n}) (the MDP has {n} {what})"
    return f"[0, {what}) (the number of {what}, from q_values' shape)"


def _checked_observed_actions(observed: Any, n_actions: int | TensorVariable, n_steps: Any):
    """The run-time conditions on observed actions; constant ones are checked here."""
    data = constant_data(observed)
    if data is None:
        _, conditions = checked_indices(observed, n_actions, "actions", "actions")
        return conditions
    if data.dtype.kind == "f":
        # NaNs are PyMC's missing values (imputed); the others must be whole numbers
        present = data[~np.isnan(data)]
        if np.any(present != np.round(present)):
            raise TypeError("actions (observed) must be integers, got non-integral values")
        data = np.where(np.isnan(data), 0, data).astype(np.int64)
    if n_steps is not None and data.ndim == 1 and data.shape[0] != n_steps:
        raise ValueError(
            f"actions (observed) must have one entry per state: {data.shape[0]} actions for "
            f"{n_steps} states"
        )
    _, conditions = checked_indices(data, n_actions, "actions", "actions")
    return conditions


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

    Raises
    ------
    TypeError
        If ``states`` or the observed actions are not integers.
    ValueError
        If ``q_values`` is not a matrix, or constant ``states`` (observed actions) are
        empty, outside ``[0, S)`` (``[0, A)``), or of different lengths.

    Notes
    -----
    Indices out of range are never wrapped (pytensor itself would wrap constant indices into
    a tensor of known shape, and ``q_star``'s ``Q`` always has one). Constants (arrays,
    lists) are refused when the model is built; data containers and other variables, whose
    values can change (``pm.set_data``), are checked whenever the graph runs:

    - the C (default) and numba (``mode="NUMBA"``, nutpie, :func:`pymc_birl.inference.fit`)
      backends raise ``ValueError`` naming ``states`` or the observed actions, at the first
      evaluation (``pm.sample``'s check of its initial point, ``compile_logp``);
    - PyMC's numpyro and blackjax samplers replace data by constants before compiling for
      JAX, so bad data raise the same ``ValueError`` when they compile;
    - a function compiled with ``mode="JAX"`` keeps data as inputs of jitted code, which
      cannot raise (the rule of :func:`pymc_birl.q_star`): ``Q`` becomes NaN, and PyMC's
      Categorical turns the log-probability into ``-inf``, which every sampler rejects.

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
    logits = _logits(q_values, beta, states, kwargs.get("observed"))
    return pm.Categorical(name, logit_p=logits, **kwargs)
