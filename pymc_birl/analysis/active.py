"""Active BIRL: where to ask the expert next, scored from posterior reward draws.

Each function takes an MDP and a posterior (anything
:func:`pymc_birl.analysis.posterior.reward_draws` reads: an ``InferenceData`` from any
sampler, an xarray ``Dataset`` or ``DataArray``, or a numpy array of draws) and returns one
score per state, as xarray with a ``state`` dim and the MDP's state coordinates; a larger
score is a more useful query (``score.idxmax("state")`` is the state to ask about).

- :func:`action_entropy`: the entropy of the posterior distribution of the optimal action
  (Lopes, Melo & Montesano 2009).
- :func:`action_information_gain`: the mutual information between the expert's next action
  and the reward, under the model's Boltzmann likelihood (the expected information gain of
  one action query).
- :func:`value_at_risk_scores`: the ``alpha``-value-at-risk of the robot's policy loss when
  started at each state (Brown, Cui & Niekum 2018, ActiveVaR).
- :func:`trajectory_information_gain`: the expected information gain of a whole
  demonstration of ``horizon`` steps from each start state, by nested Monte Carlo, with its
  Monte Carlo standard error (Bajgar et al. 2025).
- :func:`start_distribution_information_gain`: the same for a demonstration whose start
  state is drawn from a distribution (a query over a continuous family of start
  distributions).
- :func:`comparison_information_gain`: the mutual information between the outcome of a
  candidate pairwise comparison of trajectories (Bradley-Terry, Davidson's ties) and the
  reward: which comparison to ask a person for next (preference learning, RLHF).
- :func:`bayesian_optimization`: maximise any such score over a continuous query parameter
  (a start-distribution parameter, an environment parameter ``xi``) with a Gaussian-process
  surrogate and expected improvement, for when scoring every candidate is too expensive.

The draws may carry ``weights`` (non-negative, normalised to sum to one), so that a finite
set of reward hypotheses with prior or posterior probabilities is scored exactly; without
them every draw counts equally. Expectations over the posterior are the weighted sums over
the draws: the scores are exact for the posterior the draws represent, and only
:func:`trajectory_information_gain` adds Monte Carlo error of its own.

The forward solves are batched over the draws: Howard's policy iteration with exact policy
evaluation (one batched dense LU per iteration, for all draws whose policy still changes),
or soft Newton iteration for ``bellman="soft"``. Above ``DENSE_LU_MAX_STATES`` states (200,
where :mod:`pymc_birl.mdp.linalg` switches to sparse LU) each draw is solved on its own with
the sparse planners of :mod:`pymc_birl.mdp.planning`.

Terminal states: a demonstration records no action there (see
:func:`pymc_birl.simulate_demonstrations`), so a query there cannot be
answered and :func:`action_entropy` and :func:`action_information_gain` score them ``0``.
Adding a constant to every reward leaves every score unchanged in MDPs without terminal
states; with terminal states a shift changes the value of ending early, and so the policies.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp
import scipy.stats
import xarray as xr
from numpy.typing import ArrayLike
from scipy.special import logsumexp, xlogy

from pymc_birl.analysis._checks import check_mdp
from pymc_birl.analysis.posterior import (
    Posterior,
    _flatten_dataarray,
    _posterior_dataarray,
    reward_draws,
)
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp.linalg import DENSE_LU_MAX_STATES, PolicyFactor, policy_matrix
from pymc_birl.mdp.planning import (
    ConvergenceError,
    as_policy_matrix,
    policy_iteration,
    soft_policy_iteration,
)
from pymc_birl.mdp.preferences import Preferences

__all__ = [
    "action_entropy",
    "action_information_gain",
    "value_at_risk_scores",
    "trajectory_information_gain",
    "start_distribution_information_gain",
    "bayesian_optimization",
    "comparison_information_gain",
]

Bellman = Literal["hard", "soft"]

# Batched dense solves hold a (draws, S, S) block; above this many states the planners'
# per-draw sparse LU is cheaper than dense S^3 work per draw (on slippery gridworlds with
# 200 draws the two were even at 225 states, and the loop 1.3x faster at 400), the same
# crossover as the planners' own dense/sparse switch.
_BATCH_MAX_STATES = DENSE_LU_MAX_STATES
# Memory of one batched block of (draws, S, S) matrices, or of (trajectories, draws)
# log-likelihoods: the draws are processed in chunks that fit.
_BLOCK_BYTES = 64 * 2**20
_MAX_ITER = 1000


# ---------------------------------------------------------------------- reading the posterior
@dataclass
class _Draws:
    rewards: np.ndarray  # (n, S, A)
    weights: np.ndarray  # (n,), summing to one
    beta: np.ndarray | None  # (n,) inverse temperatures, when asked for


def _check_positive_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _read_draws(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    weights: ArrayLike | None,
    var_name: str,
    max_draws: int | None,
    beta: float | ArrayLike | None = None,
    beta_var_name: str = "beta",
    need_beta: bool = False,
) -> _Draws:
    rewards = reward_draws(mdp=mdp, posterior=posterior, var_name=var_name)
    n = rewards.shape[0]
    if weights is None:
        w = np.full(n, 1.0 / n)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (n,):
            raise ValueError(f"weights must have shape ({n},), one per draw, got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be finite and non-negative")
        if not w.sum() > 0:
            raise ValueError("weights must not all be zero")
        w = w / w.sum()
    betas = _read_beta(posterior, n, beta, beta_var_name) if need_beta else None
    if max_draws is not None:
        max_draws = _check_positive_int(max_draws, "max_draws", 1)
        if max_draws < n:
            index = np.unique(np.round(np.linspace(0, n - 1, max_draws)).astype(np.int64))
            rewards, w = rewards[index], w[index]
            if not w.sum() > 0:
                raise ValueError("weights: every draw that max_draws keeps has weight zero")
            w = w / w.sum()
            betas = None if betas is None else betas[index]
    return _Draws(rewards, w, betas)


def _read_beta(
    posterior: Posterior, n: int, beta: float | ArrayLike | None, beta_var_name: str
) -> np.ndarray:
    if beta is None:
        has_groups = callable(getattr(posterior, "groups", None))
        if not (isinstance(posterior, xr.Dataset) or has_groups):
            raise ValueError(
                "beta: the posterior holds only reward draws; pass beta= (the model's fixed "
                "rationality, or one value per draw)"
            )
        try:
            data = _posterior_dataarray(posterior, beta_var_name)
        except KeyError:
            raise ValueError(
                f"beta: the posterior has no variable {beta_var_name!r} (beta_var_name); pass "
                "beta= (the model's fixed rationality)"
            ) from None
        if not isinstance(data, xr.DataArray):  # pragma: no cover - Datasets give DataArrays
            raise TypeError("beta: could not read the beta draws")
        values = _flatten_beta(data)
    else:
        values = np.asarray(beta, dtype=float)
        if values.ndim == 0:
            values = np.full(n, float(values))
    if values.shape != (n,):
        raise ValueError(
            f"beta must be a scalar or have one value per draw, shape ({n},), got {values.shape}"
        )
    if not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ValueError("beta must be positive and finite (an inverse temperature)")
    return values


def _flatten_beta(da: xr.DataArray) -> np.ndarray:
    if da.ndim == 1 and da.dims[0] not in ("chain", "draw", "sample"):
        return np.asarray(da.values, dtype=float)
    if da.ndim == 0:
        return np.asarray(da.values, dtype=float)
    values, _ = _flatten_dataarray(da.expand_dims("_scalar", axis=-1))
    return values[:, 0]


def _state_scores(mdp: TabularMDP, values: np.ndarray, name: str, **attrs: Any) -> xr.DataArray:
    return xr.DataArray(
        np.asarray(values, dtype=float),
        dims=("state",),
        coords={"state": mdp.coords()["state"]},
        name=name,
        attrs=attrs,
    )


# ---------------------------------------------------------------------- batched forward solves
def _dense_continuation(mdp: TabularMDP) -> np.ndarray:
    t = mdp.continuation_matrix
    # issparse is no type guard: the cast tells mypy that this branch has a sparse matrix
    dense = cast(Any, t).toarray() if sp.issparse(t) else np.asarray(t)
    return dense.reshape(mdp.n_states, mdp.n_actions, mdp.n_states)


def _chunks(n: int, n_states: int) -> list[slice]:
    size = max(1, _BLOCK_BYTES // (8 * n_states * n_states))
    return [slice(i, min(n, i + size)) for i in range(0, n, size)]


def _q_star_draws(mdp: TabularMDP, rewards: np.ndarray) -> np.ndarray:
    """Optimal (hard) Q-values of every draw, shape (n, S, A), by batched policy iteration."""
    n, n_s, n_a = rewards.shape
    if n_s > _BATCH_MAX_STATES:
        out = np.empty_like(rewards)
        q = None
        for k in range(n):
            q = policy_iteration(mdp, rewards[k], q_init=q)
            out[k] = q
        return out
    t3 = _dense_continuation(mdp)
    t2 = t3.reshape(n_s * n_a, n_s)
    gamma = mdp.discount
    rows = np.arange(n_s)
    # warm start: every draw's first policy is greedy in its reward plus the discounted
    # optimal values of the mean reward, usually a few improvements from its optimum
    v_mean = policy_iteration(mdp, rewards.mean(axis=0)).max(axis=1)
    ahead = gamma * (t2 @ v_mean).reshape(n_s, n_a)
    out = np.empty_like(rewards)
    for part in _chunks(n, n_s):
        r = rewards[part]
        actions = np.argmax(r + ahead, axis=2)
        active = np.arange(r.shape[0])
        for _ in range(_MAX_ITER):
            acts = actions[active]
            ra = r[active]
            m = t3[rows[None, :], acts]  # (m, S, S): P_pi of each draw, made I - gamma P_pi
            m *= -gamma
            m.reshape(m.shape[0], -1)[:, :: n_s + 1] += 1.0
            r_pi = np.take_along_axis(ra, acts[:, :, None], axis=2)
            v = np.linalg.solve(m, r_pi)[:, :, 0]
            q = ra + gamma * (t2 @ v.T).T.reshape(-1, n_s, n_a)
            # Howard's improvement with policy_iteration's tie slack, per draw
            best = np.argmax(q, axis=2)
            q_best = np.take_along_axis(q, best[:, :, None], axis=2)[:, :, 0]
            q_now = np.take_along_axis(q, acts[:, :, None], axis=2)[:, :, 0]
            slack = 1e-12 * np.maximum(1.0, np.abs(q).max(axis=(1, 2)))
            improve = q_best > q_now + slack[:, None]
            done = ~improve.any(axis=1)
            idx = np.arange(part.start, part.stop)[active]
            out[idx[done]] = q[done]
            actions[active[~done]] = np.where(improve, best, acts)[~done]
            active = active[~done]
            if active.size == 0:
                break
        else:
            raise ConvergenceError(
                f"policy iteration did not converge in {_MAX_ITER} iterations for some draws"
            )
    return out


def _soft_q_draws(mdp: TabularMDP, rewards: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Soft Q-values of every draw with its own ``beta``, by batched soft Newton iteration."""
    n, n_s, n_a = rewards.shape
    if n_s > _BATCH_MAX_STATES:
        out = np.empty_like(rewards)
        q = None
        for k in range(n):
            q = soft_policy_iteration(mdp, rewards[k], beta=float(beta[k]), q_init=q)
            out[k] = q
        return out
    t3 = _dense_continuation(mdp)
    t2 = t3.reshape(n_s * n_a, n_s)
    gamma = mdp.discount
    # warm start: the soft values of the mean reward at the median beta, a few Newton steps
    # from each draw's fixed point where the posterior is concentrated
    b_mean = float(np.median(beta))
    q_mean = soft_policy_iteration(mdp, rewards.mean(axis=0), beta=b_mean)
    v_start = logsumexp(b_mean * q_mean, axis=1) / b_mean
    out = np.empty_like(rewards)
    for part in _chunks(n, n_s):
        r, b = rewards[part], beta[part][:, None, None]
        m = r.shape[0]
        v = np.tile(v_start, (m, 1))
        last = np.full(m, np.inf)
        active = np.arange(m)
        for _ in range(_MAX_ITER):
            ra, ba, va = r[active], b[active], v[active]
            q = ra + gamma * (t2 @ va.T).T.reshape(-1, n_s, n_a)
            v_new = logsumexp(ba * q, axis=2) / ba[:, :, 0]
            scale = np.maximum(1.0, np.abs(v_new).max(axis=1))
            residual = np.abs(v_new - va).max(axis=1) / scale
            # soft_policy_iteration's stop: the tolerance, or rounding stalls the residual
            done = (residual <= 1e-13) | ((residual < 1e-9) & (residual > 0.5 * last[active]))
            idx = np.arange(part.start, part.stop)[active]
            out[idx[done]] = q[done]
            last[active] = residual
            keep = ~done
            active = active[keep]
            if active.size == 0:
                break
            q, ba, v_new, va = q[keep], ba[keep], v_new[keep], va[keep]
            pi = np.exp(ba * q - (ba[:, :, 0] * v_new)[:, :, None])
            p = np.einsum("msa,sat->mst", pi, t3)
            rhs = v_new - gamma * np.einsum("mst,mt->ms", p, va)
            p *= -gamma  # I - gamma P_pi, in place
            p.reshape(p.shape[0], -1)[:, :: n_s + 1] += 1.0
            v[active] = np.linalg.solve(p, rhs[:, :, None])[:, :, 0]
        else:
            raise ConvergenceError(
                f"soft policy iteration did not converge in {_MAX_ITER} iterations for some draws"
            )
    return out


