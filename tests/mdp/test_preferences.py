"""Preferences: construction, validation against the MDP, discounted visitation counts."""

import numpy as np
import pytest

from pymc_birl import Demonstrations, TabularMDP, envs
from pymc_birl.mdp.preferences import FIRST, SECOND, TIE, Preferences


def _random_mdp(rng, n_states=5, n_actions=3, features="state"):
    t = rng.random((n_states, n_actions, n_states))
    t /= t.sum(axis=-1, keepdims=True)
    shape = (n_states, 4) if features == "state" else (n_states, n_actions, 4)
    return TabularMDP(t, 0.8, feature_matrix=rng.normal(size=shape))


def _random_trajectories(rng, mdp, n=6, max_len=7):
    return [
        [
            (int(rng.integers(mdp.n_states)), int(rng.integers(mdp.n_actions)))
            for _ in range(int(rng.integers(1, max_len)))
        ]
        for _ in range(n)
    ]


def _brute_force_return(traj, reward_of, gamma):
    """sum_t gamma^t R(s_t, a_t), one step at a time."""
    total, weight = 0.0, 1.0
    for s, a in traj:
        total += weight * reward_of(s, a)
        weight *= gamma
    return total


def test_construction_and_labels():
    prefs = Preferences(
        [[(0, 1), (1, 0)], [(2, 1)], [(1, 1), (1, 1), (0, 0)]],
        comparisons=[(0, 1), (2, 0), (1, 2)],
        labels=["first", "second", "tie"],
        rankings=[[2, 1, 0]],
    )
    assert prefs.labels.tolist() == [FIRST, SECOND, TIE]
    assert prefs.pairs.tolist() == [[0, 1], [2, 0], [1, 2]]
    assert prefs.has_actions
    assert [r.tolist() for r in prefs.rankings] == [[2, 1, 0]]
    assert Preferences([[0], [1]], comparisons=[(1, 0)]).labels.tolist() == [FIRST]
    assert "n_comparisons=3" in repr(prefs)


def test_demonstrations_ids_map_to_rows():
    # ids 9 and 4, interleaved steps: rows follow the sorted ids, steps keep their order
    demos = Demonstrations([0, 1, 2, 1], [0, 0, 1, 1], trajectory=[9, 4, 9, 4])
    prefs = Preferences(demos, comparisons=[(9, 4)], rankings=[[4, 9]])
    assert prefs.trajectory_ids.tolist() == [4, 9]
    assert prefs.pairs.tolist() == [[1, 0]]
    assert prefs.comparisons.tolist() == [[9, 4]]
    assert prefs.rankings[0].tolist() == [0, 1]
    counts = prefs.counts(envs.chain(3), reward_kind="state_action", discount=0.5)
    assert counts[1, 0, 0] == 1.0 and counts[1, 2, 1] == 0.5  # trajectory 9: (0,0), (2,1)
    assert counts[0, 1, 0] == 1.0 and counts[0, 1, 1] == 0.5  # trajectory 4: (1,0), (1,1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"trajectories": []}, "trajectories is empty"),
        ({"trajectories": [[0], []]}, r"trajectories\[1\] is empty"),
        ({"trajectories": [[0], [(0, 1)]]}, "every trajectory has actions or none"),
        ({"trajectories": [[0], [-1]]}, r"trajectories\[1\] has a negative index"),
        ({"comparisons": [(0, 5)]}, r"comparisons\[0\] = \(0, 5\) names trajectory 5"),
        ({"comparisons": [(0, 1), (1, 1)]}, r"comparisons\[1\] .* with itself"),
        ({"comparisons": [0, 1]}, "comparisons must have shape"),
        ({"comparisons": [(0, 1)], "labels": [3]}, r"labels\[0\] = 3"),
        ({"comparisons": [(0, 1)], "labels": ["better"]}, "labels must be 'first'"),
        ({"comparisons": [(0, 1)], "labels": [0, 1]}, "one entry per comparison"),
        ({"labels": [0]}, "labels were given without comparisons"),
        ({"rankings": [[0]]}, r"rankings\[0\] must rank at least two"),
        ({"rankings": [[0, 1], [1, 7]]}, r"rankings\[1\] names trajectory 7"),
        ({"rankings": [[0, 1, 0]]}, r"rankings\[0\] names a trajectory more than once"),
    ],
)
def test_invalid_preferences_name_the_argument(kwargs, match):
    kwargs = {"trajectories": [[0, 1], [2], [1, 1]], **kwargs}
    with pytest.raises(ValueError, match=match):
        Preferences(kwargs.pop("trajectories"), **kwargs)


