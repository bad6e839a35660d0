"""Native numba implementation of the ``q_star`` Op and its gradient.

Registered with pytensor's numba dispatch (``register_funcify_default_op_cache_key``), so a
model compiled with ``mode="NUMBA"`` (and nutpie, which compiles that way) runs the solver in
native code: no object-mode fallback and no warning.

Algorithm
    Hard operator: Howard's policy iteration warm-started from the previous call's policy;
    soft operator: Newton's method warm-started from the previous call's values. Every step
    is one exact policy evaluation ``(I - gamma P_pi) v = r_pi`` and the gradient is one
    transposed solve (see :mod:`pymc_birl.ops.q_star_op`). Up to
    ``SolverConfig.numba_dense_max_states`` states (``numba_dense_max_states_soft`` for the
    soft operator) the solves use a native dense LU;
    above, a native incomplete LU (ILUT) of an earlier policy's matrix preconditions GMRES,
    and is renewed when the extra iterations have cost as much as a factorisation (see the
    private module ``pymc_birl.ops.backends._numba_kernels``).
    For the hard operator, the factor is first patched where the policy's actions changed
    since it was built: those rows and the rows that read them through ``L`` (two links
    deep) are refactored in place, the others kept. A stochastic policy's ``P_pi`` is
    merged into one sparse row per state before GMRES runs on it (a stochastic policy's
    ``P_pi x`` would otherwise read every action's row of ``T`` on every iteration).
    Everything runs natively; the only ``numba.objmode`` blocks (controlled callbacks from
    native code, not pytensor's object-mode fallback) fetch and store the thread's state.

State
    Warm starts and factors live in Python-owned arrays, one set per thread and Op (nutpie
    runs chains as threads: a shared set would race). Each call fetches its thread's set in
    a ``numba.objmode`` block (a few microseconds) and then works on it natively. numba
    freezes arrays captured by closures into read-only constants, so none are captured.
    :mod:`pymc_birl.ops.warm_start` saves, restores and clears the warm-start part of this
    thread's states (the last policy and values) and reads the last solve's statistics.

Configuration
    The solver's tunables come from :class:`pymc_birl.ops.solver.SolverConfig`: the default
    config when an Op is first compiled in a process is written into each of its
    per-thread states, and native code reads them from there at run time, never from
    constants compiled into the disk-cached code. Changing the default later affects Ops
    compiled for the first time afterwards, not those already compiled in this process.

Outputs
    The forward returns ``Q`` and its policy (the Op's second output); the gradient takes
    that policy as an input, so it never depends on finding the forward solution in the
    state (it only reuses the stored factor when it is the policy's).

Compilation
    The solver is one ``numba.cfunc`` compiled once per installation (cached on disk); the
    small per-Op functions that pytensor links into a model's graph call it through a
    function pointer fetched at run time. Linking the solver's code into every graph instead
    would make numba re-optimise it for each model (minutes per new MDP).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import scipy.sparse as sp
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from pymc_birl.mdp.planning import ConvergenceError
from pymc_birl.ops import warm_start
from pymc_birl.ops.backends import _numba_callbacks as C
from pymc_birl.ops.backends import _numba_kernels as K
from pymc_birl.ops.solver import SolverConfig, solver_config
from pymc_birl.ops.warm_start import SolverStats

__all__ = [
    "register",
    "clear_cache",
    "solver_stats",
]

_log = logging.getLogger("pymc_birl")

# The tunables (dense/sparse thresholds, tolerances, iteration limits, the ILU and GMRES
# parameters) are the numba_* and shared fields of pymc_birl.ops.solver.SolverConfig. They
# are read from the default config when an Op is first compiled in a process (its _Spec is
# created then) and written into every per-thread state of the Op, where native code reads
# them at run time.
# Keep at most this many per-thread states per Op (threads come and go; an evicted state
# only costs a cold start).
MAX_THREAD_STATES = 64

INT_TUPLE = C.INT_TUPLE
FLOAT_TUPLE = C.FLOAT_TUPLE

# status codes of the native solver
OK = 0
FAIL_POLICY_ITERATION = 1
FAIL_NEWTON = 2
FAIL_LINEAR_SOLVE = 3
FAIL_FACTORIZATION = 4
FAIL_STATE = 5

FLAG_HARD = 1
FLAG_DYNAMIC = 2


# ---------------------------------------------------------------------- Python-side state
@dataclass
class _Spec:
    """What every thread's state of one Op shares: the MDP's continuation matrix as CSR."""

    key: str
    n_states: int
    n_actions: int
    dense_mode: bool
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray
    keep: np.ndarray
    bellman: str
    config: np.ndarray  # the SolverConfig values, by meta slot (see _CONFIG_SLOTS)


# which SolverConfig field goes into which meta slot of a state
_CONFIG_SLOTS = (
    (K.M_C_TIE_SLACK, "numba_tie_slack"),
    (K.M_C_MAX_PI, "max_policy_iter"),
    (K.M_C_MAX_NEWTON, "max_newton_iter"),
    (K.M_C_SOFT_TOL, "soft_tol"),
    (K.M_C_STALL_TOL, "stall_tol"),
    (K.M_C_STALL_RATIO, "stall_ratio"),
    (K.M_C_SOLVE_RTOL, "solve_rtol"),
    (K.M_C_LOOSE_RTOL, "numba_loose_rtol"),
    (K.M_C_ADJOINT_RTOL, "numba_adjoint_rtol"),
    (K.M_C_FORCING_MAX, "numba_newton_forcing_max"),
    (K.M_C_MAX_STALE, "numba_max_stale_rows"),
    (K.M_C_PATCH_DEPTH, "numba_patch_depth"),
    (K.M_C_WORK_COST, "numba_factor_work_cost"),
    (K.M_C_ROW_COST, "numba_factor_row_cost"),
    (K.M_C_ILU_DROP, "numba_ilu_drop"),
    (K.M_C_ILU_RETRY, "numba_ilu_retry_factor"),
    (K.M_C_GMRES_RESTART, "numba_gmres_restart"),
    (K.M_C_GMRES_CYCLES, "numba_gmres_cycles"),
)


def _config_values(config: SolverConfig) -> np.ndarray:
    meta = np.zeros(K.N_META)
    for slot, name in _CONFIG_SLOTS:
        meta[slot] = float(getattr(config, name))
    return meta


_SPECS: dict[int, _Spec] = {}
_STATES: dict[int, OrderedDict[int, list]] = {}
_LOCK = threading.Lock()


def _dense_max_states(bellman: str, config: SolverConfig | None = None) -> int:
    config = config or solver_config()
    if bellman == "hard":
        return config.numba_dense_max_states
    return config.numba_dense_max_states_soft


def __getattr__(name: str) -> int:
    # the thresholds' old module-level names, now read from the default SolverConfig
    if name == "DENSE_MAX_STATES":
        return solver_config().numba_dense_max_states
    if name == "DENSE_MAX_STATES_SOFT":
        return solver_config().numba_dense_max_states_soft
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _op_id(op) -> int:
    """A content id of the Op, equal in every process (it is compiled into cached code)."""
    key = f"{op.mdp.digest}:{op.bellman}:{int(op.dynamic_transitions)}"
    return int(hashlib.sha256(key.encode()).hexdigest()[:15], 16)


def _spec_for(op) -> tuple[int, _Spec]:
    op_id = _op_id(op)
    with _LOCK:
        spec = _SPECS.get(op_id)
        if spec is None:
            config = solver_config()
            mdp = op.mdp
            n_s, n_a = mdp.n_states, mdp.n_actions
            keep = (~mdp.terminal_mask).astype(np.float64)
            if op.dynamic_transitions:  # the dynamics arrive with every call
                indptr = np.zeros(1, dtype=np.int64)
                indices = np.zeros(0, dtype=np.int64)
                data = np.zeros(0)
            else:
                t_cont = sp.csr_matrix(mdp.continuation_matrix, dtype=np.float64, copy=True)
                t_cont.eliminate_zeros()
                t_cont.sort_indices()
                indptr = np.ascontiguousarray(t_cont.indptr, dtype=np.int64)
                indices = np.ascontiguousarray(t_cont.indices, dtype=np.int64)
                data = np.ascontiguousarray(t_cont.data, dtype=np.float64)
            spec = _Spec(
                key=f"{op.bellman}:{n_s}x{n_a}",
                n_states=n_s,
                n_actions=n_a,
                dense_mode=op.dynamic_transitions or n_s <= _dense_max_states(op.bellman, config),
                indptr=indptr,
                indices=indices,
                data=data,
                keep=keep,
                bellman=op.bellman,
                config=_config_values(config),
            )
            _SPECS[op_id] = spec
    return op_id, spec


def _new_state(spec: _Spec) -> list:
    n_s, n_a = spec.n_states, spec.n_actions
    empty_i = np.zeros(0, dtype=np.int64)
    empty_f = np.zeros(0)
    ints = [empty_i] * K.N_INTS
    ints[K.I_ACTIONS] = np.zeros(n_s, dtype=np.int64)
    ints[K.I_F_ACTIONS] = np.full(n_s, -1, dtype=np.int64)
    ints[K.I_T_INDPTR] = spec.indptr
    ints[K.I_T_INDICES] = spec.indices
    floats = [empty_f] * K.N_FLOATS
    floats[K.F_V] = np.zeros(n_s)
    floats[K.F_Q] = np.zeros(n_s * n_a)
    floats[K.F_Y] = np.zeros(n_s)
    floats[K.F_META] = spec.config.copy()
    floats[K.F_META][K.M_DENSE_MODE] = float(spec.dense_mode)
    floats[K.F_META][K.M_BASE_ITERS] = -1.0
    floats[K.F_DENSE_LU] = np.zeros(n_s * n_s) if spec.dense_mode else empty_f
    floats[K.F_F_PROBS] = np.zeros(n_s * n_a)
    floats[K.F_T_DATA] = spec.data
    floats[K.F_POLICY] = np.zeros(n_s * n_a)
    floats[K.F_KEEP] = spec.keep
    floats[K.F_TV] = np.zeros(n_s * n_a)
    return [ints, floats]


def _thread_state(op_id: int) -> list:
    tid = threading.get_ident()
    with _LOCK:
        states = _STATES.setdefault(op_id, OrderedDict())
        state = states.get(tid)
        if state is None:
            state = _new_state(_SPECS[op_id])
            states[tid] = state
            while len(states) > MAX_THREAD_STATES:
                states.popitem(last=False)
        else:
            states.move_to_end(tid)
    return state


_PINNED = threading.local()


def _pin_thread_state() -> None:
    """Keep this thread's Python thread state alive between objmode callbacks.

    nutpie runs chains on threads that Python did not start. There, every objmode entry
    (``PyGILState_Ensure``) creates a Python thread state and its exit destroys it again;
    with two chains that cost more than a small gridworld's whole logp + gradient, and made
    two threads slower than one. One unmatched
    ``PyGILState_Ensure`` per thread keeps the state (the GIL itself is still released at
    every objmode exit); what stays behind is one thread state per native thread that ever
    called the solver.
    """
    if not getattr(_PINNED, "done", False):
        ctypes.pythonapi.PyGILState_Ensure()
        _PINNED.done = True


def _fetch(op_id: int) -> tuple[tuple, tuple, int]:
    """This thread's state for the Op ``op_id`` (called from native code through objmode)."""
    try:
        _pin_thread_state()
        ints, floats = _thread_state(op_id)
        _LAST_OP.op_id = op_id
        warm_start.note_solve("numba")
    except Exception:  # never let an exception cross the C boundary
        _log.exception("q_star (numba): no state for op %s", op_id)
        return _EMPTY_INTS, _EMPTY_FLOATS, 0
    return tuple(ints), tuple(floats), 1


