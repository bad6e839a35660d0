"""The tabular MDP container shared by every part of pymc_birl."""

from __future__ import annotations

import hashlib
import operator
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

__all__ = ["TabularMDP", "read_only_copy"]

# The float64 tolerance of a row sum; lower precisions get a few hundred of their own eps per
# successor (see _sum_tolerance).
_ROW_SUM_TOL = 1e-8
_EPS_PER_TERM = 256


def _sum_tolerance(dtype: np.dtype, n_terms: ArrayLike) -> np.ndarray:
    """How far from 1 a sum of ``n_terms`` probabilities held in ``dtype`` may be.

    ``max(1e-8, 256 * eps(dtype) * n_terms)``: each term carries rounding of its dtype (a
    float32 Dirichlet draw or softmax is a distribution only to ~1e-7 per entry), and the
    bound grows with the number of terms summed. Integer and boolean input count as float64.
    """
    eps = float(np.finfo(dtype).eps) if dtype.kind == "f" else float(np.finfo(float).eps)
    n = np.maximum(np.asarray(n_terms, dtype=float), 1.0)
    return np.maximum(_ROW_SUM_TOL, _EPS_PER_TERM * eps * n)


def _probability_dtype(dtype: np.dtype, name: str) -> None:
    """Refuse dtypes that cannot hold probabilities: complex, non-numeric, half precision."""
    if dtype.kind == "c":
        raise TypeError(f"{name} must hold real probabilities, got complex dtype {dtype}")
    if dtype.kind == "f" and np.finfo(dtype).eps > 1e-4:
        raise TypeError(
            f"{name} has dtype {dtype}, too coarse for probabilities (256 eps per entry would "
            "accept rows far from a distribution); pass float32 or float64"
        )


def read_only_copy(array: ArrayLike) -> np.ndarray:
    """A copy of ``array`` that cannot be written to (immutable MDP and game attributes).

    Parameters
    ----------
    array : array_like
        The values to copy.

    Returns
    -------
    ndarray
        A new array with the ``writeable`` flag off.
    """
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


