"""The disk cache of the numba backend, keyed by the content of all of its source files.

numba's own ``cache=True`` keys a function's cache entry by the function's file alone (its
modification time and size): a cached caller keeps the machine code of every callee it
inlined or linked, so after an edit of ``kernels.py`` only, the solver in ``native.py``
would load its old machine code, old kernels inside. Here every function of this
subpackage is cached by :class:`SourceHashLocator` instead, whose source stamp is
:data:`SOURCE_HASH`, a SHA-256 of the content of every ``.py`` file of the subpackage, and
whose cache directory is named by it: an edit of any of them recompiles everything, and
two versions of the sources (two checkouts, or a branch switch) keep apart entries that do
not overwrite each other.

pytensor caches the graphs it compiles with numba too (``pytensor.link.numba.cache``,
keyed by each Op's ``numba_funcify`` cache key, with a constant source stamp); the machine
code of the solver is linked into those graphs, so the backend's registration passes
:func:`source_version` (from the same hash) as its cache-key salt
(:mod:`pymc_birl.ops.backends.numba.registration`).

Importing this module installs the locator (once, first in numba's list); the modules of
the subpackage import it before they define a jitted function, so no function is cached
under numba's default locator.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from numba.core import config
from numba.core.caching import CacheImpl, _CacheLocator

__all__ = ["SOURCE_HASH", "SourceHashLocator", "source_hash", "source_version"]

PACKAGE_DIR = Path(__file__).resolve().parent


def source_hash(directory: str | os.PathLike[str] = PACKAGE_DIR) -> str:
    """A SHA-256 of the names and contents of the ``.py`` files in ``directory``.

    Parameters
    ----------
    directory : path, optional
        The directory whose sources are hashed (default: this subpackage).

    Returns
    -------
    str
        The hex digest; it changes when any file's content (or the set of files) does.
    """
    h = hashlib.sha256()
    for path in sorted(Path(directory).glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        data = path.read_bytes()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


# Computed once, at import: it describes the sources this process compiles from.
SOURCE_HASH = source_hash()


def source_version(digest: str = SOURCE_HASH) -> int:
    """The source hash as the integer that pytensor's ``numba_funcify`` cache key takes.

    Parameters
    ----------
    digest : str, optional
        A :func:`source_hash` digest (default: :data:`SOURCE_HASH`).

    Returns
    -------
    int
        Its first 48 bits.
    """
    return int(digest[:12], 16)


class SourceHashLocator(_CacheLocator):
    """numba's cache locator for the functions defined in this subpackage.

    The source stamp is :data:`SOURCE_HASH` (not the defining file's modification time and
    size), and the cache directory is ``numba-<first 16 hex digits of the hash>`` under the
    first of ``$NUMBA_CACHE_DIR``, this subpackage's ``__pycache__`` and the user-wide cache
    directory that is writable. Functions defined anywhere else are left to numba's own
    locators (:meth:`from_function` returns ``None`` for them).

    Parameters
    ----------
    py_func : function
        The function being cached.
    py_file : str
        The file that defines it.
    base : str
        The directory whose ``numba-<hash>`` subdirectory holds the entries.
    """

    _writable: set[str] = set()  # cache directories already checked in this process

    def __init__(self, py_func, py_file: str, base: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(base, f"numba-{SOURCE_HASH[:16]}")

    def ensure_cache_path(self) -> None:
        """Create the cache directory and check that it is writable (once per process).

        Raises
        ------
        OSError
            If it cannot be created or written to.
        """
        if self._cache_path not in self._writable:
            super().ensure_cache_path()
            self._writable.add(self._cache_path)

    def get_cache_path(self) -> str:
        """The directory of this function's entries.

        Returns
        -------
        str
        """
        return self._cache_path

    def get_source_stamp(self) -> str:
        """The freshness stamp numba stores in (and compares against) the cache index.

        Returns
        -------
        str
            :data:`SOURCE_HASH`.
        """
        return SOURCE_HASH

    def get_disambiguator(self) -> str:
        """What tells apart functions of the same qualified name in one file.

        Returns
        -------
        str
            The first line number of the function, as numba's own locators use.
        """
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file: str) -> SourceHashLocator | None:
        """The locator of ``py_func`` if this subpackage defines it, else ``None``.

        Parameters
        ----------
        py_func : function
            The function being cached.
        py_file : str
            The file that defines it.

        Returns
        -------
        SourceHashLocator or None
            ``None`` for a function defined elsewhere, or when no candidate directory is
            writable (numba then tries its own locators).
        """
        try:
            if Path(py_file).resolve().parent != PACKAGE_DIR:
                return None
        except OSError:
            return None
        for base in _cache_bases(py_file):
            locator = cls(py_func, py_file, base)
            try:
                locator.ensure_cache_path()
            except OSError:
                continue
            return locator
        return None


def _cache_bases(py_file: str) -> list[str]:
    """The directories tried, in numba's order of preference (explicit, in tree, user)."""
    bases = []
    subpath = _CacheLocator.get_suitable_cache_subpath(py_file)
    if config.CACHE_DIR:
        bases.append(os.path.join(config.CACHE_DIR, subpath))
    bases.append(str(PACKAGE_DIR / "__pycache__"))
    from numba.misc.appdirs import AppDirs

    bases.append(os.path.join(AppDirs(appname="numba", appauthor=False).user_cache_dir, subpath))
    return bases


def install() -> None:
    """Put :class:`SourceHashLocator` first in numba's list of cache locators (once)."""
    if SourceHashLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, SourceHashLocator)


install()
