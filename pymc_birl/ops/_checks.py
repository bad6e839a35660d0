"""Checks of indices and dynamics in front of the Ops, one rule for every backend.

A constant is checked in numpy when the graph is built (a ``ValueError`` that names the
argument, the bad entry and its position). A variable (``pm.Data``, a random variable) is
checked when the graph runs, by :class:`CheckedOrNaN`: the C and numba backends raise the
``ValueError``; jitted JAX code cannot raise (it has no host callbacks, so that it runs on any
device and under ``vmap``), so under JAX the checked value becomes NaN instead, and the
log-density with it. A condition that JAX's rewrites fold to a constant ``False`` (PyMC's
numpyro and blackjax samplers replace ``pm.Data`` by constants before jaxifying) still raises,
when the function is compiled.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
import pytensor.tensor as pt
from pytensor.compile import optdb
from pytensor.graph.basic import Constant, Variable
from pytensor.graph.rewriting.basic import in2out, node_rewriter
from pytensor.raise_op import CheckAndRaise
from pytensor.scalar import Cast
from pytensor.tensor.elemwise import Elemwise
from pytensor.tensor.type import float_dtypes, integer_dtypes
from pytensor.tensor.variable import TensorVariable

from pymc_birl.mdp.tabular import _sum_tolerance

__all__ = [
    "CheckedOrNaN",
    "check_or_nan",
    "constant_data",
    "checked_indices",
    "row_sum_tolerance",
    "check_transitions",
]


class CheckedOrNaN(CheckAndRaise):
    """Its first input, unchanged, if every condition holds; else ``ValueError`` (C, numba)
    or NaN (JAX).

    A :class:`pytensor.raise_op.CheckAndRaise` whose JAX form is
    ``where(all(conditions), value, nan)`` (pytensor's own JAX form of ``CheckAndRaise``
    drops the check, with a warning). The value must be a float tensor.

    Parameters
    ----------
    exc_type : type of Exception
        The exception the C and numba backends raise.
    msg : str
        Its message.
    """


def check_or_nan(value: TensorVariable, conditions: Sequence[Variable], msg: str) -> TensorVariable:
    """``value`` behind a run-time check of ``conditions`` (boolean tensors, reduced by all).

    Parameters
    ----------
    value : TensorVariable
        A float tensor: returned when the conditions hold.
    conditions : sequence of TensorVariable
        Boolean tensors of any shape; each must hold everywhere.
    msg : str
        The ``ValueError``'s message.

    Returns
    -------
    TensorVariable
        ``value`` on success; the C and numba backends raise ``ValueError(msg)`` otherwise,
        and JAX gives NaN.
    """
    conds = [pt.all(c) for c in conditions]
    out = CheckedOrNaN(ValueError, msg)(value, *conds)
    return out  # type: ignore[return-value]


@node_rewriter([CheckedOrNaN])
def _nan_unless_valid(fgraph, node):
    """JAX only: the check becomes a ``where`` that gives NaN where it would have raised."""
    value, *conds = node.inputs
    if any(isinstance(c, Constant) and not bool(c.data) for c in conds):
        return None  # known to fail: pytensor's JAX dispatch raises when it compiles
    ok = conds[0]
    for c in conds[1:]:
        ok = pt.and_(ok, c)
    nan = np.array(np.nan, dtype=value.dtype)
    return [pt.switch(ok, value, nan)]


# After canonicalize and specialize (which fold constant conditions and drop true ones) and
# before the inplace rewrites; tagged "jax" only, so the C and numba modes keep the check.
optdb.register("pymc_birl_nan_unless_valid", in2out(_nan_unless_valid), "jax", position=48.5)


def constant_data(x: object) -> np.ndarray | None:
    """The value of ``x`` if it is known when the graph is built (numpy data, a list, a
    pytensor constant), else None.

    Parameters
    ----------
    x : object

    Returns
    -------
    numpy.ndarray or None
    """
    if isinstance(x, Constant):
        return np.asarray(x.data)
    if isinstance(x, Variable):
        return None
    return np.asarray(x)


def _first_bad(values: np.ndarray, bad: np.ndarray) -> str:
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    where = ", ".join(map(str, idx))
    return f"[{where}] is {values[idx]}"


def checked_indices(
    x: object, n: int | TensorVariable, name: str, what: str
) -> tuple[TensorVariable, list[TensorVariable]]:
    """An index tensor with its static checks done, and the run-time conditions still due.

    Parameters
    ----------
    x : array_like or tensor of int
        The indices (``states`` or ``actions``).
    n : int or scalar tensor
        Their number (the MDP's states or actions); a tensor when it is not known when the
        graph is built.
    name : str
        The argument's name, for messages.
    what : str
        What is indexed (``"states"``, ``"actions"``), for messages.

    Returns
    -------
    tensor : TensorVariable
        ``x`` as an integer tensor.
    conditions : list of TensorVariable
        What must still hold at run time (``0 <= x < n``): empty for a constant ``x`` and
        an integer ``n``, which were checked here.

    Raises
    ------
    TypeError
        If ``x`` is not an integer array.
    ValueError
        If a constant ``x`` is empty, or has an entry outside ``[0, n)``.
    """
    data = constant_data(x)
    static_n = n if isinstance(n, int) else None
    if data is not None:
        if data.size == 0:
            raise ValueError(f"{name} is empty")
        if data.dtype.kind not in "iu":
            raise TypeError(f"{name} must be integers, got dtype {data.dtype}")
        bad = (data < 0) if static_n is None else ((data < 0) | (data >= static_n))
        if bad.any():
            limit = (
                "be non-negative"
                if static_n is None
                else f"lie in [0, {static_n}) (the MDP has {static_n} {what})"
            )
            raise ValueError(f"{name} must {limit}: {name}{_first_bad(data, bad)}")
        tensor = pt.as_tensor_variable(data)
        return tensor, ([] if static_n is not None else [pt.lt(tensor, n)])
    tensor = pt.as_tensor_variable(cast(Variable, x))
    if tensor.dtype not in integer_dtypes:
        raise TypeError(f"{name} must be integers, got dtype {tensor.dtype}")
    return tensor, [pt.ge(tensor, 0), pt.lt(tensor, n)]


def _float_dtypes_behind(x: TensorVariable) -> list[str]:
    """The dtypes of ``x`` and of what it was cast from (``astype`` chains)."""
    dtypes = [x.dtype]
    while x.owner is not None and isinstance(x.owner.op, Elemwise):
        if not isinstance(x.owner.op.scalar_op, Cast):
            break
        x = x.owner.inputs[0]
        dtypes.append(x.dtype)
    return [d for d in dtypes if d in float_dtypes]


def row_sum_tolerance(x: TensorVariable, n_states: int) -> float:
    """How far a row of ``x`` may sum from 1: the rule of :class:`TabularMDP` for a row of
    ``S`` entries, ``max(1e-8, 256 * eps * S)``, with ``eps`` that of the lowest float
    precision ``x`` was (or was cast from), so that rows which are distributions up to the
    rounding of that precision (a float32 Dirichlet draw, a softmax) pass.

    Parameters
    ----------
    x : TensorVariable
        The transitions, before q_star casts them to float64.
    n_states : int

    Returns
    -------
    float
    """
    dtypes = _float_dtypes_behind(x)
    coarsest = max(dtypes, key=lambda d: np.finfo(d).eps, default=np.dtype(np.float64))
    return float(_sum_tolerance(np.dtype(coarsest), n_states))


def check_transitions(
    data: np.ndarray, tol: float, live: np.ndarray, name: str = "transition_matrix"
) -> None:
    """Refuse constant transitions that are not distributions over next states.

    Parameters
    ----------
    data : numpy.ndarray, shape (S, A, S)
    tol : float
        The tolerance on each row's sum.
    live : numpy.ndarray of bool, shape (S,)
        The states whose rows are used (non-terminal): only their rows must sum to 1.
    name : str

    Raises
    ------
    ValueError
        On the first non-finite entry, the first negative entry, or the first live row
        ``(s, a)`` whose sum is off 1 by more than ``tol``.
    """
    if not np.all(np.isfinite(data)):
        s, a, s2 = np.argwhere(~np.isfinite(data))[0]
        raise ValueError(
            f"{name} has a non-finite entry {data[s, a, s2]} at (s={s}, a={a}, s'={s2})"
        )
    if np.any(data < 0):
        s, a, s2 = np.argwhere(data < 0)[0]
        raise ValueError(
            f"{name} has a negative entry {data[s, a, s2]:.6g} at (s={s}, a={a}, s'={s2})"
        )
    states = np.flatnonzero(live)
    sums = data[live].sum(axis=2)
    off = np.abs(sums - 1.0) > tol
    if off.any():
        i, a = np.argwhere(off)[0]
        raise ValueError(
            f"{name} row (s={states[i]}, a={a}) sums to {sums[i, a]:.12g}, not 1 (tolerance "
            f"{tol:.3g}); {int(off.sum())} row(s) are off"
        )
