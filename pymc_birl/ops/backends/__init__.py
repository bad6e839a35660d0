"""Native numba and JAX implementations of the ``q_star`` Op and the policy log-determinant.

Importing this package registers the implementations with pytensor's dispatchers, lazily:
the numba one when ``pytensor.link.numba.dispatch`` is imported (by ``mode="NUMBA"`` or
nutpie), the JAX one when ``pytensor.link.jax.dispatch`` is (by ``mode="JAX"``, numpyro or
blackjax). Neither numba nor JAX is imported before pytensor itself asks for it, and both
stay optional.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import logging
import sys
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["clear_cache", "register_numba", "register_jax"]

_log = logging.getLogger("pymc_birl")

_NUMBA_DISPATCH = "pytensor.link.numba.dispatch"
_JAX_DISPATCH = "pytensor.link.jax.dispatch"


def register_numba() -> None:
    """Register the numba implementations now (the q_star Ops and the value parametrisation's
    log-determinant; imports numba and pytensor's numba dispatch)."""
    from pymc_birl.ops.backends import value_logdet
    from pymc_birl.ops.backends.numba import registration

    registration.register()
    value_logdet.register_numba()


def register_jax() -> None:
    """Register the JAX implementations now (the q_star Ops and the value parametrisation's
    log-determinant; imports jax and pytensor's JAX dispatch)."""
    from pymc_birl.ops.backends import jax_backend, value_logdet

    jax_backend.register()
    value_logdet.register_jax()


# ---------------------------------------------------------------------- lazy registration
class _HookedLoader(importlib.abc.Loader):
    """Runs a module's own loader, then a registration callback."""

    def __init__(self, loader: importlib.abc.Loader, callback: Callable[[], None]) -> None:
        self._loader = loader
        self._callback = callback

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        _run_callback(self._callback, module.__name__)

    def __getattr__(self, name: str) -> Any:  # get_source, get_filename, ... of the original
        return getattr(self._loader, name)


class _PostImportFinder(importlib.abc.MetaPathFinder):
    """A ``sys.meta_path`` finder that registers our dispatch functions right after
    pytensor imports one of its backend dispatch packages.

    It finds nothing itself: it asks the other finders for the spec and wraps its loader.
    """

    def __init__(self) -> None:
        self.hooks: dict[str, Callable[[], None]] = {}
        self._busy = threading.local()

    def find_spec(self, fullname, path, target=None):
        callback = self.hooks.get(fullname)
        if callback is None or getattr(self._busy, "name", None) == fullname:
            return None
        self._busy.name = fullname
        try:
            for finder in sys.meta_path:
                if finder is self or not hasattr(finder, "find_spec"):
                    continue
                spec = finder.find_spec(fullname, path, target)
                if spec is not None:
                    break
            else:
                return None
        finally:
            self._busy.name = None
        if spec.loader is None:
            return spec
        spec.loader = _HookedLoader(spec.loader, callback)
        return spec


def _run_callback(callback: Callable[[], None], name: str) -> None:
    try:
        callback()
    except Exception:  # an optional backend must never break pytensor's own import
        _log.warning("pymc_birl: could not register its %s implementation", name, exc_info=True)


_FINDER = _PostImportFinder()


def _install_hooks() -> None:
    for name, callback in ((_NUMBA_DISPATCH, register_numba), (_JAX_DISPATCH, register_jax)):
        if name in sys.modules:
            _run_callback(callback, name)
        else:
            _FINDER.hooks[name] = callback
    if _FINDER.hooks and _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)


_install_hooks()


def clear_cache() -> None:
    """Forget the warm starts of every backend that is loaded (C: this thread's only).

    The same as :func:`pymc_birl.ops.warm_start.clear_warm_start`, under its older name.
    :func:`pymc_birl.inference.sample` and ``BIRL.fit`` call it before sampling, so that a
    seed gives the same draws; call it before ``pm.sample`` or ``nutpie.sample`` for the same. A
    warm start changes a solution in its last bits (every solution is exact to about
    ``1e-12``), and a NUTS trajectory amplifies such differences.
    """
    from pymc_birl.ops import warm_start

    warm_start.clear_warm_start()
