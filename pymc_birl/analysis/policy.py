"""Policies from a reward posterior: mean-reward, Bayes-optimal and risk-sensitive (CVaR).

Every function takes a :class:`~pymc_birl.TabularMDP` and then the posterior (see
:func:`pymc_birl.analysis.posterior.reward_draws` for what is accepted), and returns a policy as an
:class:`xarray.DataArray` with dims ``("state", "action")`` and the MDP's coordinates: entry
``(s, a)`` is the probability ``pi(a | s)`` of taking action ``a`` in state ``s``; rows sum to
one. Scalars that describe the policy (its posterior expected value, its CVaR, solve times) are
in the DataArray's ``attrs``.

Values are expected discounted returns from the MDP's start distribution,
``V^pi(R) = mu @ V^pi_R`` with ``mu = mdp.initial_state_dist`` (or the ``initial_state_dist``
argument where one is offered), terminal states paying their reward once.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
import scipy.sparse as sp
import xarray as xr
from numpy.typing import ArrayLike
from scipy.optimize import OptimizeWarning, linprog

from pymc_birl.analysis._checks import check_alpha
from pymc_birl.analysis.posterior import (
    Posterior,
    cvar_of_values,
    policy_dataarray,
    policy_values,
    reward_draws,
    start_distribution,
)
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.planning import policy_iteration, state_action_occupancy

__all__ = [
    "mean_reward_policy",
    "bayes_optimal_policy",
    "optimal_action_probabilities",
    "cvar_policy",
    "cvar_tradeoff",
]

_log = logging.getLogger("pymc_birl")

LPMethod = Literal["auto", "highs", "highs-ds", "highs-ipm"]

# Above this many LP columns HiGHS's interior-point solver (with crossover to a vertex) beats
# its simplex on occupancy LPs: at 100 gridworld states 0.11 s against 0.17 s, at 400 states
# 0.56 s against 1.7 s, at 1000 states with state-action draws several times faster.
_IPM_ABOVE_COLUMNS = 400


def _optimal_policy(mdp: TabularMDP, reward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q, actions = policy_iteration(mdp, reward, return_policy=True)
    policy = np.zeros_like(q)
    policy[np.arange(mdp.n_states), actions] = 1.0
    return policy, q


def mean_reward_policy(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    var_name: str = "reward",
    initial_state_dist: ArrayLike | None = None,
) -> xr.DataArray:
    """The optimal policy for the posterior-mean reward (the notes' "practical shortcut").

    The posterior mean of the sampled variable is taken first (state rewards, state-action
    rewards or feature weights ``w``; for weights the reward is ``feature_matrix @ E[w]``),
    then the MDP is solved for it by policy iteration.

    Why this is the Bayes-optimal policy (the linear case): for a fixed policy ``pi`` the value
    ``V^pi_R = (I - gamma P_pi)^{-1} r_pi`` is a linear function of the reward ``R``, and the
    reward is a linear function of what was sampled. So for every state
    ``E_R[V^pi_R(s)] = V^pi_{E[R]}(s)``: the posterior expected value of *any* policy, stochastic
    or not, is its value under the mean reward. Maximising ``E_R[mu @ V^pi_R]`` over policies is
    therefore the ordinary MDP with reward ``E[R]``, whose optimal deterministic policy is
    optimal from every start state at once, hence for every start distribution ``mu``. This
    needs known dynamics and a reward linear in the sampled parameters; it fails, for
    example, for a posterior over log-rewards averaged on the log scale, or when the
    transitions are uncertain too.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP to act in. (The old order ``mean_reward_policy(posterior, mdp, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    var_name : str
        The posterior variable holding the reward (or feature weights).
    initial_state_dist : array_like (S,), optional
        Start distribution for the reported ``expected_value`` (default the MDP's).

    Returns
    -------
    xarray.DataArray
        Dims ``("state", "action")``: a deterministic (one-hot) policy, the first maximising
        action where several tie. ``attrs["expected_value"]`` is the posterior expected value
        ``E_R[mu @ V^pi_R]``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.policy import mean_reward_policy
    >>> mdp = envs.chain(3, slip=0.0)
    >>> draws = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]])  # two posterior draws
    >>> pi = mean_reward_policy(mdp, draws)
    >>> pi.dims, pi.argmax("action").values.tolist()  # always move right
    (('state', 'action'), [1, 1, 1])
    """
    mdp, posterior = mdp_first("mean_reward_policy", mdp, posterior, "posterior")
    draws = reward_draws(mdp, posterior, var_name=var_name)
    mean_reward = draws.mean(axis=0)
    pi, _ = _optimal_policy(mdp, mean_reward)
    mu = start_distribution(mdp, initial_state_dist)
    value = float(policy_values(mdp, mean_reward[None], pi, mu)[0])
    return policy_dataarray(
        mdp,
        pi,
        name="mean_reward_policy",
        attrs={"expected_value": value, "n_draws": int(draws.shape[0])},
    )


def bayes_optimal_policy(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
) -> xr.DataArray:
    """``argmax_pi E_R[mu @ V^pi_R]`` over all stochastic policies, exactly (tabular MDPs).

    The expectation is over the posterior draws (each weighted equally) and ``mu`` is the
    start distribution. Because ``mu @ V^pi_R`` is linear in ``R`` for a fixed ``pi``, the
    objective equals ``mu @ V^pi_{Rbar}`` with ``Rbar`` the mean of the draws' state-action
    rewards, and one policy iteration for ``Rbar`` gives a maximiser that is deterministic and
    optimal for every ``mu`` (see :func:`mean_reward_policy`, which is the same policy whenever
    the reward is linear in the sampled variable, as it is for every parametrisation
    :func:`~pymc_birl.analysis.posterior.reward_draws` accepts). No search over policies is needed.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP to act in. (The old order ``bayes_optimal_policy(posterior, mdp, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    var_name, max_draws, rng
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    initial_state_dist : array_like (S,), optional
        Start distribution of the objective (default the MDP's); it changes the reported
        value, not the policy.

    Returns
    -------
    xarray.DataArray
        Dims ``("state", "action")``, one-hot. ``attrs["expected_value"]`` is the maximum
        ``E_R[mu @ V^pi_R]``.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.policy import bayes_optimal_policy
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[1.0, 0.0], [-3.0, 0.0]])  # state 0 is good or very bad
    >>> pi = bayes_optimal_policy(mdp, draws)
    >>> pi.argmax("action").values.tolist()  # go right, to the safe state 1
    [1, 1]
    >>> round(pi.attrs["expected_value"], 3)  # start uniform: -1 * 1/2 from state 0
    -0.5
    """
    mdp, posterior = mdp_first("bayes_optimal_policy", mdp, posterior, "posterior")
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mean_reward = draws.mean(axis=0)
    pi, _ = _optimal_policy(mdp, mean_reward)
    mu = start_distribution(mdp, initial_state_dist)
    value = float(policy_values(mdp, draws, pi, mu).mean())
    return policy_dataarray(
        mdp,
        pi,
        name="bayes_optimal_policy",
        attrs={"expected_value": value, "n_draws": int(draws.shape[0])},
    )


def optimal_action_probabilities(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    tie_tol: float = 1e-9,
) -> xr.DataArray:
    """The posterior probability that each action is optimal in each state.

    For every draw the MDP is solved (policy iteration, warm-started from the previous draw)
    and each state's optimal action gets one vote; actions whose ``Q*`` is within
    ``tie_tol * max(1, |Q*|)`` of the best split the vote equally.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP to act in. (The old order ``optimal_action_probabilities(posterior, mdp, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    var_name, max_draws, rng
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    tie_tol : float
        Relative margin within which actions count as tied.

    Returns
    -------
    xarray.DataArray
        Dims ``("state", "action")``, rows summing to one. It is not a policy that maximises
        anything; it shows how sure the posterior is about the expert's choice.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.policy import optimal_action_probabilities
    >>> mdp = envs.chain(2, slip=0.0)
    >>> draws = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
    >>> optimal_action_probabilities(mdp, draws).sel(action="right").values.round(3).tolist()
    [0.667, 0.667]
    """
    mdp, posterior = mdp_first("optimal_action_probabilities", mdp, posterior, "posterior")
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    votes = np.zeros((mdp.n_states, mdp.n_actions))
    q = None
    for r in draws:
        q = policy_iteration(mdp, r, q_init=q)
        best = q.max(axis=1, keepdims=True)
        tied = q >= best - tie_tol * max(1.0, float(np.abs(q).max()))
        votes += tied / tied.sum(axis=1, keepdims=True)
    return policy_dataarray(
        mdp,
        votes / draws.shape[0],
        name="optimal_action_probability",
        attrs={"n_draws": int(draws.shape[0])},
    )


# ---------------------------------------------------------------------- CVaR (BROIL)
@dataclass
class _CVaRSolution:
    policy: np.ndarray
    lp_objective: float
    value_at_risk: float
    values: np.ndarray  # mu @ V^pi_{R_k} of the returned policy, per draw (exact evaluation)
    build_time: float
    solve_time: float
    rounds: int
    active: np.ndarray
    method: str


class _CVaRProblem:
    """The BROIL linear programme over occupancy measures, for fixed draws and start dist.

    Variables (state-action rewards): ``u`` (S*A, >= 0), ``sigma`` (free), ``z`` (one per
    draw in the active set, >= 0). With state-only rewards a copy ``d(s) = sum_a u(s, a)``
    (S, >= 0) carries the draws' rewards, so that each draw's row has S rather than S*A
    nonzeros.

        max  lam * mean_k (R_k . u) + (1 - lam) * (sigma - sum_k z_k / ((1 - alpha) n))
        s.t. sum_a u(s, a) - gamma sum_{s', a'} T_c(s', a', s) u(s', a') = mu(s)
             z_k >= sigma - R_k . u,   k = 1..n

    ``T_c`` is the continuation matrix (terminal rows zero), so ``R . u = mu @ V^pi_R``.
    """

    def __init__(self, mdp: TabularMDP, draws: np.ndarray, mu: np.ndarray) -> None:
        t0 = time.perf_counter()
        n, n_s, n_a = draws.shape
        self.mdp, self.mu, self.n = mdp, mu, n
        self.n_s, self.n_a = n_s, n_a
        self.flat = draws.reshape(n, n_s * n_a)
        self.state_only = bool(np.all(draws == draws[:, :, :1]))
        self.rewards = draws[:, :, 0] if self.state_only else self.flat  # (n, S) or (n, S*A)
        t_cont = sp.csr_matrix(mdp.continuation_matrix)
        sum_a = sp.kron(sp.identity(n_s, format="csr"), np.ones((1, n_a)), format="csr")
        self.flow = sp.csr_matrix(sum_a - mdp.discount * t_cont.T)
        self.sum_a = sum_a
        self.n_u = n_s * n_a
        self.n_d = n_s if self.state_only else 0
        self.build_time = time.perf_counter() - t0

    def _columns(self) -> int:
        return self.n_u + self.n_d

    def solve(
        self,
        alpha: float,
        lam: float,
        *,
        active: np.ndarray | None,
        lazy: bool,
        method: str,
        options: dict[str, Any] | None,
    ) -> _CVaRSolution:
        t_build = self.build_time
        n = self.n
        if lam >= 1.0:
            active = np.zeros(0, dtype=np.int64)
        elif not lazy or active is None:
            active = np.arange(n)
        else:
            active = np.asarray(active, dtype=np.int64)
        if method == "auto":
            method = "highs-ipm" if self._columns() > _IPM_ABOVE_COLUMNS else "highs"
        solve_time, rounds = 0.0, 0
        while True:
            rounds += 1
            t0 = time.perf_counter()
            c, a_ub, b_ub, a_eq, b_eq, bounds = self._lp(alpha, lam, active)
            t1 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OptimizeWarning)
                res = linprog(
                    c,
                    A_ub=a_ub,
                    b_ub=b_ub,
                    A_eq=a_eq,
                    b_eq=b_eq,
                    bounds=bounds,
                    method=method,
                    options=dict(options or {}),
                )
            t2 = time.perf_counter()
            t_build += t1 - t0
            solve_time += t2 - t1
            if res.status != 0:
                raise RuntimeError(
                    f"cvar_policy: the linear programme was not solved (HiGHS status "
                    f"{res.status}: {res.message})"
                )
            x = res.x
            u = np.clip(x[: self.n_u], 0.0, None)
            y = self.flat @ u
            if active.size == 0:
                break
            sigma = float(x[self._columns()])
            tol = 1e-7 * max(1.0, abs(sigma))
            violated = np.flatnonzero(y < sigma - tol)
            new = np.setdiff1d(violated, active)
            if new.size == 0:
                break
            _log.debug("cvar_policy: round %d adds %d draw constraints", rounds, new.size)
            active = np.union1d(active, new)
        u = u.reshape(self.n_s, self.n_a)
        pi = _policy_from_occupancy(u)
        values = policy_values(self.mdp, self.flat.reshape(n, self.n_s, self.n_a), pi, self.mu)
        var = float(x[self._columns()]) if active.size else float("nan")
        _log.info(
            "cvar_policy: %d states, %d draws (%d as constraints, %d rounds), %s: "
            "LP built in %.3g s, solved in %.3g s",
            self.n_s,
            n,
            active.size,
            rounds,
            method,
            t_build,
            solve_time,
        )
        return _CVaRSolution(
            policy=pi,
            lp_objective=-float(res.fun),
            value_at_risk=var,
            values=values,
            build_time=t_build,
            solve_time=solve_time,
            rounds=rounds,
            active=active,
            method=method,
        )

    def _lp(self, alpha: float, lam: float, active: np.ndarray) -> tuple[Any, ...]:
        n, n_s, n_u, n_d = self.n, self.n_s, self.n_u, self.n_d
        k = active.size
        n_cols = n_u + n_d + (1 + k if k else 0)
        mean_r = self.rewards.mean(axis=0)
        c = np.zeros(n_cols)
        if self.state_only:
            c[n_u : n_u + n_d] = -lam * mean_r
            eq_blocks = [
                sp.hstack([self.flow, sp.csr_matrix((n_s, n_cols - n_u))]),
                sp.hstack(
                    [-self.sum_a, sp.identity(n_s), sp.csr_matrix((n_s, n_cols - n_u - n_d))]
                ),
            ]
            b_eq = np.concatenate([self.mu, np.zeros(n_s)])
        else:
            c[:n_u] = -lam * mean_r
            eq_blocks = [sp.hstack([self.flow, sp.csr_matrix((n_s, n_cols - n_u))])]
            b_eq = self.mu
        a_eq = sp.vstack(eq_blocks, format="csr")
        bounds: list[tuple[float | None, float | None]] = [(0.0, None)] * (n_u + n_d)
        if not k:
            return c, None, None, a_eq, b_eq, bounds
        c[n_u + n_d] = -(1.0 - lam)
        c[n_u + n_d + 1 :] = (1.0 - lam) / ((1.0 - alpha) * n)
        r_rows = sp.csr_matrix(-self.rewards[active])
        left = sp.hstack([sp.csr_matrix((k, n_u)), r_rows]) if self.state_only else r_rows
        a_ub = sp.hstack([left, np.ones((k, 1)), -sp.identity(k)], format="csr")
        bounds += [(None, None)] + [(0.0, None)] * k
        return c, a_ub, np.zeros(k), a_eq, b_eq, bounds


def _policy_from_occupancy(u: np.ndarray) -> np.ndarray:
    """``pi(a | s) = u(s, a) / sum_a u(s, a)``; uniform where the occupancy is zero."""
    d = u.sum(axis=1)
    reached = d > 1e-12 * max(float(d.sum()), 1e-300)
    pi = np.full_like(u, 1.0 / u.shape[1])
    pi[reached] = u[reached] / d[reached, None]
    return pi


def _check_lam(lam: float) -> float:
    try:
        value = float(lam)
    except (TypeError, ValueError):
        raise TypeError(f"lam must be a float in [0, 1], got {lam!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"lam must lie in [0, 1], got {value}")
    return value


def _check_method(method: str) -> LPMethod:
    allowed = ("auto", "highs", "highs-ds", "highs-ipm")
    if method not in allowed:
        raise ValueError(f"method must be one of {allowed}, got {method!r}")
    return cast(LPMethod, method)


def _initial_active(problem: _CVaRProblem, alpha: float) -> np.ndarray:
    """A first guess at the draws in the CVaR tail: the worst for the posterior-mean policy.

    Twice the tail size plus ten of them (at least the tail size is needed, else the relaxed
    LP is unbounded in ``sigma``). Every dense draw row slows HiGHS down, so a larger first
    guess costs more than the extra round it sometimes saves (measured at 1000 and 5000
    states in benchmarks/bench_cvar.py). A poor guess costs rounds, never correctness.
    """
    mean_reward = problem.flat.mean(axis=0).reshape(problem.n_s, problem.n_a)
    pi, _ = _optimal_policy(problem.mdp, mean_reward)
    y = (
        problem.flat
        @ state_action_occupancy(problem.mdp, pi, initial_state_dist=problem.mu).ravel()
    )
    tail = int(np.ceil((1.0 - alpha) * problem.n - 1e-9))
    size = min(problem.n, 2 * tail + 10)
    return np.sort(np.argsort(y, kind="stable")[:size])


def _solution_attrs(sol: _CVaRSolution, alpha: float, lam: float, n: int) -> dict[str, Any]:
    expected = float(sol.values.mean())
    cvar = cvar_of_values(sol.values, alpha)
    return {
        "alpha": alpha,
        "lam": lam,
        "objective": lam * expected + (1.0 - lam) * cvar,
        "lp_objective": sol.lp_objective,
        "expected_value": expected,
        "cvar": cvar,
        "value_at_risk": sol.value_at_risk,
        "n_draws": n,
        "n_draw_constraints": int(sol.active.size),
        "constraint_rounds": sol.rounds,
        "build_time": sol.build_time,
        "solve_time": sol.solve_time,
        "lp_method": sol.method,
    }


def cvar_policy(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    alpha: float,
    lam: float,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
    lazy_constraints: bool = True,
    method: LPMethod = "auto",
    options: dict[str, Any] | None = None,
) -> xr.DataArray:
    """The BROIL policy: maximise ``lam * E[V^pi] + (1 - lam) * CVaR_alpha[V^pi]``.

    ``V^pi = mu @ V^pi_R`` is the policy's expected discounted return from the start
    distribution and the expectation and CVaR are over the posterior draws of ``R``, each
    weighted equally (Brown, Niekum & Petrik 2020, "Bayesian Robust Optimization for Imitation
    Learning"). The policy may be stochastic; the optimum is found exactly as one linear
    programme over the discounted state-action occupancy ``u(s, a)``::

        max_{u >= 0, sigma, z >= 0}  lam * mean_k(R_k . u)
                                     + (1 - lam) * (sigma - mean_k(z_k) / (1 - alpha))
        s.t.  sum_a u(s, a) - gamma * sum_{s', a'} T(s', a', s) u(s', a') = mu(s)   (flow)
              z_k >= sigma - R_k . u                                              (per draw)

    built with scipy.sparse and solved by HiGHS (:func:`scipy.optimize.linprog`); then
    ``pi(a | s) = u(s, a) / sum_a u(s, a)``, uniform in states the policy never reaches.
    Terminal states use the MDP's continuation dynamics, so ``R . u = mu @ V^pi_R`` exactly.

    Convention for ``alpha`` (BROIL's and the notes'): ``CVaR_alpha`` is the mean of the worst
    ``1 - alpha`` fraction of the values, ``CVaR_alpha[X] = max_sigma (sigma - E[(sigma -
    X)_+] / (1 - alpha))``. ``alpha = 0`` is the posterior mean, ``alpha = 0.95`` the mean
    of the worst 5 % of draws, ``alpha -> 1`` the worst case. At the optimum ``sigma`` is the
    ``alpha``-value-at-risk of the values.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP to act in. (The old order ``cvar_policy(posterior, mdp, ...)``
        still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    alpha : float
        Risk level in ``[0, 1)``.
    lam : float
        Weight of the expected value in ``[0, 1]``: ``1`` gives the Bayes-optimal
        (mean-reward) value, ``0`` the most risk-averse policy.
    var_name, max_draws, rng
        See :func:`pymc_birl.analysis.posterior.reward_draws`.
    initial_state_dist : array_like (S,), optional
        Start distribution ``mu`` (default the MDP's).
    lazy_constraints : bool
        Only the draws that can be in the CVaR tail enter the LP as constraints: it starts
        with the ``2 (1 - alpha) n + 10`` draws worst for the posterior-mean policy, and adds
        every draw whose constraint the solution violates, until none is violated. The
        result is the optimum of the full LP (every omitted constraint holds at it), and the
        LP is much smaller: each draw constraint is a dense row. ``False`` puts all draws in
        one LP.
    method : {"auto", "highs", "highs-ds", "highs-ipm"}
        The :func:`~scipy.optimize.linprog` method. ``"auto"`` uses HiGHS's interior-point
        solver (with crossover to a vertex) above 400 LP columns (about 80 states) and its
        simplex below.
    options : dict, optional
        Passed to :func:`~scipy.optimize.linprog` (e.g. ``{"time_limit": 60}``).

    Returns
    -------
    xarray.DataArray
        Dims ``("state", "action")``: ``pi(a | s)``. ``attrs`` hold ``objective``,
        ``expected_value`` and ``cvar`` (all from an exact evaluation of the returned policy
        on every draw), ``lp_objective`` (the LP optimum; equal to ``objective`` up to the
        LP tolerance), ``value_at_risk`` (``sigma``), ``n_draw_constraints``,
        ``constraint_rounds``, ``build_time`` and ``solve_time`` (seconds) and ``lp_method``.

    Notes
    -----
    HiGHS returns a vertex of the LP (the interior-point solver ends with a crossover), so
    the policy is deterministic except in at most ``n_draw_constraints`` states.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.policy import cvar_policy
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[1.0, 0.0]] * 9 + [[-5.0, 0.0]])  # state 0: usually good
    >>> pi = cvar_policy(mdp, draws, alpha=0.9, lam=0.0)  # the worst 10 %: leave state 0
    >>> pi.argmax("action").values.tolist(), round(pi.attrs["cvar"], 3)
    ([1, 1], -2.5)
    >>> cvar_policy(mdp, draws, alpha=0.9, lam=1.0).argmax("action").values.tolist()
    [0, 0]
    """
    mdp, posterior = mdp_first("cvar_policy", mdp, posterior, "posterior")
    alpha = check_alpha(alpha)
    lam = _check_lam(lam)
    method = _check_method(method)
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mu = start_distribution(mdp, initial_state_dist)
    problem = _CVaRProblem(mdp, draws, mu)
    active = _initial_active(problem, alpha) if lazy_constraints and lam < 1.0 else None
    sol = problem.solve(
        alpha, lam, active=active, lazy=lazy_constraints, method=method, options=options
    )
    return policy_dataarray(
        mdp, sol.policy, name="cvar_policy", attrs=_solution_attrs(sol, alpha, lam, draws.shape[0])
    )


def cvar_tradeoff(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    alpha: float,
    lams: ArrayLike | None = None,
    var_name: str = "reward",
    max_draws: int | None = None,
    rng: np.random.Generator | int | None = None,
    initial_state_dist: ArrayLike | None = None,
    lazy_constraints: bool = True,
    method: LPMethod = "auto",
    options: dict[str, Any] | None = None,
) -> xr.Dataset:
    """The expected-value / CVaR trade-off of :func:`cvar_policy` over ``lam``.

    Parameters
    ----------
    mdp, posterior, alpha, var_name, max_draws, rng, initial_state_dist, lazy_constraints,
    method, options
        As for :func:`cvar_policy`; the LP is built once and re-solved for each ``lam``. (The
        old order ``cvar_tradeoff(posterior, mdp, ...)`` still works, with a
        ``FutureWarning``.)
    lams : array_like, optional
        Weights of the expected value, each in ``[0, 1]`` (default ``0, 0.1, ..., 1``).

    Returns
    -------
    xarray.Dataset
        With dim ``lam``: ``expected_value``, ``cvar`` and ``objective`` of each policy
        (exact evaluation on every draw), ``solve_time`` (s), and ``policy`` with dims
        ``("lam", "state", "action")``. As ``lam`` grows the expected value cannot decrease
        and the CVaR cannot increase (the frontier of the two objectives).

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.policy import cvar_tradeoff
    >>> mdp = envs.chain(2, slip=0.0, discount=0.5)
    >>> draws = np.array([[1.0, 0.0]] * 9 + [[-5.0, 0.0]])
    >>> curve = cvar_tradeoff(mdp, draws, alpha=0.9, lams=[0.0, 1.0])
    >>> curve["expected_value"].values.round(3).tolist(), curve["cvar"].values.round(3).tolist()
    ([0.2, 0.6], [-2.5, -7.5])
    """
    mdp, posterior = mdp_first("cvar_tradeoff", mdp, posterior, "posterior")
    alpha = check_alpha(alpha)
    method = _check_method(method)
    grid = np.linspace(0.0, 1.0, 11) if lams is None else np.asarray(lams, dtype=float).ravel()
    if grid.size == 0:
        raise ValueError("lams must not be empty")
    grid = np.array([_check_lam(v) for v in grid])
    draws = reward_draws(mdp, posterior, var_name=var_name, max_draws=max_draws, rng=rng)
    mu = start_distribution(mdp, initial_state_dist)
    problem = _CVaRProblem(mdp, draws, mu)
    active = _initial_active(problem, alpha) if lazy_constraints else None
    rows = []
    for lam in grid:
        sol = problem.solve(
            alpha,
            float(lam),
            active=active,
            lazy=lazy_constraints,
            method=method,
            options=options,
        )
        if lam < 1.0 and lazy_constraints:
            active = sol.active  # later lams start from the tail found so far
        rows.append((sol, _solution_attrs(sol, alpha, float(lam), draws.shape[0])))
    coords = mdp.coords()
    return xr.Dataset(
        {
            "expected_value": ("lam", [a["expected_value"] for _, a in rows]),
            "cvar": ("lam", [a["cvar"] for _, a in rows]),
            "objective": ("lam", [a["objective"] for _, a in rows]),
            "solve_time": ("lam", [a["solve_time"] for _, a in rows]),
            "policy": (("lam", "state", "action"), np.stack([s.policy for s, _ in rows])),
        },
        coords={"lam": grid, "state": coords["state"], "action": coords["action"]},
        attrs={"alpha": alpha, "n_draws": int(draws.shape[0])},
    )