def _boltzmann_log_policies(
    mdp: TabularMDP, draws: _Draws, bellman: str
) -> tuple[np.ndarray, np.ndarray]:
    """``log pi_k(a | s)`` and ``pi_k(a | s)`` of the model's Boltzmann expert, (n, S, A)."""
    if bellman not in ("hard", "soft"):
        raise ValueError(f"bellman must be 'hard' or 'soft', got {bellman!r}")
    assert draws.beta is not None
    b = draws.beta[:, None, None]
    if bellman == "soft":
        q = _soft_q_draws(mdp, draws.rewards, draws.beta)
    else:
        q = _q_star_draws(mdp, draws.rewards)
    z = b * q
    log_pi = z - logsumexp(z, axis=2, keepdims=True)
    return log_pi, np.exp(log_pi)


def _entropy(p: np.ndarray) -> np.ndarray:
    """Entropy in nats over the last axis, with ``0 log 0 = 0``."""
    return -xlogy(p, p).sum(axis=-1)


# ---------------------------------------------------------------------- the scores
def action_entropy(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    max_draws: int | None = None,
    tie_tol: float = 1e-9,
) -> xr.DataArray:
    """Entropy of the posterior distribution of the optimal action in each state.

    Lopes, Melo & Montesano (2009), "Active learning for reward estimation in inverse
    reinforcement learning": query the state where the posterior is least sure what the
    expert should do. With ``w_k`` the weight of draw ``R_k`` and ``Q*_k`` its optimal
    Q-values, the posterior probability that ``a`` is optimal in ``s`` is

    ``P(a | s) = sum_k w_k 1[a in argmax Q*_k(s, .)] / |argmax Q*_k(s, .)|``,

    where the argmax holds every action whose ``Q*_k`` is within
    ``tie_tol * max(1, max |Q*_k|)`` of the best: a draw's mass is split evenly over its tied
    optimal actions (as in
    :func:`pymc_birl.analysis.policy.optimal_action_probabilities`). The score is
    ``H(s) = -sum_a P(a | s) log P(a | s)``, in nats, between ``0`` (every draw agrees) and
    ``log A``. Terminal states score ``0`` (no action is demonstrated there).

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    weights : array_like (n_draws,), optional
        Non-negative weights of the draws (normalised here); equal weights by default.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    max_draws : int, optional
        Keep at most this many draws, evenly spaced (their weights renormalised).
    tie_tol : float
        Relative margin within which actions count as tied.

    Returns
    -------
    xarray.DataArray
        Dim ``state``, named ``action_entropy``; ``attrs["n_draws"]``.

    Raises
    ------
    ValueError
        For draws of the wrong shape (naming ``posterior``), bad ``weights`` or a negative
        ``tie_tol``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import action_entropy
    >>> mdp = envs.chain(2, slip=0.0)
    >>> draws = np.array([[1.0, 0.0], [0.0, 1.0]])  # go left, or go right
    >>> action_entropy(mdp, draws).values.round(4).tolist()  # log 2 in both states
    [0.6931, 0.6931]
    >>> action_entropy(mdp, draws, weights=[1.0, 0.0]).values.tolist()
    [0.0, 0.0]
    """
    mdp = check_mdp(mdp)
    tie_tol = float(tie_tol)
    if not tie_tol >= 0:
        raise ValueError(f"tie_tol must be non-negative, got {tie_tol}")
    draws = _read_draws(mdp, posterior, weights=weights, var_name=var_name, max_draws=max_draws)
    q = _q_star_draws(mdp, draws.rewards)
    best = q.max(axis=2, keepdims=True)
    margin = tie_tol * np.maximum(1.0, np.abs(q).max(axis=(1, 2)))[:, None, None]
    tied = q >= best - margin
    votes = tied / tied.sum(axis=2, keepdims=True)
    probs = np.einsum("k,ksa->sa", draws.weights, votes)
    h = np.where(mdp.terminal_mask, 0.0, np.maximum(_entropy(probs), 0.0))
    return _state_scores(mdp, h, "action_entropy", n_draws=int(q.shape[0]))