def test_trajectories_of_the_wrong_type():
    with pytest.raises(TypeError, match="trajectories must be a Demonstrations"):
        Preferences("012")
    with pytest.raises(TypeError, match=r"trajectories\[0\] must contain integer"):
        Preferences([[0.5, 1.0]])


def test_validate_against_the_mdp():
    mdp = envs.chain(3)  # 3 states, 2 actions
    with pytest.raises(ValueError, match="trajectory 1 has state 3, out of range .* 3 states"):
        Preferences([[0, 1], [2, 3]]).validate(mdp)
    with pytest.raises(ValueError, match="trajectory 0 has action 2, out of range"):
        Preferences([[(0, 2)], [(1, 0)]]).counts(mdp)
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        Preferences([[0]]).validate("mdp")
    prefs = Preferences([[0, 1], [2]])
    assert prefs.validate(mdp) is prefs
    with pytest.raises(ValueError, match="needs the actions"):
        prefs.counts(mdp, reward_kind="state_action")
    with pytest.raises(ValueError, match="needs an MDP with a feature_matrix"):
        prefs.counts(mdp, reward_kind="feature")
    with pytest.raises(ValueError, match="reward_kind must be"):
        prefs.counts(mdp, reward_kind="value")
    with pytest.raises(ValueError, match=r"discount must lie in \[0, 1\]"):
        prefs.counts(mdp, discount=1.5)


@pytest.mark.parametrize("kind", ["state", "state_action", "feature_s", "feature_sa"])
@pytest.mark.parametrize("discount", [None, 1.0, 0.5])
def test_counts_equal_brute_force_returns(kind, discount):
    rng = np.random.default_rng(7)
    mdp = _random_mdp(rng, features="action" if kind == "feature_sa" else "state")
    trajs = _random_trajectories(rng, mdp)
    prefs = Preferences(trajs)
    gamma = mdp.discount if discount is None else discount
    feats = mdp.feature_matrix
    if kind == "state":
        reward = rng.normal(size=mdp.n_states)
        reward_kind = "state"

        def reward_of(s, a):
            return reward[s]
    elif kind == "state_action":
        reward = rng.normal(size=(mdp.n_states, mdp.n_actions))
        reward_kind = "state_action"

        def reward_of(s, a):
            return reward[s, a]
    else:
        reward = rng.normal(size=4)
        reward_kind = "feature"

        def reward_of(s, a):
            return (feats[s] if feats.ndim == 2 else feats[s, a]) @ reward

    expected = [_brute_force_return(t, reward_of, gamma) for t in trajs]
    counts = prefs.counts(mdp, reward_kind=reward_kind, discount=discount)
    got = counts.reshape(len(trajs), -1) @ reward.reshape(-1)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        prefs.returns(mdp, reward, reward_kind=reward_kind, discount=discount), expected
    )


def test_state_sequences_count_every_state():
    prefs = Preferences([[0, 0, 2], [1]])
    np.testing.assert_allclose(
        prefs.counts(envs.chain(3), discount=0.9), [[1.9, 0.0, 0.81], [0.0, 1.0, 0.0]]
    )
    with pytest.raises(ValueError, match=r"reward must have shape \(3,\)"):
        prefs.returns(envs.chain(3), [1.0, 2.0])


def test_ranking_matrix_and_coords():
    prefs = Preferences([[0], [1], [2], [0]], comparisons=[(0, 1)], rankings=[[3, 1], [2, 0, 1]])
    assert prefs.ranking_matrix().tolist() == [[3, 1, -1], [2, 0, 1]]
    assert prefs.coords() == {
        "preference_trajectory": [0, 1, 2, 3],
        "comparison": [0],
        "ranking": [0, 1],
        "rank": [0, 1, 2],
    }
    assert Preferences([[0], [1]]).ranking_matrix().shape == (0, 0)
