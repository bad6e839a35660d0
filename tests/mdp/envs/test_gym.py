import numpy as np
import pytest

from pymc_birl import envs
from pymc_birl import planning as P

gym = pytest.importorskip("gymnasium")


def test_frozenlake_known_probabilities():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    mdp, reward = envs.from_gymnasium(env, discount=0.95)
    assert (mdp.n_states, mdp.n_actions) == (16, 4)
    t = mdp.transition_matrix
    # 4x4 map "SFFF/FHFH/FFFH/HFFG"; actions 0 left, 1 down, 2 right, 3 up. From the start,
    # moving down slips with 1/3 each to left (stay), down (state 4) and right (state 1).
    np.testing.assert_allclose(t[0, 1], np.eye(16)[0] / 3 + np.eye(16)[4] / 3 + np.eye(16)[1] / 3)
    # holes and the goal are terminal
    assert set(mdp.terminal_states.tolist()) == {5, 7, 11, 12, 15}
    # only moves into the goal are rewarded: from state 14, right reaches 15 with prob 1/3
    assert reward[14, 2] == pytest.approx(1 / 3)
    assert reward[15].sum() == 0.0
    np.testing.assert_allclose(mdp.initial_state_dist, np.eye(16)[0])
    q = P.policy_iteration(mdp, reward)
    assert 0 < q.max(axis=1)[0] < 1


def test_frozenlake_deterministic():
    mdp, reward = envs.from_gymnasium(gym.make("FrozenLake-v1", is_slippery=False))
    assert mdp.transition_matrix[0, 2, 1] == 1.0


@pytest.mark.parametrize(("name", "n_s", "n_a"), [("CliffWalking-v1", 48, 4), ("Taxi-v4", 500, 6)])
def test_other_toy_text_envs_convert(name, n_s, n_a):
    mdp, reward = envs.from_gymnasium(gym.make(name), discount=0.9)
    assert (mdp.n_states, mdp.n_actions) == (n_s, n_a)
    assert reward.shape == (n_s, n_a)
    q = P.policy_iteration(mdp, reward)
    # against plain value iteration on the environment's own table (env.unwrapped.P), which
    # shares no code with the conversion or the planner; a state entered with done=True ends
    # the episode (nothing more is earned there or after)
    table = gym.make(name).unwrapped.P
    rows = [(s, a, *e[:4]) for s in table for a in table[s] for e in table[s][a]]
    s, a, prob, s_next, r, done = (np.array(c) for c in zip(*rows, strict=True))
    ended = np.isin(s, s_next[done.astype(bool)])
    weight, cont = np.where(ended, 0.0, prob), 1.0 - done
    q_ref = np.zeros((n_s, n_a))
    for _ in range(400):  # 0.9**400 < 1e-18
        target = weight * (r + 0.9 * cont * q_ref.max(axis=1)[s_next.astype(int)])
        q_ref = np.bincount(s * n_a + a, target, minlength=n_s * n_a).reshape(n_s, n_a)
    np.testing.assert_allclose(q, q_ref, atol=1e-6)


def test_non_tabular_env_is_rejected():
    with pytest.raises(TypeError, match=r"env.unwrapped.P"):
        envs.from_gymnasium(object())


def test_from_gymnasium_rejects_bad_sparse_option():
    with pytest.raises(TypeError, match="sparse"):
        envs.from_gymnasium(gym.make("FrozenLake-v1"), sparse="yes")
