"""Plan in a :class:`~pymc_birl.cirl.POMDP` with pomdp-py's POUCT or POMCP (optional).

For games too large for the exact solver, the robot's POMDP against a fixed human
(:func:`~pymc_birl.cirl.robot_pomdp`) can be searched online by Monte Carlo tree search.
This module needs the optional dependency pomdp-py (``pip install pomdp-py``). It imports
without it, but its functions then raise ``ImportError`` with that hint.

pomdp-py's states carry the hidden state, the observation that led to it and the step, so
the joint model ``P(s', o | s, a)`` of a :class:`~pymc_birl.cirl.POMDP` (and time-varying
models) fit pomdp-py's separate transition and observation models exactly.

Notes
-----
The models here draw from the numpy Generator passed as ``rng``; pomdp-py itself also draws
from Python's global :mod:`random` module (tree search and belief sampling). This adapter
never seeds it: seed :mod:`random` yourself if you need bit-for-bit reproducible plans.
"""

from __future__ import annotations

import functools
from types import SimpleNamespace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl.pomdp import POMDP

try:
    import pomdp_py
except ImportError:  # pragma: no cover - exercised only without pomdp-py
    pomdp_py = None

__all__ = ["make_agent", "plan_online", "OnlineRobot"]

Algorithm = Literal["pouct", "pomcp"]


def _require() -> None:
    if pomdp_py is None:
        raise ImportError(
            "pymc_birl.cirl.pomdp_py_adapter needs pomdp-py: pip install pomdp-py "
            "(or pip install 'pymc-birl[pomdp]')"
        )


@functools.cache
def _models() -> SimpleNamespace:
    """The pomdp-py model classes, defined on first use (pomdp-py is optional)."""
    _require()

    class _State(pomdp_py.State):
        def __init__(self, hidden: int, obs: int, t: int) -> None:
            self.hidden, self.obs, self.t = int(hidden), int(obs), int(t)

        def __reduce__(self) -> tuple[Any, tuple[int, int, int]]:
            return (_State, (self.hidden, self.obs, self.t))

        def __hash__(self) -> int:
            return hash((self.hidden, self.obs, self.t))

        def __eq__(self, other: object) -> bool:
            return isinstance(other, _State) and (self.hidden, self.obs, self.t) == (
                other.hidden,
                other.obs,
                other.t,
            )

        def __repr__(self) -> str:
            return f"_State({self.hidden}, obs={self.obs}, t={self.t})"

    class _Action(pomdp_py.Action):
        def __init__(self, index: int) -> None:
            self.index = int(index)

        def __reduce__(self) -> tuple[Any, tuple[int]]:
            return (_Action, (self.index,))

        def __hash__(self) -> int:
            return hash(("a", self.index))

        def __eq__(self, other: object) -> bool:
            return isinstance(other, _Action) and self.index == other.index

        def __repr__(self) -> str:
            return f"_Action({self.index})"

    class _Observation(pomdp_py.Observation):
        def __init__(self, index: int) -> None:
            self.index = int(index)

        def __reduce__(self) -> tuple[Any, tuple[int]]:
            return (_Observation, (self.index,))

        def __hash__(self) -> int:
            return hash(("o", self.index))

        def __eq__(self, other: object) -> bool:
            return isinstance(other, _Observation) and self.index == other.index

        def __repr__(self) -> str:
            return f"_Observation({self.index})"

    class _Transition(pomdp_py.TransitionModel):
        def __init__(self, pomdp: POMDP, rng: np.random.Generator) -> None:
            self.pomdp, self.rng = pomdp, rng
            self.horizon = pomdp.horizon

        def _done(self, t: int) -> bool:
            return self.horizon is not None and t >= self.horizon

        def probability(self, next_state: _State, state: _State, action: _Action) -> float:
            if self._done(state.t):
                return float(next_state == state)
            if next_state.t != state.t + 1 or next_state.obs < 0:
                return 0.0
            p, _ = self.pomdp.model_at(state.t if self.pomdp.time_varying else 0)
            return float(p[state.hidden, action.index, next_state.hidden, next_state.obs])

        def sample(self, state: _State, action: _Action) -> _State:
            if self._done(state.t):
                return state
            p, _ = self.pomdp.model_at(state.t if self.pomdp.time_varying else 0)
            flat = p[state.hidden, action.index].ravel()
            j = int(self.rng.choice(flat.size, p=flat / flat.sum()))
            s2, o = divmod(j, self.pomdp.n_observations)
            return _State(s2, o, state.t + 1)

    class _ObservationModel(pomdp_py.ObservationModel):
        def probability(
            self, observation: _Observation, next_state: _State, action: _Action
        ) -> float:
            return float(observation.index == next_state.obs)

        def sample(self, next_state: _State, action: _Action) -> _Observation:
            return _Observation(next_state.obs)

    class _Reward(pomdp_py.RewardModel):
        def __init__(self, pomdp: POMDP) -> None:
            self.pomdp = pomdp

        def sample(self, state: _State, action: _Action, next_state: _State) -> float:
            if self.pomdp.horizon is not None and state.t >= self.pomdp.horizon:
                return 0.0
            _, r = self.pomdp.model_at(state.t if self.pomdp.time_varying else 0)
            return float(r[state.hidden, action.index])

    class _Policy(pomdp_py.RolloutPolicy):
        def __init__(self, n_actions: int, rng: np.random.Generator) -> None:
            self.actions = [_Action(a) for a in range(n_actions)]
            self.rng = rng

        def sample(self, state: _State) -> _Action:
            return self.actions[int(self.rng.integers(len(self.actions)))]

        def rollout(self, state: _State, history: Any = None) -> _Action:
            return self.sample(state)

        def get_all_actions(
            self, state: _State | None = None, history: Any = None
        ) -> list[_Action]:
            return self.actions

    return SimpleNamespace(
        State=_State,
        Action=_Action,
        Observation=_Observation,
        Transition=_Transition,
        ObservationModel=_ObservationModel,
        Reward=_Reward,
        Policy=_Policy,
    )