_LAST_OP = threading.local()
_EMPTY_INTS = tuple(np.zeros(0, dtype=np.int64) for _ in range(K.N_INTS))
_EMPTY_FLOATS = tuple(np.zeros(0) for _ in range(K.N_FLOATS))


def _store(op_id: int, ints: tuple, floats: tuple) -> int:
    """Keep the state tuples that native code rebuilt (after a new factorisation)."""
    try:
        state = _thread_state(op_id)
        state[0], state[1] = list(ints), list(floats)
    except Exception:  # never let an exception cross the C boundary
        _log.exception("q_star (numba): could not store the solver state")
        return 0
    return 1


def clear_cache() -> None:
    """Forget every thread's warm starts and factors (for benchmarks of cold calls)."""
    with _LOCK:
        _STATES.clear()


def _this_threads_states() -> dict[int, list]:
    tid = threading.get_ident()
    with _LOCK:
        return {op_id: states[tid] for op_id, states in _STATES.items() if tid in states}


class _NumbaWarmStart:
    """The numba backend's side of :mod:`pymc_birl.ops.warm_start`.

    A saved warm start is a copy of the parts of this thread's states that the next solve
    starts from (last actions, values, Q, policy and ``T V``); the factors stay: each
    records the policy it was built for, and the solver renews or patches it when that is
    not the policy being evaluated. The first hard solve after a restore starts from exactly
    the restored policy (no predictive greedy step with the old values, no loose first
    evaluation), so its policy-iteration rounds are those of the C solver: one when that
    policy is still optimal.
    """

    def save(self) -> dict[int, tuple]:
        out = {}
        for op_id, (ints, floats) in _this_threads_states().items():
            meta = floats[K.F_META]
            out[op_id] = (
                ints[K.I_ACTIONS].copy(),
                floats[K.F_V].copy(),
                floats[K.F_Q].copy(),
                floats[K.F_POLICY].copy(),
                floats[K.F_TV].copy(),
                float(meta[K.M_HAS_WARM]),
                float(meta[K.M_TV_VALID]),
                _SPECS[op_id].n_actions,
            )
        return out

    def restore(self, saved: object | None) -> None:
        saved = saved if isinstance(saved, dict) else {}
        current = _this_threads_states()
        for op_id, (_ints, floats) in current.items():
            if op_id not in saved:
                floats[K.F_META][K.M_HAS_WARM] = 0.0
                floats[K.F_META][K.M_TV_VALID] = 0.0
                floats[K.F_META][K.M_EXACT_WARM] = 0.0
        for op_id, part in saved.items():
            if op_id not in _SPECS:
                continue
            ints, floats = current[op_id] if op_id in current else _thread_state(op_id)
            actions, v, q, policy, tv, has_warm, tv_valid, _n_a = part
            ints[K.I_ACTIONS][:] = actions
            floats[K.F_V][:] = v
            floats[K.F_Q][:] = q
            floats[K.F_POLICY][:] = policy
            floats[K.F_TV][:] = tv
            floats[K.F_META][K.M_HAS_WARM] = has_warm
            floats[K.F_META][K.M_TV_VALID] = tv_valid
            # the next solve starts from exactly this policy, as the C solver's does
            floats[K.F_META][K.M_EXACT_WARM] = has_warm

    def clear(self) -> None:
        clear_cache()

    def last_stats(self) -> SolverStats | None:
        op_id = getattr(_LAST_OP, "op_id", None)
        if op_id is None:
            return None
        state = _this_threads_states().get(op_id)
        if state is None:
            return None
        spec = _SPECS[op_id]
        meta = state[1][K.F_META]
        if meta[K.M_CALLS] == 0.0 or meta[K.M_HAS_WARM] != 1.0:
            return None
        return SolverStats(
            backend="numba",
            bellman=spec.bellman,
            iterations=int(meta[K.M_LAST_ITERS]),
            policy=state[1][K.F_POLICY].reshape(spec.n_states, spec.n_actions).copy(),
            warm=bool(meta[K.M_LAST_WARM] == 1.0),
            forward_calls=int(meta[K.M_CALLS]),
        )


