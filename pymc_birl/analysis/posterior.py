"""Posterior reward draws as plain arrays, and the small helpers every analysis module shares.

The policy, metrics and plotting modules all start from :func:`reward_draws`, which turns
whatever holds the posterior (an ArviZ ``InferenceData``, an xarray ``Dataset`` or
``DataArray``, or a numpy array of draws) into one array of shape ``(n_draws, S, A)``: the
reward of every state-action pair under every posterior draw. Results go back to the user as
xarray objects whose ``state`` and ``action`` coordinates come from
:meth:`pymc_birl.TabularMDP.coords`.
"""

from __future__ import annotations

import logging
from collections.abc import Hashable, Mapping
from typing import TYPE_CHECKING, Any, TypeAlias, cast

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from pymc_birl.analysis._checks import check_alpha, check_no_nan
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.planning import state_action_occupancy

if TYPE_CHECKING:  # arviz is slow to import, and only the hints need it here
    from arviz import InferenceData

__all__ = [
    "reward_draws",
    "posterior_mean_reward",
    "policy_dataarray",
    "state_dataarray",
    "start_distribution",
    "policy_values",
    "cvar_of_values",
]

_log = logging.getLogger("pymc_birl")

# What every analysis function accepts as a posterior (see reward_draws), for the hints. Not
# in __all__: a type alias is not API to document, and the string keeps arviz unimported.
Posterior: TypeAlias = "InferenceData | xr.Dataset | xr.DataArray | ArrayLike"

_SAMPLE_DIMS = ("chain", "draw", "sample")
_REWARD_DIMS = ("state", "action", "feature")


# ---------------------------------------------------------------------- reward draws
def _posterior_dataarray(posterior: Posterior, var_name: str) -> xr.DataArray | np.ndarray:
    """The draws of ``var_name`` as a DataArray (or the array itself for numpy input)."""
    if isinstance(posterior, xr.DataArray):
        return posterior
    if isinstance(posterior, xr.Dataset):
        if var_name not in posterior.data_vars:
            raise KeyError(
                f"posterior: the Dataset has no variable {var_name!r} (var_name); it has "
                f"{sorted(map(str, posterior.data_vars))}"
            )
        return posterior[var_name]
    groups = getattr(posterior, "groups", None)
    if callable(groups):  # an arviz.InferenceData
        if "posterior" not in groups():
            raise ValueError(
                f"posterior: the InferenceData has no 'posterior' group (groups: {groups()})"
            )
        return _posterior_dataarray(cast(Any, posterior).posterior, var_name)
    if isinstance(posterior, np.ndarray | list | tuple):
        try:
            return np.asarray(posterior, dtype=float)
        except (TypeError, ValueError):
            raise TypeError("posterior: a list or array of draws must be numeric") from None
    raise TypeError(
        "posterior must be an arviz.InferenceData, an xarray Dataset or DataArray, or a numpy "
        f"array of draws; got {type(posterior).__name__}"
    )


def _flatten_dataarray(da: xr.DataArray) -> tuple[np.ndarray, tuple[str, ...] | None]:
    """Stack the sample dims of ``da`` into one leading axis; return the reward dims too."""
    sample: list[Hashable] = [d for d in da.dims if d in _SAMPLE_DIMS]
    if not sample:
        if da.ndim < 2:
            raise ValueError(
                f"posterior: the reward draws need a sample dim and a reward dim; got dims "
                f"{da.dims}"
            )
        sample = [da.dims[0]]
    rest: list[Hashable] = [d for d in da.dims if d not in sample]
    named = all(d in _REWARD_DIMS for d in rest)
    if named:
        rest = [d for d in _REWARD_DIMS if d in rest]
    values = np.asarray(da.transpose(*sample, *rest).values, dtype=float)
    n = int(np.prod([da.sizes[d] for d in sample]))
    # named: every dim in rest is one of the strings in _REWARD_DIMS
    reward_dims = tuple(str(d) for d in rest) if named else None
    return values.reshape(n, *values.shape[len(sample) :]), reward_dims


