"""Native numba kernels behind the numba implementation of the ``q_star`` Op.

Everything here is ``@njit(cache=True)`` and takes plain arrays: no closures over arrays (numba
would freeze them into read-only constants) and no global state. Helpers called in inner
loops are plain ``njit`` functions, which LLVM inlines: numba's own ``inline="always"`` (IR
inlining) keeps LLVM from optimising ILUT's elimination loop as a whole and made it several
times slower (``benchmarks/bench_backends.py op`` times the factorisation). The kernels
know nothing of the solver's per-thread state (:mod:`pymc_birl.ops.backends.numba.state`):
the drivers (:mod:`pymc_birl.ops.backends.numba.drivers`) hand them its arrays, and
:func:`gmres` reads its preconditioner from an ``IluFactor`` by field name.

Linear algebra
    Every exact policy evaluation solves ``M x = b`` with ``M = I - gamma P_pi`` (and the
    adjoint ``M^T y = c``). ``M`` is strictly row diagonally dominant, so factorisations
    need no pivoting. Two kinds of factor are used:

    - dense (small ``S``): an in-place LU of ``M``, refactored whenever the policy changes;
    - sparse: an incomplete LU with threshold dropping (ILUT, :func:`ilut`) of the ``M`` of
      an earlier policy, as the preconditioner of restarted GMRES (:func:`gmres`). ``M`` is
      ``I`` minus a small multiple of slip probabilities away from each state's intended
      move, so dropping fill below ``1e-3`` of a row's norm keeps the factor a near-exact
      inverse (5-6 GMRES iterations at 10^4 gridworld states, gamma 0.95-0.99), with a
      third of the fill of an exact sparse LU. A stale factor still preconditions the
      current policy's ``M`` (they differ in the rows whose action flipped, or by a small
      perturbation for the soft operator); it is renewed when the extra iterations have
      cost as much as a factorisation (ski-rental amortisation), or when GMRES needs more
      than one restart cycle. For a deterministic policy it is first patched: the rows
      whose action changed, and those that read them through ``L``, are refactored in
      place (:func:`ilut_patch_rows`), which costs a few hundred rows instead of all.
      Solves stop at a sup-norm residual of ``solve_rtol (1 - gamma)`` relative to the
      solution's scale (or at the rounding floor), so values are exact to about
      ``solve_rtol`` relative (the tunables are those of
      :class:`pymc_birl.ops.solver.SolverConfig`, read from the state at run time).
"""

from __future__ import annotations

import numba
import numpy as np

from pymc_birl.ops.backends.numba import cache as _cache  # noqa: F401  (before any @njit)

_EPS = np.finfo(np.float64).eps

# numba wraps negative (signed) indices around, a check on every access that also keeps LLVM
# from optimising the loop; the hot sparse loops therefore index through unsigned copies
# (``_U(k)``) of the stored int64 pointers and columns, which roughly halves the time of a
# sparse product or triangular solve at 10^4 states (``benchmarks/bench_backends.py op``).
# (Never mix them with int64 arithmetic: numba makes a float.)
_U = np.uint64


# ---------------------------------------------------------------------- sparse products
@numba.njit(cache=True)
def csr_matvec(indptr, indices, data, x, out):
    """``out = T x`` for a CSR matrix."""
    n = indptr.size - 1
    for i in range(n):
        acc = 0.0
        for k in range(_U(indptr[i]), _U(indptr[i + 1])):
            acc += data[k] * x[_U(indices[k])]
        out[i] = acc


@numba.njit(cache=True)
def csr_rmatvec(indptr, indices, data, y, out):
    """``out = T^T y`` for a CSR matrix (scatter)."""
    out[:] = 0.0
    n = indptr.size - 1
    for i in range(n):
        yi = y[i]
        if yi != 0.0:
            for k in range(_U(indptr[i]), _U(indptr[i + 1])):
                out[_U(indices[k])] += data[k] * yi