def _belief(
    pomdp: POMDP,
    belief: np.ndarray,
    t: int,
    algorithm: str,
    n_particles: int,
    rng: np.random.Generator,
) -> Any:
    state = _models().State
    if algorithm == "pouct":
        return pomdp_py.Histogram(
            {state(s, -1, t): float(belief[s]) for s in np.flatnonzero(belief > 0)}
        )
    idx = rng.choice(pomdp.n_states, size=int(n_particles), p=belief)
    return pomdp_py.Particles([state(s, -1, t) for s in idx])


def make_agent(
    pomdp: POMDP,
    belief: ArrayLike | None = None,
    *,
    t: int = 0,
    algorithm: Algorithm = "pouct",
    n_particles: int = 1000,
    rng: np.random.Generator | int | None = None,
) -> pomdp_py.Agent:
    """A ``pomdp_py.Agent`` for a :class:`~pymc_birl.cirl.POMDP`.

    Parameters
    ----------
    pomdp : POMDP
    belief : array_like, shape (n,), optional
        The current belief over hidden states (default: the initial belief).
    t : int
        The current step (time-varying and finite-horizon models).
    algorithm : {"pouct", "pomcp"}
        ``"pouct"`` gets an exact histogram belief, ``"pomcp"`` ``n_particles`` particles.
    n_particles : int
        The number of particles for ``"pomcp"``.
    rng : numpy Generator or seed, optional
        For the models' sampling.

    Returns
    -------
    pomdp_py.Agent
        With the belief, a uniformly random rollout policy and the POMDP's models.
    """
    m = _models()
    if algorithm not in ("pouct", "pomcp"):
        raise ValueError(f"algorithm must be 'pouct' or 'pomcp', got {algorithm!r}")
    gen = np.random.default_rng(rng)
    b = pomdp.initial_belief if belief is None else np.asarray(belief, dtype=float)
    if b.shape != (pomdp.n_states,) or np.any(b < 0) or abs(b.sum() - 1) > 1e-8:
        raise ValueError(f"belief must be a distribution of shape ({pomdp.n_states},)")
    return pomdp_py.Agent(
        _belief(pomdp, b, int(t), algorithm, n_particles, gen),
        m.Policy(pomdp.n_actions, gen),
        m.Transition(pomdp, gen),
        m.ObservationModel(),
        m.Reward(pomdp),
    )


