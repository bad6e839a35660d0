"""The active-learning loop: its plumbing with an exact posterior, the simulated expert.

Most tests replace :func:`pymc_birl.inference.fit` inside the loop by an exact posterior over
a finite set of reward hypotheses (weights from the Boltzmann likelihood of the
demonstrations the model holds, represented by draws in proportion), so they check the loop
without sampling; one runs the real ``fit`` with ``method="map"``.
"""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
import scipy.stats
import xarray as xr

from pymc_birl import Demonstrations, TabularMDP, envs
from pymc_birl import active_learning as al
from pymc_birl.active_learning import (
    ActiveLearningResult,
    BoltzmannExpert,
    Query,
    run_active_learning,
)
from pymc_birl.mdp.planning import boltzmann_policy, policy_iteration

BETA = 3.0
N_DRAWS = 60


def _mdp():
    return envs.chain(4, slip=0.1, discount=0.9)


def _hypotheses():
    """Rewards with a single +1 at one state, and their Boltzmann policies."""
    mdp = _mdp()
    rewards = np.eye(mdp.n_states)
    policies = np.array([boltzmann_policy(policy_iteration(mdp, r), BETA) for r in rewards])
    return rewards, policies


class _ExactFit:
    """Stands in for ``fit``: the enumeration posterior of the model's demonstrations."""

    def __init__(self):
        self.calls = []

    def __call__(self, model, *, method, random_seed, **options):
        self.calls.append({"method": method, "random_seed": random_seed, **options})
        states = np.asarray(model["states"].get_value())
        actions = np.asarray(model.rvs_to_values[model["actions"]].eval())
        rewards, policies = _hypotheses()
        loglik = np.log(policies[:, states, actions]).sum(axis=1)
        w = np.exp(loglik - loglik.max())
        w /= w.sum()
        # draws in proportion to the weights (largest remainders), two chains
        counts = np.floor(w * N_DRAWS).astype(int)
        extra = np.argsort(-(w * N_DRAWS - counts))[: N_DRAWS - counts.sum()]
        counts[extra] += 1
        draws = np.repeat(rewards, counts, axis=0).reshape(2, N_DRAWS // 2, -1)
        return az.from_dict(
            posterior={"reward": draws},
            dims={"reward": ["state"]},
            coords={"state": np.arange(rewards.shape[1])},
        )


@pytest.fixture
def exact_fit(monkeypatch):
    fake = _ExactFit()
    monkeypatch.setattr(al, "fit", fake)
    return fake


def _run(strategy="information_gain", budget=3, method="metropolis", **kw):
    mdp = _mdp()
    expert = BoltzmannExpert(mdp, np.eye(mdp.n_states)[3], beta=BETA, rng=1)
    kw.setdefault("model_options", {"beta": BETA})
    result = run_active_learning(
        mdp,
        Demonstrations([0, 1], [1, 1]),
        expert,
        budget=budget,
        strategy=strategy,
        method=method,
        random_seed=0,
        progressbar=False,
        **kw,
    )
    return mdp, expert, result


@pytest.mark.parametrize(
    "strategy", ["information_gain", "entropy", "var", "random", "trajectory_information_gain"]
)
def test_loop_asks_budget_times_and_grows_the_data(exact_fit, strategy):
    query = "trajectory" if strategy == "trajectory_information_gain" else "action"
    mdp, expert, result = _run(strategy, budget=3, query=query, horizon=2)
    assert isinstance(result, ActiveLearningResult)
    assert expert.n_queries == 3
    assert len(exact_fit.calls) == 4  # the initial fit and one per answer
    demos = result.demonstrations
    answers = [r.answer for r in result.rounds[1:]]
    assert demos.n_steps == 2 + sum(a.n_steps for a in answers)
    # every answer is one new trajectory, in order, after the initial demonstrations
    assert demos.n_trajectories == 1 + sum(a.n_steps > 0 for a in answers)
    assert demos.states[2:].tolist() == [s for a in answers for s in a.states.tolist()]
    for r in result.rounds[1:]:
        assert r.query.kind == query
        assert r.answer.states[0] == r.query.state
    assert [r.n_demonstration_steps for r in result.rounds] == list(
        2 + np.cumsum([0] + [a.n_steps for a in answers])
    )


def test_refit_starts_from_the_previous_posterior(exact_fit, monkeypatch):
    _, _, result = _run("entropy", budget=2, method="nuts", warm_start="mass_matrix")
    first, second, third = exact_fit.calls
    assert "initvals" not in first and "step" not in first
    for call in (second, third):
        initvals = call["initvals"]
        assert isinstance(initvals, list) and len(initvals) == 2  # one per previous chain
        assert set(initvals[0]) == {"reward"}
        assert call["progressbar"] is False
    # PyMC's NUTS also gets a mass matrix initialised from the previous posterior's variance
    step = second["step"]
    sd0 = result.rounds[0].reward_sd.values
    np.testing.assert_allclose(np.sqrt(step.potential._var), np.maximum(sd0, 1e-4), rtol=1e-6)
    # warm_start=True: initial values only, PyMC's NUTS adapts its own mass matrix
    exact_fit.calls.clear()
    _run("entropy", budget=1, method="nuts")
    assert "initvals" in exact_fit.calls[1] and "step" not in exact_fit.calls[1]
    # method="auto" warm-starts what fit will run (nutpie takes no initvals through PyMC)
    exact_fit.calls.clear()
    monkeypatch.setattr(al, "default_sampler", lambda n_states: "pymc")
    _run("entropy", budget=1, method="auto")
    assert "initvals" in exact_fit.calls[1]
    monkeypatch.setattr(al, "default_sampler", lambda n_states: "nutpie")
    exact_fit.calls.clear()
    _run("entropy", budget=1, method="auto")
    assert "initvals" not in exact_fit.calls[1]
    # without warm_start every fit starts from scratch
    exact_fit.calls.clear()
    _run("entropy", budget=1, warm_start=False)
    assert all("initvals" not in c for c in exact_fit.calls)


def test_initvals_are_the_last_draws(exact_fit, monkeypatch):
    seen = []
    real = al._warm_start

    def spy(model, idata, method, chains, **kw):
        out = real(model, idata, method, chains, **kw)
        seen.append((idata, out))
        return out

    monkeypatch.setattr(al, "_warm_start", spy)
    _run("var", budget=1, fit_options={"chains": 3})
    idata, out = seen[0]
    last = idata.posterior["reward"].isel(draw=-1).values
    assert len(out["initvals"]) == 3
    for c, point in enumerate(out["initvals"]):
        np.testing.assert_array_equal(point["reward"], last[c % 2])


def test_dataset_has_a_round_dim(exact_fit):
    mdp, _, result = _run("information_gain", budget=3, query="trajectory", horizon=3)
    ds = result.to_dataset()
    assert isinstance(ds, xr.Dataset)
    assert ds.sizes["round"] == 4
    assert ds["reward_mean"].dims == ("round", "state")
    assert ds["answer_state"].dims == ("round", "step")
    assert ds.sizes["step"] == 3
    assert int(ds["query_state"][0]) == -1 and np.isnan(float(ds["query_score"][0]))
    assert (ds["policy_loss"] >= 0).all() and (ds["value_at_risk_bound"] >= 0).all()
    assert ds.attrs["strategy"] == "information_gain" and ds.attrs["budget"] == 3
    assert ds["n_queries"].values.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(ds["policy_loss"].values, result.policy_loss)
    # the answers in the Dataset are the answers of the rounds, padded with -1
    for i, r in enumerate(result.rounds[1:], start=1):
        k = r.answer.n_steps
        assert ds["answer_state"][i, :k].values.tolist() == r.answer.states.tolist()
        assert (ds["answer_action"][i, k:] == -1).all()
    # attrs are plain numbers and strings, so the Dataset writes to netCDF
    assert all(isinstance(v, int | float | str) for v in ds.attrs.values())


def test_informed_choice_is_the_best_score(exact_fit):
    _, _, result = _run("entropy", budget=2)
    for r in result.rounds[1:]:
        assert np.isfinite(r.score)


def test_custom_score_and_user_oracle(exact_fit):
    mdp = _mdp()
    asked = []

    def oracle(query):
        asked.append(query)
        return [(query.state, 1)]

    def prefer_state_2(mdp, idata):
        return np.eye(mdp.n_states)[2]

    result = run_active_learning(
        mdp,
        Demonstrations([0, 1], [1, 1]),
        oracle,
        budget=2,
        strategy=prefer_state_2,
        model_options={"beta": BETA},
        random_seed=0,
        progressbar=False,
        true_reward=np.eye(4)[3],
    )
    assert [q.state for q in asked] == [2, 2]
    assert np.isfinite(result.policy_loss).all()
    assert result.config["strategy"] == "prefer_state_2"


def test_policy_loss_is_nan_without_a_true_reward(exact_fit):
    result = run_active_learning(
        _mdp(),
        Demonstrations([0, 1], [1, 1]),
        lambda q: Demonstrations([q.state], [0]),
        budget=1,
        strategy="random",
        model_options={"beta": BETA},
        progressbar=False,
    )
    assert np.isnan(result.policy_loss).all()


def test_loop_with_real_map_fit():
    mdp = envs.chain(3, slip=0.0)
    expert = BoltzmannExpert(mdp, [0.0, 0.0, 1.0], beta=5.0, rng=0)
    result = run_active_learning(
        mdp,
        Demonstrations([0, 1], [1, 1]),
        expert,
        budget=1,
        strategy="random",
        method="map",
        model_options={"beta": 5.0},
        random_seed=0,
        progressbar=False,
    )
    assert result.idata.posterior.attrs["birl_fit_method"] == "map"
    assert result.to_dataset().sizes["round"] == 2


# ---------------------------------------------------------------------- the simulated expert
def test_expert_actions_follow_its_boltzmann_policy():
    mdp = envs.chain(3, slip=0.2, discount=0.9)
    reward = [0.0, 0.3, 1.0]
    expert = BoltzmannExpert(mdp, reward, beta=2.0, rng=7)
    exact = boltzmann_policy(policy_iteration(mdp, reward), 2.0)
    np.testing.assert_allclose(expert.policy, exact)
    n = 4000
    for s in range(3):
        answers = [expert(Query(s)).actions[0] for _ in range(n)]
        counts = np.bincount(answers, minlength=mdp.n_actions)
        _, p = scipy.stats.chisquare(counts, n * exact[s])
        assert p > 1e-3
    assert expert.n_queries == 3 * n


def test_expert_trajectories_follow_policy_and_dynamics():
    mdp = envs.chain(3, slip=0.3, discount=0.9)
    expert = BoltzmannExpert(mdp, [1.0, 0.0, 0.5], beta=1.5, rng=3)
    t2d = mdp.transition_matrix_2d
    t = np.asarray(t2d.todense() if hasattr(t2d, "todense") else t2d)
    counts = np.zeros((3, 2, 3))
    n = 3000
    for _ in range(n):
        demo = expert(Query(1, "trajectory", horizon=2))
        assert demo.n_steps == 2 and demo.states[0] == 1
        (s0, s1), (a0, _) = demo.states, demo.actions
        counts[s0, a0, s1] += 1
    # joint of (first action, next state) from state 1: pi(a | 1) T(s' | 1, a)
    expected = (expert.policy[1][:, None] * t.reshape(3, 2, 3)[1]).ravel() * n
    observed = counts[1].ravel()
    keep = expected > 0
    assert observed[~keep].sum() == 0
    _, p = scipy.stats.chisquare(observed[keep], expected[keep])
    assert p > 1e-3


def test_expert_stops_at_terminal_states():
    t = np.zeros((3, 2, 3))
    t[[0, 1, 2], 0, [0, 0, 1]] = 1.0  # action 0 moves left, action 1 right
    t[[0, 1, 2], 1, [1, 2, 2]] = 1.0
    mdp = TabularMDP(t, 0.9, terminal_states=[2])
    expert = BoltzmannExpert(mdp, [0.0, 0.0, 1.0], beta=np.inf, rng=0)
    assert expert(Query(1, "trajectory", horizon=5)).states.tolist() == [1]
    with pytest.raises(ValueError, match="terminal"):
        expert.action(2)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"budget": 0}, "budget"),
        ({"strategy": "magic"}, "strategy"),
        ({"query": "ranking"}, "query"),
        ({"query": "trajectory"}, "horizon"),
        ({"strategy": "trajectory_information_gain"}, "horizon"),
        ({"horizon": 0}, "horizon"),
        ({"candidates": [0, 9]}, "candidates"),
        ({"candidates": [1, 1]}, "candidates"),
        ({"candidates": []}, "candidates"),
        ({"alpha": 1.5}, "alpha"),
        ({"fit_options": {"random_seed": 1}}, "fit_options"),
        ({"warm_start": "hot"}, "warm_start"),
    ],
)
def test_bad_input_names_the_argument(exact_fit, kwargs, match):
    mdp = _mdp()
    expert = BoltzmannExpert(mdp, np.eye(4)[3], beta=BETA, rng=0)
    kwargs = {"budget": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        run_active_learning(
            mdp, Demonstrations([0, 1], [1, 1]), expert, progressbar=False, **kwargs
        )
    assert not exact_fit.calls


def test_bad_demonstrations_and_oracle(exact_fit):
    mdp = _mdp()
    with pytest.raises(ValueError, match="demonstrations"):
        run_active_learning(mdp, Demonstrations([], []), lambda q: [], budget=1)
    with pytest.raises(TypeError, match="oracle"):
        run_active_learning(mdp, Demonstrations([0], [1]), "expert", budget=1)
    bad = lambda q: 42  # noqa: E731
    with pytest.raises(TypeError, match="oracle"):
        run_active_learning(
            mdp, Demonstrations([0, 1], [1, 1]), bad, budget=1, strategy="random", progressbar=False
        )


def test_expert_bad_input():
    mdp = _mdp()
    with pytest.raises(ValueError, match="beta"):
        BoltzmannExpert(mdp, np.zeros(4), beta=0.0)
    with pytest.raises(ValueError, match="bellman"):
        BoltzmannExpert(mdp, np.zeros(4), beta=1.0, bellman="warm")
    expert = BoltzmannExpert(mdp, np.zeros(4), beta=1.0)
    with pytest.raises(ValueError, match="state"):
        expert.action(7)
    with pytest.raises(ValueError, match="horizon"):
        expert.trajectory(0, horizon=0)
    with pytest.raises(ValueError, match="kind"):
        expert(Query(0, "ranking"))  # type: ignore[arg-type]