def _saved_policies(saved: object) -> tuple[np.ndarray, ...]:
    return tuple(
        part[3].reshape(-1, part[7]).copy()
        for part in (saved.values() if isinstance(saved, dict) else ())
        if part[5] == 1.0
    )


warm_start.register_backend("numba", _NumbaWarmStart(), _saved_policies)


def solver_stats() -> dict[str, dict[str, float]]:
    """Counters of the numba solver, summed over threads, per Op (for benchmarks).

    Returns
    -------
    dict of str to dict of str to float
        One entry per Op compiled in this process, keyed ``"{bellman}:{S}x{A}:{op_id}"``.
        Each maps ``"factorizations"`` (LU or ILU factorisations), ``"patches"`` (factors
        patched in the rows where a deterministic policy changed), ``"solves"`` (linear
        solves), ``"krylov_iterations"`` (GMRES iterations), ``"forward_calls"``,
        ``"gradient_calls"`` and ``"gradient_matched"`` (gradient calls that found their
        forward solution) to counts since the Op's state was created, summed over the
        threads that ran it, and ``"threads"`` to the number of those threads.
    """
    names = {
        "factorizations": K.M_N_FACTOR,
        "patches": K.M_N_PATCH,
        "solves": K.M_N_SOLVES,
        "krylov_iterations": K.M_N_KRYLOV,
        "forward_calls": K.M_CALLS,
        "gradient_calls": K.M_GRAD_CALLS,
        "gradient_matched": K.M_GRAD_MATCHED,
    }
    out: dict[str, dict[str, float]] = {}
    with _LOCK:
        for op_id, states in _STATES.items():
            tot = dict.fromkeys(names, 0.0)
            tot["threads"] = float(len(states))
            for _ints, floats in states.values():
                meta = floats[K.F_META]
                for name, idx in names.items():
                    tot[name] += float(meta[idx])
            out[f"{_SPECS[op_id].key}:{op_id}"] = tot
    return out


# ---------------------------------------------------------------------- native solver
# Explicit signatures where a driver is called with literal flags: numba would otherwise
# compile one more specialisation per literal value.
_B = types.boolean
_I = types.int64
_F = types.float64
_I1 = types.int64[::1]
_F1 = types.float64[::1]


@numba.njit(cache=True)
def _refactor(op_id, indptr, indices, data, n_a, hard, actions, probs, gamma, ints, floats, drop):
    """A new ILUT factor of ``I - gamma P_pi`` into the thread's state."""
    n_s = floats[K.F_V].size
    mp, mi, mx = K.policy_matrix_csr(indptr, indices, data, n_a, hard, actions, probs, gamma, n_s)
    lp, li, lx, up, ui, ux, ud, work = K.ilut(mp, mi, mx, n_s, drop)
    ints, floats = K.with_factor(
        ints, floats, lp[:-1].copy(), lp[1:].copy(), li, up[:-1].copy(), up[1:].copy(), ui,
        lx, ux, ud,
    )  # fmt: skip
    if hard:
        ints[K.I_F_ACTIONS][:] = actions
    else:
        floats[K.F_F_PROBS][:] = probs
    meta = floats[K.F_META]
    meta[K.M_HAS_FACTOR] = 1.0
    meta[K.M_FACTOR_KIND] = K.FACTOR_SPARSE
    meta[K.M_F_GAMMA] = gamma
    meta[K.M_F_HARD] = 1.0 if hard else 0.0
    meta[K.M_DROP] = drop
    meta[K.M_L_USED] = lp[n_s]
    meta[K.M_U_USED] = up[n_s]
    meta[K.M_EXCESS] = 0.0
    meta[K.M_REFACTOR] = 0.0
    meta[K.M_BASE_ITERS] = -1.0
    meta[K.M_N_FACTOR] += 1.0
    # a factorisation's price in GMRES iterations, from operation counts (an iteration
    # applies the factor, M and a few vector operations)
    n_lu = lp[n_s] + up[n_s] + n_s  # entries of the factor (its pools have room beyond)
    per_iteration = n_lu + mi.size + 6.0 * n_s
    price = meta[K.M_C_WORK_COST] * work + meta[K.M_C_ROW_COST] * n_s + 2.0 * mi.size + 2.0 * n_lu
    meta[K.M_BUDGET] = min(max(price / per_iteration, 2.0), 1000.0)
    ok = C.store_state(op_id, ints, floats)
    return ints, floats, ok == 1