def plan_online(
    pomdp: POMDP,
    belief: ArrayLike | None = None,
    *,
    t: int = 0,
    algorithm: Algorithm = "pouct",
    num_sims: int = 2000,
    max_depth: int | None = None,
    exploration_const: float | None = None,
    n_particles: int = 1000,
    rng: np.random.Generator | int | None = None,
) -> int:
    """The action POUCT (or POMCP) chooses at ``belief``.

    Parameters
    ----------
    pomdp : POMDP
        The POMDP to plan in.
    belief : array_like, shape (n,), optional
        The current belief (default: the initial belief).
    t : int
        The current step.
    algorithm : {"pouct", "pomcp"}
        See :func:`make_agent`.
    num_sims : int
        Simulations per decision (default 2000).
    max_depth : int, optional
        Search depth; default: the remaining horizon, or 20 for infinite horizons.
    exploration_const : float, optional
        UCB constant; default: the reward range times the remaining horizon (values are
        sums of rewards).
    n_particles : int
        Particles for POMCP.
    rng : numpy Generator or seed, optional
        For the models' sampling.

    Returns
    -------
    int
        The action index.
    """
    agent = make_agent(pomdp, belief, t=t, algorithm=algorithm, n_particles=n_particles, rng=rng)
    remaining = (pomdp.horizon - int(t)) if pomdp.horizon is not None else 20
    depth = int(max_depth) if max_depth is not None else max(1, remaining)
    if exploration_const is None:
        exploration_const = max(1e-6, float(np.ptp(pomdp.rewards))) * max(1, remaining)
    planner_cls = pomdp_py.POUCT if algorithm == "pouct" else pomdp_py.POMCP
    planner = planner_cls(
        max_depth=depth,
        discount_factor=pomdp.discount,
        num_sims=int(num_sims),
        planning_time=-1.0,
        exploration_const=float(exploration_const),
        rollout_policy=agent.policy_model,
    )
    return planner.plan(agent).index


class OnlineRobot:
    """A robot that replans with POUCT/POMCP at each step and tracks its exact belief.

    Parameters
    ----------
    pomdp : POMDP
        For instance ``robot_pomdp(game, dbe_policy(game))``.
    **plan_kwargs
        Passed to :func:`plan_online` (``num_sims``, ``algorithm``, ...).

    Examples
    --------
    The example runs as a doctest only where pomdp-py is installed. In the paperclip game
    the robot sees the human make (0, 2), so theta = 1/4, and makes (0, 90):

    >>> from pymc_birl.cirl import paperclip_game, robot_pomdp, dbe_policy  # doctest: +SKIP
    >>> from pymc_birl.cirl.pomdp_py_adapter import OnlineRobot  # doctest: +SKIP
    >>> game = paperclip_game([0.25, 0.75])  # doctest: +SKIP
    >>> pomdp = robot_pomdp(game, dbe_policy(game))  # doctest: +SKIP
    >>> robot = OnlineRobot(pomdp, num_sims=500, rng=0)  # doctest: +SKIP
    >>> robot.observe(game.robot_noop, 0 * game.n_states + 1)  # doctest: +SKIP
    >>> robot.belief.reshape(3, 2).sum(axis=0).tolist()  # doctest: +SKIP
    [1.0, 0.0]
    >>> robot.act()  # doctest: +SKIP
    0
    """

    # the keywords of plan_online, of different types
    def __init__(self, pomdp: POMDP, **plan_kwargs: Any) -> None:
        self.pomdp = pomdp
        self.belief = pomdp.initial_belief.copy()
        self.t = 0
        self.plan_kwargs = plan_kwargs

    def act(self) -> int:
        """Plan at the current belief and return the action.

        Returns
        -------
        int
            The action :func:`plan_online` chooses.
        """
        return plan_online(self.pomdp, self.belief, t=self.t, **self.plan_kwargs)

    def observe(self, action: int, observation: int) -> None:
        """Update the belief exactly with Bayes' rule and advance one step.

        Parameters
        ----------
        action : int
            The robot's action just taken.
        observation : int
            What it observed (an observation index of the POMDP).
        """
        step = self.t if self.pomdp.time_varying else 0
        self.belief = self.pomdp.update_belief(self.belief, action, observation, step)
        self.t += 1


# The example above needs pomdp-py; register it for doctest only when it is installed.
__test__ = (
    {"OnlineRobot": OnlineRobot.__doc__.split("--------\n", 1)[1].replace("  # doctest: +SKIP", "")}
    if pomdp_py is not None and OnlineRobot.__doc__
    else {}
)