@numba.njit(cache=True)
def policy_matvec(indptr, indices, data, n_a, hard, actions, probs, x, out):
    """``out = P_pi x``: for each state the policy-weighted rows of ``T``."""
    n_s = out.size
    for s in range(n_s):
        acc = 0.0
        if hard:
            r = _U(s * n_a + actions[s])
            for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                acc += data[k] * x[_U(indices[k])]
        else:
            for a in range(n_a):
                p = probs[s * n_a + a]
                if p != 0.0:
                    r = s * n_a + a
                    row = 0.0
                    for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                        row += data[k] * x[_U(indices[k])]
                    acc += p * row
        out[s] = acc


@numba.njit(cache=True)
def policy_rmatvec(indptr, indices, data, n_a, hard, actions, probs, y, out):
    """``out = P_pi^T y`` (scatter over the policy-weighted rows of ``T``)."""
    out[:] = 0.0
    n_s = y.size
    for s in range(n_s):
        ys = y[s]
        if ys == 0.0:
            continue
        if hard:
            r = _U(s * n_a + actions[s])
            for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                out[_U(indices[k])] += data[k] * ys
        else:
            for a in range(n_a):
                p = probs[s * n_a + a] * ys
                if p != 0.0:
                    r = s * n_a + a
                    for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                        out[_U(indices[k])] += data[k] * p


@numba.njit(cache=True)
def apply_m(indptr, indices, data, n_a, hard, actions, probs, gamma, transpose, x, out):
    """``out = (I - gamma P_pi) x`` or its transpose."""
    if transpose:
        policy_rmatvec(indptr, indices, data, n_a, hard, actions, probs, x, out)
    else:
        policy_matvec(indptr, indices, data, n_a, hard, actions, probs, x, out)
    for i in range(x.size):
        out[i] = x[i] - gamma * out[i]


@numba.njit(cache=True)
def dense_policy_matrix(indptr, indices, data, n_a, hard, actions, probs, gamma, out):
    """Write ``I - gamma P_pi`` into ``out`` (row-major, ``S * S``)."""
    n_s = actions.size if hard else probs.size // n_a
    out[: n_s * n_s] = 0.0
    for s in range(n_s):
        base = s * n_s
        if hard:
            r = s * n_a + actions[s]
            for k in range(indptr[r], indptr[r + 1]):
                out[base + indices[k]] -= gamma * data[k]
        else:
            for a in range(n_a):
                p = probs[s * n_a + a]
                if p != 0.0:
                    r = s * n_a + a
                    for k in range(indptr[r], indptr[r + 1]):
                        out[base + indices[k]] -= gamma * p * data[k]
        out[base + s] += 1.0


# ---------------------------------------------------------------------- dense LU (no pivoting)
@numba.njit(cache=True)
def dense_lu_inplace(a, n):
    """LU without pivoting of the row-major ``n x n`` matrix in ``a`` (unit-diagonal L).

    Stable for row diagonally dominant matrices such as ``I - gamma P`` (dominance is
    inherited by every Schur complement, so the pivots stay away from zero).
    """
    for k in range(n):
        piv = a[k * n + k]
        inv = 1.0 / piv
        for i in range(k + 1, n):
            lik = a[i * n + k]
            if lik != 0.0:
                lik *= inv
                a[i * n + k] = lik
                ri = i * n
                rk = k * n
                for j in range(k + 1, n):
                    a[ri + j] -= lik * a[rk + j]