@numba.njit(cache=True)
def _patch(op_id, indptr, indices, data, n_a, actions, gamma, ints, floats, rows):
    """Refactor the thread's ILUT factor near ``rows`` (where a deterministic policy's
    action changed), in place; the factor is then the current policy's, up to the rows
    further below (so the ski-rental count of extra iterations goes on)."""
    meta = floats[K.F_META]
    used = np.array([meta[K.M_L_USED], meta[K.M_U_USED]], dtype=np.int64)
    li, lx, ui, ux, reallocated = K.ilut_patch_rows(
        ints[K.I_LP],
        ints[K.I_LE],
        ints[K.I_LI],
        floats[K.F_LX],
        ints[K.I_UP],
        ints[K.I_UE],
        ints[K.I_UI],
        floats[K.F_UX],
        floats[K.F_UD],
        used,
        rows,
        int(meta[K.M_C_PATCH_DEPTH]),
        indptr,
        indices,
        data,
        n_a,
        actions,
        gamma,
        meta[K.M_DROP],
    )
    meta[K.M_L_USED] = used[0]
    meta[K.M_U_USED] = used[1]
    meta[K.M_N_PATCH] += 1.0
    ints[K.I_F_ACTIONS][:] = actions
    if not reallocated:
        return ints, floats, True
    ints, floats = K.with_factor(
        ints, floats, ints[K.I_LP], ints[K.I_LE], li, ints[K.I_UP], ints[K.I_UE], ui, lx, ux,
        floats[K.F_UD],
    )  # fmt: skip
    ok = C.store_state(op_id, ints, floats)
    return ints, floats, ok == 1


@numba.njit(cache=True)
def _same_policy(hard, actions, probs, ints, floats):
    if hard:
        fa = ints[K.I_F_ACTIONS]
        for i in range(actions.size):
            if fa[i] != actions[i]:
                return False
        return True
    fp = floats[K.F_F_PROBS]
    for i in range(probs.size):
        if fp[i] != probs[i]:
            return False
    return True