def action_information_gain(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    beta: float | ArrayLike | None = None,
    bellman: Bellman = "hard",
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    beta_var_name: str = "beta",
    max_draws: int | None = None,
) -> xr.DataArray:
    """Expected information gain about the reward from one demonstrated action at each state.

    Under the model's Boltzmann likelihood the expert's action at ``s`` given draw ``R_k`` is
    ``pi_k(. | s) = softmax(beta_k Q_k(s, .))`` (``Q_k`` the hard optimal Q-values, or the
    soft ones for ``bellman="soft"``). The mutual information between that action and the
    reward, under the posterior the weighted draws represent, is

    ``I(s) = H(sum_k w_k pi_k(. | s)) - sum_k w_k H(pi_k(. | s))``

    in nats: how much, in expectation, the answer to "what would you do in ``s``?" would
    shrink the posterior's entropy. It is ``0`` where all draws predict the same action
    distribution, at most ``log A``, and ``0`` at terminal states.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    beta : float or array_like (n_draws,), optional
        The expert's rationality (inverse temperature, positive and finite): the model's
        fixed value, or one per draw. By default it is read per draw from the posterior's
        ``beta_var_name`` variable (a model that infers ``beta``); a posterior without one
        needs ``beta``.
    bellman : {"hard", "soft"}
        The model's Bellman operator (``"soft"`` uses each draw's ``beta`` as its
        temperature too, as :func:`pymc_birl.build_birl_model` does).
    weights : array_like (n_draws,), optional
        Non-negative weights of the draws (normalised here); equal weights by default.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    beta_var_name : str
        The posterior variable holding ``beta``, when ``beta`` is not given.
    max_draws : int, optional
        Keep at most this many draws, evenly spaced (their weights renormalised).

    Returns
    -------
    xarray.DataArray
        Dim ``state``, named ``action_information_gain``; ``attrs["n_draws"]`` and
        ``attrs["bellman"]``.

    Raises
    ------
    ValueError
        For draws of the wrong shape (naming ``posterior``), bad ``weights``, or a missing or
        non-positive ``beta``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import action_information_gain
    >>> mdp = envs.chain(2, slip=0.0)
    >>> draws = np.array([[1.0, 0.0], [0.0, 1.0]])
    >>> action_information_gain(mdp, draws, beta=5.0).values.round(4).tolist()
    [0.6327, 0.6327]
    >>> action_information_gain(mdp, draws[:1], beta=5.0).values.tolist()  # one hypothesis
    [0.0, 0.0]
    """
    mdp = check_mdp(mdp)
    draws = _read_draws(
        mdp,
        posterior,
        weights=weights,
        var_name=var_name,
        max_draws=max_draws,
        beta=beta,
        beta_var_name=beta_var_name,
        need_beta=True,
    )
    log_pi, pi = _boltzmann_log_policies(mdp, draws, bellman)
    # I(s) = sum_k w_k KL(pi_k(. | s) || mixture): the same number as the entropy difference,
    # without cancelling two O(log A) entropies when the gain is small
    log_mixture = logsumexp(log_pi, b=draws.weights[:, None, None], axis=0)
    kl = (pi * (log_pi - log_mixture[None])).sum(axis=2)
    gain = np.maximum(draws.weights @ kl, 0.0)
    gain = np.where(mdp.terminal_mask, 0.0, gain)
    return _state_scores(
        mdp, gain, "action_information_gain", n_draws=int(pi.shape[0]), bellman=bellman
    )


