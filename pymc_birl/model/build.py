"""``build_birl_model``: the BIRL posterior as an ordinary :class:`pymc.Model`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
from pymc.distributions.distribution import SymbolicRandomVariable
from pytensor.tensor.random.op import RandomVariable
from pytensor.tensor.variable import TensorVariable

from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp.demonstrations import Demonstrations
from pymc_birl.model.likelihood import BoltzmannPolicy
from pymc_birl.model.value_parametrization import expected_next_values, soft_or_hard_values
from pymc_birl.ops.logdet_op import policy_logdet
from pymc_birl.ops.q_star_op import q_star

__all__ = ["build_birl_model", "REWARD_KINDS", "PRIORS"]

REWARD_KINDS = ("state", "state_action", "feature")
PRIORS = ("normal", "laplace", "uniform")
IDENTIFICATIONS = (None, "zero_sum", "reference")
_DETERMINISTICS = ("q_values", "policy")


def _reward_dims(kind: str) -> tuple[str, ...]:
    return {"state": ("state",), "state_action": ("state", "action"), "feature": ("feature",)}[kind]


def _make_prior(name: str, prior: str, scale: float, dims: tuple[str, ...], **kw: Any):
    if prior == "normal":
        return pm.Normal(name, mu=0.0, sigma=scale, dims=dims, **kw)
    if prior == "laplace":
        return pm.Laplace(name, mu=0.0, b=scale, dims=dims, **kw)
    return pm.Uniform(name, lower=-scale, upper=scale, dims=dims, **kw)


def _check_options(mdp, demonstrations, reward_kind, prior, prior_scale, bellman, identification):
    _check_mdp_type(mdp)
    _check_demonstrations(mdp, demonstrations)
    _check_reward_options(mdp, reward_kind, prior, prior_scale)
    if bellman not in ("hard", "soft"):
        raise ValueError(f"bellman must be 'hard' or 'soft', got {bellman!r}")
    _check_identification(reward_kind, identification)


def _check_mdp_type(mdp):
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")


def _check_demonstrations(mdp, demonstrations):
    if not isinstance(demonstrations, Demonstrations):
        raise TypeError(
            "demonstrations must be a pymc_birl.Demonstrations (see Demonstrations.from_pairs "
            f"and .from_trajectories), got {type(demonstrations).__name__}"
        )
    if demonstrations.n_steps == 0:
        raise ValueError("demonstrations is empty")
    demonstrations.validate(mdp)


def _check_reward_options(mdp, reward_kind, prior, prior_scale):
    """The options of the reward variable (shared with the preference model)."""
    if reward_kind not in REWARD_KINDS:
        raise ValueError(f"reward_kind must be one of {REWARD_KINDS}, got {reward_kind!r}")
    if reward_kind == "feature" and mdp.feature_matrix is None:
        raise ValueError("reward_kind='feature' needs an MDP with a feature_matrix")
    if not callable(prior) and prior not in PRIORS:
        raise ValueError(f"prior must be one of {PRIORS} or a callable, got {prior!r}")
    if not (np.isfinite(prior_scale) and prior_scale > 0):
        raise ValueError(f"prior_scale must be a positive number, got {prior_scale}")


def _check_identification(reward_kind, identification):
    if identification not in IDENTIFICATIONS:
        raise ValueError(f"identification must be one of {IDENTIFICATIONS}, got {identification!r}")
    if identification is not None and reward_kind == "feature":
        raise ValueError(
            "identification applies to state and state_action rewards; a feature reward is "
            "shift-identified unless its features contain a constant"
        )


def _make_beta(model: pm.Model, beta: Any, name: str = "beta") -> Any:
    """A fixed positive float, or the variable ``name`` (the preference model's ``tie_strength``
    and ``demonstration_beta`` are made the same way)."""
    if isinstance(beta, int | float | np.number):
        beta = float(beta)
        if not (np.isfinite(beta) and beta > 0):
            raise ValueError(f"{name} must be a positive finite number, got {beta}")
        return beta
    if isinstance(beta, TensorVariable):
        if beta.owner is not None and isinstance(
            beta.owner.op, RandomVariable | SymbolicRandomVariable
        ):
            if beta.ndim != 0:
                raise ValueError(f"{name} must be a scalar distribution, got {beta.ndim} dims")
            return model.register_rv(beta, name)
        raise TypeError(
            f"{name} must be a float, an unnamed PyMC distribution such as pm.Gamma.dist(2, 1), "
            "or a callable that creates the variable inside the model"
        )
    if callable(beta):
        return beta(name)
    raise TypeError(f"{name} must be a float, a PyMC distribution or a callable, got {beta!r}")


def _make_reward(
    mdp: TabularMDP,
    kind: str,
    prior: str | Callable,
    scale: float,
    identification: str | None,
    reference_state: int,
):
    dims = _reward_dims(kind)
    # _check_options has made sure that a feature reward comes with features
    shape: tuple[int, ...] = {
        "state": (mdp.n_states,),
        "state_action": (mdp.n_states, mdp.n_actions),
        "feature": (int(mdp.n_features or 0),),
    }[kind]
    n = int(np.prod(shape))
    if identification is None:
        if callable(prior):
            rv = prior("reward", dims)
            got = tuple(int(d) for d in pt.as_tensor_variable(rv).shape.eval())
            if got != shape:
                raise ValueError(
                    f"the prior callable must return a reward of shape {shape} (dims {dims}), "
                    f"got {got}"
                )
            return rv
        return _make_prior("reward", prior, scale, dims)
    if identification == "zero_sum":
        if prior == "normal":
            if kind == "state":
                return pm.ZeroSumNormal("reward", sigma=scale, dims=dims)
            flat = pm.ZeroSumNormal("reward_flat", sigma=scale, shape=(n,))
            return pm.Deterministic("reward", flat.reshape(shape), dims=dims)
        raw = (
            prior("reward_raw", dims)
            if callable(prior)
            else _make_prior("reward_raw", prior, scale, dims)
        )
        return pm.Deterministic("reward", raw - raw.mean(), dims=dims)
    # identification == "reference": one entry (reward[reference_state], first action for
    # state-action rewards) is fixed at zero and the other n - 1 are free.
    if not 0 <= reference_state < mdp.n_states:
        raise ValueError(f"reference_state must lie in [0, {mdp.n_states}), got {reference_state}")
    ref = reference_state if kind == "state" else reference_state * mdp.n_actions
    pm.Model.get_context().add_coord("reward_free_index", [i for i in range(n) if i != ref])
    free_dims = ("reward_free_index",)
    free = (
        prior("reward_free", free_dims)
        if callable(prior)
        else _make_prior("reward_free", prior, scale, free_dims)
    )
    full = pt.concatenate([free[:ref], pt.zeros((1,)), free[ref:]])
    return pm.Deterministic("reward", full.reshape(shape), dims=dims)


def build_birl_model(
    mdp: TabularMDP,
    demonstrations: Demonstrations,
    *,
    reward_kind: Literal["state", "state_action", "feature"] = "state",
    prior: str | Callable[[str, tuple[str, ...]], TensorVariable] = "normal",
    prior_scale: float = 1.0,
    beta: float | TensorVariable | Callable[[str], TensorVariable] = 1.0,
    bellman: Literal["hard", "soft"] = "hard",
    identification: Literal["zero_sum", "reference"] | None = None,
    reference_state: int = 0,
    deterministics: Sequence[str] = (),
    parametrization: Literal["reward", "value"] = "reward",
) -> pm.Model:
    """The BIRL posterior ``p(R | D) ∝ p(D | R) p(R)`` as a PyMC model.

    The likelihood is Boltzmann-rational, ``p(a | s, R) = softmax(beta Q*(s, .; R))``, with
    ``Q*`` from :func:`pymc_birl.q_star` (implicit-function gradients, so NUTS applies).

    Parameters
    ----------
    mdp : TabularMDP
    demonstrations : Demonstrations
    reward_kind : {"state", "state_action", "feature"}
        What the reward is a function of: the free variable ``reward`` has dims
        ``("state",)``, ``("state", "action")`` or ``("feature",)`` (then the reward is
        ``mdp.feature_matrix @ reward``). Named apart from ``reward``, which everywhere in
        the package is an array of reward values.
    prior : {"normal", "laplace", "uniform"} or callable
        ``"normal"``: ``N(0, prior_scale^2)``, the ridge analogue (its MAP is L2-regularised
        IRL). ``"laplace"``: ``Laplace(0, prior_scale)``, the lasso analogue, whose MAP
        recovers the sparse rewards of Ng & Russell's IRL. ``"uniform"``: the bounded box
        ``[-prior_scale, prior_scale]`` (``prior_scale`` is ``r_max``), as in PolicyWalk. A
        callable ``prior(name, dims)`` is called inside the model and must return the reward
        variable, e.g. ``lambda name, dims: pm.StudentT(name, nu=3, sigma=1, dims=dims)``.
    prior_scale : float
    beta : float, PyMC distribution or callable
        The expert's rationality. A float fixes it; an unnamed distribution such as
        ``pm.Gamma.dist(alpha=2, beta=0.5)`` or a callable ``beta(name)`` infers it (named
        ``"beta"``). With the soft operator the same ``beta`` is its temperature.
    bellman : {"hard", "soft"}
    identification : {None, "zero_sum", "reference"}
        Removes the unidentified constant shift of the reward (see Notes). ``"zero_sum"``
        constrains the reward to sum to zero (a ``ZeroSumNormal`` for the normal prior, the
        centred raw reward otherwise); ``"reference"`` fixes the reward of
        ``reference_state`` (its first action for state-action rewards) at zero.
    reference_state : int
    deterministics : sequence of {"q_values", "policy"}
        Also record Q* and the Boltzmann policy (dims ``state``, ``action``) in the trace.
    parametrization : {"reward", "value"}
        ``"reward"``: the free variable is the reward and every evaluation solves the MDP
        with :func:`pymc_birl.q_star`. ``"value"``: ValueWalk (Bajgar et al. 2024); the free
        variable ``value`` is the value function (``V``, dims ``state``, for state rewards;
        ``Q``, dims ``state, action``, for state-action rewards), the reward is the
        deterministic ``reward`` read back from the Bellman equation, and the prior on the
        reward plus the log-determinant of the Jacobian enter as potentials, so the posterior
        over ``reward`` is the same as with ``"reward"``. No MDP is solved while sampling.
        Needs a built-in prior; use ``bellman="soft"`` with NUTS (the hard operator's
        log-determinant is piecewise constant). See :mod:`pymc_birl.ops.logdet_op`.

    Returns
    -------
    pymc.Model
        Free variable ``reward`` (or ``reward_flat``/``reward_raw``/``reward_free`` with a
        deterministic ``reward`` when ``identification`` is set); data ``states`` and
        ``trajectory`` (dim ``step``); observed ``actions`` (dim ``step``).

    Notes
    -----
    The Boltzmann likelihood does not identify the reward completely: adding a constant to
    every reward, potential-based shaping ``R'(s, a) = R(s, a) + gamma E[Phi(s')] - Phi(s)``
    and jointly rescaling ``beta`` and ``R`` all leave it unchanged (terminal states break
    some of these). The prior settles what the data cannot, so posterior means of single
    states are only meaningful relative to each other; use ``identification`` to remove the
    shift and fix ``beta`` (or give it an informative prior) to fix the scale.

    Sample with ``pm.sample(idata_kwargs={"log_likelihood": True})`` to get a
    ``log_likelihood`` group for ``az.loo`` (per step). For leave-one-trajectory-out LOO,
    sum the pointwise log-likelihood per trajectory with
    :func:`pymc_birl.analysis.diagnostics.trajectory_log_likelihood`.

    Examples
    --------
    >>> import numpy as np, pymc as pm
    >>> from pymc_birl import build_birl_model, envs, simulate_demonstrations
    >>> mdp = envs.gridworld(3, 3)
    >>> true_reward = np.zeros(9); true_reward[8] = 1.0
    >>> demos = simulate_demonstrations(mdp, true_reward, beta=5.0, n_trajectories=5,
    ...                                 horizon=6, rng=0)
    >>> model = build_birl_model(mdp, demos, beta=5.0)
    >>> sorted(model.named_vars_to_dims["reward"])
    ['state']
    >>> with model:
    ...     map_estimate = pm.find_MAP(progressbar=False)
    >>> int(np.argmax(map_estimate["reward"]))
    8
    """
    _check_options(mdp, demonstrations, reward_kind, prior, prior_scale, bellman, identification)
    if parametrization not in ("reward", "value"):
        raise ValueError(f"parametrization must be 'reward' or 'value', got {parametrization!r}")
    if parametrization == "value":
        if reward_kind == "feature":
            raise ValueError("parametrization='value' needs reward_kind='state' or 'state_action'")
        if callable(prior):
            raise ValueError("parametrization='value' needs a built-in prior name")
        if identification is not None:
            raise ValueError("parametrization='value' does not take identification")
    unknown = set(deterministics) - set(_DETERMINISTICS)
    if unknown:
        raise ValueError(f"deterministics must be among {_DETERMINISTICS}, got {sorted(unknown)}")
    coords: dict[str, Any] = {**mdp.coords(), **demonstrations.coords()}
    if reward_kind != "feature":
        coords.pop("feature", None)
    with pm.Model(coords=coords) as model:
        beta_var = _make_beta(model, beta)
        states = pm.Data("states", demonstrations.states, dims="step")
        pm.Data("trajectory", demonstrations.trajectory, dims="step")
        if parametrization == "value":
            q = _value_parametrized_q(
                mdp, reward_kind, prior, float(prior_scale), bellman, beta_var
            )
        else:
            reward_var = _make_reward(
                mdp, reward_kind, prior, float(prior_scale), identification, int(reference_state)
            )
            q = q_star(
                mdp,
                _reward_values(mdp, reward_kind, reward_var),
                bellman=bellman,
                beta=beta_var if bellman == "soft" else 1.0,
            )
        _demonstration_likelihood(
            q, beta_var, states, demonstrations.actions, deterministics=deterministics
        )
    return model


def _demonstration_likelihood(
    q: TensorVariable,
    beta: Any,
    states: Any,
    actions: Any,
    *,
    deterministics: Sequence[str] = (),
) -> None:
    """The part every model with demonstrations shares: the requested deterministics of
    ``q`` (``"q_values"``, ``"policy"``) and the Boltzmann likelihood ``"actions"`` of the
    demonstrated actions over the ``step`` dim (build_birl_model, the preference model with
    demonstrations, the reward-machine model)."""
    if "q_values" in deterministics:
        pm.Deterministic("q_values", q, dims=("state", "action"))
    if "policy" in deterministics:
        pm.Deterministic("policy", pt.special.softmax(beta * q, axis=1), dims=("state", "action"))
    BoltzmannPolicy("actions", q_values=q, beta=beta, states=states, observed=actions, dims="step")


def _reward_values(mdp: TabularMDP, reward_kind: str, reward_var: Any) -> Any:
    """The reward per state (or state-action) from the reward variable of ``reward_kind``."""
    if reward_kind != "feature":
        return reward_var
    features = np.asarray(mdp.feature_matrix)  # present: checked by _check_reward_options
    return pt.tensordot(pt.as_tensor_variable(features), reward_var, axes=[[-1], [0]])


def _prior_dist(prior: str, scale: float):
    if prior == "normal":
        return pm.Normal.dist(mu=0.0, sigma=scale)
    if prior == "laplace":
        return pm.Laplace.dist(mu=0.0, b=scale)
    return pm.Uniform.dist(lower=-scale, upper=scale)


def _greedy_one_hot(x):
    best = pt.eq(x, x.max(axis=1, keepdims=True)).astype("float64")
    # piecewise constant: no gradient flows through the greedy policy
    return pytensor.gradient.disconnected_grad(best / best.sum(axis=1, keepdims=True))


def _value_parametrized_q(mdp, reward_kind, prior, prior_scale, bellman, beta_var):
    """Free values, the reward read back from the Bellman equation, prior and Jacobian."""
    gamma = mdp.discount
    if reward_kind == "state":
        values = pm.Flat("value", dims="state")
        nxt = gamma * expected_next_values(mdp, values)
        if bellman == "soft":
            reward_t = values - pt.logsumexp(beta_var * nxt, axis=1) / beta_var
            policy = pt.special.softmax(beta_var * nxt, axis=1)
        else:
            reward_t = values - nxt.max(axis=1)
            policy = _greedy_one_hot(nxt)
        q = reward_t[:, None] + nxt
        dims: tuple[str, ...] = ("state",)
    else:
        q = pm.Flat("value", dims=("state", "action"))
        v = soft_or_hard_values(q, bellman, beta_var)
        reward_t = q - gamma * expected_next_values(mdp, v)
        policy = (
            pt.special.softmax(beta_var * q, axis=1) if bellman == "soft" else _greedy_one_hot(q)
        )
        dims = ("state", "action")
    reward_t = pm.Deterministic("reward", reward_t, dims=dims)
    pm.Potential("reward_prior", pm.logp(_prior_dist(prior, prior_scale), reward_t).sum())
    pm.Potential("log_jacobian", policy_logdet(mdp, policy))
    return q
