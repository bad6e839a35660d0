"""Preferences over trajectories: pairwise comparisons (with ties) and rankings.

The evidence of Bayesian REX (Brown, Coleman, Srinivasan & Niekum, ICML 2020) and of RLHF's
reward models: a person says which of two trajectories is better, or ranks several. The
likelihoods over these data are in :mod:`pymc_birl.model.preferences`; this module holds the
data and the discounted visitation counts that make a trajectory's return linear in the
reward, ``G_i = counts[i] . reward``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.mdp.demonstrations import Demonstrations, _int_array
from pymc_birl.mdp.tabular import TabularMDP, _check_choice, _check_mdp, _check_real

__all__ = ["Preferences", "FIRST", "SECOND", "TIE"]

#: Label of a comparison ``(i, j)`` in which trajectory ``i`` is preferred.
FIRST = 0
#: Label of a comparison ``(i, j)`` in which trajectory ``j`` is preferred.
SECOND = 1
#: Label of a comparison ``(i, j)`` judged a tie.
TIE = 2

_REWARD_KINDS = ("state", "state_action", "feature")
_LABEL_NAMES = {"first": FIRST, "second": SECOND, "tie": TIE}


def _labels(labels: Any, n: int) -> np.ndarray:
    if labels is None:
        return np.full(n, FIRST, dtype=np.int64)
    raw = np.asarray(labels)
    if raw.dtype.kind in "US":
        bad = [str(v) for v in raw.reshape(-1) if str(v) not in _LABEL_NAMES]
        if bad:
            raise ValueError(
                f"labels must be 'first', 'second' or 'tie' (or {FIRST}, {SECOND}, {TIE}), "
                f"got {bad[0]!r}"
            )
        raw = np.asarray([_LABEL_NAMES[str(v)] for v in raw.reshape(-1)], dtype=np.int64)
    out = _int_array(raw, "labels")
    if out.size != n:
        raise ValueError(f"labels must have one entry per comparison ({n}), got {out.size}")
    bad_pos = np.flatnonzero((out < FIRST) | (out > TIE))
    if bad_pos.size:
        k = int(bad_pos[0])
        raise ValueError(
            f"labels[{k}] = {int(out[k])}: a label is {FIRST} (first preferred), {SECOND} "
            f"(second preferred) or {TIE} (tie)"
        )
    return out


class Preferences:
    """Trajectories and the preferences between them: comparisons and rankings.

    Parameters
    ----------
    trajectories : Demonstrations or sequence of trajectories
        The compared trajectories. A :class:`~pymc_birl.Demonstrations` (each trajectory id is
        one trajectory), or a sequence whose entries are each a sequence of ``(state,
        action)`` pairs or a flat sequence of states (then the trajectories have no actions,
        which is enough for state rewards and state features).
    comparisons : array_like of int, shape (M, 2), optional
        Pairs ``(i, j)`` of trajectory ids (``Demonstrations``' ids, or positions ``0, 1,
        ...`` in the sequence given).
    labels : array_like, shape (M,), optional
        The outcome of each comparison: :data:`FIRST` (0, ``i`` preferred), :data:`SECOND`
        (1, ``j`` preferred) or :data:`TIE` (2), or the strings ``"first"``, ``"second"``,
        ``"tie"``. Default: ``i`` is preferred in every pair.
    rankings : sequence of sequences of int, optional
        Full rankings of two or more distinct trajectories each, best first (no ties).

    Raises
    ------
    ValueError
        If a trajectory is empty, a comparison or a ranking names a trajectory that does not
        exist or the same one twice, or a label is not one of the three.

    Notes
    -----
    The return of trajectory ``i`` with steps ``(s_t, a_t)``, ``t = 0, ..., T_i - 1``, is
    ``G_i = sum_t discount^t R(s_t, a_t)`` over the recorded steps (a rollout that stops at a
    terminal state does not record the terminal state). :meth:`counts` gives the discounted
    visitation counts with ``G_i = counts[i] . reward``.

    Examples
    --------
    >>> from pymc_birl.mdp.preferences import Preferences
    >>> prefs = Preferences([[0, 1, 2], [0, 0], [2]], comparisons=[(0, 1), (1, 2)],
    ...                     labels=["first", "tie"], rankings=[[2, 0, 1]])
    >>> prefs.n_trajectories, prefs.n_comparisons, prefs.n_rankings
    (3, 2, 1)
    >>> prefs.labels.tolist()
    [0, 2]
    """

    __slots__ = (
        "_states",
        "_actions",
        "_position",
        "_ids",
        "_pairs",
        "_labels",
        "_rankings",
    )

    def __init__(
        self,
        trajectories: Demonstrations | Sequence[Any],
        *,
        comparisons: ArrayLike | None = None,
        labels: ArrayLike | None = None,
        rankings: Iterable[Sequence[int]] | None = None,
    ) -> None:
        states, actions, position, ids = self._read_trajectories(trajectories)
        index_of = {int(v): k for k, v in enumerate(ids)}
        if comparisons is None:
            pairs = np.zeros((0, 2), dtype=np.int64)
        else:
            raw = np.asarray(comparisons)
            if raw.size == 0:
                raw = raw.reshape(0, 2)
            if raw.ndim != 2 or raw.shape[1] != 2:
                raise ValueError(f"comparisons must have shape (M, 2), got {raw.shape}")
            pairs = _int_array(raw.reshape(-1), "comparisons").reshape(-1, 2)
            for k, (i, j) in enumerate(pairs.tolist()):
                for v in (i, j):
                    if v not in index_of:
                        raise ValueError(
                            f"comparisons[{k}] = ({i}, {j}) names trajectory {v}, which is not "
                            f"among the {len(ids)} trajectories"
                        )
                if i == j:
                    raise ValueError(
                        f"comparisons[{k}] = ({i}, {j}) compares a trajectory with itself"
                    )
            pairs = np.asarray(
                [[index_of[i], index_of[j]] for i, j in pairs.tolist()], dtype=np.int64
            ).reshape(-1, 2)
        if comparisons is None and labels is not None:
            raise ValueError("labels were given without comparisons")
        lab = _labels(labels, pairs.shape[0])
        ranks: list[np.ndarray] = []
        for k, ranking in enumerate(rankings or ()):
            r = _int_array(np.asarray(list(ranking)), f"rankings[{k}]")
            if r.size < 2:
                raise ValueError(f"rankings[{k}] must rank at least two trajectories")
            for v in r.tolist():
                if v not in index_of:
                    raise ValueError(
                        f"rankings[{k}] names trajectory {v}, which is not among the "
                        f"{len(ids)} trajectories"
                    )
            if np.unique(r).size != r.size:
                raise ValueError(f"rankings[{k}] names a trajectory more than once")
            ranks.append(np.asarray([index_of[v] for v in r.tolist()], dtype=np.int64))
        for arr in (states, position, ids, pairs, lab, *ranks):
            arr.setflags(write=False)
        if actions is not None:
            actions.setflags(write=False)
        self._states, self._actions, self._position, self._ids = states, actions, position, ids
        self._pairs, self._labels, self._rankings = pairs, lab, tuple(ranks)

    @staticmethod
    def _read_trajectories(
        trajectories: Any,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """Flat states, actions (or None), the position of each step's trajectory, the ids."""
        if isinstance(trajectories, Demonstrations):
            ids, where = np.unique(trajectories.trajectory, return_inverse=True)
            if ids.size == 0:
                raise ValueError("trajectories is empty: there is nothing to compare")
            return (
                np.array(trajectories.states),
                np.array(trajectories.actions),
                where.astype(np.int64),
                ids.astype(np.int64),
            )
        if isinstance(trajectories, str | bytes) or not isinstance(trajectories, Sequence):
            raise TypeError(
                "trajectories must be a Demonstrations or a sequence of trajectories, got "
                f"{type(trajectories).__name__}"
            )
        if len(trajectories) == 0:
            raise ValueError("trajectories is empty: there is nothing to compare")
        states: list[np.ndarray] = []
        actions: list[np.ndarray] = []
        position: list[np.ndarray] = []
        with_actions: bool | None = None
        for k, traj in enumerate(trajectories):
            arr = np.asarray(traj)
            if arr.size == 0:
                raise ValueError(f"trajectories[{k}] is empty")
            has_actions = arr.ndim == 2
            if arr.ndim not in (1, 2) or (has_actions and arr.shape[1] != 2):
                raise ValueError(
                    f"trajectories[{k}] must be a sequence of states or of (state, action) "
                    f"pairs, got shape {arr.shape}"
                )
            if with_actions is None:
                with_actions = has_actions
            elif with_actions != has_actions:
                raise ValueError(
                    f"trajectories[{k}]: either every trajectory has actions or none has"
                )
            flat = _int_array(arr.reshape(-1), f"trajectories[{k}]")
            if flat.min() < 0:
                raise ValueError(f"trajectories[{k}] has a negative index {int(flat.min())}")
            if has_actions:
                flat = flat.reshape(-1, 2)
                states.append(flat[:, 0])
                actions.append(flat[:, 1])
            else:
                states.append(flat)
            position.append(np.full(states[-1].size, k, dtype=np.int64))
        return (
            np.concatenate(states),
            np.concatenate(actions) if with_actions else None,
            np.concatenate(position),
            np.arange(len(trajectories), dtype=np.int64),
        )

    # ------------------------------------------------------------------ access
    @property
    def trajectory_ids(self) -> np.ndarray:
        """The id of each trajectory, shape (T,), in the order of :meth:`counts`' rows."""
        return self._ids

    @property
    def pairs(self) -> np.ndarray:
        """The compared trajectories as row positions ``0..T-1``, shape (M, 2), read-only."""
        return self._pairs

    @property
    def comparisons(self) -> np.ndarray:
        """The compared trajectories by id, shape (M, 2), as given."""
        return self._ids[self._pairs]

    @property
    def labels(self) -> np.ndarray:
        """The outcome of each comparison (:data:`FIRST`, :data:`SECOND`, :data:`TIE`)."""
        return self._labels

    @property
    def rankings(self) -> tuple[np.ndarray, ...]:
        """Each ranking as row positions ``0..T-1``, best first."""
        return self._rankings

    @property
    def n_trajectories(self) -> int:
        """The number of trajectories ``T``."""
        return int(self._ids.size)

    @property
    def n_comparisons(self) -> int:
        """The number of comparisons ``M``."""
        return int(self._pairs.shape[0])

    @property
    def n_rankings(self) -> int:
        """The number of rankings."""
        return len(self._rankings)

    @property
    def has_actions(self) -> bool:
        """Whether the trajectories record actions."""
        return self._actions is not None

    def __repr__(self) -> str:
        return (
            f"Preferences(n_trajectories={self.n_trajectories}, "
            f"n_comparisons={self.n_comparisons}, n_rankings={self.n_rankings})"
        )

    def ranking_matrix(self) -> np.ndarray:
        """The rankings padded into one array: row positions best first, ``-1`` after the end.

        Returns
        -------
        ndarray of int, shape (K, L)
            ``L`` is the length of the longest ranking.

        Examples
        --------
        >>> from pymc_birl.mdp.preferences import Preferences
        >>> Preferences([[0], [1], [2]], rankings=[[2, 0, 1], [1, 0]]).ranking_matrix().tolist()
        [[2, 0, 1], [1, 0, -1]]
        """
        length = max((r.size for r in self._rankings), default=0)
        out = np.full((len(self._rankings), length), -1, dtype=np.int64)
        for k, r in enumerate(self._rankings):
            out[k, : r.size] = r
        return out

    def coords(self) -> dict[str, list[int]]:
        """Coordinates for the dims ``preference_trajectory``, ``comparison``, ``ranking``.

        Returns
        -------
        dict of str to list of int
            The trajectory ids, ``0..M-1`` and ``0..K-1`` (``rank``: ``0..L-1``).
        """
        return {
            "preference_trajectory": [int(v) for v in self._ids],
            "comparison": list(range(self.n_comparisons)),
            "ranking": list(range(self.n_rankings)),
            "rank": list(range(self.ranking_matrix().shape[1])),
        }

    def validate(self, mdp: TabularMDP) -> Preferences:
        """Check that every state and action index exists in ``mdp``.

        Parameters
        ----------
        mdp : TabularMDP
            The MDP the trajectories were recorded in.

        Returns
        -------
        Preferences
            ``self``, so that the call can be chained.

        Raises
        ------
        ValueError
            If a state or an action is out of range (the message names the trajectory).
        """
        _check_mdp(mdp)
        for name, arr, n in (
            ("states", self._states, mdp.n_states),
            ("actions", self._actions, mdp.n_actions),
        ):
            if arr is None:
                continue
            bad = np.flatnonzero(arr >= n)
            if bad.size:
                step = int(bad[0])
                traj = int(self._ids[self._position[step]])
                raise ValueError(
                    f"trajectories: trajectory {traj} has {name[:-1]} {int(arr[step])}, out of "
                    f"range for an MDP with {n} {name}"
                )
        return self

    def counts(
        self,
        mdp: TabularMDP,
        *,
        reward_kind: Literal["state", "state_action", "feature"] = "state",
        discount: float | None = None,
    ) -> np.ndarray:
        """Discounted visitation counts, so that the returns are ``counts @ reward``.

        Parameters
        ----------
        mdp : TabularMDP
            Gives the sizes and the features; the trajectories are validated against it.
        reward_kind : {"state", "state_action", "feature"}
            The reward the counts are contracted with: per state ``(S,)``, per state-action
            ``(S, A)`` or feature weights ``(F,)`` (``mdp.feature_matrix``).
        discount : float, optional
            ``gamma`` in ``G_i = sum_t gamma^t R(s_t, a_t)``; default ``mdp.discount``.

        Returns
        -------
        ndarray of float, shape (T, S), (T, S, A) or (T, F)
            Row ``i`` belongs to trajectory ``trajectory_ids[i]``.

        Raises
        ------
        ValueError
            If ``reward_kind`` is unknown, ``discount`` lies outside ``[0, 1]``, the MDP has
            no features for ``reward_kind="feature"``, or actions are needed and missing.

        Examples
        --------
        >>> import numpy as np
        >>> from pymc_birl import envs
        >>> from pymc_birl.mdp.preferences import Preferences
        >>> mdp = envs.chain(3)
        >>> prefs = Preferences([[0, 1, 2], [2]])
        >>> prefs.counts(mdp, discount=0.5).tolist()
        [[1.0, 0.5, 0.25], [0.0, 0.0, 1.0]]
        """
        self.validate(mdp)
        _check_choice(reward_kind, "reward_kind", _REWARD_KINDS)
        gamma = mdp.discount if discount is None else _check_real(discount, "discount")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"discount must lie in [0, 1], got {gamma}")
        features = np.zeros((mdp.n_states, 0)) if mdp.feature_matrix is None else mdp.feature_matrix
        if reward_kind == "feature" and mdp.feature_matrix is None:
            raise ValueError("reward_kind='feature' needs an MDP with a feature_matrix")
        per_action = reward_kind == "state_action" or (
            reward_kind == "feature" and features.ndim == 3
        )
        if per_action and self._actions is None:
            raise ValueError(
                f"reward_kind={reward_kind!r} needs the actions of the trajectories; these "
                "trajectories are state sequences"
            )
        # the time index of each step within its trajectory (Demonstrations may interleave
        # trajectories; the steps of each are in order)
        n = self._states.size
        order = np.argsort(self._position, kind="stable")
        sorted_pos = self._position[order]
        firsts = np.r_[0, np.flatnonzero(np.diff(sorted_pos)) + 1]
        t = np.empty(n, dtype=np.int64)
        t[order] = np.arange(n) - np.repeat(firsts, np.diff(np.r_[firsts, n]))
        weight = gamma ** t.astype(float)
        n_traj = self.n_trajectories
        if per_action:
            sa = np.zeros((n_traj, mdp.n_states, mdp.n_actions))
            assert self._actions is not None  # per_action: checked above
            np.add.at(sa, (self._position, self._states, self._actions), weight)
            if reward_kind == "state_action":
                return sa
            return np.asarray(np.einsum("tsa,saf->tf", sa, features))
        s = np.zeros((n_traj, mdp.n_states))
        np.add.at(s, (self._position, self._states), weight)
        if reward_kind == "feature":
            return s @ features
        return s

    def returns(
        self,
        mdp: TabularMDP,
        reward: ArrayLike,
        *,
        reward_kind: Literal["state", "state_action", "feature"] = "state",
        discount: float | None = None,
    ) -> np.ndarray:
        """The discounted return ``G_i`` of each trajectory under ``reward``.

        Parameters
        ----------
        mdp : TabularMDP
            The MDP of the trajectories.
        reward : array_like, shape (S,), (S, A) or (F,)
            Reward values of the kind ``reward_kind``.
        reward_kind, discount
            As in :meth:`counts`.

        Returns
        -------
        ndarray of float, shape (T,)

        Examples
        --------
        >>> import numpy as np
        >>> from pymc_birl import envs
        >>> from pymc_birl.mdp.preferences import Preferences
        >>> Preferences([[0, 1, 2], [2]]).returns(envs.chain(3), [0.0, 0.0, 1.0],
        ...                                       discount=0.5).tolist()
        [0.25, 1.0]
        """
        c = self.counts(mdp, reward_kind=reward_kind, discount=discount)
        r = np.asarray(reward, dtype=float)
        if r.shape != c.shape[1:]:
            raise ValueError(
                f"reward must have shape {c.shape[1:]} for reward_kind={reward_kind!r}, "
                f"got {r.shape}"
            )
        return c.reshape(c.shape[0], -1) @ r.reshape(-1)