def _check_open_alpha(alpha: float) -> float:
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise TypeError(f"alpha must be a float in (0, 1), got {alpha!r}") from None
    if not 0.0 < value < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {value}")
    return value


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, alpha: float) -> np.ndarray:
    """Per column, the smallest value whose weighted CDF reaches ``alpha`` (inverted CDF)."""
    order = np.argsort(values, axis=0, kind="stable")
    sorted_values = np.take_along_axis(values, order, axis=0)
    cum = np.cumsum(weights[order], axis=0)
    # the slack absorbs the rounding of the cumulative sum (equal weights: ceil(alpha n))
    index = np.argmax(cum >= alpha - 1e-10, axis=0)
    return sorted_values[index, np.arange(values.shape[1])]


def value_at_risk_scores(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    alpha: float = 0.95,
    policy: ArrayLike | xr.DataArray | None = None,
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    max_draws: int | None = None,
) -> xr.DataArray:
    """The ``alpha``-value-at-risk of the robot's policy loss when started at each state.

    ActiveVaR (Brown, Cui & Niekum 2018, "Risk-aware active inverse reinforcement
    learning"): under draw ``R_k`` the robot's policy ``pi`` loses

    ``L_k(s) = V*_{R_k}(s) - V^pi_{R_k}(s) >= 0``

    when started at ``s`` (the draw's optimal value minus the value of ``pi``, both under
    ``R_k``). The score is the ``alpha``-quantile of ``L_k(s)`` over the weighted draws, the
    inverted-CDF quantile ``min {x : sum_k w_k 1[L_k(s) <= x] >= alpha}`` (for equal weights
    the order statistic ``L_(ceil(alpha n))``, the convention of
    :func:`pymc_birl.analysis.metrics.value_at_risk_bound`): with posterior probability
    ``alpha`` the loss from ``s`` is at most the score, so a large score is a state where
    the robot risks most and a demonstration is worth most. Losses at rounding level are
    counted as zero.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    alpha : float
        The quantile, in ``(0, 1)``.
    policy : DataArray (state, action), array_like (S, A) or (S,) of int, optional
        The robot's current policy; by default the optimal policy for the (weighted)
        posterior-mean reward, the mean-reward policy.
    weights : array_like (n_draws,), optional
        Non-negative weights of the draws (normalised here); equal weights by default.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    max_draws : int, optional
        Keep at most this many draws, evenly spaced (their weights renormalised).

    Returns
    -------
    xarray.DataArray
        Dim ``state``, named ``value_at_risk``: non-negative; ``attrs["alpha"]`` and
        ``attrs["n_draws"]``.

    Raises
    ------
    ValueError
        For ``alpha`` outside ``(0, 1)``, draws of the wrong shape (naming ``posterior``),
        bad ``weights`` or a ``policy`` of the wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import value_at_risk_scores
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[0.0, 1.0]] * 3 + [[1.0, 0.0]])  # usually: go right
    >>> value_at_risk_scores(mdp, draws, alpha=0.75).values.tolist()  # 3 of 4 draws: no loss
    [0.0, 0.0]
    >>> value_at_risk_scores(mdp, draws, alpha=0.9).values.tolist()  # the fourth loses 1
    [1.0, 1.0]
    """
    mdp = check_mdp(mdp)
    alpha = _check_open_alpha(alpha)
    draws = _read_draws(mdp, posterior, weights=weights, var_name=var_name, max_draws=max_draws)
    rewards = draws.rewards
    n_s = mdp.n_states
    if policy is None:
        mean_reward = np.einsum("k,ksa->sa", draws.weights, rewards)
        _, actions = policy_iteration(mdp, mean_reward, return_policy=True)
        pi = np.zeros((n_s, mdp.n_actions))
        pi[np.arange(n_s), actions] = 1.0
    else:
        pi = as_policy_matrix(mdp, policy)
    v_star = _q_star_draws(mdp, rewards).max(axis=2)  # (n, S)
    factor = PolicyFactor(policy_matrix(mdp.continuation_matrix, pi), mdp.discount)
    v_pi = factor.solve(np.einsum("sa,ksa->sk", pi, rewards)).T  # (n, S)
    loss = v_star - v_pi
    scale = max(1.0, float(np.abs(v_star).max()))
    loss = np.where(np.abs(loss) <= 1e-10 * scale, 0.0, loss)
    var = _weighted_quantile(loss, draws.weights, alpha)
    return _state_scores(mdp, var, "value_at_risk", alpha=alpha, n_draws=int(loss.shape[0]))


def _check_start_states(mdp: TabularMDP, start_states: ArrayLike) -> np.ndarray:
    starts = np.asarray(start_states)
    if starts.ndim == 0:
        starts = starts[None]
    if starts.ndim != 1 or starts.size == 0:
        raise ValueError(f"start_states must be a 1-d list of states, got shape {starts.shape}")
    if not np.issubdtype(starts.dtype, np.integer):
        raise TypeError(f"start_states must be integer state indices, got dtype {starts.dtype}")
    bad = (starts < 0) | (starts >= mdp.n_states)
    if bad.any():
        raise ValueError(
            f"start_states: state {int(starts[bad][0])} is out of range for an MDP with "
            f"{mdp.n_states} states"
        )
    if np.unique(starts).size != starts.size:
        raise ValueError("start_states must not repeat a state")
    return starts.astype(np.int64)


