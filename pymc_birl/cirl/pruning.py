"""Pruning sets of alpha vectors to their upper envelope over the belief simplex.

A vector ``w`` of a set ``Gamma`` is needed if some belief ``b`` makes it strictly better than
every other vector: ``max_b min_{u != w} b . (w - u) > 0``. :func:`prune_vectors` keeps exactly
those (up to a tolerance) with Lark's filter: a cheap pointwise-dominance pass, then one small
linear program per remaining candidate (scipy's HiGHS), each LP against the vectors already
proven necessary and, when it finds a witness belief, adding the best candidate there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linprog

__all__ = ["prune_vectors", "pointwise_dominance_filter", "upper_envelope"]

_LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def upper_envelope(vectors: ArrayLike, beliefs: ArrayLike) -> np.ndarray:
    """``max_alpha b @ alpha`` for each belief ``b`` (rows of ``beliefs``).

    Parameters
    ----------
    vectors : array_like, shape (n, d)
        Alpha vectors.
    beliefs : array_like, shape (m, d) or (d,)
        Beliefs.

    Returns
    -------
    ndarray, shape (m,)
        The value of the best vector at each belief.
    """
    v = np.asarray(vectors, dtype=float)
    b = np.atleast_2d(np.asarray(beliefs, dtype=float))
    return (b @ v.T).max(axis=1)


def pointwise_dominance_filter(vectors: ArrayLike, *, tol: float = 1e-10) -> np.ndarray:
    """Indices of the vectors not weakly dominated, entry by entry, by another one.

    Of (near-)duplicates the first is kept. ``tol`` is relative to ``max(1, max |v|)``.

    Parameters
    ----------
    vectors : array_like, shape (n, d)
        Alpha vectors.
    tol : float
        Relative slack of the comparisons.

    Returns
    -------
    ndarray of int
        Sorted indices of the vectors kept.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import pointwise_dominance_filter
    >>> pointwise_dominance_filter(np.array([[1.0, 0.0], [0.5, -1.0], [0.0, 1.0]])).tolist()
    [0, 2]
    """
    v = np.asarray(vectors, dtype=float)
    if v.ndim != 2:
        raise ValueError(f"vectors must have shape (n, d), got {v.shape}")
    n = v.shape[0]
    if n <= 1:
        return np.arange(n)
    atol = tol * max(1.0, float(np.abs(v).max()))
    # A dominator has a sum at least as large, so scanning by decreasing sum only needs to
    # compare each vector with those already kept. Stable sort keeps the first duplicate.
    order = np.argsort(-v.sum(axis=1), kind="stable")
    kept: list[int] = []
    kept_arr = np.empty((0, v.shape[1]))
    for i in order:
        if kept and np.any(np.all(v[i] <= kept_arr + atol, axis=1)):
            continue
        kept.append(int(i))
        kept_arr = v[kept]
    return np.sort(np.asarray(kept, dtype=np.int64))


_PROBE_CACHE: dict[int, np.ndarray] = {}


def _probes(d: int) -> np.ndarray:
    if d not in _PROBE_CACHE:
        rng = np.random.default_rng(12345)  # a fixed design, not a source of randomness
        _PROBE_CACHE[d] = np.vstack(
            [np.eye(d), np.full((1, d), 1.0 / d), rng.dirichlet(np.ones(d), size=64 * d)]
        )
    return _PROBE_CACHE[d]


def _witness(w: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, float]:
    """max_b min_u b.(w - u) over the simplex: the best belief and its advantage."""
    d = w.size
    diff = w[None, :] - others  # (m, d)
    # variables x = (b_1..b_d, delta); minimise -delta
    c = np.zeros(d + 1)
    c[-1] = -1.0
    a_ub = np.hstack([-diff, np.ones((diff.shape[0], 1))])
    b_ub = np.zeros(diff.shape[0])
    a_eq = np.zeros((1, d + 1))
    a_eq[0, :d] = 1.0
    bounds = [(0.0, 1.0)] * d + [(None, None)]
    res = linprog(
        c,
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=a_eq,
        b_eq=[1.0],
        bounds=bounds,
        method="highs",
        options=_LP_OPTIONS,
    )
    if res.status != 0 or res.x is None:  # pragma: no cover - tiny LPs are always solvable
        raise RuntimeError(f"pruning LP failed: {res.message}")
    b = np.clip(res.x[:d], 0.0, None)
    b /= b.sum()
    # Recompute the advantage at the witness rather than trusting the LP's objective.
    return b, float((diff @ b).min())


def _hull_2d(v: np.ndarray, atol: float) -> np.ndarray:
    """Envelope of 2-D vectors with no pointwise dominance: the upper-right convex hull.

    Sorted by the first entry (descending) the points form a staircase; the value at the
    belief ``(1 - x, x)`` is a linear functional with a direction in the positive quadrant,
    so the needed vectors are the hull vertices that bulge out by more than ``atol``.
    """
    order = np.argsort(-v[:, 0], kind="stable")
    hull: list[int] = []
    for i in order:
        while len(hull) >= 2:
            o, a = v[hull[-2]], v[hull[-1]]
            ob = v[i] - o
            cross = (a[0] - o[0]) * ob[1] - (a[1] - o[1]) * ob[0]
            if cross > atol * float(np.hypot(ob[0], ob[1])):
                break
            hull.pop()
        hull.append(int(i))
    return np.asarray(hull, dtype=np.int64)


def prune_vectors(vectors: ArrayLike, *, tol: float = 1e-10) -> np.ndarray:
    """Indices of a minimal subset of ``vectors`` with the same upper envelope.

    Parameters
    ----------
    vectors : array_like, shape (n, d)
        Alpha vectors over ``d`` hidden states (or ``d`` reward parameters).
    tol : float
        A vector is dropped when no belief makes it better than the kept ones by more than
        ``tol * max(1, max |v|)``; the envelope changes by at most that much.

    Returns
    -------
    ndarray of int
        Sorted indices of the kept vectors (never empty for non-empty input).

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.cirl import prune_vectors
    >>> V = np.array([[1.0, 0.0], [0.0, 1.0], [0.4, 0.4], [0.6, 0.6]])
    >>> prune_vectors(V).tolist()   # [0.4, 0.4] is dominated pointwise, [0.6, 0.6] is not
    [0, 1, 3]
    """
    v = np.asarray(vectors, dtype=float)
    if v.ndim != 2:
        raise ValueError(f"vectors must have shape (n, d), got {v.shape}")
    n, d = v.shape
    if n <= 1:
        return np.arange(n)
    cand = pointwise_dominance_filter(v, tol=tol)
    if cand.size <= 1 or d == 1:
        if d == 1:
            return np.array([int(cand[np.argmax(v[cand, 0])])])
        return cand
    atol = tol * max(1.0, float(np.abs(v).max()))
    if d == 2:
        return np.sort(cand[_hull_2d(v[cand], atol)])
    vc = v[cand]
    # Seed with the winners at the corners, the centre and a fixed set of random beliefs
    # (each winner is needed); only the rest need a linear program.
    winners = np.unique(np.argmax(_probes(d) @ vc.T, axis=1))
    kept = [int(i) for i in winners]
    remaining = [i for i in range(vc.shape[0]) if i not in set(kept)]
    while remaining:
        w = remaining[-1]
        b, adv = _witness(vc[w], vc[kept])
        if adv <= atol:
            remaining.pop()
            continue
        vals = vc[remaining] @ b
        j = remaining[int(np.argmax(vals))]
        kept.append(j)
        remaining.remove(j)
    return np.sort(cand[np.asarray(kept, dtype=np.int64)])
