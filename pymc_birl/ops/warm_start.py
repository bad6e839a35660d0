"""One protocol for the ``q_star`` solvers' warm starts and statistics, on every backend.

Each backend keeps, per thread, the last solution of every ``q_star`` Op it ran, and starts
the next solve of that Op from it (hard operator: from its policy; soft: from its values).
These functions save, restore and forget that state and report what the last solve did,
whatever backend ran it:

- C (the Python solver of :mod:`pymc_birl.ops.solver`, pytensor's default mode): the
  solutions themselves, per compiled node;
- numba: the native solver's per-thread state arrays, per Op;
- JAX: none. Pure JAX keeps no state between calls, so every call starts cold; its
  implementation of this protocol is a no-op (nothing saved or restored, no statistics).

PolicyWalk uses it to start every proposal from the *current* state's policy, as in the
paper, even after a rejected proposal, and to report each step's policy-iteration rounds::

    token = save_warm_start()      # after solving the current state
    ...                            # solve a proposal
    restore_warm_start(token)      # rejected: the next solve starts from the current state
    last_solver_stats()            # what the proposal's solve did

Tokens are opaque and belong to the thread that saved them (restoring one in another thread
gives that thread the saved warm starts). A token holds copies: later solves never change it,
and it can be restored any number of times.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

__all__ = [
    "SolverStats",
    "WarmStartToken",
    "save_warm_start",
    "restore_warm_start",
    "clear_warm_start",
    "last_solver_stats",
]


class SolverStats(NamedTuple):
    """What the last forward solve in this thread did (see :func:`last_solver_stats`).

    Attributes
    ----------
    backend : str
        ``"c"`` (the Python solver) or ``"numba"``.
    bellman : str
        ``"hard"`` or ``"soft"``.
    iterations : int
        Policy evaluations (hard; 1 when the warm-start policy was already optimal) or
        Newton steps (soft) of the solve.
    policy : ndarray of shape (S, A)
        The solution's policy: one-hot greedy (hard) or Boltzmann (soft). A copy.
    warm : bool
        Whether the solve started from a warm start.
    forward_calls : int
        Forward solves of this Op in this thread so far, this one included: two statistics
        of the same Op with the same value describe the same solve.
    """

    backend: str
    bellman: str
    iterations: int
    policy: np.ndarray
    warm: bool
    forward_calls: int


class WarmStartBackend(Protocol):
    """What a backend implements for this protocol (internal)."""

    def save(self) -> object:
        """A copy of this thread's warm starts (any object the backend understands)."""

    def restore(self, saved: object | None) -> None:
        """Make ``saved`` (from :meth:`save`; None: nothing) this thread's warm starts."""

    def clear(self) -> None:
        """Forget the warm starts (and any cached factors)."""

    def last_stats(self) -> SolverStats | None:
        """Statistics of this thread's last forward solve, if any."""


@dataclass(frozen=True)
class WarmStartToken:
    """This thread's warm starts at one moment, from :func:`save_warm_start` (opaque).

    Attributes
    ----------
    parts : Mapping of str to object
        Each registered backend's saved state, by backend name (what its ``save`` returned;
        opaque, for its ``restore``).
    policies : tuple of ndarray
        The policies the next solves would start from, one per Op state held (for
        diagnostics and tests; for the soft operator, the Boltzmann policy of the values).
    """

    parts: Mapping[str, object] = field(repr=False)
    policies: tuple[np.ndarray, ...] = field(repr=False)


_BACKENDS: dict[str, WarmStartBackend] = {}
_POLICIES: dict[str, Callable[[object], tuple[np.ndarray, ...]]] = {}
_LAST = threading.local()


def register_backend(
    name: str,
    backend: WarmStartBackend,
    policies: Callable[[object], tuple[np.ndarray, ...]] | None = None,
) -> None:
    """Register a backend's implementation of the protocol (called by the backends).

    Parameters
    ----------
    name : str
        ``"c"``, ``"numba"`` or ``"jax"``.
    backend : WarmStartBackend
    policies : callable, optional
        The warm-start policies held by one of the backend's saved objects.
    """
    _BACKENDS[name] = backend
    if policies is not None:
        _POLICIES[name] = policies


def note_solve(name: str) -> None:
    """Record that backend ``name`` is solving in this thread (called by the backends)."""
    _LAST.backend = name


def save_warm_start() -> WarmStartToken:
    """This thread's warm starts on every loaded backend, to hand to
    :func:`restore_warm_start`.

    Returns
    -------
    WarmStartToken
    """
    parts = {name: backend.save() for name, backend in _BACKENDS.items()}
    policies: list[np.ndarray] = []
    for name, saved in parts.items():
        if name in _POLICIES and saved is not None:
            policies.extend(_POLICIES[name](saved))
    return WarmStartToken(parts=parts, policies=tuple(policies))


def restore_warm_start(token: WarmStartToken | None) -> None:
    """Make the warm starts saved in ``token`` this thread's, on every loaded backend.

    The next solve of each Op starts from the solution it had when the token was saved,
    exactly: a hard solve first evaluates the saved policy (on numba too, which otherwise
    starts with a greedy step on the saved values), so one policy evaluation means that the
    saved policy is still optimal. An Op without a saved solution starts cold. ``None``
    forgets this thread's warm starts.

    Parameters
    ----------
    token : WarmStartToken or None
    """
    if token is not None and not isinstance(token, WarmStartToken):
        raise TypeError(f"token must come from save_warm_start(), got {type(token).__name__}")
    parts = {} if token is None else token.parts
    for name, backend in _BACKENDS.items():
        backend.restore(parts.get(name))


def clear_warm_start() -> None:
    """Forget the warm starts of every loaded backend.

    C: this thread's (the others' are out of reach); numba: every thread's, with its
    cached factors; JAX: nothing to forget. The next solves start cold.
    """
    for backend in _BACKENDS.values():
        backend.clear()


def last_solver_stats() -> SolverStats | None:
    """Statistics of the last forward solve in this thread, on whichever backend ran it.

    Returns
    -------
    SolverStats or None
        None if no C or numba solve ran in this thread since the warm starts were cleared.
        JAX solves (inside jitted code) are not recorded.
    """
    name = getattr(_LAST, "backend", None)
    backend = _BACKENDS.get(name) if name is not None else None
    return None if backend is None else backend.last_stats()
