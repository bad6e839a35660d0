"""Reward machines and the product MDP, checked against brute-force simulation."""

import numpy as np
import pytest
import scipy.stats

from pymc_birl import Demonstrations, envs, simulate_demonstrations
from pymc_birl.mdp.planning import boltzmann_policy, policy_evaluation, policy_iteration
from pymc_birl.mdp.reward_machines import (
    ProductMDP,
    RewardMachine,
    product_mdp,
    project_demonstrations,
)


def _grid_and_machine(slip=0.2, terminal_cells=None, state_rewards=None):
    """A 3x3 grid, "reach A (0, 2), then B (2, 0)", with costs on waiting."""
    mdp = envs.gridworld(3, 3, slip=slip, discount=0.9, terminal_cells=terminal_cells)
    labelling = [None] * mdp.n_states
    labelling[2], labelling[6] = "A", "B"
    labelling[4] = 7  # an integer label no transition reads: the machine stays
    rm = RewardMachine(
        {(0, "A"): 1, (1, "B"): 2},
        labelling,
        terminal_states=[2],
        rewards={(0, 0): -0.1, (0, 1): 0.5, (1, 1): -0.05, (1, 2): 1.0},
        state_rewards=state_rewards,
    )
    return mdp, rm


def _draw(probabilities, gen):
    """An index drawn from ``probabilities`` (faster than ``Generator.choice`` per call)."""
    pick = int(np.searchsorted(np.cumsum(probabilities), gen.random(), side="right"))
    return min(pick, len(probabilities) - 1)


def _next_state(mdp, s, a, gen):
    return _draw(np.asarray(mdp.transition_matrix)[s, a], gen)


def _simulate_base(mdp, rm, policy_of, gen, horizon):
    """Roll out the base MDP and run the machine by hand: (return, [(s, u, a)])."""
    s = _draw(mdp.initial_state_dist, gen)
    u = rm.initial_state
    edges = {e: k for k, e in enumerate(rm.edges)}
    sr = rm.state_rewards
    g, disc, steps = 0.0, 1.0, []
    for _ in range(horizon):
        if sr is not None:
            g += disc * (sr[u] if sr.ndim == 1 else sr[u, s])
        if mdp.terminal_mask[s] or rm.terminal_mask[u]:
            break
        a = policy_of(s, u, gen)
        steps.append((s, u, a))
        s = _next_state(mdp, s, a, gen)
        u_next = rm.step(u, rm.label_of(s))
        g += disc * rm.rewards[edges[(u, u_next)]]
        u = u_next
        disc *= mdp.discount
    return g, steps


def test_machine_basics_and_text():
    _, rm = _grid_and_machine()
    assert rm.n_states == 3 and rm.initial_state == 0
    assert rm.terminal_states.tolist() == [2]
    assert rm.edges == [(0, 0), (0, 1), (1, 1), (1, 2)]
    assert rm.edge_names == ["u0->u0", "u0->u1", "u1->u1", "u1->u2"]
    assert rm.alphabet == [7, "A", "B"]
    assert rm.step(0, "B") == 0 and rm.step(0, None) == 0 and rm.step(1, "B") == 2
    assert rm.run([None, "B", "A", 7, "B", "A"]).tolist() == [0, 0, 1, 1, 2, 2]
    text = str(rm)
    assert text == rm.describe()
    assert "u0 --A--> u1   reward 0.5" in text and "u0 --(stay)--> u0   reward -0.1" in text
    assert "A at MDP states [2]" in text and "7 at MDP states [4]" in text
    assert np.allclose(rm.with_rewards([1, 2, 3, 4]).rewards, [1, 2, 3, 4])


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"transitions": [(0, "A")]}, TypeError, "transitions must be a mapping"),
        ({"transitions": {(0, None): 1}}, ValueError, "empty label"),
        ({"transitions": {(0, True): 1}}, TypeError, "string or an integer"),
        ({"transitions": {(0, "A"): 1.5}}, TypeError, r"transitions\[\(0, 'A'\)\]"),
        ({"transitions": {(0, "A"): 3}, "n_states": 2}, ValueError, "outside"),
        ({"terminal_states": [0]}, ValueError, "initial_state 0 is terminal"),
        ({"terminal_states": [1], "transitions": {(1, "A"): 0}}, ValueError, "terminal"),
        ({"rewards": {(1, 0): 1.0}}, ValueError, "not an edge"),
        ({"rewards": {(0, 1): np.inf}}, ValueError, "finite"),
        ({"labelling": "AB"}, TypeError, "labelling"),
        ({"labelling": [None, 2.5]}, TypeError, r"labelling\[1\]"),
        ({"state_rewards": np.zeros(5)}, ValueError, "state_rewards"),
        ({"state_names": ["a", "a"]}, ValueError, "state_names"),
        ({"initial_state": -1}, ValueError, "initial_state"),
    ],
)
def test_machine_validation(kwargs, error, match):
    args = {"transitions": {(0, "A"): 1}, "labelling": [None, "A"], **kwargs}
    with pytest.raises(error, match=match):
        RewardMachine(args.pop("transitions"), args.pop("labelling"), **args)


