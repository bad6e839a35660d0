"""Evaluating a reward posterior and the policies made from it.

- :func:`reward_loss`: the notes' per-state loss of a point estimate of the reward.
- :func:`normalized_reward_distance`: distances that ignore what demonstrations cannot
  identify (a constant shift, and optionally the scale).
- :func:`expected_value_difference` and :func:`policy_loss`: how much worse a policy does
  than the optimal one under the true reward.
- :func:`expected_value_difference_draws` and :func:`value_at_risk_bound`: the same, under
  each posterior draw, and the high-confidence bound of Brown & Niekum (2018).
- :func:`policy_value_draws` and :func:`conditional_value_at_risk`: a policy's value under
  each draw and the CVaR of such values.
- :func:`value_variance_decomposition`: ``Var(V^pi)`` split into its aleatoric and epistemic
  parts.
- :func:`action_match_rate`: how often the posterior predictive repeats the expert's action.

Values are expected discounted returns from the start distribution ``mu``
(``mdp.initial_state_dist`` unless ``initial_state_dist`` is given), ``mu @ V^pi_R``.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.sparse as sp
import xarray as xr
from numpy.typing import ArrayLike
from scipy import stats

from pymc_birl.analysis._checks import check_alpha, check_mdp, check_no_nan
from pymc_birl.analysis.posterior import (
    Posterior,
    _flatten_dataarray,
    _posterior_dataarray,
    cvar_of_values,
    policy_values,
    reward_draws,
    start_distribution,
    state_dataarray,
)
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.demonstrations import Demonstrations
from pymc_birl.mdp.linalg import PolicyFactor
from pymc_birl.mdp.planning import (
    as_policy_matrix,
    policy_evaluation,
    policy_iteration,
    reward_matrix,
)

if TYPE_CHECKING:  # arviz is slow to import, and only the hints need it here
    from arviz import InferenceData

__all__ = [
    "reward_loss",
    "normalized_reward_distance",
    "expected_value_difference",
    "policy_loss",
    "expected_value_difference_draws",
    "value_at_risk_bound",
    "policy_value_draws",
    "conditional_value_at_risk",
    "value_variance_decomposition",
    "action_match_rate",
]

_log = logging.getLogger("pymc_birl")


# ---------------------------------------------------------------------- reward losses
def _raw_draws(posterior: Posterior, var_name: str) -> np.ndarray:
    """Draws of ``var_name`` as stored, shape ``(n, *event)``, without mapping to (S, A)."""
    data = _posterior_dataarray(posterior, var_name)
    if isinstance(data, xr.DataArray):
        values, _ = _flatten_dataarray(data)
    else:
        if data.ndim < 2:
            raise ValueError(
                f"posterior: an array of draws needs a leading draw axis, got shape {data.shape}"
            )
        values = data
    return values


def _point_estimate(draws: np.ndarray, estimator: str | ArrayLike, caller: str) -> np.ndarray:
    if isinstance(estimator, str):
        if estimator == "mean":
            return draws.mean(axis=0)
        if estimator == "median":
            return np.median(draws, axis=0)
        raise ValueError(f"estimator must be 'mean', 'median' or an array, got {estimator!r}")
    est = check_no_nan(np.asarray(estimator, dtype=float), "estimator", caller)
    if est.shape != draws.shape[1:]:
        raise ValueError(
            f"estimator: an explicit estimate must have the draws' shape {draws.shape[1:]}, "
            f"got {est.shape}"
        )
    return est


def _mean_power(diff: np.ndarray, ord: float) -> float:
    diff = np.abs(np.asarray(diff, dtype=float).ravel())
    if ord == np.inf:
        return float(diff.max())
    if not ord > 0:
        raise ValueError(f"ord must be positive (or inf), got {ord}")
    return float(np.mean(diff**ord) ** (1.0 / ord))


def reward_loss(
    posterior: Posterior,
    true_reward: ArrayLike,
    *,
    estimator: Literal["mean", "median"] | ArrayLike = "mean",
    ord: float = 1,
    mdp: TabularMDP | None = None,
    var_name: str = "reward",
) -> float:
    """Loss of a point estimate of the reward: ``(mean_s |Rhat(s) - R*(s)|^ord)^(1/ord)``.

    With ``ord=1`` this is the notes' loss ``(1/|S|) sum_s |Rhat(s) - R*(s)|``; ``ord=2`` is
    the root-mean-square error, ``ord=inf`` the largest error. The posterior mean minimises
    the posterior expected squared loss ``E[sum_s (Rhat(s) - R(s))^2]`` and the elementwise
    posterior median the expected absolute loss ``E[sum_s |Rhat(s) - R(s)|]``: report the
    loss of the estimator that matches the loss you care about.

    Parameters
    ----------
    posterior : InferenceData, Dataset, DataArray or array_like
        The posterior draws of ``var_name``.
    true_reward : array_like
        Without ``mdp``: the true value of the posterior variable, of the draws' shape (for
        example ``(S,)`` for state rewards, ``(F,)`` for feature weights). With ``mdp``: any
        reward :func:`pymc_birl.mdp.planning.reward_matrix` accepts; the comparison is then over
        the ``(S, A)`` rewards (for state rewards the mean over ``(S, A)`` equals the mean
        over ``S``).
    estimator : {"mean", "median"} or array_like
        The posterior summary to score, or an explicit estimate.
    ord : float
        The power of the loss (positive, or ``numpy.inf``).
    mdp : TabularMDP, optional
        Compare ``(S, A)`` rewards instead of raw draws.
    var_name : str
        The posterior variable holding the reward.

    Returns
    -------
    float
        The loss, non-negative.

    Raises
    ------
    ValueError
        If the draws, ``true_reward`` or an explicit ``estimator`` contain NaN.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.analysis.metrics import reward_loss
    >>> draws = np.array([[0.0, 1.0], [1.0, 1.0], [5.0, 1.0]])
    >>> reward_loss(draws, [1.0, 1.0], estimator="median"), reward_loss(draws, [1.0, 1.0])
    (0.0, 0.5)
    """
    if mdp is not None:
        mdp = check_mdp(mdp)
        draws = reward_draws(mdp, posterior, var_name=var_name)
        truth = reward_matrix(mdp, true_reward)
    else:
        draws = check_no_nan(_raw_draws(posterior, var_name), "posterior", "reward_loss")
        truth = np.asarray(true_reward, dtype=float)
        if truth.shape != draws.shape[1:]:
            raise ValueError(
                f"true_reward must have the shape of one draw, {draws.shape[1:]}, got "
                f"{truth.shape} (pass mdp= to compare (S, A) rewards)"
            )
    check_no_nan(truth, "true_reward", "reward_loss")
    return _mean_power(_point_estimate(draws, estimator, "reward_loss") - truth, ord)


def _normalise(x: np.ndarray, method: str) -> np.ndarray:
    x = x - x.mean()
    if method == "center":
        return x
    sd = x.std()
    if not sd > 0:
        raise ValueError(
            f"normalized_reward_distance(method={method!r}): a constant reward has no scale "
            "to normalise"
        )
    return x / sd


_NRD = "normalized_reward_distance"


def normalized_reward_distance(
    reward: Posterior,
    true_reward: ArrayLike,
    *,
    method: Literal["center", "standardize", "pearson"] = "center",
    ord: float = 1,
    mdp: TabularMDP | None = None,
    estimator: Literal["mean", "median"] = "mean",
    var_name: str = "reward",
) -> float:
    """A reward distance that ignores the shift demonstrations cannot identify.

    Boltzmann-rational (and optimal) behaviour does not change when a constant is added to
    every reward: without terminal states all Q-values move by ``c / (1 - gamma)`` and the
    policy is the same, so the data carry no information about the reward's level and a
    posterior's location along that direction is set by the prior alone. (With terminal
    states, where a shift changes the value of ending early, it is identified only weakly.)
    These distances remove it:

    - ``"center"``: subtract each reward's mean over all its entries, then take
      :func:`reward_loss`'s ``(mean |x - y|^ord)^(1/ord)``. Invariant to shifts; keeps the
      scale, which a fixed rationality ``beta`` does identify.
    - ``"standardize"``: also divide each reward by its standard deviation. Invariant to
      positive affine maps ``a R + b`` (``a > 0``), for when ``beta`` is free too.
    - ``"pearson"``: ``sqrt((1 - rho) / 2)`` with ``rho`` the correlation of the two rewards,
      in ``[0, 1]``; the same invariances (``ord`` is ignored).

    Potential-based shaping ``R + gamma Phi(s') - Phi(s)`` is also invisible to optimal
    behaviour; these distances do *not* remove it (EPIC, Gleave et al. 2021, canonicalises
    for that).

    Parameters
    ----------
    reward : array_like or posterior
        A reward, or a posterior whose ``estimator`` (mean or median) is compared.
    true_reward : array_like
        The reference reward.
    method : {"center", "standardize", "pearson"}
        What is removed before comparing (see above).
    ord : float
        The power of the loss, as in :func:`reward_loss`.
    mdp : TabularMDP, optional
        Compare ``(S, A)`` rewards (needed for feature weights, or to compare a state reward
        with a state-action one); without it both must have the same shape.
    estimator : {"mean", "median"}
        Used when ``reward`` is a posterior (InferenceData, Dataset or DataArray).
    var_name : str
        The posterior variable holding the reward.

    Returns
    -------
    float
        The distance, non-negative.

    Raises
    ------
    ValueError
        If ``reward`` (or its posterior point estimate) or ``true_reward`` contains NaN.

    Examples
    --------
    >>> from pymc_birl.analysis.metrics import normalized_reward_distance
    >>> normalized_reward_distance([0.0, 1.0, 2.0], [5.0, 6.0, 7.0])  # only a shift
    0.0
    >>> normalized_reward_distance([0.0, 1.0, 2.0], [0.0, 2.0, 4.0], method="standardize")
    0.0
    """
    if method not in ("center", "standardize", "pearson"):
        raise ValueError(f"method must be 'center', 'standardize' or 'pearson', got {method!r}")
    is_posterior = isinstance(reward, xr.DataArray | xr.Dataset) or callable(
        getattr(reward, "groups", None)
    )
    if is_posterior:
        if mdp is not None:
            draws = reward_draws(check_mdp(mdp), reward, var_name=var_name)
        else:
            draws = check_no_nan(_raw_draws(reward, var_name), "reward", _NRD)
        est = _point_estimate(draws, estimator, _NRD)
    else:
        est = np.asarray(reward, dtype=float)
        if mdp is not None:
            est = reward_matrix(mdp, est)
    truth = reward_matrix(mdp, true_reward) if mdp is not None else np.asarray(true_reward, float)
    check_no_nan(est, "reward", _NRD)
    check_no_nan(truth, "true_reward", _NRD)
    if est.shape != truth.shape:
        raise ValueError(
            f"reward and true_reward must have the same shape, got {est.shape} and "
            f"{truth.shape} (pass mdp= to compare them as (S, A) rewards)"
        )
    if method == "pearson":
        a, b = _normalise(est.ravel(), "standardize"), _normalise(truth.ravel(), "standardize")
        rho = float(np.clip(np.mean(a * b), -1.0, 1.0))
        return float(np.sqrt((1.0 - rho) / 2.0))
    return _mean_power(_normalise(est.ravel(), method) - _normalise(truth.ravel(), method), ord)


# ---------------------------------------------------------------------- policy losses
def _optimal_values(
    mdp: TabularMDP, reward: np.ndarray, q_init: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    q, actions = policy_iteration(mdp, reward, q_init=q_init, return_policy=True)
    return q[np.arange(mdp.n_states), actions], q


def _clip_rounding(diff: np.ndarray, scale: float) -> np.ndarray:
    """Zero where ``|diff| <= 1e-10 * max(1, scale)``: rounding error of a value gap."""
    return np.where(np.abs(diff) <= 1e-10 * max(1.0, scale), 0.0, diff)


def expected_value_difference(
    mdp: TabularMDP,
    policy: ArrayLike,
    true_reward: ArrayLike,
    *,
    initial_state_dist: ArrayLike | None = None,
) -> float:
    """``mu @ V*_R - mu @ V^pi_R`` under the true reward ``R``: the expected value difference.

    Non-negative (the optimal policy is optimal from every start state); zero exactly when
    ``policy`` is optimal wherever ``mu`` leads. Differences at rounding level are returned
    as zero.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``expected_value_difference(policy, mdp, true_reward)``
        still works, with a ``FutureWarning``.)
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy to score.
    true_reward : array_like
        Any reward :func:`pymc_birl.mdp.planning.reward_matrix` accepts.
    initial_state_dist : array_like (S,), optional
        ``mu`` (default the MDP's).

    Returns
    -------
    float
        The expected value difference, non-negative.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.metrics import expected_value_difference
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> expected_value_difference(mdp, np.array([0, 0]), [0.0, 1.0])  # never goes right
    1.0
    """
    mdp, policy = mdp_first("expected_value_difference", mdp, policy, "policy")
    pi = as_policy_matrix(mdp, policy)
    r = reward_matrix(mdp, true_reward)
    mu = start_distribution(mdp, initial_state_dist)
    v_star, _ = _optimal_values(mdp, r)
    v_pi, _ = policy_evaluation(mdp, r, pi)
    diff = float(mu @ v_star - mu @ v_pi)
    return float(_clip_rounding(np.array(diff), float(np.abs(v_star).max())))


def policy_loss(
    mdp: TabularMDP, policy: ArrayLike, true_reward: ArrayLike, *, ord: float = 1
) -> float:
    """Ramachandran & Amir's policy loss ``||V*_R - V^pi_R||_ord`` over states.

    A vector norm of the per-state value gap (every entry is non-negative), in contrast with
    :func:`expected_value_difference`, which weights the gap by the start distribution.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``policy_loss(policy, mdp, true_reward)`` still works, with a
        ``FutureWarning``.)
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy to score.
    true_reward : array_like
        Any reward :func:`pymc_birl.mdp.planning.reward_matrix` accepts.
    ord : float
        The order of the vector norm (``numpy.linalg.norm``).

    Returns
    -------
    float
        The norm of the value gap.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.metrics import policy_loss
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> policy_loss(mdp, np.array([0, 0]), [0.0, 1.0])  # V* = (1, 2), V^pi = (0, 1)
    2.0
    """
    mdp, policy = mdp_first("policy_loss", mdp, policy, "policy")
    pi = as_policy_matrix(mdp, policy)
    r = reward_matrix(mdp, true_reward)
    v_star, _ = _optimal_values(mdp, r)
    v_pi, _ = policy_evaluation(mdp, r, pi)
    gap = _clip_rounding(v_star - v_pi, float(np.abs(v_star).max()))
    return float(np.linalg.norm(gap, ord=ord))


def expected_value_difference_draws(
    mdp: TabularMDP,
    posterior: Posterior,
    policy: ArrayLike,
    *,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
) -> xr.DataArray:
    """``EVD_k = mu @ V*_{R_k} - mu @ V^pi_{R_k}`` for every posterior draw ``R_k``.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``expected_value_difference_draws(posterior, mdp, policy, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy to score.
    var_name, max_draws, rng
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    initial_state_dist : array_like (S,), optional
        ``mu`` (default the MDP's).

    Returns
    -------
    xarray.DataArray
        Dim ``draw`` (the flattened, possibly thinned samples).
    """
    mdp, posterior = mdp_first("expected_value_difference_draws", mdp, posterior, "posterior")
    pi = as_policy_matrix(mdp, policy)
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mu = start_distribution(mdp, initial_state_dist)
    evd = _evd_of_draws(mdp, draws, pi, mu)
    return xr.DataArray(
        evd, dims=("draw",), coords={"draw": np.arange(evd.size)}, name="expected_value_difference"
    )


def _evd_of_draws(mdp: TabularMDP, draws: np.ndarray, pi: np.ndarray, mu: np.ndarray) -> np.ndarray:
    v_pi = policy_values(mdp, draws, pi, mu)
    v_star = np.empty(draws.shape[0])
    q = None
    for k, r in enumerate(draws):
        v, q = _optimal_values(mdp, r, q_init=q)
        v_star[k] = mu @ v
    return _clip_rounding(v_star - v_pi, float(np.abs(v_star).max()))


def value_at_risk_bound(
    mdp: TabularMDP,
    posterior: Posterior,
    policy: ArrayLike,
    *,
    alpha: float = 0.95,
    delta: float | None = None,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
) -> float:
    """A high-confidence upper bound on the expected value difference of ``policy``.

    Brown & Niekum (2018, "Efficient probabilistic performance bounds for inverse
    reinforcement learning"): under each posterior draw ``R_k`` the policy loses
    ``EVD_k = mu @ V*_{R_k} - mu @ V^pi_{R_k}``; the ``alpha``-value-at-risk of that loss,
    its posterior ``alpha``-quantile, bounds the loss under the true reward with posterior
    probability ``alpha``. Without ``delta`` the bound is the order statistic
    ``EVD_(ceil(alpha n))`` of the ``n`` draws (the empirical quantile, ``numpy.quantile``'s
    ``method="inverted_cdf"``). With ``delta`` it is the smallest order statistic
    ``EVD_(j)`` that exceeds the true ``alpha``-quantile with probability at least
    ``1 - delta`` over the sampling of ``n`` independent draws:
    ``P(Binomial(n, alpha) < j) >= 1 - delta``.

    MCMC draws are correlated; the ``delta`` guarantee assumes independent ones, so thin the
    chains to about their effective sample size first (``max_draws``).

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``value_at_risk_bound(posterior, mdp, policy, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy to bound.
    alpha : float
        Confidence level of the bound, in ``[0, 1)``.
    delta : float, optional
        In ``(0, 1)``: also bound the sampling error of the quantile.
    var_name, max_draws, rng, initial_state_dist
        See :func:`expected_value_difference_draws`.

    Returns
    -------
    float
        The bound on the expected value difference.

    Raises
    ------
    ValueError
        If ``delta`` asks for more confidence than ``n`` draws can give (it needs
        ``alpha ** n <= delta``).

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.metrics import value_at_risk_bound
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [1.0, 0.0]])
    >>> value_at_risk_bound(mdp, draws, np.array([1, 1]), alpha=0.75)  # 3 of 4 draws: 0 loss
    0.0
    """
    mdp, posterior = mdp_first("value_at_risk_bound", mdp, posterior, "posterior")
    alpha = check_alpha(alpha)
    pi = as_policy_matrix(mdp, policy)
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mu = start_distribution(mdp, initial_state_dist)
    evd = np.sort(_evd_of_draws(mdp, draws, pi, mu))
    n = evd.size
    if delta is None:
        j = max(1, int(np.ceil(alpha * n - 1e-9)))
    else:
        delta = float(delta)
        if not 0.0 < delta < 1.0:
            raise ValueError(f"delta must lie in (0, 1), got {delta}")
        js = np.arange(1, n + 1)
        ok = stats.binom.cdf(js - 1, n, alpha) >= 1.0 - delta
        if not ok.any():
            need = int(np.ceil(np.log(delta) / np.log(alpha))) if alpha > 0 else 1
            raise ValueError(
                f"value_at_risk_bound: {n} draws cannot give confidence 1 - delta = "
                f"{1 - delta} for the {alpha}-quantile; at least {need} are needed"
            )
        j = int(js[ok][0])
    return float(evd[j - 1])


def policy_value_draws(
    mdp: TabularMDP,
    posterior: Posterior,
    policy: ArrayLike,
    *,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
) -> xr.DataArray:
    """``mu @ V^pi_{R_k}`` for every posterior draw ``R_k`` (one linear solve for all).

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``policy_value_draws(posterior, mdp, policy, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy to evaluate.
    var_name, max_draws, rng
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    initial_state_dist : array_like (S,), optional
        ``mu`` (default the MDP's).

    Returns
    -------
    xarray.DataArray
        Dim ``draw`` (the flattened, possibly thinned samples), named ``policy_value``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.metrics import policy_value_draws
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> policy_value_draws(mdp, np.array([[0.0, 1.0], [0.0, 2.0]]), np.array([1, 1])).values
    array([1.5, 3. ])
    """
    mdp, posterior = mdp_first("policy_value_draws", mdp, posterior, "posterior")
    pi = as_policy_matrix(mdp, policy)
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mu = start_distribution(mdp, initial_state_dist)
    values = policy_values(mdp, draws, pi, mu)
    return xr.DataArray(
        values, dims=("draw",), coords={"draw": np.arange(values.size)}, name="policy_value"
    )


def conditional_value_at_risk(values: ArrayLike, *, alpha: float) -> float:
    """Mean of the worst ``1 - alpha`` fraction of equally likely ``values``.

    The convention of :func:`pymc_birl.analysis.policy.cvar_policy`; see
    :func:`pymc_birl.analysis.posterior.cvar_of_values`.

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
        If ``values`` contains NaN: the worst fraction of values with some of them unknown
        is unknown, and dropping them would move the tail.

    Examples
    --------
    >>> from pymc_birl.analysis.metrics import conditional_value_at_risk
    >>> conditional_value_at_risk([1.0, 2.0, 3.0, 10.0], alpha=0.5)
    1.5
    """
    y = np.asarray(values, dtype=float).ravel()
    return cvar_of_values(check_no_nan(y, "values", "conditional_value_at_risk"), alpha)


# ---------------------------------------------------------------------- variance split
def value_variance_decomposition(
    mdp: TabularMDP,
    posterior: Posterior,
    policy: ArrayLike,
    *,
    method: Literal["exact", "rollout"] = "exact",
    n_rollouts: int | None = None,
    rng: np.random.Generator | int | None = None,
    horizon: int | None = None,
    var_name: str = "reward",
    max_draws: int | None = None,
    initial_state_dist: ArrayLike | None = None,
) -> xr.Dataset:
    """Split the variance of the discounted return into aleatoric and epistemic parts.

    Let ``G = sum_t gamma^t R(s_t, a_t)`` be the discounted return of one episode that starts
    at ``s_0 ~ mu`` and follows ``policy`` through the stochastic dynamics. By the law of
    total variance over the posterior,

    ``Var(G) = E_R[Var(G | R)] + Var_R(E[G | R])``

    - ``aleatoric = E_R[Var(G | R)]``: the randomness of the start state, of the policy's
      actions and of the transitions, averaged over the posterior; more demonstrations do
      not remove it;
    - ``epistemic = Var_R(E[G | R])``, with ``E[G | R] = mu @ V^pi_R``: the uncertainty about
      the reward; it shrinks as the posterior concentrates.

    The variance over draws treats the draws as the posterior (divisor ``n``), so with
    ``method="exact"`` the two parts add up to the variance of ``G`` under the posterior
    mixture exactly.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``value_variance_decomposition(posterior, mdp, policy, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    policy : DataArray (state, action), array_like (S, A) or (S,) of int
        The policy whose return is split.
    method : {"exact", "rollout"}
        ``"exact"``: ``Var(G | R)`` from the second moment ``M = E[G^2 | s_0 = s]``, which
        solves ``(I - gamma^2 P_pi) M = sum_a pi(a|s) (R^2 + 2 gamma R (T V))`` (two sparse
        factorisations for all draws). ``"rollout"``: Monte Carlo over ``n_rollouts``
        simulated episodes, the same episodes scored under every draw (common random
        numbers), with the unbiased sample variance; ``E[G | R]`` is still exact.
    n_rollouts : int, optional
        Episodes for ``method="rollout"`` (default 1000); an error with ``"exact"``.
    rng : numpy Generator or seed, optional
        Randomness of the rollouts.
    horizon : int, optional
        Rollout length; by default the smallest ``H`` with ``gamma^H < 1e-6`` (episodes also
        end at terminal states).
    var_name, max_draws, initial_state_dist
        See :func:`expected_value_difference_draws` (``rng`` also picks the thinned draws
        when ``max_draws`` is set).

    Returns
    -------
    xarray.Dataset
        Scalars ``aleatoric``, ``epistemic`` and ``total`` (their sum); per draw (dim
        ``draw``) ``value`` (``E[G | R_k]``) and ``return_variance`` (``Var(G | R_k)``).

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.metrics import value_variance_decomposition
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[0.0, 1.0], [0.0, 3.0]])  # reward 1 or 3 in state 1
    >>> out = value_variance_decomposition(mdp, draws, np.array([1, 1]))
    >>> float(out["epistemic"]), float(out["aleatoric"])  # V = (1, 2) or (3, 6), mu uniform
    (2.25, 1.25)
    """
    mdp, posterior = mdp_first("value_variance_decomposition", mdp, posterior, "posterior")
    if method not in ("exact", "rollout"):
        raise ValueError(f"method must be 'exact' or 'rollout', got {method!r}")
    if method == "exact" and n_rollouts is not None:
        raise ValueError("n_rollouts is only used with method='rollout'")
    pi = as_policy_matrix(mdp, policy)
    gen = np.random.default_rng(rng)
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=gen)
    mu = start_distribution(mdp, initial_state_dist)
    n_s, n_a = mdp.n_states, mdp.n_actions
    gamma = mdp.discount
    p_pi = mdp.policy_transitions(pi)
    factor = PolicyFactor(p_pi, gamma)
    r_pi = np.einsum("nsa,sa->sn", draws, pi)  # (S, n)
    v = factor.solve(r_pi)  # (S, n): V^pi for every draw
    value = mu @ v
    attrs: dict[str, Any] = {"method": method}
    if method == "exact":
        t_cont = mdp.continuation_matrix
        tv = np.asarray(t_cont @ v).reshape(n_s, n_a, -1)  # (S, A, n)
        r_sa = np.moveaxis(draws, 0, -1)  # (S, A, n)
        b = np.einsum("sa,san->sn", pi, r_sa**2 + 2.0 * gamma * r_sa * tv)
        second = PolicyFactor(p_pi, gamma**2).solve(b)
        ret_var = np.maximum(mu @ second - value**2, 0.0)
    else:
        n_rollouts = 1000 if n_rollouts is None else int(n_rollouts)
        if n_rollouts < 2:
            raise ValueError(f"n_rollouts must be at least 2, got {n_rollouts}")
        if horizon is None:
            horizon = 1 if gamma == 0 else int(np.ceil(np.log(1e-6) / np.log(gamma)))
        horizon = int(horizon)
        if horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon}")
        visits = _discounted_visits(mdp, pi, mu, n_rollouts, horizon, gen)
        returns = np.asarray(visits @ draws.reshape(draws.shape[0], -1).T)  # (rollouts, n)
        ret_var = returns.var(axis=0, ddof=1)
        attrs.update(n_rollouts=n_rollouts, horizon=horizon)
    aleatoric = float(ret_var.mean())
    epistemic = float(value.var())
    coords = {"draw": np.arange(value.size)}
    return xr.Dataset(
        {
            "aleatoric": aleatoric,
            "epistemic": epistemic,
            "total": aleatoric + epistemic,
            "value": ("draw", value),
            "return_variance": ("draw", ret_var),
        },
        coords=coords,
        attrs=attrs,
    )


def _discounted_visits(
    mdp: TabularMDP,
    pi: np.ndarray,
    mu: np.ndarray,
    n_rollouts: int,
    horizon: int,
    rng: np.random.Generator,
) -> sp.csr_matrix:
    """Sparse ``(n_rollouts, S * A)`` matrix of ``sum_t gamma^t 1[(s_t, a_t) = (s, a)]``."""
    n_s, n_a = mdp.n_states, mdp.n_actions
    t2d = sp.csr_matrix(mdp.transition_matrix_2d)
    # Row r's next-state CDF lives in cum[indptr[r]:indptr[r + 1]], offset by r so that the
    # whole array is sorted and one searchsorted samples every rollout at once.
    row_of_entry = np.repeat(np.arange(t2d.shape[0]), np.diff(t2d.indptr))
    within = np.cumsum(t2d.data) - np.repeat(
        np.concatenate([[0.0], np.cumsum(t2d.data)[t2d.indptr[1:-1] - 1]]), np.diff(t2d.indptr)
    )
    keys = row_of_entry + np.minimum(within, 1.0)
    pi_cdf = np.cumsum(pi, axis=1)
    mu_cdf = np.cumsum(mu)
    terminal = mdp.terminal_mask
    states = np.minimum(np.searchsorted(mu_cdf, rng.random(n_rollouts), side="right"), n_s - 1)
    alive = np.ones(n_rollouts, dtype=bool)
    rows, cols, vals = [], [], []
    weight = 1.0
    idx = np.arange(n_rollouts)
    for _ in range(horizon):
        if not alive.any():
            break
        u = rng.random(n_rollouts)
        actions = np.minimum((u[:, None] >= pi_cdf[states]).sum(axis=1), n_a - 1)
        sa = states * n_a + actions
        rows.append(idx[alive])
        cols.append(sa[alive])
        vals.append(np.full(int(alive.sum()), weight))
        alive = alive & ~terminal[states]
        pos = np.searchsorted(keys, sa + rng.random(n_rollouts), side="left")
        pos = np.clip(pos, t2d.indptr[sa], t2d.indptr[sa + 1] - 1)
        states = t2d.indices[pos]
        weight *= mdp.discount
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n_rollouts, n_s * n_a),
    )


# ---------------------------------------------------------------------- posterior predictive
def action_match_rate(
    mdp: TabularMDP,
    idata: InferenceData,
    demonstrations: Demonstrations | None = None,
    *,
    var_name: str = "actions",
) -> xr.DataArray:
    """Per state, how often a posterior-predictive action equals the demonstrated one.

    For every demonstrated step ``i`` (state ``s_i``, action ``a_i``) the rate of
    ``posterior_predictive[var_name][..., i] == a_i`` over all predictive samples, averaged
    over the steps in each state.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP. (The old order ``action_match_rate(idata, mdp, ...)`` still works, with a
        ``FutureWarning``.)
    idata : arviz.InferenceData
        With ``posterior_predictive[var_name]`` (dims ``chain, draw, step``) and, unless
        ``demonstrations`` is given, ``observed_data[var_name]`` and
        ``constant_data["states"]`` (dim ``step``).
    demonstrations : Demonstrations, optional
        The demonstrated states and actions (they take precedence over ``idata``'s).
    var_name : str
        The observed variable.

    Returns
    -------
    xarray.DataArray
        Dim ``state``; ``NaN`` in states without demonstrations. The coordinate ``n_steps``
        holds the number of demonstrated steps per state.
    """
    mdp, idata = mdp_first("action_match_rate", mdp, idata, "idata")
    groups = idata.groups() if callable(getattr(idata, "groups", None)) else []
    if "posterior_predictive" not in groups:
        raise ValueError(
            "idata has no posterior_predictive group (run pymc.sample_posterior_predictive)"
        )
    pp = idata.posterior_predictive
    if var_name not in pp.data_vars:
        raise KeyError(f"posterior_predictive has no variable {var_name!r} (var_name)")
    da = pp[var_name]
    if "step" not in da.dims:
        raise ValueError(f"posterior_predictive[{var_name!r}] needs a 'step' dim, has {da.dims}")
    sample_dims = [d for d in da.dims if d != "step"]
    pred = np.asarray(da.transpose(*sample_dims, "step").values).reshape(-1, da.sizes["step"])
    if demonstrations is not None:
        demonstrations.validate(mdp)
        states, actions = demonstrations.states, demonstrations.actions
    else:
        if "observed_data" not in groups or var_name not in idata.observed_data:
            raise ValueError(f"idata has no observed_data[{var_name!r}]; pass demonstrations=")
        if "constant_data" not in groups or "states" not in idata.constant_data:
            raise ValueError("idata has no constant_data['states']; pass demonstrations=")
        actions = np.asarray(idata.observed_data[var_name].values).astype(np.int64)
        states = np.asarray(idata.constant_data["states"].values).astype(np.int64)
    if states.shape != (pred.shape[1],) or actions.shape != states.shape:
        raise ValueError(
            f"the posterior predictive has {pred.shape[1]} steps but the demonstrations have "
            f"{states.size} states and {actions.size} actions"
        )
    if states.size and (states.min() < 0 or states.max() >= mdp.n_states):
        raise ValueError("demonstrated states are out of range for mdp")
    per_step = (pred == actions[None, :]).mean(axis=0)
    counts = np.bincount(states, minlength=mdp.n_states)
    sums = np.bincount(states, weights=per_step, minlength=mdp.n_states)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    out = state_dataarray(mdp, rate, name="action_match_rate")
    return out.assign_coords(n_steps=("state", counts))