class TabularMDP:
    """A finite MDP without a reward: states, actions, transitions and a discount.

    Parameters
    ----------
    transition_matrix : array_like or scipy.sparse matrix
        Either a dense array of shape ``(S, A, S)`` with ``T[s, a, s'] = P(s' | s, a)``, or a
        scipy.sparse matrix of shape ``(S * A, S)`` whose row ``s * A + a`` is ``T(s, a, .)``,
        with ``S, A >= 1``. Sparse input stays sparse in every planner and in the Op.
        Entries must be real (complex is refused), finite and non-negative, and each row must
        sum to one within ``max(1e-8, 256 * eps * n)``, where ``eps`` is the machine epsilon
        of the input's dtype (float64 for integers and booleans) and ``n`` the row's number
        of nonzero successors: 1e-8 for float64, about ``3e-5 * n`` for float32. Input of a
        lower precision than float64 is stored in float64 with its rows renormalised; float16
        is refused (its rounding is too coarse to tell a distribution).
    discount : float
        The discount factor gamma, a real number in ``[0, 1)``.
    initial_state_dist : array_like of shape (S,), optional
        Start-state distribution (the same dtype rules and sum tolerance as a row of
        ``transition_matrix``). Defaults to uniform over the non-terminal states.
    feature_matrix : array_like of shape (S, F) or (S, A, F), optional
        Reward features, for rewards that are linear in a weight vector; real, finite,
        ``F >= 1``.
    terminal_states : array_like of int, optional
        Absorbing states. Their rows of ``transition_matrix`` are replaced by self-loops, and
        an episode ends there: a terminal state pays its own reward ``R(s, a)`` once and nothing
        after it, so ``Q(s, a) = R(s, a)`` and ``V(s) = max_a R(s, a)`` (hard operator).
        States that are merely absorbing in ``transition_matrix`` keep collecting reward
        (``V = R / (1 - gamma)``); declare them terminal to stop that.
    state_labels, action_labels : sequence, optional
        Labels used as ArviZ coordinates, for example ``(row, col)`` tuples for a gridworld.

    Raises
    ------
    ValueError
        If a shape, a value or a row sum is out of range (the message names the argument and
        the first offending row or entry).
    TypeError
        If an argument has the wrong kind: complex, float16 or non-numeric arrays, a
        discount that is a string or a bool, non-integer terminal states, unhashable labels.

    Notes
    -----
    Instances are immutable and hashable by content, so that two different MDPs are never
    confused (the q_star Op keeps its MDP among its ``__props__``).

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import TabularMDP
    >>> T = np.zeros((2, 2, 2))
    >>> T[:, 0, 0] = 1.0  # action 0 goes to state 0
    >>> T[:, 1, 1] = 1.0  # action 1 goes to state 1
    >>> mdp = TabularMDP(T, 0.9, action_labels=["left", "right"])
    >>> mdp.n_states, mdp.n_actions
    (2, 2)
    >>> mdp.coords()["action"]
    ['left', 'right']
    """

    def __init__(
        self,
        transition_matrix: ArrayLike | sp.spmatrix | sp.sparray,
        discount: float,
        *,
        initial_state_dist: ArrayLike | None = None,
        feature_matrix: ArrayLike | None = None,
        terminal_states: ArrayLike | None = None,
        state_labels: Sequence[Hashable] | None = None,
        action_labels: Sequence[Hashable] | None = None,
    ) -> None:
        t2d, n_states, n_actions, is_sparse = _check_transitions(transition_matrix)
        self._n_states = n_states
        self._n_actions = n_actions
        self._is_sparse = is_sparse

        discount = _check_real(discount, "discount")
        if not (0.0 <= discount < 1.0):
            raise ValueError(f"discount must lie in [0, 1), got {discount}")
        self._discount = discount

        terminal = np.zeros(n_states, dtype=bool)
        if terminal_states is not None:
            idx = np.asarray(terminal_states).ravel()
            if idx.size and (not np.issubdtype(idx.dtype, np.integer)):
                raise TypeError(
                    f"terminal_states must be integer state indices, got dtype {idx.dtype}"
                )
            bad = idx[(idx < 0) | (idx >= n_states)]
            if bad.size:
                raise ValueError(
                    f"terminal_states contains index {int(bad[0])}, outside [0, {n_states})"
                )
            terminal[idx.astype(int)] = True
        if terminal.any():
            t2d = _make_self_loops(t2d, terminal, n_actions, is_sparse)
        self._terminal = read_only_copy(terminal)

        if is_sparse:
            t2d = sp.csr_matrix(t2d, dtype=float)
            t2d.sort_indices()
            t2d.data.setflags(write=False)
            self._t2d = t2d
        else:
            self._t2d = read_only_copy(t2d)

        # Continuation dynamics: terminal rows are zero, so every Bellman operator can use
        # Q = R + gamma * T_cont V without special cases.
        if terminal.any():
            keep = np.repeat(~terminal, n_actions).astype(float)
            if is_sparse:
                cont = sp.diags(keep) @ self._t2d
                cont = sp.csr_matrix(cont)
                cont.eliminate_zeros()
                cont.sort_indices()
                self._t_cont = cont
            else:
                self._t_cont = read_only_copy(self._t2d * keep[:, None])
        else:
            self._t_cont = self._t2d

        self._initial = _check_initial(initial_state_dist, n_states, terminal)
        self._features = _check_features(feature_matrix, n_states, n_actions)
        self._state_labels = _check_labels(state_labels, n_states, "state_labels")
        self._action_labels = _check_labels(action_labels, n_actions, "action_labels")
        self._digest: str | None = None

    # ------------------------------------------------------------------ basic properties
    @property
    def n_states(self) -> int:
        """Number of states ``S``."""
        return self._n_states

    @property
    def n_actions(self) -> int:
        """Number of actions ``A``."""
        return self._n_actions

    @property
    def discount(self) -> float:
        """The discount factor gamma."""
        return self._discount

    @property
    def is_sparse(self) -> bool:
        """Whether the transitions are held as a scipy.sparse matrix."""
        return self._is_sparse

    @property
    def transition_matrix(self) -> np.ndarray | sp.csr_matrix:
        """Transitions in the form given: dense ``(S, A, S)`` or sparse CSR ``(S * A, S)``.

        Rows of terminal states are self-loops.
        """
        if self._is_sparse:
            return self._t2d
        return self._t2d.reshape(self._n_states, self._n_actions, self._n_states)

    @property
    def transition_matrix_2d(self) -> np.ndarray | sp.csr_matrix:
        """Transitions as a ``(S * A, S)`` matrix (dense or CSR), row ``s * A + a``."""
        return self._t2d

    @property
    def continuation_matrix(self) -> np.ndarray | sp.csr_matrix:
        """``(S * A, S)`` transitions with the rows of terminal states set to zero.

        Every Bellman operator in pymc_birl is ``Q = R + gamma * continuation_matrix @ V``.
        """
        return self._t_cont

    @property
    def terminal_mask(self) -> np.ndarray:
        """Boolean array of shape ``(S,)``, true at terminal states."""
        return self._terminal

    @property
    def terminal_states(self) -> np.ndarray:
        """Indices of the terminal states."""
        return np.flatnonzero(self._terminal)

    @property
    def initial_state_dist(self) -> np.ndarray:
        """Start-state distribution of shape ``(S,)``."""
        return self._initial

    @property
    def feature_matrix(self) -> np.ndarray | None:
        """Reward features of shape ``(S, F)`` or ``(S, A, F)``, or None."""
        return self._features

    @property
    def n_features(self) -> int | None:
        """Number of reward features ``F``, or None without features."""
        return None if self._features is None else self._features.shape[-1]

    @property
    def state_labels(self) -> list[Any]:
        """State labels (integers when none were given)."""
        return (
            list(self._state_labels)
            if self._state_labels is not None
            else list(range(self._n_states))
        )

    @property
    def action_labels(self) -> list[Any]:
        """Action labels (integers when none were given)."""
        return (
            list(self._action_labels)
            if self._action_labels is not None
            else list(range(self._n_actions))
        )

    @property
    def n_transitions(self) -> int:
        """Number of stored (nonzero for sparse) transition entries."""
        if self._is_sparse:
            return int(self._t2d.nnz)
        return int(self._t2d.size)

    def coords(self) -> dict[str, list[Any]]:
        """ArviZ/PyMC coordinates for the dims ``state`` and ``action`` (and ``feature``).

        Tuple labels (such as gridworld ``(row, col)``) are turned into strings such as
        ``"(0, 1)"``, because netcdf cannot store tuples as coordinate values.

        Returns
        -------
        dict of str to list
            ``{"state": [...], "action": [...]}``, plus ``"feature": [0, ..., F - 1]`` when the
            MDP has features.
        """
        coords = {
            "state": [_coord_value(v) for v in self.state_labels],
            "action": [_coord_value(v) for v in self.action_labels],
        }
        if self._features is not None:
            coords["feature"] = list(range(self._features.shape[-1]))
        return coords

    # ------------------------------------------------------------------ numerics
    def expected_next(self, values: ArrayLike) -> np.ndarray:
        """``sum_s' T_cont(s, a, s') values[s']`` as an ``(S, A)`` array.

        Parameters
        ----------
        values : array_like, shape (S,)
            A value per state.

        Returns
        -------
        ndarray, shape (S, A)
            The expected value of the next state (zero at terminal states).
        """
        v = np.asarray(values)
        if v.shape != (self._n_states,):
            raise ValueError(f"values must have shape ({self._n_states},), got {v.shape}")
        return np.asarray(self._t_cont @ v).reshape(self._n_states, self._n_actions)

    def policy_transitions(
        self, policy: ArrayLike, *, continuation: bool = True
    ) -> np.ndarray | sp.csr_matrix:
        """The state-to-state matrix ``P_pi[s, s'] = sum_a pi(a | s) T(s, a, s')``.

        Parameters
        ----------
        policy : array_like
            Either ``(S,)`` integer actions (deterministic) or ``(S, A)`` probabilities.
        continuation : bool
            If true (default), terminal rows are zero (the episode ends there), which is the
            matrix of every Bellman equation; if false, terminal rows are self-loops.

        Returns
        -------
        ndarray or scipy.sparse.csr_matrix, shape (S, S)
            ``P_pi``, sparse when the MDP is.
        """
        t2d = self._t_cont if _check_bool(continuation, "continuation") else self._t2d
        n_s, n_a = self._n_states, self._n_actions
        policy = np.asarray(policy)
        if policy.ndim == 1:
            if policy.shape != (n_s,):
                raise ValueError(
                    f"policy: a deterministic policy must be ({n_s},) actions, got shape "
                    f"{policy.shape}"
                )
            if policy.dtype.kind not in "iu":
                raise TypeError(f"policy: actions must be integers, got dtype {policy.dtype}")
            if policy.min() < 0 or policy.max() >= n_a:
                raise ValueError(f"policy: actions must lie in [0, {n_a})")
            rows = np.arange(n_s) * n_a + policy.astype(np.int64)
            return t2d[rows]
        if policy.shape != (n_s, n_a):
            raise ValueError(
                f"policy must have shape ({n_s},) integer actions or ({n_s}, {n_a}) "
                f"probabilities; got {policy.shape}"
            )
        weights = sp.csr_matrix(
            (policy.ravel(), np.arange(n_s * n_a), np.arange(0, n_s * n_a + 1, n_a)),
            shape=(n_s, n_s * n_a),
        )
        if self._is_sparse:
            return sp.csr_matrix(weights @ t2d)
        return np.einsum("sa,sat->st", policy, t2d.reshape(n_s, n_a, n_s))

    # ------------------------------------------------------------------ identity
    @property
    def digest(self) -> str:
        """A content hash: equal for MDPs with equal data."""
        if self._digest is None:
            h = hashlib.sha256()
            h.update(repr((self._n_states, self._n_actions, self._discount)).encode())
            if self._is_sparse:
                for part in (self._t2d.indptr, self._t2d.indices, self._t2d.data):
                    h.update(np.ascontiguousarray(part).tobytes())
            else:
                h.update(np.ascontiguousarray(self._t2d).tobytes())
            for part in (self._terminal, self._initial):
                h.update(np.ascontiguousarray(part).tobytes())
            if self._features is not None:
                h.update(repr(self._features.shape).encode())
                h.update(np.ascontiguousarray(self._features).tobytes())
            h.update(repr((self._state_labels, self._action_labels)).encode())
            self._digest = h.hexdigest()
        return self._digest

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TabularMDP):
            return NotImplemented
        return self is other or self.digest == other.digest

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_") and not hasattr(self, "_digest"):
            object.__setattr__(self, name, value)
        elif name == "_digest":
            object.__setattr__(self, name, value)
        else:
            raise AttributeError("TabularMDP is immutable")

    def __repr__(self) -> str:
        kind = "sparse" if self._is_sparse else "dense"
        extra = f", terminal={len(self.terminal_states)}" if self._terminal.any() else ""
        feats = f", features={self.n_features}" if self._features is not None else ""
        return (
            f"TabularMDP(n_states={self._n_states}, n_actions={self._n_actions}, "
            f"discount={self._discount}, {kind}{extra}{feats})"
        )

    def __reduce__(self) -> tuple[Callable[[dict[str, Any]], TabularMDP], tuple[dict[str, Any]]]:
        return (_rebuild, (self.to_dict(),))

    def to_dict(self) -> dict[str, Any]:
        """Plain arrays and lists that :meth:`from_dict` turns back into the same MDP.

        Returns
        -------
        dict of str
            Sizes, discount, start distribution, terminal states, labels, features and the
            transitions (dense, or as COO rows, columns and data when sparse).
        """
        out: dict[str, Any] = {
            "n_states": self._n_states,
            "n_actions": self._n_actions,
            "discount": self._discount,
            "sparse": self._is_sparse,
            "initial_state_dist": np.array(self._initial),
            "terminal_states": self.terminal_states,
            "state_labels": None if self._state_labels is None else list(self._state_labels),
            "action_labels": None if self._action_labels is None else list(self._action_labels),
            "feature_matrix": None if self._features is None else np.array(self._features),
        }
        if self._is_sparse:
            coo = self._t2d.tocoo()
            out["transition_rows"] = coo.row.astype(np.int64)
            out["transition_cols"] = coo.col.astype(np.int64)
            out["transition_data"] = coo.data.copy()
        else:
            out["transition_matrix"] = np.array(self.transition_matrix)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TabularMDP:
        """Rebuild an MDP written by :meth:`to_dict`.

        Parameters
        ----------
        data : dict of str
            The output of :meth:`to_dict` (or the same keys read back from a file).

        Returns
        -------
        TabularMDP
            An MDP equal to the one that wrote ``data``.
        """
        n_s, n_a = int(data["n_states"]), int(data["n_actions"])
        if data["sparse"]:
            t = sp.csr_matrix(
                (data["transition_data"], (data["transition_rows"], data["transition_cols"])),
                shape=(n_s * n_a, n_s),
            )
        else:
            t = np.asarray(data["transition_matrix"])
        labels_s = data.get("state_labels")
        labels_a = data.get("action_labels")
        return cls(
            t,
            float(data["discount"]),
            initial_state_dist=data.get("initial_state_dist"),
            feature_matrix=data.get("feature_matrix"),
            terminal_states=data.get("terminal_states"),
            state_labels=[tuple(v) if isinstance(v, list) else v for v in labels_s]
            if labels_s is not None
            else None,
            action_labels=labels_a,
        )