def test_labelling_must_fit_the_mdp():
    mdp = envs.gridworld(2, 2)
    with pytest.raises(ValueError, match="labelling has 3 entries"):
        product_mdp(mdp, RewardMachine({(0, "A"): 1}, [None, "A", None]))
    with pytest.raises(ValueError, match="MDP state 9"):
        product_mdp(mdp, RewardMachine({(0, "A"): 1}, {9: "A"}))
    with pytest.raises(TypeError, match="machine must be a RewardMachine"):
        ProductMDP(mdp, "machine")


def test_product_transitions_match_a_brute_force_construction():
    mdp, rm = _grid_and_machine(terminal_cells=[(1, 1)])
    prod = product_mdp(mdp, rm)
    n_s, n_a, n_u = mdp.n_states, mdp.n_actions, rm.n_states
    assert prod.mdp.is_sparse and prod.n_states == n_s * n_u
    t = np.asarray(mdp.transition_matrix)
    expected = np.zeros((n_s * n_u, n_a, n_s * n_u))
    terminal = np.zeros(n_s * n_u, dtype=bool)
    for s in range(n_s):
        for u in range(n_u):
            p = prod.state(s, u)
            assert (prod.mdp_state[p], prod.machine_state[p]) == (s, u)
            assert prod.labels[p] == rm.label_of(s)
            terminal[p] = mdp.terminal_mask[s] or rm.terminal_mask[u]
            for a in range(n_a):
                if terminal[p]:
                    expected[p, a, p] = 1.0
                    continue
                for s2 in range(n_s):
                    expected[p, a, prod.state(s2, rm.step(u, rm.label_of(s2)))] += t[s, a, s2]
    assert np.array_equal(prod.mdp.terminal_mask, terminal)
    dense = prod.mdp.transition_matrix_2d.toarray().reshape(expected.shape)
    assert np.allclose(dense, expected)
    assert np.all(prod.transition_features[terminal] == 0)
    assert np.allclose(prod.transition_features[~terminal].sum(axis=-1), 1.0)
    start = np.zeros(n_s * n_u)
    start[prod.index[:, 0]] = mdp.initial_state_dist
    assert np.allclose(prod.mdp.initial_state_dist, start)
    assert prod.mdp.state_labels[prod.state(2, 1)] == ((0, 2), "u1")


def test_deterministic_returns_equal_policy_evaluation_exactly():
    mdp, rm = _grid_and_machine(slip=0.0, state_rewards=[0.2, -0.3, 0.7])
    prod = product_mdp(mdp, rm)
    q = policy_iteration(prod.mdp, prod.reward())
    greedy = np.argmax(q, axis=1)
    v, _ = policy_evaluation(prod.mdp, prod.reward(), greedy)
    for s0 in range(mdp.n_states):
        start = np.zeros(mdp.n_states)
        start[s0] = 1.0
        one = envs.gridworld(3, 3, slip=0.0, discount=0.9, initial_state_dist=start)
        g, _ = _simulate_base(
            one, rm, lambda s, u, _: int(greedy[prod.state(s, u)]), np.random.default_rng(0), 400
        )
        assert g == pytest.approx(v[prod.state(s0, 0)], abs=1e-9)