def _log_mean_exp(x: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``log sum_j weights_j exp(x[:, j])`` per row, in place on ``x`` (which it consumes)."""
    top = x.max(axis=1)
    x -= top[:, None]
    np.exp(x, out=x)
    return np.log(x @ weights) + top


class _Sampler:
    """Vectorised next-state sampling from ``(S * A, S)`` transitions (dense or sparse)."""

    def __init__(self, mdp: TabularMDP) -> None:
        t2d = sp.csr_matrix(mdp.transition_matrix_2d)
        counts = np.diff(t2d.indptr)
        prefix = np.concatenate([[0.0], np.cumsum(t2d.data)])
        within = prefix[1:] - np.repeat(prefix[t2d.indptr[:-1]], counts)
        # row r's CDF offset by r: one sorted array, so one searchsorted samples every row
        self.keys = np.repeat(np.arange(t2d.shape[0]), counts) + np.minimum(within, 1.0)
        self.indptr, self.indices = t2d.indptr, t2d.indices

    def next_states(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        pos = np.searchsorted(self.keys, rows + u, side="left")
        pos = np.clip(pos, self.indptr[rows], self.indptr[rows + 1] - 1)
        return self.indices[pos]


def trajectory_information_gain(
    mdp: TabularMDP,
    posterior: Posterior,
    start_states: ArrayLike,
    *,
    horizon: int,
    n_outer: int = 256,
    beta: float | ArrayLike | None = None,
    bellman: Bellman = "hard",
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    beta_var_name: str = "beta",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> xr.Dataset:
    """Expected information gain of a demonstration of ``horizon`` steps from each start state.

    The expert starts at ``s``, follows its Boltzmann policy ``pi_R`` (as in
    :func:`action_information_gain`) through the MDP's dynamics for ``horizon`` steps or
    until a terminal state, and the trajectory ``tau`` is observed. Its mutual information
    with the reward (Bajgar et al. 2025) is estimated by nested Monte Carlo over the weighted
    draws: for ``i = 1..n_outer`` draw ``k_i`` with probability ``w_k``, simulate
    ``tau_i ~ p(. | R_{k_i}, s)`` and score it under every draw,

    ``EIG(s) = mean_i [log p(tau_i | R_{k_i}) - log sum_j w_j p(tau_i | R_j)]``,

    where ``log p(tau | R_j) = sum_t log pi_j(a_t | s_t)`` (the transition probabilities
    are the same under every draw and cancel). The inner sum is over all draws, so the
    estimator is unbiased for the information gain under the posterior the draws represent;
    its standard error is the outer sample's standard deviation over ``sqrt(n_outer)``. A
    trajectory tells at least as much as its first action, so ``EIG(s)`` is at least
    :func:`action_information_gain` at ``s`` (and equals it in expectation for
    ``horizon=1``).

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    start_states : array_like of int
        The candidate start states (indices, without repeats); ``range(mdp.n_states)``
        scores every state.
    horizon : int
        The number of demonstrated steps, at least 1.
    n_outer : int
        Simulated trajectories per start state, at least 2.
    beta : float or array_like (n_draws,), optional
        The expert's rationality; see :func:`action_information_gain`.
    bellman : {"hard", "soft"}
        The model's Bellman operator; see :func:`action_information_gain`.
    weights : array_like (n_draws,), optional
        Non-negative weights of the draws (normalised here); equal weights by default.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    beta_var_name : str
        The posterior variable holding ``beta``, when ``beta`` is not given.
    max_draws : int, optional
        Keep at most this many draws, evenly spaced (their weights renormalised).
    rng : numpy Generator or seed, optional
        Randomness of the outer draws and the simulated trajectories.

    Returns
    -------
    xarray.Dataset
        Dim ``state`` (the start states, in the order given, with the MDP's state labels and
        a coordinate ``state_index``): ``information_gain`` (nats) and ``standard_error``;
        ``attrs`` hold ``horizon``, ``n_outer``, ``n_draws`` and ``bellman``.

    Raises
    ------
    ValueError
        For ``horizon < 1``, ``n_outer < 2``, a start state out of range or repeated, draws
        of the wrong shape (naming ``posterior``), bad ``weights`` or ``beta``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import trajectory_information_gain
    >>> mdp = envs.chain(3, slip=0.0)
    >>> draws = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> eig = trajectory_information_gain(mdp, draws, [0, 1], horizon=3, beta=5.0, rng=0)
    >>> bool((eig["information_gain"] > 0.5).all()), eig["information_gain"].dims
    (True, ('state',))
    >>> same = trajectory_information_gain(mdp, draws[[0, 0]], [1], horizon=3, beta=5.0)
    >>> float(same["information_gain"][0])  # every draw agrees: nothing to learn
    0.0
    """
    mdp = check_mdp(mdp)
    horizon = _check_positive_int(horizon, "horizon", 1)
    n_outer = _check_positive_int(n_outer, "n_outer", 2)
    starts = _check_start_states(mdp, start_states)
    gen = np.random.default_rng(rng)
    draws = _read_draws(
        mdp,
        posterior,
        weights=weights,
        var_name=var_name,
        max_draws=max_draws,
        beta=beta,
        beta_var_name=beta_var_name,
        need_beta=True,
    )
    log_pi, pi = _boltzmann_log_policies(mdp, draws, bellman)
    n, n_s, n_a = pi.shape
    log_pi_rows = np.ascontiguousarray(log_pi.reshape(n, n_s * n_a).T)  # (S * A, n)
    pi_cdf = np.cumsum(pi, axis=2)
    w_cdf = np.cumsum(draws.weights)
    w_cdf /= w_cdf[-1]
    sampler = _Sampler(mdp)
    terminal = mdp.terminal_mask
    gain = np.empty(starts.size)
    error = np.empty(starts.size)
    per_chunk = max(1, _BLOCK_BYTES // (8 * n * n_outer))
    for lo in range(0, starts.size, per_chunk):
        chunk = starts[lo : lo + per_chunk]
        b = chunk.size * n_outer
        state = np.repeat(chunk, n_outer)
        k = np.minimum(np.searchsorted(w_cdf, gen.random(b), side="right"), n - 1)
        alive = np.ones(b, dtype=bool)
        which, steps = [], []
        for _ in range(horizon):
            alive &= ~terminal[state]
            if not alive.any():
                break
            u = gen.random(b)
            action = np.minimum((u[:, None] >= pi_cdf[k, state]).sum(axis=1), n_a - 1)
            rows = state * n_a + action
            which.append(np.flatnonzero(alive))
            steps.append(rows[alive])
            state = sampler.next_states(rows, gen.random(b))
        # each trajectory's (state, action) counts, times every draw's log-policy: one sparse
        # product gives the log-likelihood of every trajectory under every draw
        ones = np.ones(sum(x.size for x in which))
        index = (np.concatenate(which or [np.zeros(0, np.int64)]),) + (
            np.concatenate(steps or [np.zeros(0, np.int64)]),
        )
        counts = sp.csr_matrix((ones, index), shape=(b, n_s * n_a))
        loglik = np.asarray(counts @ log_pi_rows)  # (b, n)
        own = loglik[np.arange(b), k]
        terms = (own - _log_mean_exp(loglik, draws.weights)).reshape(chunk.size, n_outer)
        gain[lo : lo + chunk.size] = terms.mean(axis=1)
        error[lo : lo + chunk.size] = terms.std(axis=1, ddof=1) / np.sqrt(n_outer)
    labels = mdp.coords()["state"]
    return xr.Dataset(
        {
            "information_gain": ("state", gain),
            "standard_error": ("state", error),
        },
        coords={
            "state": [labels[s] for s in starts],
            "state_index": ("state", starts),
        },
        attrs={"horizon": horizon, "n_outer": n_outer, "n_draws": n, "bellman": bellman},
    )


def start_distribution_information_gain(
    mdp: TabularMDP,
    posterior: Posterior,
    start_dist: ArrayLike,
    *,
    horizon: int,
    n_outer: int = 256,
    beta: float | ArrayLike | None = None,
    bellman: Bellman = "hard",
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    beta_var_name: str = "beta",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> xr.Dataset:
    """Expected information gain of a demonstration whose start state is drawn from ``mu``.

    The start state ``s ~ mu`` is drawn independently of the reward and observed with the
    trajectory, so the information gain is the ``mu``-average of the per-state gains,
    ``EIG(mu) = sum_s mu(s) EIG(s)``. It is estimated by stratification: ``n_outer``
    nested Monte Carlo trajectories from every state of ``mu``'s support
    (:func:`trajectory_information_gain`), combined with the weights ``mu(s)``; the
    standard error is ``sqrt(sum_s mu(s)^2 se(s)^2)``. With a fixed ``rng`` seed and a
    fixed support the per-state estimates are the same from call to call, so the estimate
    is a smooth (linear) function of ``mu``, which suits :func:`bayesian_optimization`
    over a family of start distributions.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP.
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    start_dist : array_like (S,)
        The start-state distribution ``mu``: non-negative, summing to one.
    horizon, n_outer, beta, bellman, weights, var_name, beta_var_name, max_draws, rng
        As for :func:`trajectory_information_gain`.

    Returns
    -------
    xarray.Dataset
        Scalars ``information_gain`` (nats) and ``standard_error``; ``attrs`` as
        :func:`trajectory_information_gain`'s.

    Raises
    ------
    ValueError
        For a ``start_dist`` of the wrong shape, negative, non-finite or not summing to one,
        and the errors of :func:`trajectory_information_gain`.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import start_distribution_information_gain
    >>> mdp = envs.chain(3, slip=0.0)
    >>> draws = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> eig = start_distribution_information_gain(mdp, draws, [0.5, 0.5, 0.0], horizon=3,
    ...                                           beta=5.0, rng=0)
    >>> bool(eig["information_gain"] > 0.5), eig["information_gain"].dims
    (True, ())
    """
    mdp = check_mdp(mdp)
    mu = np.asarray(start_dist, dtype=float)
    if mu.shape != (mdp.n_states,):
        raise ValueError(
            f"start_dist must have one probability per state, shape ({mdp.n_states},), got "
            f"{mu.shape}"
        )
    if not np.all(np.isfinite(mu)) or np.any(mu < 0) or not np.isclose(mu.sum(), 1.0):
        raise ValueError("start_dist must be non-negative and finite and sum to one")
    support = np.flatnonzero(mu > 0)
    eig = trajectory_information_gain(
        mdp,
        posterior,
        support,
        horizon=horizon,
        n_outer=n_outer,
        beta=beta,
        bellman=bellman,
        weights=weights,
        var_name=var_name,
        beta_var_name=beta_var_name,
        max_draws=max_draws,
        rng=rng,
    )
    w = mu[support]
    gain = float(w @ eig["information_gain"].values)
    error = float(np.sqrt(np.sum((w * eig["standard_error"].values) ** 2)))
    return xr.Dataset({"information_gain": gain, "standard_error": error}, attrs=dict(eig.attrs))


# ---------------------------------------------------------------------- Bayesian optimisation
def _matern52(a: np.ndarray, b: np.ndarray, length: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.maximum((((a[:, None, :] - b[None, :, :]) / length) ** 2).sum(-1), 0.0))
    r = np.sqrt(5.0) * d
    return (1.0 + r + r * r / 3.0) * np.exp(-r)


class _GP:
    """A zero-mean GP on standardised outputs: Matern 5/2 with ARD length scales."""

    def __init__(
        self,
        x: np.ndarray,
        y: np.ndarray,
        known_var: np.ndarray,
        restarts: int,
        rng: np.random.Generator,
    ) -> None:
        self.x = x
        self.mean, self.scale = float(y.mean()), float(y.std()) or 1.0
        self.y = (y - self.mean) / self.scale
        self.known = known_var / self.scale**2
        d = x.shape[1]
        # log length scales, log signal variance, log noise variance
        bounds = [(np.log(0.02), np.log(5.0))] * d + [(np.log(0.05), np.log(20.0))]
        bounds += [(np.log(1e-8), np.log(1.0))]
        starts = [np.r_[np.full(d, np.log(0.3)), 0.0, np.log(1e-4)]]
        starts += [np.array([rng.uniform(lo, hi) for lo, hi in bounds]) for _ in range(restarts)]
        best = None
        for theta0 in starts:
            res = scipy.optimize.minimize(self._nll, theta0, method="L-BFGS-B", bounds=bounds)
            if best is None or res.fun < best.fun:
                best = res
        assert best is not None
        self._set(best.x)

    def _factor(self, theta: np.ndarray) -> tuple[Any, np.ndarray]:
        d = self.x.shape[1]
        length, signal, noise = np.exp(theta[:d]), np.exp(theta[d]), np.exp(theta[d + 1])
        k = signal * _matern52(self.x, self.x, length)
        k[np.diag_indices_from(k)] += noise + self.known + 1e-10
        chol = scipy.linalg.cho_factor(k, lower=True)
        return chol, scipy.linalg.cho_solve(chol, self.y)

    def _nll(self, theta: np.ndarray) -> float:
        try:
            chol, alpha = self._factor(theta)
        except np.linalg.LinAlgError:
            return 1e10
        return float(0.5 * self.y @ alpha + np.log(np.diag(chol[0])).sum())

    def _set(self, theta: np.ndarray) -> None:
        d = self.x.shape[1]
        self.length, self.signal = np.exp(theta[:d]), float(np.exp(theta[d]))
        self.noise = float(np.exp(theta[d + 1]))
        self.chol, self.alpha = self._factor(theta)

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and sd of the latent function (original units) at ``x``."""
        ks = self.signal * _matern52(x, self.x, self.length)
        mean = ks @ self.alpha
        v = scipy.linalg.cho_solve(self.chol, ks.T)
        var = np.maximum(self.signal - np.einsum("ij,ji->i", ks, v), 1e-12)
        return self.mean + self.scale * mean, self.scale * np.sqrt(var)


def _expected_improvement(mean: np.ndarray, sd: np.ndarray, best: float, xi: float) -> np.ndarray:
    z = (mean - best - xi) / sd
    return (mean - best - xi) * scipy.stats.norm.cdf(z) + sd * scipy.stats.norm.pdf(z)


def bayesian_optimization(
    objective: Callable[[np.ndarray], Any],
    bounds: ArrayLike,
    *,
    n_init: int = 4,
    n_iter: int = 12,
    xi: float = 0.01,
    n_candidates: int = 1024,
    restarts: int = 3,
    rng: np.random.Generator | int | None = None,
) -> xr.Dataset:
    """Maximise an expensive, possibly noisy score over a box with a GP and expected improvement.

    For query spaces too large or continuous to score exhaustively (Bajgar et al. 2025): a
    parameter ``x`` of the query (the centre of a start-state distribution, an environment
    parameter ``xi``) whose score, e.g. :func:`start_distribution_information_gain`, costs
    a nested Monte Carlo run. After ``n_init`` space-filling evaluations (a scrambled Sobol
    design), each of ``n_iter`` steps fits a Gaussian-process surrogate to the scores so far
    (zero mean on standardised scores, Matern 5/2 kernel with one length scale per
    dimension, signal and noise variance by maximum marginal likelihood; a score's own
    standard error, when the objective returns one, enters as known noise) and evaluates
    the point of largest expected improvement over the best posterior mean at an evaluated
    point, ``EI(x) = E[max(f(x) - f_best - xi, 0)]``, found on ``n_candidates`` Sobol
    points and polished by L-BFGS-B. The result's ``x_best`` is the evaluated point of
    largest GP posterior mean (with noisy scores the largest observation overrates its
    point).

    The surrogate is written on scipy, not on ``pymc.gp``: each step refits a GP to a few
    dozen points, which scipy does in milliseconds, while a PyMC model would be compiled
    (seconds) per step; the hyperparameters' point estimate is the usual choice in Bayesian
    optimisation.

    Parameters
    ----------
    objective : callable
        ``objective(x)`` for ``x`` an array of shape ``(d,)``: a float, or a pair
        ``(value, standard_error)`` (a Dataset with ``information_gain`` and
        ``standard_error``, as the scores return, works too). Larger is better.
    bounds : array_like (d, 2)
        The lower and upper bound of each dimension (a pair for ``d = 1``).
    n_init : int
        Initial space-filling evaluations, at least 2.
    n_iter : int
        Evaluations chosen by expected improvement, at least 0.
    xi : float
        The improvement margin, in units of the scores' standard deviation; larger explores
        more.
    n_candidates : int
        Sobol candidates on which the expected improvement is maximised per step.
    restarts : int
        Random restarts of the hyperparameter fit (after one default start).
    rng : numpy Generator or seed, optional
        Randomness of the designs and the restarts.

    Returns
    -------
    xarray.Dataset
        ``x`` (dims ``evaluation``, ``parameter``), ``value`` and ``standard_error``
        (``evaluation``; the order of evaluation, ``n_init + n_iter`` of them), ``x_best``
        (``parameter``), ``value_best`` (the GP posterior mean there) and ``gp_mean``
        (``evaluation``, the final surrogate's mean at the evaluated points).

    Raises
    ------
    ValueError
        For bad ``bounds`` (naming the dimension), ``n_init < 2``, ``n_iter < 0`` or an
        objective value that is not finite.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl.analysis.active import bayesian_optimization
    >>> res = bayesian_optimization(lambda x: -(x[0] - 0.3) ** 2, [0.0, 1.0], n_iter=8,
    ...                             rng=0)
    >>> bool(abs(float(res["x_best"][0]) - 0.3) < 0.05), res.sizes["evaluation"]
    (True, 12)
    """
    box = np.atleast_2d(np.asarray(bounds, dtype=float))
    if box.ndim != 2 or box.shape[1] != 2:
        raise ValueError(f"bounds must be (low, high) pairs, shape (d, 2), got {box.shape}")
    for i, (lo, hi) in enumerate(box):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds: dimension {i} needs finite low < high, got ({lo}, {hi})")
    n_init = _check_positive_int(n_init, "n_init", 2)
    n_iter = _check_positive_int(n_iter, "n_iter", 0)
    n_candidates = _check_positive_int(n_candidates, "n_candidates", 1)
    restarts = _check_positive_int(restarts, "restarts", 0)
    if not callable(objective):
        raise TypeError(f"objective must be callable, got {objective!r}")
    gen = np.random.default_rng(rng)
    d = box.shape[0]
    low, width = box[:, 0], box[:, 1] - box[:, 0]

    def sobol(n: int) -> np.ndarray:
        engine = scipy.stats.qmc.Sobol(d, scramble=True, seed=gen)
        with warnings.catch_warnings():  # balance needs n = 2^m; any n fills the box well
            warnings.filterwarnings("ignore", "The balance properties", UserWarning)
            return engine.random(n)

    def evaluate(u: np.ndarray) -> tuple[float, float]:
        out = objective(low + width * u)
        if isinstance(out, xr.Dataset):
            out = (out["information_gain"], out["standard_error"])
        if isinstance(out, tuple | list):
            value, se = float(out[0]), float(out[1])
        else:
            value, se = float(out), 0.0
        if not (np.isfinite(value) and np.isfinite(se) and se >= 0):
            raise ValueError(f"objective returned {out!r} at {low + width * u}; need finite")
        return value, se

    us = list(sobol(n_init))
    results = [evaluate(u) for u in us]
    gp = None
    for _ in range(n_iter + 1):
        x = np.array(us)
        y = np.array([r[0] for r in results])
        var = np.array([r[1] ** 2 for r in results])
        gp = _GP(x, y, var, restarts, gen)
        if len(us) == n_init + n_iter:
            break
        mean_at, _ = gp.predict(x)
        best = float(mean_at.max())
        margin = xi * gp.scale

        def neg_ei(u: np.ndarray, gp: _GP = gp, best: float = best, m: float = margin) -> float:
            mu, sd = gp.predict(u[None, :])
            return -float(_expected_improvement(mu, sd, best, m)[0])

        cand = sobol(n_candidates)
        mu, sd = gp.predict(cand)
        ei = _expected_improvement(mu, sd, best, margin)
        top = cand[np.argsort(-ei)[:3]]
        polished = [
            scipy.optimize.minimize(neg_ei, u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * d)
            for u0 in top
        ]
        u_next = min(polished, key=lambda r: r.fun).x
        us.append(np.clip(u_next, 0.0, 1.0))
        results.append(evaluate(us[-1]))
    assert gp is not None
    x = np.array(us)
    gp_mean, _ = gp.predict(x)
    i_best = int(np.argmax(gp_mean))
    params = np.arange(d)
    return xr.Dataset(
        {
            "x": (("evaluation", "parameter"), low + width * x),
            "value": ("evaluation", np.array([r[0] for r in results])),
            "standard_error": ("evaluation", np.array([r[1] for r in results])),
            "gp_mean": ("evaluation", gp_mean),
            "x_best": ("parameter", low + width * x[i_best]),
            "value_best": float(gp_mean[i_best]),
        },
        coords={"evaluation": np.arange(len(us)), "parameter": params},
        attrs={"n_init": n_init, "n_iter": n_iter, "xi": float(xi), "kernel": "matern52"},
    )


# ---------------------------------------------------------------------- comparisons
def _candidate_rows(candidates: ArrayLike, ids: np.ndarray | None, n: int) -> np.ndarray:
    arr = np.asarray(candidates)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ValueError(f"candidates must have shape (C, 2) with C >= 1, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"candidates must hold integer trajectories, got dtype {arr.dtype}")
    if ids is not None:
        index_of = {int(v): k for k, v in enumerate(ids)}
        for k, pair in enumerate(arr.tolist()):
            for v in pair:
                if v not in index_of:
                    raise ValueError(
                        f"candidates[{k}] = {tuple(pair)} names trajectory {v}, which is not "
                        "among the preferences' trajectory ids"
                    )
        arr = np.vectorize(index_of.__getitem__, otypes=[np.int64])(arr)
    bad = np.flatnonzero(((arr < 0) | (arr >= n)).any(axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"candidates[{k}] = {tuple(arr[k].tolist())} is outside [0, {n})")
    same = np.flatnonzero(arr[:, 0] == arr[:, 1])
    if same.size:
        raise ValueError(f"candidates[{int(same[0])}] compares a trajectory with itself")
    return arr.astype(np.int64)


def comparison_information_gain(
    mdp: TabularMDP,
    posterior: Posterior,
    preferences_or_counts: Preferences | ArrayLike,
    candidates: ArrayLike,
    *,
    beta: float | ArrayLike | None = None,
    tie_strength: float | None = None,
    discount: float | None = None,
    weights: ArrayLike | None = None,
    var_name: str = "reward",
    beta_var_name: str = "beta",
    max_draws: int | None = None,
) -> xr.DataArray:
    """Expected information gain about the reward from each candidate pairwise comparison.

    Under the Bradley-Terry likelihood of
    :func:`pymc_birl.model.preferences.build_preference_model` the outcome of comparing
    trajectories ``i`` and ``j`` given draw ``R_k`` has the probabilities
    ``p_k = softmax(beta_k [G_i, G_j])`` (with ``tie_strength`` ``nu``, Davidson's third
    outcome with logit ``log nu + beta_k (G_i + G_j) / 2``), ``G = counts . R_k`` the
    discounted returns. The mutual information between the outcome and the reward, under
    the weighted draws, is

    ``I(i, j) = H(sum_k w_k p_k) - sum_k w_k H(p_k)``

    in nats: ``0`` when every draw predicts the same outcome probabilities, at most
    ``log 2`` (``log 3`` with ties). The comparison to ask for next is the argmax.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP (it turns state rewards and feature weights into state-action rewards).
    posterior : InferenceData, Dataset, DataArray or array_like
        The reward draws; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    preferences_or_counts : Preferences or array_like (T, S) or (T, S, A)
        The trajectories that may be compared: a
        :class:`~pymc_birl.mdp.preferences.Preferences` (its comparisons are not used), or
        their discounted visitation counts per state or per state-action, so that
        ``G_t = sum counts[t] * R``.
    candidates : array_like of int, shape (C, 2)
        The comparisons ``(i, j)`` to score: trajectory ids of the ``Preferences``
        (as its ``comparisons`` take them), or rows of the counts.
    beta : float or array_like (n_draws,), optional
        The rationality of the person comparing (inverse temperature): the model's fixed
        value or one per draw; by default read per draw from ``beta_var_name``.
    tie_strength : float, optional
        Davidson's ``nu > 0`` when the person may answer "tie"; None: two outcomes.
    discount : float, optional
        The discount of the returns when ``preferences_or_counts`` is a ``Preferences``
        (default ``mdp.discount``).
    weights : array_like (n_draws,), optional
        Non-negative weights of the draws (normalised here); equal weights by default.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    beta_var_name : str
        The posterior variable holding ``beta``, when ``beta`` is not given.
    max_draws : int, optional
        Keep at most this many draws, evenly spaced (their weights renormalised).

    Returns
    -------
    xarray.DataArray
        Dim ``candidate`` (coords ``0..C-1``, with ``first`` and ``second`` the compared
        trajectories as given), named ``comparison_information_gain``;
        ``attrs["n_draws"]``.

    Raises
    ------
    ValueError
        For candidates that are not (C, 2), name an unknown trajectory or the same one twice;
        counts of the wrong shape; state counts with a reward that depends on the action; bad
        ``weights``, ``beta`` or ``tie_strength``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.active import comparison_information_gain
    >>> mdp = envs.chain(3)
    >>> counts = np.eye(3)  # trajectory t visits state t once
    >>> draws = np.array([[0.0, 1.0, 2.0], [0.0, 2.0, 1.0]])  # is state 1 or 2 better?
    >>> comparison_information_gain(mdp, draws, counts, [(0, 1), (1, 2)],
    ...                             beta=5.0).values.round(3).tolist()
    [0.002, 0.653]
    """
    mdp = check_mdp(mdp)
    draws = _read_draws(
        mdp,
        posterior,
        weights=weights,
        var_name=var_name,
        max_draws=max_draws,
        beta=beta,
        beta_var_name=beta_var_name,
        need_beta=True,
    )
    rewards = draws.rewards  # (n, S, A)
    if isinstance(preferences_or_counts, Preferences):
        prefs = preferences_or_counts
        counts = prefs.counts(
            mdp, reward_kind="state_action" if prefs.has_actions else "state", discount=discount
        )
        ids: np.ndarray | None = prefs.trajectory_ids
    else:
        counts = np.asarray(preferences_or_counts, dtype=float)
        ids = None
    if counts.ndim == 2 and counts.shape[1] == mdp.n_states:
        if not np.allclose(rewards, rewards[:, :, :1]):
            raise ValueError(
                "preferences_or_counts: state counts cannot give the returns of a reward that "
                "depends on the action; give state-action counts (T, S, A) or trajectories "
                "with actions"
            )
        returns = np.einsum("ts,ns->nt", counts, rewards[:, :, 0])
    elif counts.shape[1:] == (mdp.n_states, mdp.n_actions):
        returns = np.einsum("tsa,nsa->nt", counts, rewards)
    else:
        raise ValueError(
            f"preferences_or_counts must be counts of shape (T, {mdp.n_states}) or (T, "
            f"{mdp.n_states}, {mdp.n_actions}), got {counts.shape}"
        )
    pairs = _candidate_rows(candidates, ids, counts.shape[0])
    assert draws.beta is not None  # need_beta
    b = draws.beta[:, None]
    first, second = b * returns[:, pairs[:, 0]], b * returns[:, pairs[:, 1]]  # (n, C)
    logits = [first, second]
    if tie_strength is not None:
        nu = float(tie_strength)
        if not (np.isfinite(nu) and nu > 0):
            raise ValueError(f"tie_strength must be positive and finite, got {tie_strength!r}")
        logits.append(np.log(nu) + (first + second) / 2)
    z = np.stack(logits, axis=-1)  # (n, C, outcomes)
    log_p = z - logsumexp(z, axis=-1, keepdims=True)
    log_mixture = logsumexp(log_p, b=draws.weights[:, None, None], axis=0)
    # I = sum_k w_k KL(p_k || mixture), as in action_information_gain
    kl = (np.exp(log_p) * (log_p - log_mixture[None])).sum(axis=-1)
    gain = np.maximum(draws.weights @ kl, 0.0)
    given = np.asarray(candidates)
    return xr.DataArray(
        gain,
        dims=("candidate",),
        coords={
            "candidate": np.arange(gain.size),
            "first": ("candidate", given[:, 0]),
            "second": ("candidate", given[:, 1]),
        },
        name="comparison_information_gain",
        attrs={"n_draws": int(rewards.shape[0])},
    )