def _rebuild(data: dict[str, Any]) -> TabularMDP:
    return TabularMDP.from_dict(data)


def _coord_value(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return str(tuple(value))
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---------------------------------------------------------------------- argument checks
# Shared by every module of the mdp layer (planning, demonstrations, envs): an option of the
# wrong kind fails at once with its name, instead of being truncated (``int(2.7)``), read as
# true (``bool("no")``) or ignored (an unknown ``bellman``).
def _check_int(value: Any, name: str, *, minimum: int | None = None) -> int:
    """``value`` as an int: Python and numpy integers only (not bool, float or str)."""
    if isinstance(value, bool | np.bool_) or (
        isinstance(value, np.ndarray) and (value.ndim != 0 or value.dtype.kind not in "iu")
    ):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    try:
        out = operator.index(value)
    except TypeError:
        raise TypeError(
            f"{name} must be an integer, got {value!r} of type {type(value).__name__}"
        ) from None
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {out}")
    return out


def _check_real(value: Any, name: str) -> float:
    """``value`` as a float: a real number (not bool, str, complex or an array of size > 1)."""
    if (
        isinstance(value, bool | np.bool_ | str | bytes)
        or np.iscomplexobj(value)
        or (isinstance(value, np.ndarray) and (value.ndim != 0 or value.dtype.kind not in "iuf"))
    ):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be a real number, got {value!r} of type {type(value).__name__}"
        ) from None