@numba.njit(
    (_I, _I1, _I1, _F1, _I, _B, _I1, _F1, _F, _B, _B, INT_TUPLE, FLOAT_TUPLE, _F1, _F1, _F),
    cache=True,
)
def _solve(  # noqa: C901
    op_id,
    indptr,
    indices,
    data,
    n_a,
    hard,
    actions,
    probs,
    gamma,
    transpose,
    dense_mode,
    ints,
    floats,
    b,
    x,
    tol,
):
    """Solve ``(I - gamma P_pi) x = b`` (or the transpose); ``x`` holds the initial guess.

    Returns the (possibly renewed) state tuples and a status code.
    """
    meta = floats[K.F_META]
    n = b.size
    meta[K.M_N_SOLVES] += 1.0
    if dense_mode:
        fresh = (
            meta[K.M_HAS_FACTOR] == 1.0
            and meta[K.M_F_GAMMA] == gamma
            and meta[K.M_F_HARD] == (1.0 if hard else 0.0)
            and _same_policy(hard, actions, probs, ints, floats)
        )
        lu = floats[K.F_DENSE_LU]
        if not fresh:
            K.dense_policy_matrix(indptr, indices, data, n_a, hard, actions, probs, gamma, lu)
            K.dense_lu_inplace(lu, n)
            if hard:
                ints[K.I_F_ACTIONS][:] = actions
            else:
                floats[K.F_F_PROBS][:] = probs
            meta[K.M_HAS_FACTOR] = 1.0
            meta[K.M_FACTOR_KIND] = K.FACTOR_DENSE
            meta[K.M_F_GAMMA] = gamma
            meta[K.M_F_HARD] = 1.0 if hard else 0.0
            meta[K.M_N_FACTOR] += 1.0
        K.dense_lu_solve(lu, n, b, x, transpose)
        return ints, floats, OK
    renew = meta[K.M_HAS_FACTOR] == 0.0 or meta[K.M_REFACTOR] == 1.0
    if not renew and hard and meta[K.M_F_HARD] == 1.0 and meta[K.M_F_GAMMA] == gamma:
        # a deterministic policy's M differs from the factor's in the rows whose action
        # changed: refactor the factor near those, in place (a few hundred rows against a
        # whole factorisation), or all of it once they are too many. (A factor of another
        # discount is left to the ski rental below.)
        fa = ints[K.I_F_ACTIONS]
        changed = 0
        for i in range(actions.size):
            if fa[i] != actions[i]:
                changed += 1
        if changed > max(int(meta[K.M_C_MAX_STALE]), actions.size // 10):
            renew = True
        elif changed > 0:
            rows = np.empty(changed, dtype=np.int64)
            c = 0
            for i in range(actions.size):
                if fa[i] != actions[i]:
                    rows[c] = i
                    c += 1
            ints, floats, ok = _patch(
                op_id, indptr, indices, data, n_a, actions, gamma, ints, floats, rows
            )
            if not ok:
                return ints, floats, FAIL_FACTORIZATION
            meta = floats[K.F_META]
    if renew:
        ints, floats, ok = _refactor(
            op_id,
            indptr,
            indices,
            data,
            n_a,
            hard,
            actions,
            probs,
            gamma,
            ints,
            floats,
            meta[K.M_C_ILU_DROP],
        )
        if not ok:
            return ints, floats, FAIL_FACTORIZATION
        meta = floats[K.F_META]
    # GMRES applies P_pi some ten times per solve: for a stochastic policy, on its rows
    # merged once (every action's row of T read each time costs more than the merge)
    g_indptr, g_indices, g_data, g_n_a, g_actions = indptr, indices, data, n_a, actions
    if not hard:
        g_indptr, g_indices, g_data = K.policy_csr(
            indptr, indices, data, n_a, False, actions, probs, n
        )
        g_n_a = 1
        g_actions = np.zeros(n, dtype=np.int64)
    # one restart cycle with a stale factor; if that is not enough, a fresh factor, then a
    # fresh factor with (almost) no dropping
    total = 0
    drop = meta[K.M_C_ILU_DROP]
    cycles = int(meta[K.M_C_GMRES_CYCLES])
    restart = int(meta[K.M_C_GMRES_RESTART])
    attempt = 0
    while True:
        its, ok = K.gmres(
            g_indptr,
            g_indices,
            g_data,
            g_n_a,
            True,
            g_actions,
            probs,
            gamma,
            transpose,
            ints,
            floats,
            b,
            x,
            tol,
            cycles if renew else 1,
            restart,
        )
        total += its
        if ok or attempt == 2:
            break
        if renew:
            drop *= meta[K.M_C_ILU_RETRY]
        renew = True
        attempt += 1
        ints, floats, factored = _refactor(
            op_id, indptr, indices, data, n_a, hard, actions, probs, gamma, ints, floats, drop
        )
        if not factored:
            return ints, floats, FAIL_FACTORIZATION
        meta = floats[K.F_META]
    if not ok:
        return ints, floats, FAIL_LINEAR_SOLVE
    meta[K.M_N_KRYLOV] += total
    # ski rental: the iterations a stale factor costs beyond what the fresh one needed
    if meta[K.M_BASE_ITERS] < 0.0:
        meta[K.M_BASE_ITERS] = its
    else:
        meta[K.M_EXCESS] += max(its - meta[K.M_BASE_ITERS], 0.0)
    if meta[K.M_EXCESS] > meta[K.M_BUDGET]:
        meta[K.M_REFACTOR] = 1.0
    return ints, floats, OK


# The drivers below are inlined into the solver's cfunc at numba's IR level (a warm call at
# 10^4 states was measurably faster than with calls: benchmarks/bench_backends.py op); the
# kernels' inner-loop helpers are not (see _numba_kernels).
@numba.njit(cache=True, inline="always")
def _improve(q, actions, n_s, n_a, tie_slack):
    """Greedy policy improvement in place; returns whether an action changed.

    The current action is kept unless another is better by more than ``tie_slack``
    (relative): without this, ties make the policy flip between equivalent actions forever.
    """
    slack = tie_slack * max(1.0, K._inf_norm(q))
    changed = False
    for s in range(n_s):
        cur = q[s * n_a + actions[s]]
        best = actions[s]
        bq = cur
        for a in range(n_a):
            if q[s * n_a + a] > bq:
                bq = q[s * n_a + a]
                best = a
        if bq > cur + slack:
            actions[s] = best
            changed = True
    return changed


@numba.njit(cache=True, inline="always")
def _forward_hard(
    op_id, r, gamma, indptr, indices, data, n_s, n_a, dense_mode, ints, floats, q, pol
):
    """Policy iteration into ``q`` and its policy into ``pol`` (flat); updates the thread's
    warm start."""
    meta = floats[K.F_META]
    meta[K.M_CALLS] += 1.0
    meta[K.M_LAST_WARM] = meta[K.M_HAS_WARM]
    tie_slack = meta[K.M_C_TIE_SLACK]
    max_iter = int(meta[K.M_C_MAX_PI])
    solve_rtol = meta[K.M_C_SOLVE_RTOL]
    loose_rtol = meta[K.M_C_LOOSE_RTOL]
    actions = np.empty(n_s, dtype=np.int64)
    v = np.zeros(n_s)
    empty = np.zeros(0)
    b = np.empty(n_s)
    tv = np.empty(n_s * n_a)
    exact = meta[K.M_EXACT_WARM] == 1.0
    meta[K.M_EXACT_WARM] = 0.0
    if meta[K.M_HAS_WARM] == 1.0:
        actions[:] = ints[K.I_ACTIONS]
        v[:] = floats[K.F_V]
        if not exact:
            # One greedy step with the old values and the new reward predicts most of the
            # actions that the move flips, which usually saves a policy evaluation. (T V
            # of the old values is there if the gradient of the last call was taken.)
            tv_old = floats[K.F_TV]
            if meta[K.M_TV_VALID] != 1.0:
                K.csr_matvec(indptr, indices, data, v, tv_old)
            for i in range(n_s * n_a):
                q[i] = r[i] + gamma * tv_old[i]
            _improve(q, actions, n_s, n_a, tie_slack)
    else:
        K.argmax_rows(r, n_s, n_a, actions)
    meta[K.M_TV_VALID] = 0.0
    # The first evaluation of a warm call is usually followed by more flips: it is solved
    # to the loose tolerance only, and every later one (and a final refinement) to solve_rtol.
    loose = meta[K.M_HAS_WARM] == 1.0 and not dense_mode and not exact
    it = 0
    while True:
        if it >= max_iter:
            return FAIL_POLICY_ITERATION
        it += 1
        for s in range(n_s):
            b[s] = r[s * n_a + actions[s]]
        scale = max(1.0, K._inf_norm(b), K._inf_norm(v))
        tol = (loose_rtol if loose else solve_rtol) * (1.0 - gamma) * scale
        ints, floats, status = _solve(
            op_id,
            indptr,
            indices,
            data,
            n_a,
            True,
            actions,
            empty,
            gamma,
            False,
            dense_mode,
            ints,
            floats,
            b,
            v,
            tol,
        )
        if status != OK:
            return status
        K.csr_matvec(indptr, indices, data, v, tv)
        for i in range(n_s * n_a):
            q[i] = r[i] + gamma * tv[i]
        changed = _improve(q, actions, n_s, n_a, tie_slack)
        if not changed and not loose:
            break
        loose = False
    meta = floats[K.F_META]
    ints[K.I_ACTIONS][:] = actions
    fv = floats[K.F_V]
    for s in range(n_s):
        fv[s] = q[s * n_a + actions[s]]
    floats[K.F_Q][:] = q
    K.one_hot(actions, n_a, floats[K.F_POLICY])
    pol[:] = floats[K.F_POLICY]
    meta[K.M_HAS_WARM] = 1.0
    meta[K.M_LAST_ITERS] = it
    return OK


@numba.njit(cache=True, inline="always")
def _forward_soft(
    op_id, r, gamma, beta, indptr, indices, data, n_s, n_a, dense_mode, ints, floats, q, pol
):
    """Newton's method on the soft Bellman equation into ``q`` and its policy into ``pol``
    (flat)."""
    meta = floats[K.F_META]
    meta[K.M_CALLS] += 1.0
    meta[K.M_LAST_WARM] = meta[K.M_HAS_WARM]
    max_iter = int(meta[K.M_C_MAX_NEWTON])
    soft_tol = meta[K.M_C_SOFT_TOL]
    stall_tol = meta[K.M_C_STALL_TOL]
    stall_ratio = meta[K.M_C_STALL_RATIO]
    solve_rtol = meta[K.M_C_SOLVE_RTOL]
    forcing_max = meta[K.M_C_FORCING_MAX]
    v = np.zeros(n_s)
    if meta[K.M_HAS_WARM] == 1.0:
        v[:] = floats[K.F_V]
    no_actions = np.zeros(0, dtype=np.int64)
    tv = np.empty(n_s * n_a)
    v_new = np.empty(n_s)
    f = np.empty(n_s)
    delta = np.empty(n_s)
    probs = np.empty(n_s * n_a)
    last = np.inf
    it = 0
    # T V of the warm start is there if the gradient of the last call was taken
    if meta[K.M_HAS_WARM] == 1.0 and meta[K.M_TV_VALID] == 1.0:
        tv[:] = floats[K.F_TV]
    else:
        K.csr_matvec(indptr, indices, data, v, tv)
    meta[K.M_TV_VALID] = 0.0
    while True:
        if it > 0:
            K.csr_matvec(indptr, indices, data, v, tv)
        for i in range(n_s * n_a):
            q[i] = r[i] + gamma * tv[i]
        # the policy too: the Newton step needs it, and so does the state after the last
        K.soft_values_and_policy(q, n_s, n_a, beta, v_new, probs)
        scale = max(1.0, K._inf_norm(v_new))
        for s in range(n_s):
            f[s] = v_new[s] - v[s]
        fnorm = K._inf_norm(f)
        residual = fnorm / scale
        # the stopping rule of planning.soft_newton_iteration
        stalled = residual < stall_tol and residual > stall_ratio * last
        last = residual
        if residual <= soft_tol or stalled:
            break
        if it >= max_iter:
            return FAIL_NEWTON
        it += 1
        # inexact Newton: the inner accuracy tightens with the outer residual, as
        # sqrt(residual) (a forcing term of order 1.5, Eisenstat & Walker 1996): per warm
        # call at 400 states (gamma 0.9, 3e-2 moves) 22.7 GMRES iterations against 28.5
        # with 1e-2 * residual, for about 4.3 Newton steps instead of 4.2
        forcing = min(forcing_max, np.sqrt(residual))
        tol = (1.0 - gamma) * max(1e-2 * solve_rtol * scale, forcing * fnorm)
        delta[:] = 0.0
        ints, floats, status = _solve(
            op_id,
            indptr,
            indices,
            data,
            n_a,
            False,
            no_actions,
            probs,
            gamma,
            False,
            dense_mode,
            ints,
            floats,
            f,
            delta,
            tol,
        )
        if status != OK:
            return status
        for s in range(n_s):
            v[s] += delta[s]
    meta = floats[K.F_META]
    floats[K.F_V][:] = v_new
    floats[K.F_Q][:] = q
    floats[K.F_POLICY][:] = probs
    pol[:] = probs
    meta[K.M_HAS_WARM] = 1.0
    meta[K.M_LAST_ITERS] = it
    return OK


@numba.njit(cache=True, inline="always")
def _adjoint(
    op_id,
    q,
    pol_in,
    g,
    gamma,
    beta,
    hard,
    indptr,
    indices,
    data,
    n_s,
    n_a,
    dense_mode,
    ints,
    floats,
    lam,
    scalars,
):
    """The implicit VJP at the solution ``(q, pol_in)`` (the forward's outputs) into
    ``lam`` (flat) and ``scalars = (g_gamma, g_beta)``.

    Returns ``(status, v)``.
    """
    meta = floats[K.F_META]
    meta[K.M_GRAD_CALLS] += 1.0
    actions = np.empty(n_s if hard else 0, dtype=np.int64)
    probs = np.empty(n_s * n_a)
    v = np.empty(n_s)
    if hard:
        K.argmax_rows(pol_in, n_s, n_a, actions)
        K.one_hot(actions, n_a, probs)
        for s in range(n_s):
            v[s] = q[s * n_a + actions[s]]
    else:
        K.soft_values_and_policy(q, n_s, n_a, beta, v, probs)
        probs[:] = pol_in
    # whether this is the stored solution: then T V below is the stored V's, which the
    # next forward's first step reuses (the gradient itself never needs the match)
    matched = meta[K.M_HAS_WARM] == 1.0
    if matched:
        fq = floats[K.F_Q]
        for i in range(q.size):
            if fq[i] != q[i]:
                matched = False
                break
    if matched and hard:
        fa = ints[K.I_ACTIONS]
        for s in range(n_s):
            if fa[s] != actions[s]:
                matched = False
                break
    if matched:
        meta[K.M_GRAD_MATCHED] += 1.0
    c = np.empty(n_s)
    K.csr_rmatvec(indptr, indices, data, g, c)
    for s in range(n_s):
        c[s] *= gamma
    y = np.zeros(n_s)
    if meta[K.M_HAS_Y] == 1.0:
        y[:] = floats[K.F_Y]
    scale = max(1.0, K._inf_norm(c), K._inf_norm(y))
    tol = floats[K.F_META][K.M_C_ADJOINT_RTOL] * (1.0 - gamma) * scale
    ints, floats, status = _solve(
        op_id,
        indptr,
        indices,
        data,
        n_a,
        hard,
        actions,
        probs,
        gamma,
        True,
        dense_mode,
        ints,
        floats,
        c,
        y,
        tol,
    )
    if status != OK:
        return status, v
    meta = floats[K.F_META]
    floats[K.F_Y][:] = y
    meta[K.M_HAS_Y] = 1.0
    for s in range(n_s):
        for a in range(n_a):
            i = s * n_a + a
            lam[i] = g[i] + probs[i] * y[s]
    # T V: of the stored V when this gradient belongs to the last forward, where the next
    # forward's first step finds it
    tv = floats[K.F_TV] if matched else np.empty(n_s * n_a)
    K.csr_matvec(indptr, indices, data, v, tv)
    if matched:
        meta[K.M_TV_VALID] = 1.0
    g_gamma = 0.0
    for i in range(n_s * n_a):
        g_gamma += lam[i] * tv[i]
    g_beta = 0.0
    if not hard:
        dv = np.empty(n_s)
        for s in range(n_s):
            ent = 0.0
            for a in range(n_a):
                p = probs[s * n_a + a]
                if p > 0.0:
                    ent -= p * np.log(p)
            dv[s] = -ent / (beta * beta)
        tdv = np.empty(n_s * n_a)
        K.csr_matvec(indptr, indices, data, dv, tdv)
        for i in range(n_s * n_a):
            g_beta += lam[i] * tdv[i]
        g_beta *= gamma
    scalars[0] = g_gamma
    scalars[1] = g_beta
    return OK, v


@numba.njit(cache=True, inline="always")
def _dense_to_csr(t, keep, n_s, n_a):
    """CSR (rows ``s * A + a``) of dense ``(S, A, S)`` transitions, terminal rows zeroed."""
    nnz = 0
    for s in range(n_s):
        if keep[s] != 0.0:
            for a in range(n_a):
                for j in range(n_s):
                    if t[s, a, j] != 0.0:
                        nnz += 1
    indptr = np.zeros(n_s * n_a + 1, dtype=np.int64)
    indices = np.empty(nnz, dtype=np.int64)
    data = np.empty(nnz)
    k = 0
    for s in range(n_s):
        for a in range(n_a):
            if keep[s] != 0.0:
                for j in range(n_s):
                    x = t[s, a, j]
                    if x != 0.0:
                        indices[k] = j
                        data[k] = x
                        k += 1
            indptr[s * n_a + a + 1] = k
    return indptr, indices, data


@intrinsic
def _as_voidptr(typingctx, addr):
    """An integer address as a ``void*`` (for ``numba.carray``)."""

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(addr), codegen


@numba.njit(cache=True, inline="always")
def _solver(op_id, mode, flags, n_s, n_a, p_r, p_q, p_g, p_t, p_lam, p_gt, p_sc, gamma, beta):
    hard = (flags & FLAG_HARD) != 0
    dynamic = (flags & FLAG_DYNAMIC) != 0
    ints, floats, ok = C.fetch_state(op_id)
    if ok != 1:
        return FAIL_STATE
    # the solver's choices come from this process's state, never from compiled-in constants
    # (a graph loaded from the disk cache may predate a change of the SolverConfig)
    dense_mode = floats[K.F_META][K.M_DENSE_MODE] == 1.0
    if (
        floats[K.F_V].size != n_s
        or floats[K.F_Q].size != n_s * n_a
        or floats[K.F_TV].size != n_s * n_a
        or (dense_mode and floats[K.F_DENSE_LU].size != n_s * n_s)
        or (not dynamic and ints[K.I_T_INDPTR].size != n_s * n_a + 1)
    ):
        return FAIL_STATE
    if dynamic:
        t = numba.carray(_as_voidptr(p_t), (n_s, n_a, n_s), np.float64)
        indptr, indices, data = _dense_to_csr(t, floats[K.F_KEEP], n_s, n_a)
        floats[K.F_META][K.M_HAS_FACTOR] = 0.0  # the dynamics changed: the factor is stale
        floats[K.F_META][K.M_TV_VALID] = 0.0  # and so is T V
    else:
        indptr, indices, data = ints[K.I_T_INDPTR], ints[K.I_T_INDICES], floats[K.F_T_DATA]
    q = numba.carray(_as_voidptr(p_q), (n_s * n_a,), np.float64)
    if mode == 0:
        r = numba.carray(_as_voidptr(p_r), (n_s * n_a,), np.float64)
        pol = numba.carray(_as_voidptr(p_lam), (n_s * n_a,), np.float64)
        if hard:
            return _forward_hard(
                op_id, r, gamma, indptr, indices, data, n_s, n_a, dense_mode, ints, floats, q, pol
            )
        return _forward_soft(
            op_id,
            r,
            gamma,
            beta,
            indptr,
            indices,
            data,
            n_s,
            n_a,
            dense_mode,
            ints,
            floats,
            q,
            pol,
        )
    pol_in = numba.carray(_as_voidptr(p_r), (n_s * n_a,), np.float64)
    g = numba.carray(_as_voidptr(p_g), (n_s * n_a,), np.float64)
    lam = numba.carray(_as_voidptr(p_lam), (n_s * n_a,), np.float64)
    scalars = numba.carray(_as_voidptr(p_sc), (2,), np.float64)
    status, v = _adjoint(
        op_id,
        q,
        pol_in,
        g,
        gamma,
        beta,
        hard,
        indptr,
        indices,
        data,
        n_s,
        n_a,
        dense_mode,
        ints,
        floats,
        lam,
        scalars,
    )
    if status == OK and dynamic:
        keep = floats[K.F_KEEP]
        g_t = numba.carray(_as_voidptr(p_gt), (n_s, n_a, n_s), np.float64)
        for s in range(n_s):
            for a in range(n_a):
                c = gamma * lam[s * n_a + a] * keep[s]
                for j in range(n_s):
                    g_t[s, a, j] = c * v[j]
    return status


_P = types.uintp
SOLVER_SIGNATURE = types.int64(
    types.int64,  # op id
    types.int64,  # mode: 0 forward, 1 gradient
    types.int64,  # flags: FLAG_HARD | FLAG_DYNAMIC
    types.int64,  # S
    types.int64,  # A
    _P,  # reward (S, A), C order (forward); the forward's policy (S, A) (gradient)
    _P,  # Q (S, A): output of the forward, input of the gradient
    _P,  # cotangent of Q (S, A) (gradient)
    _P,  # transitions (S, A, S) (dynamic only)
    _P,  # out: the policy (S, A) (forward); the cotangent of the reward (S, A) (gradient)
    _P,  # out: cotangent of the transitions (S, A, S) (gradient, dynamic only)
    _P,  # out: (g_discount, g_beta) (gradient)
    types.float64,  # discount
    types.float64,  # beta
)


@numba.cfunc(SOLVER_SIGNATURE, cache=True)
def _solver_cfunc(op_id, mode, flags, n_s, n_a, p_r, p_q, p_g, p_t, p_lam, p_gt, p_sc, gamma, beta):
    return _solver(op_id, mode, flags, n_s, n_a, p_r, p_q, p_g, p_t, p_lam, p_gt, p_sc, gamma, beta)


_SOLVER_FN = types.FunctionType(SOLVER_SIGNATURE)
_GET_ADDRESS_TYPE = numba.typeof(C.solver_address)


@intrinsic
def _solver_fn(typingctx):
    """The solver as a function pointer, fetched once per compiled module and kept in a
    private global (an address compiled in as a constant would break on-disk caching)."""

    def codegen(context, builder, signature, args):
        ptr_ty = ir.PointerType(ir.IntType(8))
        null = ptr_ty(None)
        var = cgutils.add_global_variable(builder.module, ptr_ty, "_pymc_birl_qstar_solver")
        var.linkage = "private"
        var.initializer = null
        var.align = 8
        val = builder.load_atomic(var, "acquire", 8)
        result = cgutils.alloca_once_value(builder, val)
        with builder.if_then(builder.icmp_unsigned("==", val, null), likely=False):
            sig = typingctx.resolve_function_type(_GET_ADDRESS_TYPE, [], {})
            get = context.get_function(_GET_ADDRESS_TYPE, sig)
            new = builder.inttoptr(get(builder, []), ptr_ty)
            builder.store_atomic(new, var, "release", 8)
            builder.store(new, result)
        fn = cgutils.create_struct_proxy(_SOLVER_FN)(context, builder)
        fn.c_addr = builder.load(result)
        return fn._getvalue()

    return _SOLVER_FN(), codegen


# ---------------------------------------------------------------------- Op-level functions
@numba.njit(cache=True)
def _all_finite(x):
    for v in x.ravel():
        if not np.isfinite(v):
            return False
    return True


@numba.njit(cache=True)
def _raise_for(status):
    if status == FAIL_POLICY_ITERATION:
        raise ConvergenceError("q_star (numba): policy iteration did not converge")
    if status == FAIL_NEWTON:
        raise ConvergenceError("q_star (numba): soft Newton iteration did not converge")
    if status == FAIL_LINEAR_SOLVE:
        raise ConvergenceError("q_star (numba): GMRES did not converge with a fresh factor")
    if status == FAIL_FACTORIZATION:
        raise RuntimeError("q_star (numba): sparse factorisation failed (see the log)")
    if status != OK:
        raise RuntimeError("q_star (numba): solver state unavailable (see the log)")


@numba.njit(cache=True)
def _run_forward(op_id, flags, n_s, n_a, reward, gamma, beta, transitions):
    r = np.ascontiguousarray(reward)
    if not (_all_finite(r) and np.isfinite(beta)):
        return np.full((n_s, n_a), np.nan), np.full((n_s, n_a), np.nan)
    if not (gamma >= 0.0 and gamma < 1.0):
        raise ValueError("q_star: discount must lie in [0, 1)")
    if (flags & FLAG_HARD) == 0 and not beta > 0.0:
        raise ValueError("q_star: beta must be positive for bellman='soft'")
    t = np.ascontiguousarray(transitions)
    q = np.empty((n_s, n_a))
    policy = np.empty((n_s, n_a))
    solver = _solver_fn()
    null = np.uintp(0)
    status = solver(
        np.int64(op_id),
        np.int64(0),
        np.int64(flags),
        np.int64(n_s),
        np.int64(n_a),
        np.uintp(r.ctypes.data),
        np.uintp(q.ctypes.data),
        null,
        np.uintp(t.ctypes.data),
        np.uintp(policy.ctypes.data),
        null,
        null,
        np.float64(gamma),
        np.float64(beta),
    )
    _raise_for(status)
    return q, policy


@numba.njit(cache=True)
def _run_gradient(op_id, flags, n_s, n_a, q_in, policy_in, g_in, gamma, beta, transitions):
    q = np.ascontiguousarray(q_in)
    policy = np.ascontiguousarray(policy_in)
    dynamic = (flags & FLAG_DYNAMIC) != 0
    g_t = np.empty((n_s, n_a, n_s) if dynamic else (0, 0, 0))
    if not (_all_finite(q) and _all_finite(policy)):
        g_t[:] = np.nan
        return np.full((n_s, n_a), np.nan), np.nan, np.nan, g_t
    g = np.ascontiguousarray(g_in)
    t = np.ascontiguousarray(transitions)
    lam = np.empty((n_s, n_a))
    scalars = np.zeros(2)
    solver = _solver_fn()
    status = solver(
        np.int64(op_id),
        np.int64(1),
        np.int64(flags),
        np.int64(n_s),
        np.int64(n_a),
        np.uintp(policy.ctypes.data),
        np.uintp(q.ctypes.data),
        np.uintp(g.ctypes.data),
        np.uintp(t.ctypes.data),
        np.uintp(lam.ctypes.data),
        np.uintp(g_t.ctypes.data),
        np.uintp(scalars.ctypes.data),
        np.float64(gamma),
        np.float64(beta),
    )
    _raise_for(status)
    return lam, scalars[0], scalars[1], g_t


# ---------------------------------------------------------------------- registration
def _source_version() -> int:
    """A cache salt from this backend's sources, so that edits invalidate cached graphs."""
    h = hashlib.sha256()
    here = Path(__file__).parent
    for name in ("numba_backend.py", "_numba_kernels.py", "_numba_callbacks.py"):
        h.update((here / name).read_bytes())
    return int(h.hexdigest()[:12], 16)


_VERSION = _source_version()
_REGISTERED = False


def register() -> None:
    """Register the numba implementations of ``QStar`` and ``QStarGrad`` with pytensor.

    Called automatically when pytensor's numba dispatch is imported (see
    :mod:`pymc_birl.ops.backends`); safe to call more than once.
    """
    global _REGISTERED
    if _REGISTERED:
        return
    from pytensor.link.numba.dispatch.basic import register_funcify_default_op_cache_key

    from pymc_birl.ops.q_star_op import QStar, QStarGrad

    @register_funcify_default_op_cache_key(QStar)
    def numba_funcify_QStar(op, node=None, **kwargs):
        return _make_forward(op), _VERSION

    @register_funcify_default_op_cache_key(QStarGrad)
    def numba_funcify_QStarGrad(op, node=None, **kwargs):
        return _make_gradient(op), _VERSION

    _REGISTERED = True


def _flags(op) -> int:
    """Flags from the Op's props only (they are compiled into cached code)."""
    return (FLAG_HARD if op.bellman == "hard" else 0) | (
        FLAG_DYNAMIC if op.dynamic_transitions else 0
    )


def _make_forward(op):
    op_id, spec = _spec_for(op)
    n_s, n_a = spec.n_states, spec.n_actions
    flags = _flags(op)
    hard = op.bellman == "hard"
    dynamic = op.dynamic_transitions

    if hard and not dynamic:

        @numba.njit
        def q_star_hard(reward, discount):
            return _run_forward(
                op_id, flags, n_s, n_a, reward, discount.item(), 1.0, np.zeros((0, 0, 0))
            )

        return q_star_hard
    if hard:

        @numba.njit
        def q_star_hard_dynamic(reward, discount, transitions):
            return _run_forward(op_id, flags, n_s, n_a, reward, discount.item(), 1.0, transitions)

        return q_star_hard_dynamic
    if not dynamic:

        @numba.njit
        def q_star_soft(reward, discount, beta):
            return _run_forward(
                op_id, flags, n_s, n_a, reward, discount.item(), beta.item(), np.zeros((0, 0, 0))
            )

        return q_star_soft

    @numba.njit
    def q_star_soft_dynamic(reward, discount, beta, transitions):
        return _run_forward(
            op_id, flags, n_s, n_a, reward, discount.item(), beta.item(), transitions
        )

    return q_star_soft_dynamic


def _make_gradient(op):
    op_id, spec = _spec_for(op)
    n_s, n_a = spec.n_states, spec.n_actions
    flags = _flags(op)
    hard = op.bellman == "hard"
    dynamic = op.dynamic_transitions

    if hard and not dynamic:

        @numba.njit
        def q_star_grad_hard(reward, discount, q, policy, g_q):
            lam, g_gamma, _gb, _gt = _run_gradient(
                op_id, flags, n_s, n_a, q, policy, g_q, discount.item(), 1.0, np.zeros((0, 0, 0))
            )
            return lam, np.asarray(g_gamma)

        return q_star_grad_hard
    if hard:

        @numba.njit
        def q_star_grad_hard_dynamic(reward, discount, transitions, q, policy, g_q):
            lam, g_gamma, _gb, g_t = _run_gradient(
                op_id, flags, n_s, n_a, q, policy, g_q, discount.item(), 1.0, transitions
            )
            return lam, np.asarray(g_gamma), g_t

        return q_star_grad_hard_dynamic
    if not dynamic:

        @numba.njit
        def q_star_grad_soft(reward, discount, beta, q, policy, g_q):
            lam, g_gamma, g_beta, _gt = _run_gradient(
                op_id,
                flags,
                n_s,
                n_a,
                q,
                policy,
                g_q,
                discount.item(),
                beta.item(),
                np.zeros((0, 0, 0)),
            )
            return lam, np.asarray(g_gamma), np.asarray(g_beta)

        return q_star_grad_soft

    @numba.njit
    def q_star_grad_soft_dynamic(reward, discount, beta, transitions, q, policy, g_q):
        lam, g_gamma, g_beta, g_t = _run_gradient(
            op_id, flags, n_s, n_a, q, policy, g_q, discount.item(), beta.item(), transitions
        )
        return lam, np.asarray(g_gamma), np.asarray(g_beta), g_t

    return q_star_grad_soft_dynamic