@numba.njit(cache=True)
def dense_lu_solve(a, n, b, out, transpose):
    """Solve with the factor from :func:`dense_lu_inplace` (``out`` may alias ``b``)."""
    for i in range(n):
        out[i] = b[i]
    if not transpose:
        for i in range(n):  # L (unit) forward
            acc = out[i]
            ri = i * n
            for j in range(i):
                acc -= a[ri + j] * out[j]
            out[i] = acc
        for i in range(n - 1, -1, -1):  # U backward
            acc = out[i]
            ri = i * n
            for j in range(i + 1, n):
                acc -= a[ri + j] * out[j]
            out[i] = acc / a[ri + i]
    else:
        for j in range(n):  # U^T forward (column j of U is row j of U^T)
            xj = out[j] / a[j * n + j]
            out[j] = xj
            if xj != 0.0:
                rj = j * n
                for i in range(j + 1, n):
                    out[i] -= a[rj + i] * xj
        for j in range(n - 1, -1, -1):  # L^T backward (unit)
            xj = out[j]
            if xj != 0.0:
                rj = j * n
                for i in range(j):
                    out[i] -= a[rj + i] * xj


# ---------------------------------------------------------------------- sparse ILU
@numba.njit(cache=True)
def policy_matrix_csr(indptr, indices, data, n_a, hard, actions, probs, gamma, n_s):
    """CSR pointers, columns and values of ``M = I - gamma P_pi`` (diagonal always stored)."""
    return _policy_rows(indptr, indices, data, n_a, hard, actions, probs, -gamma, n_s, True)


@numba.njit(cache=True)
def policy_csr(indptr, indices, data, n_a, hard, actions, probs, n_s):
    """CSR of ``P_pi`` itself, each state's action rows merged into one row.

    A stochastic policy's ``P_pi x`` otherwise reads every action's row of ``T``; the merged
    rows hold each successor once (a gridworld's four actions share their five successors).
    """
    return _policy_rows(indptr, indices, data, n_a, hard, actions, probs, 1.0, n_s, False)


@numba.njit(cache=True)
def _policy_rows(indptr, indices, data, n_a, hard, actions, probs, scale, n_s, identity):
    """CSR of ``identity * I + scale * P_pi`` (with ``identity`` the diagonal always stored)."""
    mark = np.full(n_s, -1, dtype=np.int64)
    pos = np.zeros(n_s, dtype=np.int64)
    nnz = 0
    for s in range(n_s):  # count
        if identity:
            mark[s] = s
            nnz += 1
        for a in range(n_a):
            if hard:
                if a != actions[s]:
                    continue
            elif probs[s * n_a + a] == 0.0:
                continue
            r = s * n_a + a
            for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                j = _U(indices[k])
                if mark[j] != s:
                    mark[j] = s
                    nnz += 1
    mp = np.zeros(n_s + 1, dtype=np.int64)
    mi = np.empty(nnz, dtype=np.int64)
    mx = np.empty(nnz)
    mark[:] = -1
    k_out = 0
    for s in range(n_s):
        if identity:
            mark[s] = s
            pos[s] = k_out
            mi[k_out] = s
            mx[k_out] = 1.0
            k_out += 1
        for a in range(n_a):
            if hard:
                if a != actions[s]:
                    continue
                p = 1.0
            else:
                p = probs[s * n_a + a]
                if p == 0.0:
                    continue
            r = s * n_a + a
            for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                j = _U(indices[k])
                if mark[j] != s:
                    mark[j] = s
                    pos[j] = k_out
                    mi[k_out] = indices[k]
                    mx[k_out] = 0.0
                    k_out += 1
                mx[_U(pos[j])] += scale * p * data[k]
        mp[s + 1] = k_out
    return mp, mi, mx


@numba.njit(cache=True)
def _heap_push(heap, size, value):
    i = size
    heap[i] = value
    while i > 0:
        parent = (i - 1) // 2
        if heap[parent] <= heap[i]:
            break
        heap[parent], heap[i] = heap[i], heap[parent]
        i = parent
    return size + 1


