"""The numba backend's disk cache is keyed by the content of all of its sources: an edit of
any file of the subpackage changes the key of every function in it (numba's own key is the
defining file's modification time and size, which left callers with stale inlined callees),
and pytensor's cache of the compiled graphs is salted with the same hash."""

import shutil
from pathlib import Path

import pytest

pytest.importorskip("numba")


def _copy_sources(tmp_path: Path) -> Path:
    from pymc_birl.ops.backends.numba import cache

    dest = tmp_path / "numba_sources"
    dest.mkdir()
    for path in cache.PACKAGE_DIR.glob("*.py"):
        shutil.copy(path, dest / path.name)
    return dest


def test_the_source_hash_changes_with_any_file_of_the_subpackage(tmp_path):
    from pymc_birl.ops.backends.numba import cache

    copy = _copy_sources(tmp_path)
    assert cache.source_hash(copy) == cache.SOURCE_HASH  # the content, not the place
    names = sorted(p.name for p in copy.glob("*.py"))
    assert {"kernels.py", "drivers.py", "native.py", "state.py"} <= set(names)
    seen = {cache.SOURCE_HASH}
    for name in names:
        path = copy / name
        original = path.read_bytes()
        # one byte, same size, and the file's time does not matter
        edited = original.replace(b"0", b"1", 1) if b"0" in original else original + b"#"
        path.write_bytes(edited)
        digest = cache.source_hash(copy)
        assert digest not in seen, name
        seen.add(digest)
        path.write_bytes(original)
        assert cache.source_hash(copy) == cache.SOURCE_HASH
    (copy / "new_kernels.py").write_text("")  # a new file counts too
    assert cache.source_hash(copy) not in seen


def test_every_cached_function_of_the_subpackage_uses_the_source_hash_locator():
    import numba
    from numba.core.caching import CacheImpl

    from pymc_birl.ops.backends.numba import cache, drivers, kernels, native, state

    assert CacheImpl._locator_classes.index(cache.SourceHashLocator) <= 1  # pytensor's may lead
    found = 0
    for module in (kernels, drivers, native, state):
        for obj in vars(module).values():
            if isinstance(obj, numba.core.dispatcher.Dispatcher | numba.core.ccallback.CFunc):
                if obj.__module__ != module.__name__ or getattr(obj, "_cache", None) is None:
                    continue
                locator = obj._cache._impl.locator
                assert isinstance(locator, cache.SourceHashLocator), obj
                assert locator.get_source_stamp() == cache.SOURCE_HASH
                assert Path(locator.get_cache_path()).name == f"numba-{cache.SOURCE_HASH[:16]}"
                found += 1
    assert found > 40  # the kernels, the drivers, the callbacks and the solver's cfunc
    assert isinstance(native._solver_cfunc._cache._impl.locator, cache.SourceHashLocator)


def test_functions_outside_the_subpackage_keep_numbas_locators(tmp_path):
    from pymc_birl.ops.backends.numba import cache

    other = tmp_path / "elsewhere.py"
    other.write_text("def f():\n    return 1\n")
    namespace: dict = {}
    exec(compile(other.read_text(), str(other), "exec"), namespace)
    assert cache.SourceHashLocator.from_function(namespace["f"], str(other)) is None


def test_pytensors_graph_cache_key_carries_the_source_hash():
    """pytensor caches compiled graphs on disk by the Op's props and the integer its
    numba_funcify returns; the solver is linked into those graphs, so the integer is the
    source hash."""
    pytest.importorskip("pytensor.link.numba.dispatch")
    from pytensor.link.numba.dispatch.basic import numba_funcify_and_cache_key

    from pymc_birl import envs
    from pymc_birl.ops.backends.numba import cache, registration
    from pymc_birl.ops.q_star_op import QStar

    registration.register()
    assert registration._VERSION == cache.source_version(cache.SOURCE_HASH)
    assert cache.source_version("f" * 64) != registration._VERSION
    op = QStar(envs.gridworld(2, 2, slip=0.1))
    _fn, key = numba_funcify_and_cache_key(op)
    assert key is not None  # pytensor caches this Op's graphs ...
    real = registration._VERSION
    try:
        registration._VERSION = real + 1  # ... and a different source hash changes the key
        _fn, other = numba_funcify_and_cache_key(op)
    finally:
        registration._VERSION = real
    assert other != key


_SOLVE_SCRIPT = """
import numpy as np, pytensor, pytensor.tensor as pt
from pymc_birl import envs, q_star
from pymc_birl.ops.backends.numba import native
mdp = envs.gridworld(12, 12, slip=0.1, discount=0.95)  # ILU + GMRES: a factor is stored
r = pt.vector("r")
for bellman in ("hard", "soft"):
    q = q_star(mdp, r, bellman=bellman, beta=5.0)
    f = pytensor.function([r], [q, pt.grad(q.sum(), r)], mode="NUMBA")
    x = np.random.default_rng(0).normal(size=mdp.n_states)
    for _ in range(3):
        x = x + 1e-2
        q_val, g_val = f(x)
    print(bellman, repr(float(q_val.sum())), repr(float(g_val.sum())))
print("cfunc_hits", native._solver_cfunc.cache_hits)
"""


@pytest.mark.slow
def test_a_solver_loaded_from_the_disk_cache_solves_like_a_fresh_one(tmp_path):
    """The second process loads the solver's cfunc and every kernel from the disk cache (an
    empty one at first) and must give the first process's answers, sparse factors stored
    through the native callbacks included."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), OPENBLAS_NUM_THREADS="1")
    env["PYTENSOR_FLAGS"] = f"base_compiledir={tmp_path / 'pytensor'}"

    def run() -> list[str]:
        done = subprocess.run(
            [sys.executable, "-c", _SOLVE_SCRIPT], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stdout.splitlines()

    fresh, cached = run(), run()
    assert fresh[-1] == "cfunc_hits 0" and cached[-1] == "cfunc_hits 1"
    assert fresh[:-1] == cached[:-1]
