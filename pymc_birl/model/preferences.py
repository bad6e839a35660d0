"""Preference likelihoods (Bayesian REX): Bradley-Terry comparisons and Plackett-Luce rankings.

Brown, Coleman, Srinivasan & Niekum (ICML 2020) infer a linear reward from preferences over
trajectories: the return of trajectory ``i`` is linear in the reward, ``G_i = counts_i .
reward`` (:meth:`pymc_birl.mdp.preferences.Preferences.counts`), and the person prefers the
trajectory with the larger return, noisily: ``P(i > j) = sigmoid(beta (G_i - G_j))``. No MDP
is solved. :func:`build_preference_model` builds the posterior, alone or together with
demonstrations (whose Boltzmann likelihood goes through :func:`pymc_birl.q_star`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.tensor.variable import TensorVariable

from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp.demonstrations import Demonstrations
from pymc_birl.mdp.preferences import FIRST, SECOND, TIE, Preferences
from pymc_birl.model.build import (
    _check_demonstrations,
    _check_identification,
    _check_mdp_type,
    _check_reward_options,
    _demonstration_likelihood,
    _make_beta,
    _make_reward,
    _reward_values,
)
from pymc_birl.ops.q_star_op import q_star

__all__ = [
    "BradleyTerry",
    "PlackettLuce",
    "bradley_terry_logits",
    "plackett_luce_logp",
    "build_preference_model",
    "TIES",
]

TIES = ("davidson", "drop")
_log = logging.getLogger("pymc_birl")
# stands in for -inf at the padding of a ranking: exp() of it is 0, and no inf - inf NaN
# reaches the gradient through pt.where
_PAD_LOGIT = -1e30


def _pairs_array(pairs: Any, n_trajectories: int | None) -> np.ndarray:
    arr = np.asarray(pairs)
    if arr.size == 0:
        raise ValueError("pairs is empty: there is no comparison")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"pairs must have shape (M, 2), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"pairs must hold integer trajectory positions, got dtype {arr.dtype}")
    bad = np.flatnonzero((arr < 0).any(axis=1))
    if n_trajectories is not None:
        bad = np.flatnonzero(((arr < 0) | (arr >= n_trajectories)).any(axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"pairs[{k}] = {tuple(int(v) for v in arr[k])} is outside [0, "
            f"{n_trajectories if n_trajectories is not None else 'T'}) (the returns' length)"
        )
    same = np.flatnonzero(arr[:, 0] == arr[:, 1])
    if same.size:
        k = int(same[0])
        raise ValueError(f"pairs[{k}] compares trajectory {int(arr[k, 0])} with itself")
    return arr.astype(np.int64)


def _returns_vector(returns: pt.TensorLike) -> TensorVariable:
    g = pt.as_tensor_variable(returns)
    if g.ndim != 1:
        raise ValueError(f"returns must be a vector (T,), got {g.ndim} dimensions")
    return g if g.dtype.startswith("float") else g.astype("float64")


def bradley_terry_logits(
    returns: pt.TensorLike,
    beta: float | pt.TensorLike,
    pairs: Any,
    *,
    tie_strength: float | pt.TensorLike | None = None,
) -> TensorVariable:
    """The logits of each comparison's outcome: ``(first, second)``, or ``(first, second, tie)``.

    Without ties, ``[beta G_i, beta G_j]``, so that ``P(i > j) = sigmoid(beta (G_i - G_j))``
    (Bradley-Terry). With ``tie_strength`` ``nu``, Davidson's (1970) model adds a tie with
    logit ``log(nu) + beta (G_i + G_j) / 2``: ``P(tie) = nu sqrt(p_i p_j) / (p_i + p_j + nu
    sqrt(p_i p_j))`` with ``p = exp(beta G)``, and given that there is no tie the
    preference is Bradley-Terry's.

    Parameters
    ----------
    returns : tensor or array_like, shape (T,)
        The return of each trajectory.
    beta : float or scalar tensor
        Rationality (inverse temperature) of the person comparing.
    pairs : array_like of int, shape (M, 2)
        The positions ``(i, j)`` in ``returns`` of each comparison.
    tie_strength : float or scalar tensor, optional
        Davidson's ``nu > 0``; None: no tie outcome.

    Returns
    -------
    TensorVariable, shape (M, 2) or (M, 3)

    Raises
    ------
    ValueError
        If ``pairs`` is empty, not (M, 2), outside ``[0, T)`` or compares a trajectory with
        itself, or ``returns`` is not a vector.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.model.preferences import bradley_terry_logits
    >>> bradley_terry_logits(np.array([1.0, 3.0]), 2.0, [[1, 0]]).eval().tolist()
    [[6.0, 2.0]]
    >>> bradley_terry_logits(np.array([1.0, 3.0]), 2.0, [[1, 0]], tie_strength=1.0).eval()
    array([[6., 2., 4.]])
    """
    g = _returns_vector(returns)
    n = g.type.shape[0]
    idx = _pairs_array(pairs, int(n) if n is not None else None)
    b = pt.as_tensor_variable(beta)
    first = b * g[idx[:, 0]]
    second = b * g[idx[:, 1]]
    if tie_strength is None:
        return pt.stack([first, second], axis=1)
    tie = pt.log(pt.as_tensor_variable(tie_strength)) + (first + second) / 2
    return pt.stack([first, second, tie], axis=1)


def BradleyTerry(  # noqa: N802  (named like the PyMC distributions it stands beside)
    name: str,
    *,
    returns: pt.TensorLike,
    beta: float | pt.TensorLike,
    pairs: Any,
    tie_strength: float | pt.TensorLike | None = None,
    **kwargs: Any,
) -> TensorVariable:
    """Observed outcomes of pairwise comparisons: Bradley-Terry over returns (Davidson's ties).

    A function, like :func:`pymc_birl.BoltzmannPolicy`: it creates and returns the
    :class:`pymc.Categorical` variable with ``logit_p`` from :func:`bradley_terry_logits`,
    registered in the model on the context stack. The outcome of comparison ``(i, j)`` is
    :data:`~pymc_birl.mdp.preferences.FIRST` (0, ``i`` preferred),
    :data:`~pymc_birl.mdp.preferences.SECOND` (1) or, with ``tie_strength``,
    :data:`~pymc_birl.mdp.preferences.TIE` (2); ``P(i > j) = sigmoid(beta (G_i - G_j))``
    without ties.

    Parameters
    ----------
    name : str
        The variable's name in the model.
    returns : tensor or array_like, shape (T,)
        The return of each trajectory (``counts @ reward``).
    beta : float or scalar tensor
        Rationality (inverse temperature); not identified apart from the reward's scale.
    pairs : array_like of int, shape (M, 2)
        The positions ``(i, j)`` in ``returns`` of each comparison.
    tie_strength : float or scalar tensor, optional
        Davidson's ``nu``; None: the outcomes are 0 and 1 only.
    **kwargs
        Passed to :class:`pymc.Categorical` (``observed``, ``dims``, ...).

    Returns
    -------
    TensorVariable
        The Categorical variable, shape (M,).

    Raises
    ------
    ValueError
        As :func:`bradley_terry_logits`, or if an observed outcome is a tie (or not 0, 1, 2)
        while the model has no tie outcome.

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl.model.preferences import BradleyTerry
    >>> with pm.Model() as model:
    ...     g = pm.Normal("g", shape=3)
    ...     out = BradleyTerry("comparisons", returns=g, beta=1.0, pairs=[[0, 1], [2, 1]],
    ...                        observed=[0, 1])
    >>> float(np.exp(model.compile_logp(vars=[out])({"g": [1.0, 0.0, 0.0]})).round(4))
    0.3655
    """
    observed = kwargs.get("observed")
    if observed is not None and not isinstance(observed, pt.Variable):
        obs = np.asarray(observed)
        allowed = (FIRST, SECOND) if tie_strength is None else (FIRST, SECOND, TIE)
        bad = np.flatnonzero(~np.isin(obs, allowed))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"observed[{k}] = {obs.reshape(-1)[k].item()!r}: the outcomes must be in {allowed}"
                + (" (pass tie_strength to model ties)" if tie_strength is None else "")
            )
    logits = bradley_terry_logits(returns, beta, pairs, tie_strength=tie_strength)
    return pm.Categorical(name, logit_p=logits, **kwargs)


def plackett_luce_logp(
    rankings: pt.TensorLike, returns: pt.TensorLike, beta: float | pt.TensorLike
) -> TensorVariable:
    """Log-probability of each ranking under Plackett-Luce over ``exp(beta G)``.

    ``log P(r) = sum_k [beta G_{r_k} - log sum_{m >= k} exp(beta G_{r_m})]``: the best is
    chosen first from all, the second from the rest, and so on (a ranking of two is a
    Bradley-Terry comparison).

    Parameters
    ----------
    rankings : tensor or array_like of int, shape (K, L)
        Positions in ``returns``, best first, padded with ``-1`` after each ranking's end.
    returns : tensor or array_like, shape (T,)
        The return of each trajectory.
    beta : float or scalar tensor
        Rationality (inverse temperature).

    Returns
    -------
    TensorVariable, shape (K,)

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.model.preferences import plackett_luce_logp
    >>> lp = plackett_luce_logp(np.array([[1, 0, -1]]), np.array([0.0, np.log(3.0)]), 1.0)
    >>> round(float(np.exp(lp.eval()[0])), 6)
    0.75
    """
    g = _returns_vector(returns)
    r = pt.as_tensor_variable(rankings)
    if r.ndim == 1:
        r = r[None, :]
    return _plackett_luce_logp(r, g, pt.as_tensor_variable(beta))


def _plackett_luce_logp(r, g, beta):
    """The log-probability with returns (T,) or batched (K, T) and beta () or (K,).

    PyMC's CustomDist hands its logp the parameters broadcast to the batch shape.
    """
    valid = pt.ge(r, 0)
    index = pt.where(valid, r, 0).astype("int64")
    g_rows = pt.broadcast_to(g, (r.shape[0], g.shape[-1])) if g.ndim == 1 else g
    b = beta[:, None] if beta.ndim == 1 else beta
    u = b * pt.take_along_axis(g_rows, index, axis=-1)
    u = pt.where(valid, u, _PAD_LOGIT)
    positions = pt.arange(r.shape[-1])
    later = pt.ge(positions[None, :], positions[:, None])  # later[k, m]: m >= k
    rest = pt.where(later[None, :, :], u[:, None, :], _PAD_LOGIT)
    lse = pt.logsumexp(rest, axis=-1)
    return pt.where(valid, u - lse, 0.0).sum(axis=-1)


def _plackett_luce_random(returns, beta, rankings, rng=None, size=None):
    """Rankings of the same trajectories as ``rankings``, by the Gumbel-max trick."""
    rng = np.random.default_rng(rng)
    items = np.asarray(rankings)
    returns = np.asarray(returns, dtype=float)
    batch = np.broadcast_shapes(items.shape[:-1], returns.shape[:-1], np.shape(beta))
    if size is not None:
        batch = tuple(size)
    items = np.broadcast_to(items, (*batch, items.shape[-1])).reshape(-1, items.shape[-1])
    g = np.broadcast_to(returns, (*batch, returns.shape[-1])).reshape(-1, returns.shape[-1])
    b = np.broadcast_to(np.asarray(beta, dtype=float), batch).reshape(-1)
    out = np.full(items.shape, -1, dtype=np.int64)
    for k in range(items.shape[0]):
        row = items[k][items[k] >= 0]
        score = b[k] * g[k, row] + rng.gumbel(size=row.size)
        out[k, : row.size] = row[np.argsort(-score, kind="stable")]
    return out.reshape(*batch, items.shape[-1])


def PlackettLuce(  # noqa: N802  (named like the PyMC distributions it stands beside)
    name: str,
    *,
    returns: pt.TensorLike,
    beta: float | pt.TensorLike,
    items: Any = None,
    **kwargs: Any,
) -> TensorVariable:
    """Observed rankings of trajectories: Plackett-Luce over ``exp(beta G)``.

    A ``pymc.CustomDist`` with the log-probability :func:`plackett_luce_logp` (one
    value per ranking, so ``log_likelihood`` is per ranking) and a Gumbel-max sampler that
    reorders the trajectories of each observed ranking (posterior predictive rankings of
    the same sets).

    Parameters
    ----------
    name : str
        The variable's name in the model.
    returns : tensor or array_like, shape (T,)
        The return of each trajectory.
    beta : float or scalar tensor
        Rationality (inverse temperature).
    items : array_like of int, shape (K, L), optional
        Which trajectories each ranking orders (any order, ``-1`` padding); default the
        observed rankings.
    **kwargs
        Passed to ``pymc.CustomDist`` (``observed``, ``dims``, ...).

    Returns
    -------
    TensorVariable
        The ranking variable, shape (K, L).

    Raises
    ------
    ValueError
        If neither ``items`` nor ``observed`` is given, or a ranking is shorter than two,
        names a position outside ``[0, T)`` or one twice.

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl.model.preferences import PlackettLuce
    >>> with pm.Model() as model:
    ...     g = pm.Normal("g", shape=3)
    ...     ranks = PlackettLuce("rankings", returns=g, beta=1.0, observed=[[2, 0, 1]])
    >>> ranks.eval().shape
    (1, 3)
    """
    g = _returns_vector(returns)
    if pt.as_tensor_variable(beta).ndim != 0:
        raise ValueError("beta must be a scalar")
    source = items if items is not None else kwargs.get("observed")
    if source is None:
        raise ValueError("PlackettLuce needs items or observed (the rankings)")
    arr = np.atleast_2d(np.asarray(source))
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"items must be an integer (K, L) array, got {arr.dtype} {arr.shape}")
    n = g.type.shape[0]
    for k, row in enumerate(arr):
        present = row[row >= 0]
        if present.size < 2:
            raise ValueError(f"ranking {k} orders fewer than two trajectories")
        if np.unique(present).size != present.size:
            raise ValueError(f"ranking {k} names a trajectory twice")
        if n is not None and present.max() >= n:
            raise ValueError(f"ranking {k} names position {int(present.max())}, outside [0, {n})")
    return pm.CustomDist(
        name,
        g,
        pt.as_tensor_variable(beta, dtype=g.dtype),
        pt.as_tensor_variable(arr.astype(np.int64)),
        logp=lambda value, returns_, beta_, _items: _plackett_luce_logp(value, returns_, beta_),
        random=_plackett_luce_random,
        signature="(t),(),(l)->(l)",
        dtype="int64",
        **kwargs,
    )


def build_preference_model(
    mdp: TabularMDP,
    preferences: Preferences,
    *,
    demonstrations: Demonstrations | None = None,
    reward_kind: Literal["state", "state_action", "feature"] = "state",
    prior: str | Callable[[str, tuple[str, ...]], TensorVariable] = "normal",
    prior_scale: float = 1.0,
    beta: float | TensorVariable | Callable[[str], TensorVariable] = 1.0,
    ties: Literal["davidson", "drop"] = "davidson",
    tie_strength: float | TensorVariable | Callable[[str], TensorVariable] = 1.0,
    discount: float | None = None,
    identification: Literal["zero_sum", "reference"] | None = None,
    reference_state: int = 0,
    demonstration_beta: float | TensorVariable | Callable[[str], TensorVariable] | None = None,
    bellman: Literal["hard", "soft"] = "hard",
) -> pm.Model:
    """The posterior of the reward given preferences (and demonstrations) as a PyMC model.

    Bayesian REX: the return of each compared trajectory is ``G = counts @ reward``
    (:meth:`~pymc_birl.mdp.preferences.Preferences.counts`), comparisons are Bradley-Terry
    (:func:`BradleyTerry`) and rankings Plackett-Luce (:func:`PlackettLuce`) over ``beta G``.
    With ``demonstrations`` the same reward variable also enters the Boltzmann likelihood
    of :func:`pymc_birl.build_birl_model` through :func:`pymc_birl.q_star`: one posterior
    with both kinds of evidence.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP of the trajectories (sizes, features, discount, and the Q* of the
        demonstrations).
    preferences : Preferences
        Comparisons and/or rankings.
    demonstrations : Demonstrations, optional
        Also condition on these demonstrations (:func:`pymc_birl.BoltzmannPolicy`).
    reward_kind, prior, prior_scale, identification, reference_state
        The reward variable, as in :func:`pymc_birl.build_birl_model` (the same code).
    beta : float, PyMC distribution or callable
        Rationality of the person comparing: a float fixes it; an unnamed distribution
        (``pm.Gamma.dist(2, 1)``) or a callable ``beta(name)`` infers it (named ``"beta"``).
    ties : {"davidson", "drop"}
        How tied comparisons enter. ``"davidson"``: Davidson's (1970) model, a third outcome
        with probability ``nu sqrt(p_i p_j) / (p_i + p_j + nu sqrt(p_i p_j))``, ``p =
        exp(beta G)``; given no tie the preference is Bradley-Terry's, so a tie says that
        the returns are close. ``"drop"``: tied comparisons are left out (logged). Either
        way, the tie outcome is in the model only when the data contain a tie; without
        ties the likelihood is Bradley-Terry's, exactly Bayesian REX.
    tie_strength : float, PyMC distribution or callable
        Davidson's ``nu > 0`` (``1``: equal returns give a tie with probability 1/3); a
        distribution or callable infers it (named ``"tie_strength"``).
    discount : float, optional
        The discount of the returns; default ``mdp.discount``.
    demonstration_beta : float, PyMC distribution or callable, optional
        The demonstrator's rationality; default the same ``beta`` as the comparisons.
    bellman : {"hard", "soft"}
        The demonstrations' Bellman operator, as in :func:`pymc_birl.build_birl_model`.

    Returns
    -------
    pymc.Model
        Free variable ``reward`` (or its identified parametrisation, as in
        :func:`pymc_birl.build_birl_model`); deterministic ``returns`` (dim
        ``preference_trajectory``); observed ``comparisons`` (dim ``comparison``),
        ``rankings`` (dims ``ranking``, ``rank``) and ``actions`` (dim ``step``), each when
        there are such data.

    Raises
    ------
    TypeError
        If ``mdp``, ``preferences`` or ``demonstrations`` is of the wrong type.
    ValueError
        If ``preferences`` has neither comparisons nor rankings (after dropping ties), its
        trajectories or the demonstrations do not fit ``mdp``, or an option is invalid (the
        message names it).

    Notes
    -----
    Preferences identify the reward less than they seem to. The scale is shared with
    ``beta`` (fix one). Adding ``c`` to every state reward adds ``c sum_t discount^t`` to
    ``G``, which cancels between trajectories of equal length; ``identification`` removes
    that shift as for demonstrations. Any reward direction no trajectory's counts see is
    left to the prior.

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl import envs
    >>> from pymc_birl.mdp.preferences import Preferences
    >>> from pymc_birl.model.preferences import build_preference_model
    >>> mdp = envs.chain(3)
    >>> prefs = Preferences([[2, 2], [0, 1], [1, 1]], comparisons=[(0, 1), (0, 2), (2, 1)])
    >>> model = build_preference_model(mdp, prefs, beta=2.0)
    >>> sorted(v.name for v in model.observed_RVs)
    ['comparisons']
    >>> with model:
    ...     map_estimate = pm.find_MAP(progressbar=False)
    >>> int(np.argmax(map_estimate["reward"]))
    2
    """
    _check_mdp_type(mdp)
    if not isinstance(preferences, Preferences):
        raise TypeError(
            "preferences must be a pymc_birl.mdp.preferences.Preferences, got "
            f"{type(preferences).__name__}"
        )
    if demonstrations is not None:
        _check_demonstrations(mdp, demonstrations)
    _check_reward_options(mdp, reward_kind, prior, prior_scale)
    if bellman not in ("hard", "soft"):
        raise ValueError(f"bellman must be 'hard' or 'soft', got {bellman!r}")
    _check_identification(reward_kind, identification)
    if ties not in TIES:
        raise ValueError(f"ties must be one of {TIES}, got {ties!r}")
    counts = preferences.counts(mdp, reward_kind=reward_kind, discount=discount)
    counts = counts.reshape(counts.shape[0], -1)
    pairs, labels = preferences.pairs, preferences.labels
    keep = np.arange(preferences.n_comparisons)
    if ties == "drop":
        keep = np.flatnonzero(labels != TIE)
        if keep.size < labels.size:
            _log.info("ties='drop': %d tied comparisons left out", labels.size - keep.size)
    has_comparisons = keep.size > 0
    if not has_comparisons and preferences.n_rankings == 0:
        raise ValueError(
            "preferences has no comparisons or rankings"
            + (" left after ties='drop'" if preferences.n_comparisons else "")
        )
    coords: dict[str, Any] = mdp.coords()
    if reward_kind != "feature":
        coords.pop("feature", None)
    pref_coords = preferences.coords()
    coords["preference_trajectory"] = pref_coords["preference_trajectory"]
    if has_comparisons:
        coords["comparison"] = [int(k) for k in keep]
    if preferences.n_rankings:
        coords["ranking"] = pref_coords["ranking"]
        coords["rank"] = pref_coords["rank"]
    if demonstrations is not None:
        coords.update(demonstrations.coords())
    with pm.Model(coords=coords) as model:
        beta_var = _make_beta(model, beta)
        reward_var = _make_reward(
            mdp, reward_kind, prior, float(prior_scale), identification, int(reference_state)
        )
        returns = pm.Deterministic(
            "returns",
            pt.dot(pt.as_tensor_variable(counts), pt.as_tensor_variable(reward_var).reshape((-1,))),
            dims="preference_trajectory",
        )
        if has_comparisons:
            observed = labels[keep]
            tie_var = (
                _make_beta(model, tie_strength, "tie_strength") if (observed == TIE).any() else None
            )
            BradleyTerry(
                "comparisons",
                returns=returns,
                beta=beta_var,
                pairs=pairs[keep],
                tie_strength=tie_var,
                observed=observed,
                dims="comparison",
            )
        if preferences.n_rankings:
            PlackettLuce(
                "rankings",
                returns=returns,
                beta=beta_var,
                observed=preferences.ranking_matrix(),
                dims=("ranking", "rank"),
            )
        if demonstrations is not None:
            demo_beta = (
                beta_var
                if demonstration_beta is None
                else _make_beta(model, demonstration_beta, "demonstration_beta")
            )
            states = pm.Data("states", demonstrations.states, dims="step")
            pm.Data("trajectory", demonstrations.trajectory, dims="step")
            q = q_star(
                mdp,
                _reward_values(mdp, reward_kind, reward_var),
                bellman=bellman,
                beta=demo_beta if bellman == "soft" else 1.0,
            )
            _demonstration_likelihood(q, demo_beta, states, demonstrations.actions)
    return model
