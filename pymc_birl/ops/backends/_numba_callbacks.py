"""The ``numba.objmode`` callbacks of the numba backend, kept apart on purpose.

numba stores the object-mode part of a function in the compiled (and disk-cached) code by
pickling its IR, and with it, by value, every jitted function that the enclosing function
refers to. Loading a cached graph then rebuilt (and recompiled) the whole solver. The
callbacks therefore live in these three tiny functions, whose only globals are plain
Python functions that look the backend up at run time.
"""

from __future__ import annotations

import numba
from numba import types

from pymc_birl.ops.backends import _numba_kernels as K

# The state layout these callbacks are compiled for, spelled out: numba's disk cache of a
# function is keyed by its own file only, so a cached callback would keep an old tuple size
# (and every solver compiled against it would fail to type) unless a layout change edits
# this file too. The check makes sure it does.
N_INTS = 10
N_FLOATS = 13
if (N_INTS, N_FLOATS) != (K.N_INTS, K.N_FLOATS):
    raise ImportError(
        "pymc_birl.ops.backends._numba_callbacks: update N_INTS/N_FLOATS to the state layout of "
        f"_numba_kernels ({K.N_INTS}, {K.N_FLOATS})"
    )
INT_TUPLE = types.UniTuple(types.int64[::1], N_INTS)
FLOAT_TUPLE = types.UniTuple(types.float64[::1], N_FLOATS)


def _py_fetch(op_id):
    from pymc_birl.ops.backends import numba_backend

    return numba_backend._fetch(op_id)


def _py_store(op_id, ints, floats):
    from pymc_birl.ops.backends import numba_backend

    return numba_backend._store(op_id, ints, floats)


def _py_solver_address():
    from pymc_birl.ops.backends import numba_backend

    return numba_backend._solver_cfunc.address


@numba.njit(cache=True)
def fetch_state(op_id):
    """This thread's state tuples for the Op ``op_id``, and 1 (0 if unavailable)."""
    with numba.objmode(ints=INT_TUPLE, floats=FLOAT_TUPLE, ok="int64"):
        ints, floats, ok = _py_fetch(op_id)
    return ints, floats, ok


@numba.njit(cache=True)
def store_state(op_id, ints, floats):
    """Hand state tuples with newly allocated arrays (a new factor) back to Python."""
    with numba.objmode(ok="int64"):
        ok = _py_store(op_id, ints, floats)
    return ok


@numba.njit(cache=True)
def solver_address():
    """The address of the solver's ``cfunc`` in this process."""
    with numba.objmode(ptr=types.intp):
        ptr = _py_solver_address()
    return ptr