@numba.njit(cache=True)
def _heap_pop(heap, size):
    top = heap[0]
    size -= 1
    heap[0] = heap[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and heap[left + 1] < heap[left]:
            child = left + 1
        if heap[i] <= heap[child]:
            break
        heap[i], heap[child] = heap[child], heap[i]
        i = child
    return top, size


@numba.njit(cache=True)
def _grow(a, need):
    if need <= a.size:
        return a
    out = np.empty(max(need, 2 * a.size), dtype=a.dtype)
    out[: a.size] = a
    return out


@numba.njit(cache=True)
def _scatter_add(i, j, x, w, mark, cols, nz, heap, hsize):
    """``w[j] += x`` in row ``i``'s scattered work row: a new column is zeroed, listed in
    ``cols`` and, left of the diagonal, pushed on the heap. Returns ``(nz, hsize)``."""
    uj = _U(j)
    if mark[uj] != i:
        mark[uj] = i
        w[uj] = 0.0
        cols[nz] = j
        nz += 1
        if j < i:
            hsize = _heap_push(heap, hsize, j)
    w[uj] += x
    return nz, hsize


@numba.njit(cache=True)
def _ilut_eliminate(i, nz, hsize, w, mark, cols, heap, u_start, u_end, ui, ux, ud, thresh):
    """Eliminate row ``i`` (scattered into ``w``, its columns in ``cols[:nz]``, those left of
    the diagonal in the heap) against the rows of ``U`` above it, in increasing column order.

    Row ``k`` of ``U`` is ``ui/ux[u_start[k]:u_end[k]]`` and ``ud[k]`` the reciprocal of its
    diagonal. Multipliers below ``thresh`` are
    dropped. Returns the row's new number of columns and the multiply-adds done.
    """
    work = 0
    while hsize > 0:
        top, hsize = _heap_pop(heap, hsize)
        k = _U(top)
        wk = w[k]
        if wk == 0.0:
            continue
        wk *= ud[k]
        if abs(wk) < thresh:
            w[k] = 0.0
            continue
        w[k] = wk
        for p in range(_U(u_start[k]), _U(u_end[k])):
            nz, hsize = _scatter_add(i, ui[p], -wk * ux[p], w, mark, cols, nz, heap, hsize)
        work += u_end[k] - u_start[k]
    return nz, work


@numba.njit(cache=True)
def _ilut_store(i, nz, w, cols, thresh, li, lx, nl, ui, ux, nu):
    """Gather the eliminated row ``i`` into ``L`` (from ``nl``) and ``U`` (from ``nu``),
    dropping entries below ``thresh`` (never the diagonal); clears ``w``.

    The arrays must have room for ``nz`` more entries. Returns ``(diagonal, nl, nu)``.
    """
    diag = 0.0
    for t in range(nz):
        j = cols[t]
        uj = _U(j)
        x = w[uj]
        w[uj] = 0.0
        if j == i:
            diag = x
        elif x != 0.0 and abs(x) >= thresh:
            if j < i:
                li[nl] = j
                lx[nl] = x
                nl += 1
            else:
                ui[nu] = j
                ux[nu] = x
                nu += 1
    return diag, nl, nu


@numba.njit(cache=True)
def ilut(mp, mi, mx, n, drop):
    """Incomplete LU of the CSR matrix ``M`` with threshold dropping (Saad's ILUT).

    Row ``i`` is eliminated against the rows of ``U`` above it in increasing column order;
    multipliers and fill smaller than ``drop`` times the row's 2-norm are dropped (the
    diagonal never). ``drop = 0`` gives the exact LU without pivoting.

    Returns
    -------
    lp, li, lx : CSR of the unit lower factor (diagonal not stored); ``li``/``lx`` have room
        for patched rows past ``lp[n]``
    up, ui, ux, ud : the same of the strictly upper factor, and the reciprocals of its
        diagonal (multiplications in the triangular solves, not divisions on their critical
        path)
    work : number of multiply-adds (to price a factorisation against solves)
    """
    cap = 2 * mx.size + n
    lp = np.zeros(n + 1, dtype=np.int64)
    li = np.empty(cap, dtype=np.int64)
    lx = np.empty(cap)
    up = np.zeros(n + 1, dtype=np.int64)
    ui = np.empty(cap, dtype=np.int64)
    ux = np.empty(cap)
    ud = np.empty(n)
    w = np.zeros(n)
    mark = np.full(n, -1, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    heap = np.empty(n, dtype=np.int64)
    u_start = up[:-1]
    u_end = up[1:]
    nl = 0
    nu = 0
    work = 0
    for i in range(n):
        nz = 0
        hsize = 0
        norm = 0.0
        for k in range(_U(mp[i]), _U(mp[i + 1])):
            j = mi[k]
            uj = _U(j)
            w[uj] = mx[k]
            mark[uj] = i
            cols[nz] = j
            nz += 1
            norm += mx[k] * mx[k]
            if j < i:
                hsize = _heap_push(heap, hsize, j)
        thresh = drop * np.sqrt(norm)
        nz, row_work = _ilut_eliminate(
            i, nz, hsize, w, mark, cols, heap, u_start, u_end, ui, ux, ud, thresh
        )
        work += row_work
        # (checked here: rebinding the arrays every row costs reference counting)
        if nl + nz > li.size:
            li = _grow(li, nl + nz)
            lx = _grow(lx, nl + nz)
        if nu + nz > ui.size:
            ui = _grow(ui, nu + nz)
            ux = _grow(ux, nu + nz)
        diag, nl, nu = _ilut_store(i, nz, w, cols, thresh, li, lx, nl, ui, ux, nu)
        ud[i] = 1.0 / diag
        lp[i + 1] = nl
        up[i + 1] = nu
    room = max(nl // 4, 64)
    li, lx = _resized(li, lx, nl, nl + room)
    room = max(nu // 4, 64)
    ui, ux = _resized(ui, ux, nu, nu + room)
    return lp, li, lx, up, ui, ux, ud, work


@numba.njit(cache=True)
def _resized(idx, val, used, size):
    """Copies of the first ``used`` entries of a pool, in arrays of ``size`` entries."""
    new_i = np.empty(size, dtype=np.int64)
    new_v = np.empty(size)
    new_i[:used] = idx[:used]
    new_v[:used] = val[:used]
    return new_i, new_v


@numba.njit(cache=True)
def ilut_patch_rows(
    ls, le, li, lx, us, ue, ui, ux, ud, used, changed, depth, indptr, indices, data, n_a,
    actions, gamma, drop,
):  # fmt: skip
    """Refactor the ILUT factor near the rows ``changed`` (increasing), where the
    deterministic policy ``actions`` differs from the factor's.

    The rows refactored are the changed ones and the rows that read them through ``L``, up
    to ``depth`` links away; each is eliminated afresh against the current rows of ``U``.
    Rows further down keep their old elimination, so the result is a slightly inexact
    preconditioner, as a stale factor is. Refactoring only the changed rows leaves most of
    a stale factor's extra GMRES iterations; two links deep recovers nearly a fresh factor's
    count for a fraction of its cost (the choice of ``numba_patch_depth`` in
    :class:`~pymc_birl.ops.solver.SolverConfig`).

    The factor is updated in place: refactored rows are appended to the pools (``used``
    holds the entries in use of the L and U pools and is updated); a full pool is compacted
    into new, larger arrays. Returns ``(li, lx, ui, ux, reallocated)``.
    """
    n = ud.size
    # the rows to refactor: one pass down L (lower triangular, so a row's links are decided
    # before the row itself), keeping each row's distance from a changed row
    dist = np.full(n, depth + 1, dtype=np.int64)
    for t in range(changed.size):
        dist[changed[t]] = 0
    w = np.zeros(n)
    mark = np.full(n, -1, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    heap = np.empty(n, dtype=np.int64)
    nl = np.int64(used[0])
    nu = np.int64(used[1])
    reallocated = False
    for i in range(n):
        for p in range(_U(ls[i]), _U(le[i])):
            d = dist[_U(li[p])] + 1
            if d < dist[i]:
                dist[i] = d
        if dist[i] > depth:
            continue
        # row i of M: the identity minus gamma times the chosen action's row of T
        w[i] = 1.0
        mark[i] = i
        cols[0] = i
        nz = 1
        hsize = 0
        row = _U(i * n_a + actions[i])
        for k in range(_U(indptr[row]), _U(indptr[row + 1])):
            nz, hsize = _scatter_add(
                i, indices[k], -gamma * data[k], w, mark, cols, nz, heap, hsize
            )
        norm = 0.0
        for c in range(nz):
            wc = w[_U(cols[c])]
            norm += wc * wc
        thresh = drop * np.sqrt(norm)
        nz, _ = _ilut_eliminate(i, nz, hsize, w, mark, cols, heap, us, ue, ui, ux, ud, thresh)
        if nl + nz > li.size:
            nl = _compact_pool(ls, le, li, lx, i)
            li, lx = _resized(li, lx, nl, nl + max(nl // 4, 64) + nz)
            reallocated = True
        if nu + nz > ui.size:
            nu = _compact_pool(us, ue, ui, ux, i)
            ui, ux = _resized(ui, ux, nu, nu + max(nu // 4, 64) + nz)
            reallocated = True
        ls[i] = nl
        us[i] = nu
        diag, nl, nu = _ilut_store(i, nz, w, cols, thresh, li, lx, nl, ui, ux, nu)
        ud[i] = 1.0 / diag
        le[i] = nl
        ue[i] = nu
    used[0] = nl
    used[1] = nu
    return li, lx, ui, ux, reallocated


@numba.njit(cache=True)
def _compact_pool(start, end, idx, val, skip):
    """Move the live rows of a pool to its front (in row order; row ``skip``, about to be
    rewritten, is dropped). Returns the entries in use."""
    # (patched rows sit after the rows below them, so the copy goes through scratch arrays)
    n = start.size
    live = 0
    for i in range(n):
        if i != skip:
            live += end[i] - start[i]
    tmp_i = np.empty(live, dtype=np.int64)
    tmp_v = np.empty(live)
    o = 0
    for i in range(n):
        if i == skip:
            start[i] = o
            end[i] = o
            continue
        s0 = start[i]
        start[i] = o
        for p in range(s0, end[i]):
            tmp_i[o] = idx[p]
            tmp_v[o] = val[p]
            o += 1
        end[i] = o
    idx[:live] = tmp_i
    val[:live] = tmp_v
    return live


@numba.njit(cache=True)
def ilu_solve(factor, b, out, transpose):
    """Apply an ILU factor's inverse: ``out = (L U)^{-1} b`` (or ``(L U)^{-T} b``).

    ``factor`` is an :class:`~pymc_birl.ops.backends.numba.state.IluFactor`.
    """
    ls = factor.l_start
    le = factor.l_end
    li = factor.l_cols
    lx = factor.l_vals
    us = factor.u_start
    ue = factor.u_end
    ui = factor.u_cols
    ux = factor.u_vals
    ud = factor.u_inv_diag
    n = b.size
    if not transpose:
        for i in range(n):  # L y = b
            acc = b[i]
            for p in range(_U(ls[i]), _U(le[i])):
                acc -= lx[p] * out[_U(li[p])]
            out[i] = acc
        for i in range(n - 1, -1, -1):  # U x = y
            acc = out[i]
            for p in range(_U(us[i]), _U(ue[i])):
                acc -= ux[p] * out[_U(ui[p])]
            out[i] = acc * ud[i]
    else:
        for i in range(n):
            out[i] = b[i]
        for i in range(n):  # U^T z = b (scatter along the rows of U)
            zi = out[i] * ud[i]
            out[i] = zi
            if zi != 0.0:
                for p in range(_U(us[i]), _U(ue[i])):
                    out[_U(ui[p])] -= ux[p] * zi
        for i in range(n - 1, -1, -1):  # L^T x = z
            xi = out[i]
            if xi != 0.0:
                for p in range(_U(ls[i]), _U(le[i])):
                    out[_U(li[p])] -= lx[p] * xi


# ---------------------------------------------------------------------- GMRES
@numba.njit(cache=True)
def _inf_norm(x):
    m = 0.0
    for i in range(x.size):
        a = abs(x[i])
        if a > m:
            m = a
    return m


@numba.njit(cache=True)
def _policy_products(indptr, indices, data, n_a, hard, actions, probs, transpose, x, out, out_abs):
    """``out = P_pi x`` and ``out_abs = P_pi |x|`` (or both transposed) in one pass.

    The residual's rounding floor needs ``|P| |x|``; reading ``P`` once for both products
    costs little more than one of them (a second pass costs a whole product).
    """
    out[:] = 0.0
    out_abs[:] = 0.0
    n_s = out.size
    for s in range(n_s):
        xs = x[s]
        axs = abs(xs)
        for a in range(1 if hard else n_a):
            if hard:
                r = _U(s * n_a + actions[s])
                p = 1.0
            else:
                r = _U(s * n_a + a)
                p = probs[s * n_a + a]
                if p == 0.0:
                    continue
            acc = 0.0
            aacc = 0.0
            if transpose:
                for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                    c = _U(indices[k])
                    d = p * data[k]
                    out[c] += d * xs
                    out_abs[c] += d * axs
            else:
                for k in range(_U(indptr[r]), _U(indptr[r + 1])):
                    d = data[k]
                    xc = x[_U(indices[k])]
                    acc += d * xc
                    aacc += d * abs(xc)
                out[s] += p * acc
                out_abs[s] += p * aacc


@numba.njit(cache=True)
def _residual(indptr, indices, data, n_a, hard, actions, probs, gamma, transpose, b, x, tol, r, w):
    """``r = b - M x``; returns ``(|r|_inf, rounding floor of |r|_inf)``.

    The floor is what rounding alone leaves in the residual,
    ``16 eps max_i (|b| + |x| + gamma |P| |x|)_i``: no solver gets below it, so asking for
    less would never stop (the adjoint's column sums of ``P`` can be large). It matters only
    above ``tol``: a residual within ``tol`` gets a floor of 0.
    """
    n = b.size
    _policy_products(indptr, indices, data, n_a, hard, actions, probs, transpose, x, w, r[n:])
    rmax = 0.0
    fmax = 0.0
    for i in range(n):
        ri = b[i] - (x[i] - gamma * w[i])
        r[i] = ri
        a = abs(ri)
        if a > rmax:
            rmax = a
        f = abs(b[i]) + abs(x[i]) + gamma * r[n + i]
        if f > fmax:
            fmax = f
    if rmax <= tol:
        return rmax, 0.0
    return rmax, 16.0 * _EPS * fmax


@numba.njit(cache=True)
def gmres(
    indptr,
    indices,
    data,
    n_a,
    hard,
    actions,
    probs,
    gamma,
    transpose,
    factor,
    b,
    x,
    tol,
    max_cycles,
    restart,
):
    """Right-preconditioned restarted GMRES for ``M x = b`` (or ``M^T x = b``).

    The preconditioner is ``factor``, the ILU factor (an ``IluFactor``) of an earlier
    policy's ``M``. ``x`` holds the initial guess and receives the solution. Converged
    means a sup-norm residual of at most ``max(tol, rounding floor)``; at most
    ``max_cycles`` restart cycles of ``restart`` iterations are run.

    Returns
    -------
    (iterations, converged)
    """
    n = b.size
    m = min(restart, n)
    basis = np.empty((m + 1, n))
    # the preconditioned directions M0^{-1} v_j, kept so that the update x += M0^{-1} V y
    # is a combination of them rather than one more application of the factor
    zs = np.empty((m, n))
    hess = np.zeros((m + 1, m))
    cs = np.zeros(m)
    sn = np.zeros(m)
    g = np.zeros(m + 1)
    yk = np.zeros(m)
    r = np.empty(2 * n)
    w = np.empty(n)
    total = 0
    for cycle in range(max_cycles + 1):
        rnorm, floor = _residual(
            indptr, indices, data, n_a, hard, actions, probs, gamma, transpose, b, x, tol, r, w
        )
        target = max(tol, floor)
        if rnorm <= target:
            return total, True
        if cycle == max_cycles:
            break
        beta = np.sqrt(np.dot(r[:n], r[:n]))
        for i in range(n):
            basis[0, i] = r[i] / beta
        g[:] = 0.0
        g[0] = beta
        hess[:, :] = 0.0
        k = 0
        for j in range(m):
            ilu_solve(factor, basis[j], zs[j], transpose)
            apply_m(indptr, indices, data, n_a, hard, actions, probs, gamma, transpose, zs[j], w)
            total += 1
            for i in range(j + 1):  # modified Gram-Schmidt
                h = np.dot(w, basis[i])
                hess[i, j] = h
                for t in range(n):
                    w[t] -= h * basis[i, t]
            hn = np.sqrt(np.dot(w, w))
            hess[j + 1, j] = hn
            for i in range(j):
                tmp = cs[i] * hess[i, j] + sn[i] * hess[i + 1, j]
                hess[i + 1, j] = -sn[i] * hess[i, j] + cs[i] * hess[i + 1, j]
                hess[i, j] = tmp
            d = np.hypot(hess[j, j], hess[j + 1, j])
            if d == 0.0:
                break
            cs[j] = hess[j, j] / d
            sn[j] = hess[j + 1, j] / d
            hess[j, j] = d
            hess[j + 1, j] = 0.0
            g[j + 1] = -sn[j] * g[j]
            g[j] = cs[j] * g[j]
            k = j + 1
            # The 2-norm estimate bounds the sup-norm. It keeps falling past the rounding
            # floor of the true residual, so this stop is always reached; the true residual
            # (checked against max(tol, floor) at the next cycle) then decides.
            est = abs(g[j + 1])
            if est <= target or hn == 0.0:
                break
            for t in range(n):
                basis[j + 1, t] = w[t] / hn
        # back substitution for the Krylov coefficients, then x += M0^{-1} V y = Z y
        for i in range(k - 1, -1, -1):
            acc = g[i]
            for t in range(i + 1, k):
                acc -= hess[i, t] * yk[t]
            yk[i] = acc / hess[i, i]
        for i in range(k):
            c = yk[i]
            for t in range(n):
                x[t] += c * zs[i, t]
    return total, False


# ---------------------------------------------------------------------- Bellman pieces
@numba.njit(cache=True)
def soft_values_and_policy(q, n_s, n_a, beta, v_out, p_out):
    """Soft values ``v_out[s] = (1 / beta) logsumexp(beta q[s, :])`` and the Boltzmann
    policy ``p_out[s, :] = softmax(beta q[s, :])`` (``q``, ``p_out`` flat, row-major), from
    one pass of exponentials."""
    for s in range(n_s):
        mx = q[s * n_a]
        for a in range(1, n_a):
            if q[s * n_a + a] > mx:
                mx = q[s * n_a + a]
        tot = 0.0
        for a in range(n_a):
            e = np.exp(beta * (q[s * n_a + a] - mx))
            p_out[s * n_a + a] = e
            tot += e
        v_out[s] = mx + np.log(tot) / beta
        for a in range(n_a):
            p_out[s * n_a + a] /= tot


@numba.njit(cache=True)
def argmax_rows(q, n_s, n_a, out):
    for s in range(n_s):
        best = 0
        mx = q[s * n_a]
        for a in range(1, n_a):
            if q[s * n_a + a] > mx:
                mx = q[s * n_a + a]
                best = a
        out[s] = best


@numba.njit(cache=True)
def one_hot(actions, n_a, out):
    out[:] = 0.0
    for s in range(actions.size):
        out[s * n_a + actions[s]] = 1.0


@numba.njit(cache=True, inline="always")
def dense_to_csr(t, keep, n_s, n_a):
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