def _thin_index(
    n: int, max_draws: int | None, rng: np.random.Generator | int | None
) -> np.ndarray | None:
    if max_draws is None:
        return None
    if isinstance(max_draws, bool) or not isinstance(max_draws, int | np.integer):
        raise TypeError(f"max_draws must be a positive integer or None, got {max_draws!r}")
    if max_draws < 1:
        raise ValueError(f"max_draws must be a positive integer, got {max_draws}")
    if n <= max_draws:
        return None
    if rng is None:
        return np.unique(np.round(np.linspace(0, n - 1, int(max_draws))).astype(np.int64))
    gen = np.random.default_rng(rng)
    return np.sort(gen.choice(n, size=int(max_draws), replace=False))


def reward_draws(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """The posterior reward draws as one array of shape ``(n_draws, S, A)``.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP the rewards belong to. (The old order ``reward_draws(posterior, mdp)`` still
        works, with a ``FutureWarning``.)
    posterior : InferenceData, xarray.Dataset, xarray.DataArray or array_like
        Where the draws live. For ``InferenceData`` and ``Dataset`` the variable
        ``var_name`` of the posterior is used. A ``DataArray`` may have the sample dims
        ``chain`` and ``draw`` (or ``sample``, as from :func:`arviz.extract`); without them its
        first dim is the sample dim. The remaining dims say what the draws are:
        ``("state",)`` state rewards, ``("state", "action")`` state-action rewards,
        ``("feature",)`` weights of ``mdp.feature_matrix``. Unnamed dims (and numpy arrays
        ``(n, S)``, ``(n, S, A)`` or ``(n, F)``) are read by shape, as
        :func:`pymc_birl.mdp.planning.reward_matrix` reads a single reward: a length that equals
        ``S`` is a state reward even when ``F == S``.
    var_name : str
        Name of the reward variable in the posterior.
    max_draws : int, optional
        Keep at most this many draws, evenly spaced over the flattened ``(chain, draw)``
        sequence (or, when ``rng`` is given, a random subset without replacement, in order).
    rng : numpy Generator or seed, optional
        Only used to pick a random subset when ``max_draws`` thins the draws.

    Returns
    -------
    ndarray of shape (n_draws, S, A)
        Draw ``k`` is ``posterior[var_name]`` at flattened sample ``k`` (chains one after the
        other), turned into a state-action reward; a state reward is repeated over actions
        and feature weights ``w`` become ``feature_matrix @ w``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.posterior import reward_draws
    >>> mdp = envs.chain(3)
    >>> draws = reward_draws(mdp, np.arange(12.0).reshape(4, 3), max_draws=2)
    >>> draws.shape
    (2, 3, 2)
    >>> draws[1, :, 0].tolist()  # the last draw, repeated over the two actions
    [9.0, 10.0, 11.0]
    """
    mdp, posterior = mdp_first("reward_draws", mdp, posterior, "posterior")
    data = _posterior_dataarray(posterior, var_name)
    if isinstance(data, xr.DataArray):
        values, dims = _flatten_dataarray(data)
    else:
        if data.ndim not in (2, 3):
            raise ValueError(
                "posterior: a numpy array of draws must have shape (n, S), (n, S, A) or "
                f"(n, F); got {data.shape}"
            )
        values, dims = data, None
    if values.shape[0] == 0:
        raise ValueError("posterior: there are no draws")
    index = _thin_index(values.shape[0], max_draws, rng)
    if index is not None:
        values = values[index]
    out = _to_state_action(values, dims, mdp)
    if not np.all(np.isfinite(out)):
        raise ValueError("posterior: the reward draws contain non-finite values")
    return out


def _to_state_action(
    values: np.ndarray, dims: tuple[str, ...] | None, mdp: TabularMDP
) -> np.ndarray:
    n_s, n_a = mdp.n_states, mdp.n_actions
    event = values.shape[1:]
    is_feature = dims == ("feature",) or (
        dims is None
        and len(event) == 1
        and event[0] != n_s
        and mdp.feature_matrix is not None
        and event[0] == mdp.n_features
    )
    if is_feature:
        phi = mdp.feature_matrix
        if phi is None:
            raise ValueError("posterior: the draws are feature weights but the MDP has no features")
        if event != (phi.shape[-1],):
            raise ValueError(
                f"posterior: feature-weight draws have {event} weights but feature_matrix has "
                f"{phi.shape[-1]} features"
            )
        if phi.ndim == 2:
            r = values @ phi.T
            return np.ascontiguousarray(np.repeat(r[:, :, None], n_a, axis=2))
        return np.ascontiguousarray(np.einsum("saf,nf->nsa", phi, values))
    if event == (n_s,) and dims in (None, ("state",)):
        return np.ascontiguousarray(np.repeat(values[:, :, None], n_a, axis=2))
    if event == (n_s, n_a) and dims in (None, ("state", "action")):
        return np.ascontiguousarray(values)
    feat = f", ({mdp.n_features},) feature weights" if mdp.n_features else ""
    named = f" with dims {dims}" if dims else ""
    raise ValueError(
        f"posterior: each reward draw must have shape ({n_s},) state rewards, "
        f"({n_s}, {n_a}) state-action rewards{feat}; got {event}{named}"
    )


def posterior_mean_reward(
    mdp: TabularMDP, posterior: Posterior, *, var_name: str = "reward"
) -> np.ndarray:
    """The posterior mean of the state-action reward, shape ``(S, A)``.

    For feature weights this is ``feature_matrix @ E[w]``, the same thing by linearity.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP the rewards belong to. (The old order ``posterior_mean_reward(posterior,
        mdp)`` still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`reward_draws`.
    var_name : str
        Name of the reward variable in the posterior.

    Returns
    -------
    ndarray, shape (S, A)
        The mean over all draws.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.posterior import posterior_mean_reward
    >>> posterior_mean_reward(envs.chain(2), np.array([[0.0, 2.0], [2.0, 4.0]]))[:, 0].tolist()
    [1.0, 3.0]
    """
    mdp, posterior = mdp_first("posterior_mean_reward", mdp, posterior, "posterior")
    return reward_draws(mdp, posterior, var_name=var_name).mean(axis=0)


# ---------------------------------------------------------------------- policies and xarray
def policy_dataarray(
    mdp: TabularMDP,
    probs: ArrayLike,
    *,
    name: str = "policy",
    attrs: Mapping[str, Any] | None = None,
) -> xr.DataArray:
    """Wrap ``(S, A)`` action probabilities as a DataArray with dims ``("state", "action")``.

    Parameters
    ----------
    mdp : TabularMDP
        Gives the ``state`` and ``action`` coordinates. (The old order
        ``policy_dataarray(probs, mdp)`` still works, with a ``FutureWarning``.)
    probs : array_like, shape (S, A)
        ``pi(a | s)``.
    name : str
        The DataArray's name.
    attrs : mapping, optional
        The DataArray's ``attrs`` (copied).

    Returns
    -------
    xarray.DataArray
        Float, dims ``("state", "action")``.

    Examples
    --------
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.posterior import policy_dataarray
    >>> pi = policy_dataarray(envs.chain(2), [[1.0, 0.0], [0.5, 0.5]])
    >>> pi.dims, pi.sel(state=1).values.tolist()
    (('state', 'action'), [0.5, 0.5])
    """
    mdp, probs = mdp_first("policy_dataarray", mdp, probs, "probs")
    coords = mdp.coords()
    return xr.DataArray(
        np.asarray(probs, dtype=float),
        dims=("state", "action"),
        coords={"state": coords["state"], "action": coords["action"]},
        name=name,
        attrs=dict(attrs or {}),
    )


def state_dataarray(
    mdp: TabularMDP, values: ArrayLike, *, name: str, attrs: Mapping[str, Any] | None = None
) -> xr.DataArray:
    """Wrap an ``(S,)`` array as a DataArray with dim ``state``.

    Parameters
    ----------
    mdp : TabularMDP
        Gives the ``state`` coordinate. (The old order ``state_dataarray(values, mdp, ...)``
        still works, with a ``FutureWarning``.)
    values : array_like, shape (S,)
        A value per state.
    name : str
        The DataArray's name.
    attrs : mapping, optional
        The DataArray's ``attrs`` (copied).

    Returns
    -------
    xarray.DataArray
        Float, dim ``state``.

    Examples
    --------
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.posterior import state_dataarray
    >>> state_dataarray(envs.chain(3), [0.0, 1.0, 2.0], name="value").sel(state=2).item()
    2.0
    """
    mdp, values = mdp_first("state_dataarray", mdp, values, "values")
    return xr.DataArray(
        np.asarray(values, dtype=float),
        dims=("state",),
        coords={"state": mdp.coords()["state"]},
        name=name,
        attrs=dict(attrs or {}),
    )


def start_distribution(mdp: TabularMDP, initial_state_dist: ArrayLike | None = None) -> np.ndarray:
    """``initial_state_dist`` checked against ``mdp``, or the MDP's own start distribution.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    initial_state_dist : array_like, shape (S,), optional
        A start distribution: non-negative, summing to one.

    Returns
    -------
    ndarray, shape (S,)
        ``initial_state_dist`` as floats, or ``mdp.initial_state_dist``.
    """
    if initial_state_dist is None:
        return np.asarray(mdp.initial_state_dist, dtype=float)
    mu = np.asarray(initial_state_dist, dtype=float)
    if mu.shape != (mdp.n_states,):
        raise ValueError(f"initial_state_dist must have shape ({mdp.n_states},), got {mu.shape}")
    if not np.all(np.isfinite(mu)) or np.any(mu < 0) or abs(mu.sum() - 1.0) > 1e-8:
        raise ValueError("initial_state_dist must be non-negative and sum to 1")
    return mu


# ---------------------------------------------------------------------- values over draws
def policy_values(mdp: TabularMDP, draws: np.ndarray, pi: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``mu @ V^pi_{R_k}`` for every draw ``R_k`` of ``draws`` (n, S, A): one linear solve.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``policy_values(draws, mdp, pi, mu)`` still works, with a
        ``FutureWarning``.)
    draws : ndarray, shape (n, S, A)
        State-action reward draws (as from :func:`reward_draws`).
    pi : ndarray, shape (S, A)
        The policy's action probabilities.
    mu : ndarray, shape (S,)
        The start distribution.

    Returns
    -------
    ndarray, shape (n,)
        The policy's expected discounted return under each draw.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.posterior import policy_values, reward_draws
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = reward_draws(mdp, np.array([[0.0, 1.0], [0.0, 2.0]]))
    >>> right = np.array([[0.0, 1.0], [0.0, 1.0]])  # always move right
    >>> policy_values(mdp, draws, right, mdp.initial_state_dist).tolist()
    [1.5, 3.0]
    """
    mdp, draws = mdp_first("policy_values", mdp, draws, "draws")
    u = state_action_occupancy(mdp, pi, initial_state_dist=mu)
    return draws.reshape(draws.shape[0], -1) @ u.ravel()


def cvar_of_values(values: ArrayLike, alpha: float) -> float:
    """``CVaR_alpha`` of equally weighted values: the mean of their worst ``1 - alpha`` fraction.

    ``CVaR_alpha[X] = max_sigma (sigma - E[(sigma - X)_+] / (1 - alpha))``, which for ``n``
    equally likely values is the mean of the ``m = (1 - alpha) n`` smallest, the last one
    counted with its fractional weight when ``m`` is not an integer. ``alpha = 0`` gives the
    mean, ``alpha -> 1`` the minimum.

    Parameters
    ----------
    values : array_like
        The values, flattened.
    alpha : float
        Risk level in ``[0, 1)``.

    Returns
    -------
    float
        ``CVaR_alpha`` of ``values``.

    Raises
    ------
    ValueError
        If ``values`` is empty or contains NaN (a NaN is never dropped silently).

    Examples
    --------
    >>> from pymc_birl.analysis.posterior import cvar_of_values
    >>> cvar_of_values([4.0, 1.0, 3.0, 2.0], 0.5)  # mean of the worst two
    1.5
    >>> cvar_of_values([4.0, 1.0, 3.0, 2.0], 0.0)
    2.5
    """
    alpha = check_alpha(alpha)
    y = np.sort(check_no_nan(np.asarray(values, dtype=float).ravel(), "values", "cvar_of_values"))
    n = y.size
    if n == 0:
        raise ValueError("cvar_of_values: no values")
    m = (1.0 - alpha) * n
    j = max(1, int(np.ceil(m - 1e-9)))
    head = y[: j - 1].sum()
    return float((head + (m - (j - 1)) * y[j - 1]) / m)
