"""Lazy registration with pytensor's dispatchers, solver state (sampler selection is tested
in tests/inference/test_sampling.py)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import envs, q_star
from pymc_birl.ops.q_star_op import QStar, QStarGrad


def _run(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_import_is_lazy():
    """Importing the package imports neither JAX nor pytensor's backend dispatchers."""
    out = _run(
        """
        import sys
        import pymc_birl, pymc_birl.ops.backends
        mods = ("jax", "pytensor.link.jax.dispatch", "pytensor.link.numba.dispatch")
        print(sorted(m for m in mods if m in sys.modules))
        """
    )
    assert out == "[]"


def test_registration_happens_when_pytensor_loads_a_backend():
    pytest.importorskip("jax")
    pytest.importorskip("numba")
    out = _run(
        """
        import pymc_birl.ops.backends
        from pymc_birl.ops.q_star_op import QStar, QStarGrad
        from pytensor.link.numba.dispatch.basic import numba_funcify
        from pytensor.link.jax.dispatch import jax_funcify
        default_n = numba_funcify.dispatch(object)
        default_j = jax_funcify.dispatch(object)
        print(all(numba_funcify.dispatch(op) is not default_n for op in (QStar, QStarGrad)),
              all(jax_funcify.dispatch(op) is not default_j for op in (QStar, QStarGrad)))
        """
    )
    assert out == "True True"


def test_registration_when_the_backend_was_imported_first():
    pytest.importorskip("numba")
    out = _run(
        """
        from pytensor.link.numba.dispatch.basic import numba_funcify
        import pymc_birl.ops.backends
        from pymc_birl.ops.q_star_op import QStar
        print(numba_funcify.dispatch(QStar) is not numba_funcify.dispatch(object))
        """
    )
    assert out == "True"


def test_registered_in_this_process():
    pytest.importorskip("numba")
    from pytensor.link.numba.dispatch.basic import numba_funcify

    for op in (QStar, QStarGrad):
        assert numba_funcify.dispatch(op) is not numba_funcify.dispatch(object)


def test_numba_state_is_per_thread_and_clearable():
    pytest.importorskip("numba")
    import threading

    from pymc_birl.ops.backends import numba as numba_backend

    mdp = envs.gridworld(12, 12, slip=0.1, discount=0.95)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r), mode="NUMBA")
    x = np.random.default_rng(0).normal(size=mdp.n_states)
    numba_backend.clear_cache()
    ref = f(x)
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("q", f(x)))
    t.start()
    t.join()
    np.testing.assert_allclose(out["q"], ref, rtol=1e-12, atol=1e-12)
    stats = numba_backend.solver_stats()
    assert max(s["threads"] for s in stats.values()) == 2
    numba_backend.clear_cache()
    assert numba_backend.solver_stats() == {}


def test_numba_state_lookup_pins_each_threads_python_state_once(monkeypatch):
    """The objmode state lookup keeps a thread's Python thread state alive with one
    unmatched ``PyGILState_Ensure`` per thread (on threads Python did not start, as
    nutpie's, every objmode call would otherwise create and destroy one)."""
    pytest.importorskip("numba")
    import threading

    from pymc_birl.ops.backends.numba import native

    calls = []

    class FakeApi:
        @staticmethod
        def PyGILState_Ensure():  # noqa: N802 (the C API's name)
            calls.append(threading.get_ident())
            return 1

    monkeypatch.setattr(native.ctypes, "pythonapi", FakeApi)
    mdp = envs.gridworld(3, 3, slip=0.1)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r), mode="NUMBA")

    def three_calls():
        for _ in range(3):
            f(np.zeros(mdp.n_states))

    threads = [threading.Thread(target=three_calls) for _ in range(2)]
    for t in threads:
        t.start()
        t.join()
    assert len(calls) == 2  # once per thread, not per call (the OS may reuse the ident)


def test_numba_invalid_inputs():
    pytest.importorskip("numba")
    mdp = envs.gridworld(3, 3, slip=0.1)
    r, g, b = pt.vector("r"), pt.scalar("g"), pt.scalar("b")
    f_hard = pytensor.function([r, g], q_star(mdp, r, discount=g), mode="NUMBA")
    f_soft = pytensor.function([r, b], q_star(mdp, r, bellman="soft", beta=b), mode="NUMBA")
    x = np.zeros(9)
    with pytest.raises(ValueError, match="discount"):
        f_hard(x, 1.0)
    with pytest.raises(ValueError, match="beta"):
        f_soft(x, -1.0)
    bad = x.copy()
    bad[0] = np.inf
    assert np.all(np.isnan(f_hard(bad, 0.9)))
    assert np.all(np.isnan(f_soft(x, np.nan)))


def test_jax_invalid_inputs_give_nan():
    pytest.importorskip("jax")
    mdp = envs.gridworld(3, 3, slip=0.1)
    r, g = pt.vector("r"), pt.scalar("g")
    f = pytensor.function([r, g], q_star(mdp, r, discount=g), mode="JAX")
    assert np.all(np.isnan(np.asarray(f(np.zeros(9), 1.0))))
    bad = np.zeros(9)
    bad[0] = np.nan
    assert np.all(np.isnan(np.asarray(f(bad, 0.9))))
    # valid values after invalid ones: the independent planner's Q
    from pymc_birl import planning as P

    y = np.linspace(-0.5, 0.5, 9)
    np.testing.assert_allclose(
        np.asarray(f(y, mdp.discount)), P.policy_iteration(mdp, y), rtol=1e-8, atol=1e-8
    )