def _check_positive(value: Any, name: str) -> float:
    """A positive finite float (tolerances)."""
    out = _check_real(value, name)
    if not (out > 0 and np.isfinite(out)):
        raise ValueError(f"{name} must be a positive finite number, got {out}")
    return out


def _check_bool(value: Any, name: str) -> bool:
    """``True`` or ``False`` (also numpy's), never a truthy string or number."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _check_choice(value: Any, name: str, allowed: Sequence[str]) -> str:
    """One of the strings ``allowed``."""
    choices = " or ".join(repr(a) for a in allowed)
    if not isinstance(value, str):
        raise TypeError(f"{name} must be {choices}, got {value!r}")
    if value not in allowed:
        raise ValueError(f"{name} must be {choices}, got {value!r}")
    return value


def _real_array(values: Any, name: str) -> np.ndarray:
    """``values`` as a float array; complex, string and other non-numeric input is refused."""
    arr = np.asarray(values)
    # strings are refused even when they spell numbers ("0.5"): a table read as text is a
    # bug to report, not to convert; an object array of numbers is converted
    if np.iscomplexobj(arr) or arr.dtype.kind in "USVMm":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(float)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}") from None
    return np.asarray(arr, dtype=float)


def _make_rng(rng: Any) -> np.random.Generator:
    """``np.random.default_rng(rng)``, with the argument named when it is not a seed."""
    if isinstance(rng, bool | np.bool_ | float | str):
        raise TypeError(f"rng must be a numpy Generator, an int seed or None, got {rng!r}")
    try:
        return np.random.default_rng(rng)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"rng must be a numpy Generator, an int seed or None, got {rng!r} ({err})"
        ) from None


def _check_mdp(mdp: Any) -> None:
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")


# ---------------------------------------------------------------------- validation helpers
def _check_transitions(t: Any) -> tuple[Any, int, int, bool]:
    if sp.issparse(t):
        in_dtype = np.dtype(t.dtype)
        _probability_dtype(in_dtype, "transition_matrix")
        if in_dtype.kind not in "biuf":
            raise TypeError(f"transition_matrix must hold real numbers, got dtype {in_dtype}")
        t = sp.csr_matrix(t, dtype=float)
        n_rows, n_states = t.shape
        if n_states == 0 or n_rows == 0 or n_rows % n_states != 0:
            raise ValueError(
                "transition_matrix: a sparse transition matrix must have shape (S * A, S) "
                f"with S, A >= 1; got {t.shape}"
            )
        n_actions = n_rows // n_states
        data = t.data
        if not np.all(np.isfinite(data)):
            bad = np.flatnonzero(~np.isfinite(data))[0]
            row = int(np.searchsorted(t.indptr, bad, side="right") - 1)
            raise ValueError(
                f"transition_matrix has a non-finite entry at (s={row // n_actions}, "
                f"a={row % n_actions}, s'={int(t.indices[bad])})"
            )
        if np.any(data < 0):
            bad = np.flatnonzero(data < 0)[0]
            row = int(np.searchsorted(t.indptr, bad, side="right") - 1)
            raise ValueError(
                f"transition_matrix has a negative entry {data[bad]:.3g} at "
                f"(s={row // n_actions}, a={row % n_actions}, s'={int(t.indices[bad])})"
            )
        sums = np.asarray(t.sum(axis=1)).ravel()
        n_successors = np.diff(t.indptr)
        is_sparse = True
    else:
        try:
            raw = np.asarray(t)
            in_dtype = raw.dtype
            _probability_dtype(in_dtype, "transition_matrix")
            if in_dtype.kind not in "biufO":
                raise TypeError
            t = np.array(raw, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(
                "transition_matrix must be a numeric array of shape (S, A, S) or a "
                "scipy.sparse matrix of shape (S * A, S)"
            ) from None
        if t.ndim != 3 or t.shape[0] != t.shape[2] or t.shape[0] == 0 or t.shape[1] == 0:
            raise ValueError(
                f"transition_matrix must have shape (S, A, S) (or be sparse (S * A, S)); "
                f"got shape {t.shape}"
            )
        n_states, n_actions = t.shape[0], t.shape[1]
        if not np.all(np.isfinite(t)):
            s, a, s2 = np.argwhere(~np.isfinite(t))[0]
            raise ValueError(f"transition_matrix has a non-finite entry at (s={s}, a={a}, s'={s2})")
        if np.any(t < 0):
            s, a, s2 = np.argwhere(t < 0)[0]
            raise ValueError(
                f"transition_matrix has a negative entry {t[s, a, s2]:.3g} at "
                f"(s={s}, a={a}, s'={s2})"
            )
        sums = t.sum(axis=2).ravel()
        t = t.reshape(n_states * n_actions, n_states)
        n_successors = np.count_nonzero(t, axis=1)
        is_sparse = False
    tol = _sum_tolerance(in_dtype, n_successors)
    off = np.abs(sums - 1.0) > tol
    if off.any():
        row = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"transition_matrix row (s={row // n_actions}, a={row % n_actions}) sums to "
            f"{sums[row]:.12g}, not 1 (tolerance {tol[row]:.3g} for {in_dtype}); "
            f"{int(off.sum())} row(s) are off"
        )
    if in_dtype.kind == "f" and np.finfo(in_dtype).eps > np.finfo(float).eps:
        # A lower precision is a distribution only up to its rounding: renormalise in float64
        # so that every planner sees stochastic rows.
        if is_sparse:
            t = sp.csr_matrix(sp.diags(1.0 / sums) @ t)
        else:
            t = t / sums[:, None]
    return t, n_states, n_actions, is_sparse


def _make_self_loops(
    t2d: np.ndarray | sp.spmatrix, terminal: np.ndarray, n_actions: int, is_sparse: bool
) -> np.ndarray | sp.spmatrix:
    n_states = terminal.size
    rows = np.flatnonzero(np.repeat(terminal, n_actions))
    states = rows // n_actions
    if is_sparse:
        t2d = sp.lil_matrix(t2d)
        for r, s in zip(rows, states, strict=True):
            t2d.rows[r] = [int(s)]
            t2d.data[r] = [1.0]
        return sp.csr_matrix(t2d)
    t2d = np.array(t2d, copy=True)
    t2d[rows] = 0.0
    t2d[rows, states] = 1.0
    assert t2d.shape[1] == n_states
    return t2d


def _check_initial(dist: Any, n_states: int, terminal: np.ndarray) -> np.ndarray:
    if dist is None:
        live = ~terminal if not terminal.all() else np.ones(n_states, dtype=bool)
        dist = live / live.sum()
        return read_only_copy(dist.astype(float))
    raw = np.asarray(dist)
    _probability_dtype(raw.dtype, "initial_state_dist")
    dist = _real_array(raw, "initial_state_dist")
    if dist.shape != (n_states,):
        raise ValueError(f"initial_state_dist must have shape ({n_states},), got {dist.shape}")
    if not np.all(np.isfinite(dist)) or np.any(dist < 0):
        bad = int(np.flatnonzero(~np.isfinite(dist) | (dist < 0))[0])
        raise ValueError(
            f"initial_state_dist must be finite and non-negative; entry {bad} is {dist[bad]}"
        )
    total = dist.sum()
    tol = float(_sum_tolerance(raw.dtype, np.count_nonzero(dist)))
    if abs(total - 1.0) > tol:
        raise ValueError(
            f"initial_state_dist must sum to 1 (tolerance {tol:.3g}), it sums to {total:.12g}"
        )
    if raw.dtype.kind == "f" and np.finfo(raw.dtype).eps > np.finfo(float).eps:
        dist = dist / total
    return read_only_copy(dist)


def _check_features(features: Any, n_states: int, n_actions: int) -> np.ndarray | None:
    if features is None:
        return None
    features = _real_array(features, "feature_matrix")
    ok = (features.ndim == 2 and features.shape[0] == n_states) or (
        features.ndim == 3 and features.shape[:2] == (n_states, n_actions)
    )
    if ok and features.shape[-1] == 0:
        raise ValueError(
            f"feature_matrix has no features (shape {features.shape}); pass None for an MDP "
            "without features"
        )
    if not ok:
        raise ValueError(
            f"feature_matrix must have shape (S, F) = ({n_states}, F) or "
            f"(S, A, F) = ({n_states}, {n_actions}, F); got {features.shape}"
        )
    if not np.all(np.isfinite(features)):
        raise ValueError("feature_matrix contains non-finite values")
    return read_only_copy(features)


def _check_labels(labels: Any, n: int, name: str) -> tuple[Any, ...] | None:
    if labels is None:
        return None
    if isinstance(labels, str | bytes):
        raise TypeError(f"{name} must be a sequence of labels, not a string: {labels!r}")
    labels = tuple(tuple(v) if isinstance(v, list) else v for v in labels)
    if len(labels) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(labels)}")
    try:
        distinct = len(set(labels))
    except TypeError:
        raise TypeError(f"{name} must be hashable (strings, numbers, tuples)") from None
    if distinct != n:
        raise ValueError(f"{name} must be unique")
    return labels