@pytest.mark.parametrize("state_rewards", [None, np.arange(27.0).reshape(3, 9) / 20 - 0.5])
def test_monte_carlo_returns_match_the_product(state_rewards):
    mdp, rm = _grid_and_machine(terminal_cells=[(1, 1)], state_rewards=state_rewards)
    prod = product_mdp(mdp, rm)
    policy = boltzmann_policy(policy_iteration(prod.mdp, prod.reward()), 2.0)
    v, _ = policy_evaluation(prod.mdp, prod.reward(), policy)
    expected = float(prod.mdp.initial_state_dist @ v)

    def act(s, u, gen):
        return _draw(policy[prod.state(s, u)], gen)

    gen = np.random.default_rng(1)
    base = np.array([_simulate_base(mdp, rm, act, gen, 120)[0] for _ in range(3000)])
    se = base.std() / np.sqrt(base.size)
    assert abs(base.mean() - expected) < 4 * se

    # the same return distribution from rollouts of the product MDP itself, paying each
    # step the reward of the machine edge its pair of product states shows
    edges = {e: k for k, e in enumerate(rm.edges)}
    t = prod.mdp.transition_matrix_2d.toarray()
    sr = rm.state_rewards

    def product_return():
        p = _draw(prod.mdp.initial_state_dist, gen)
        g, disc = 0.0, 1.0
        for _ in range(120):
            s, u = prod.mdp_state[p], prod.machine_state[p]
            if sr is not None:
                g += disc * sr[u, s]
            if prod.mdp.terminal_mask[p]:
                break
            a = _draw(policy[p], gen)
            p = _draw(t[p * mdp.n_actions + a], gen)
            g += disc * rm.rewards[edges[(u, prod.machine_state[p])]]
            disc *= mdp.discount
        return g

    product = np.array([product_return() for _ in range(3000)])
    assert abs(product.mean() - expected) < 4 * product.std() / np.sqrt(product.size)
    assert scipy.stats.ks_2samp(base, product).pvalue > 1e-3


def test_projection_equals_direct_simulation():
    mdp, rm = _grid_and_machine()
    prod = product_mdp(mdp, rm)
    policy = boltzmann_policy(policy_iteration(prod.mdp, prod.reward()), 3.0)
    gen = np.random.default_rng(2)
    base_traj, product_traj = [], []
    for _ in range(20):
        _, steps = _simulate_base(
            mdp,
            rm,
            lambda s, u, g: _draw(policy[prod.state(s, u)], g),
            gen,
            25,
        )
        base_traj.append([(s, a) for s, _, a in steps])
        product_traj.append([(prod.state(s, u), a) for s, u, a in steps])
    base = Demonstrations.from_trajectories(base_traj)
    assert project_demonstrations(mdp, rm, base) == Demonstrations.from_trajectories(product_traj)
    # and for demonstrations simulated on the product by the package's own simulator
    sim = simulate_demonstrations(
        prod.mdp, prod.reward(), beta=3.0, n_trajectories=15, horizon=30, rng=3
    )
    as_base = Demonstrations(prod.mdp_state[sim.states], sim.actions, sim.trajectory)
    assert prod.project(as_base) == sim


def test_projection_drops_steps_after_a_terminal_machine_state():
    mdp = envs.gridworld(1, 3, slip=0.0)
    rm = RewardMachine({(0, "goal"): 1}, {1: "goal"}, terminal_states=[1])
    demos = Demonstrations.from_trajectories([[(0, 3), (1, 3), (2, 2)], [(2, 2), (1, 2)]])
    projected = project_demonstrations(mdp, rm, demos)
    assert projected.states.tolist() == [0, 4]
    assert projected.trajectory.tolist() == [0, 1]
    with pytest.raises(TypeError, match="demonstrations"):
        product_mdp(mdp, rm).project([(0, 1)])
