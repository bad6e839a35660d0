"""The numba implementation of the ``q_star`` Op and its gradient (nutpie, ``mode="NUMBA"``).

The modules, by concern, each importing only those above it in this list:

- :mod:`~pymc_birl.ops.backends.numba.cache`: numba's disk cache for this subpackage, keyed
  by the content of all of its sources (an edit of any file recompiles).
- :mod:`~pymc_birl.ops.backends.numba.kernels`: the njit kernels (sparse products, dense
  LU, ILUT and its patching, GMRES, softmax).
- :mod:`~pymc_birl.ops.backends.numba.state`: the typed per-thread state (NamedTuples and
  one record), its registry, the warm-start protocol and :func:`solver_stats`.
- :mod:`~pymc_birl.ops.backends.numba.drivers`: policy iteration, soft Newton and the
  adjoint, on a thread's state.
- :mod:`~pymc_birl.ops.backends.numba.native`: the native ABI (the solver's ``cfunc``, its
  function pointer, the callbacks into the registry) and the GIL handling.
- :mod:`~pymc_birl.ops.backends.numba.registration`: the ``numba_funcify`` registrations of
  ``QStar`` and ``QStarGrad``.

Outputs
    The forward returns ``Q`` and its policy (the Op's second output); the gradient takes
    that policy as an input, so it never depends on finding the forward solution in the
    state (it only reuses the stored factor when it is the policy's).

Configuration
    The solver's tunables come from :class:`pymc_birl.ops.solver.SolverConfig`: the default
    config when an Op is first compiled in a process is written into each of its
    per-thread states, and native code reads them from there at run time, never from
    constants compiled into the disk-cached code. Changing the default later affects Ops
    compiled for the first time afterwards, not those already compiled in this process.

:mod:`pymc_birl.ops.warm_start` saves, restores and clears the warm-start part of this
thread's states (the last policy and values) and reads the last solve's statistics.
"""

from __future__ import annotations

from pymc_birl.ops.backends.numba import cache  # noqa: F401  (first: the cache locator)
from pymc_birl.ops.backends.numba.registration import register
from pymc_birl.ops.backends.numba.state import clear_cache, solver_stats

__all__ = ["register", "clear_cache", "solver_stats"]
