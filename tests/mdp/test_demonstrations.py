from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from pymc_birl import Demonstrations, envs, simulate_demonstrations
from pymc_birl import planning as P


def test_constructors_agree():
    a = Demonstrations.from_pairs([(0, 1), (2, 0), (1, 1)])
    b = Demonstrations([0, 2, 1], [1, 0, 1])
    assert a == b and a.n_trajectories == 1
    c = Demonstrations.from_trajectories([[(0, 1), (2, 0)], [(1, 1)]])
    assert c.trajectory.tolist() == [0, 0, 1] and c.n_steps == 3
    imit = [
        SimpleNamespace(obs=np.array([0, 2, 5]), acts=np.array([1, 0])),
        SimpleNamespace(obs=np.array([1, 3]), acts=np.array([1])),
    ]
    d = Demonstrations.from_imitation(imit)
    assert d == c
    assert d.coords() == {"step": [0, 1, 2], "trajectory": [0, 1]}


def test_validation_against_mdp():
    mdp = envs.chain(3)
    Demonstrations([0, 2], [1, 0]).validate(mdp)
    with pytest.raises(ValueError, match=r"states\[1\] = 3 is out of range"):
        Demonstrations([0, 3], [1, 0]).validate(mdp)
    with pytest.raises(ValueError, match=r"actions\[0\] = 2 is out of range"):
        Demonstrations([0, 1], [2, 0]).validate(mdp)
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        Demonstrations([0], [0]).validate("not an mdp")


def test_constructor_errors():
    with pytest.raises(ValueError, match="same length"):
        Demonstrations([0, 1], [0])
    with pytest.raises(ValueError, match="non-negative"):
        Demonstrations([0, -1], [0, 0])
    with pytest.raises(TypeError, match="integer"):
        Demonstrations([0.5], [0])
    with pytest.raises(ValueError, match="one id per step"):
        Demonstrations([0, 1], [0, 0], trajectory=[0])
    with pytest.raises(ValueError, match="trajectory 0"):
        Demonstrations.from_imitation([SimpleNamespace(obs=[0, 1, 2, 3], acts=[0])])


def test_greedy_expert_follows_greedy_policy():
    mdp = envs.gridworld(4, 4, slip=0.2)
    r = np.zeros(16)
    r[15] = 1.0
    r[5] = -1.0
    demos = simulate_demonstrations(mdp, r, beta=np.inf, n_trajectories=20, horizon=15, rng=0)
    # every recorded action is optimal (value iteration as the reference; ties allowed)
    q = P.value_iteration(mdp, r)
    gap = q.max(axis=1)[demos.states] - q[demos.states, demos.actions]
    assert gap.max() < 1e-8
    # and where the optimum is unique, it is the greedy action
    unique = np.sort(q, axis=1)[:, -1] - np.sort(q, axis=1)[:, -2] > 1e-6
    sel = unique[demos.states]
    np.testing.assert_array_equal(demos.actions[sel], P.greedy_policy(q)[demos.states[sel]])
    assert demos.n_trajectories == 20 and demos.n_steps == 300


def test_boltzmann_expert_frequencies_match_policy():
    mdp = envs.chain(3, slip=0.3, discount=0.8)
    r = np.array([0.0, 0.2, 1.0])
    beta = 1.5
    demos = simulate_demonstrations(mdp, r, beta=beta, n_trajectories=40, horizon=100, rng=42)
    pi = P.boltzmann_policy(P.policy_iteration(mdp, r), beta)
    counts = demos.action_counts(mdp)
    for s in range(3):
        n = counts[s].sum()
        assert n > 200
        chi2 = stats.chisquare(counts[s], n * pi[s])
        assert chi2.pvalue > 1e-3


def test_rollouts_stop_at_terminal_states():
    mdp = envs.gridworld(1, 4, slip=0.0, terminal_cells=[(0, 3)], initial_state_dist=[1, 0, 0, 0])
    demos = simulate_demonstrations(
        mdp, [0, 0, 0, 1.0], beta=np.inf, n_trajectories=3, horizon=10, rng=0
    )
    assert 3 not in demos.states
    assert demos.n_steps == 9  # three moves right per trajectory, then the episode ends


def test_simulation_is_reproducible():
    mdp = envs.gridworld(3, 3)
    a = simulate_demonstrations(mdp, np.arange(9.0), beta=2, n_trajectories=5, horizon=5, rng=3)
    b = simulate_demonstrations(mdp, np.arange(9.0), beta=2, n_trajectories=5, horizon=5, rng=3)
    assert a == b


# issue #22, item 3: options outside their allowed set fail early, naming the argument
def test_simulate_rejects_unknown_bellman():
    mdp = envs.chain(3)
    with pytest.raises(ValueError, match="bellman must be .hard. or .soft."):
        simulate_demonstrations(
            mdp, np.arange(3.0), beta=2.0, n_trajectories=2, horizon=3, bellman="bogus"
        )
    with pytest.raises(TypeError, match="bellman must be .hard. or .soft."):
        simulate_demonstrations(
            mdp, np.arange(3.0), beta=2.0, n_trajectories=2, horizon=3, bellman=None
        )


@pytest.mark.parametrize("name", ["n_trajectories", "horizon"])
@pytest.mark.parametrize(
    ("value", "error"),
    [
        (2.5, TypeError),
        (2.0, TypeError),
        (True, TypeError),
        ("3", TypeError),
        (0, ValueError),
        (-1, ValueError),
        (np.array([2]), TypeError),
    ],
)
def test_simulate_rejects_non_integer_counts(name, value, error):
    options = {"beta": 2.0, "n_trajectories": 2, "horizon": 3, name: value}
    with pytest.raises(error, match=name):
        simulate_demonstrations(envs.chain(3), np.arange(3.0), **options)


def test_simulate_accepts_numpy_integers_and_rejects_bad_beta_and_rng():
    mdp = envs.chain(3)
    demos = simulate_demonstrations(
        mdp,
        np.arange(3.0),
        beta=np.float32(2.0),
        n_trajectories=np.int64(2),
        horizon=np.int32(3),
        rng=0,
    )
    assert demos.n_trajectories == 2
    with pytest.raises(TypeError, match="beta"):
        simulate_demonstrations(mdp, np.arange(3.0), beta="2", n_trajectories=2, horizon=3)
    with pytest.raises(TypeError, match="rng"):
        simulate_demonstrations(
            mdp, np.arange(3.0), beta=2.0, n_trajectories=2, horizon=3, rng=True
        )
    with pytest.raises(TypeError, match="rng"):
        simulate_demonstrations(mdp, np.arange(3.0), beta=2.0, n_trajectories=2, horizon=3, rng=2.5)
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        simulate_demonstrations("mdp", np.arange(3.0), beta=2.0, n_trajectories=2, horizon=3)


def test_demonstration_constructors_reject_silent_truncation():
    with pytest.raises(TypeError, match="states"):
        Demonstrations.from_pairs([(0.5, 1), (1, 0)])
    with pytest.raises(TypeError, match="actions"):
        Demonstrations.from_trajectories([[(0, 1.5)]])
    with pytest.raises(TypeError, match="states"):
        Demonstrations([np.inf, 1.0], [0, 0])
    with pytest.raises(TypeError, match="states"):
        Demonstrations([True, False], [0, 0])
    with pytest.raises(ValueError, match="from_pairs"):
        Demonstrations.from_pairs([(0, 1, 2)])
    # integer-valued floats and numpy integers stay accepted
    assert Demonstrations.from_pairs([(np.int64(0), 1.0)]) == Demonstrations([0], [1])
