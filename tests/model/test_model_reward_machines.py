"""BIRL of reward-machine rewards on the product MDP: logp against numpy, recovery."""

import numpy as np
import pymc as pm
import pytest
from scipy.special import log_softmax

from pymc_birl import Demonstrations, envs, simulate_demonstrations
from pymc_birl.mdp.reward_machines import RewardMachine, product_mdp
from pymc_birl.model.reward_machines import build_reward_machine_model

BETA = 5.0


@pytest.fixture(scope="module")
def reach_a_then_b():
    """A 4x4 grid, "reach A (0, 3), then B (3, 0)", and a Boltzmann expert's demonstrations."""
    mdp = envs.gridworld(4, 4, slip=0.1, discount=0.9)
    rm = RewardMachine(
        {(0, "A"): 1, (1, "B"): 2},
        {3: "A", 12: "B"},
        terminal_states=[2],
        rewards={(0, 1): 1.0, (1, 2): 2.0},
    )
    prod = product_mdp(mdp, rm)
    on_product = simulate_demonstrations(
        prod.mdp, prod.reward(), beta=BETA, n_trajectories=20, horizon=25, rng=0
    )
    demos = Demonstrations(
        prod.mdp_state[on_product.states], on_product.actions, on_product.trajectory
    )
    return mdp, rm, demos


def _reference_logp(mdp, rm, demos, theta, parameters):
    """Value iteration on a product built by loops, then the Boltzmann log-likelihood."""
    n_s, n_a, n_u = mdp.n_states, mdp.n_actions, rm.n_states
    t = np.asarray(mdp.transition_matrix)
    edges = {e: k for k, e in enumerate(rm.edges)}
    pairs = [(s, u) for s in range(n_s) for u in range(n_u)]
    where = {pair: p for p, pair in enumerate(pairs)}
    terminal = np.array([mdp.terminal_mask[s] or rm.terminal_mask[u] for s, u in pairs])
    reward = np.zeros((len(pairs), n_a))
    nxt = np.zeros((len(pairs), n_a, len(pairs)))
    for p, (s, u) in enumerate(pairs):
        if parameters == "state":
            reward[p] = theta[u]
        if terminal[p]:
            continue
        for a in range(n_a):
            for s2 in range(n_s):
                u2 = rm.step(u, rm.label_of(s2))
                nxt[p, a, where[(s2, u2)]] += t[s, a, s2]
                if parameters == "transition":
                    reward[p, a] += t[s, a, s2] * theta[edges[(u, u2)]]
    q = reward.copy()
    for _ in range(2000):
        q_new = reward + mdp.discount * nxt @ q.max(axis=1)
        if np.max(np.abs(q_new - q)) < 1e-13:
            break
        q = q_new
    # the machine state of each step, run by hand along each trajectory
    logp, u, last = 0.0, rm.initial_state, None
    for s, a, k in zip(demos.states, demos.actions, demos.trajectory, strict=True):
        u = rm.initial_state if k != last else rm.step(u, rm.label_of(s))
        last = k
        p = where[(s, u)]
        if terminal[p]:
            continue
        logp += log_softmax(BETA * q[p])[a]
    return logp


@pytest.mark.parametrize(
    ("parameters", "theta"),
    [("transition", [-0.3, 0.8, 0.1, 1.7]), ("state", [0.4, -0.2, 1.1])],
)
def test_logp_equals_a_numpy_reference(reach_a_then_b, parameters, theta):
    mdp, rm, demos = reach_a_then_b
    model = build_reward_machine_model(mdp, rm, demos, beta=BETA, parameters=parameters)
    dim = "machine_transition" if parameters == "transition" else "machine_state"
    assert model.named_vars_to_dims["machine_reward"] == (dim,)
    expected = rm.edge_names if parameters == "transition" else rm.state_names
    assert list(model.coords[dim]) == expected
    logp = model.compile_logp(vars=[model["actions"]])({"machine_reward": np.asarray(theta)})
    assert logp == pytest.approx(_reference_logp(mdp, rm, demos, theta, parameters), rel=1e-8)


@pytest.mark.parametrize("parameters", ["transition", "state"])
def test_gradient_equals_central_differences(reach_a_then_b, parameters):
    mdp, rm, demos = reach_a_then_b
    model = build_reward_machine_model(mdp, rm, demos, beta=BETA, parameters=parameters)
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    theta = np.array([-0.3, 0.8, 0.1, 1.7] if parameters == "transition" else [0.4, -0.2, 1.1])
    h, numeric = 1e-6, []
    for k in range(theta.size):
        step = np.zeros_like(theta)
        step[k] = h
        up, down = logp({"machine_reward": theta + step}), logp({"machine_reward": theta - step})
        numeric.append((up - down) / (2 * h))
    assert np.allclose(dlogp({"machine_reward": theta}), numeric, rtol=1e-5, atol=1e-6)


def test_map_recovers_the_order_of_the_machine_rewards(reach_a_then_b):
    mdp, rm, demos = reach_a_then_b
    with build_reward_machine_model(mdp, rm, demos, beta=BETA):
        theta = pm.find_MAP(progressbar=False)["machine_reward"]
    stay = theta[[rm.edges.index((0, 0)), rm.edges.index((1, 1))]]
    progress = theta[[rm.edges.index((0, 1)), rm.edges.index((1, 2))]]
    assert progress.min() > stay.max()
    with build_reward_machine_model(mdp, rm, demos, beta=BETA, parameters="state"):
        per_state = pm.find_MAP(progressbar=False)["machine_reward"]
    assert per_state[0] < per_state[1] < per_state[2]


def test_options_are_checked(reach_a_then_b):
    mdp, rm, demos = reach_a_then_b
    with pytest.raises(ValueError, match="parameters"):
        build_reward_machine_model(mdp, rm, demos, parameters="edge")
    with pytest.raises(ValueError, match="prior_scale"):
        build_reward_machine_model(mdp, rm, demos, prior_scale=0.0)
    with pytest.raises(TypeError, match="machine must be a RewardMachine"):
        build_reward_machine_model(mdp, None, demos)
    with pytest.raises(ValueError, match="deterministics"):
        build_reward_machine_model(mdp, rm, demos, deterministics=["value"])
    ends = envs.gridworld(4, 4, terminal_cells=[(0, 0)])
    with pytest.raises(ValueError, match="no step is left"):
        build_reward_machine_model(ends, rm, Demonstrations.from_pairs([(0, 3)]))


def test_deterministics_and_a_callable_prior(reach_a_then_b):
    mdp, rm, demos = reach_a_then_b
    model = build_reward_machine_model(
        mdp,
        rm,
        demos,
        prior=lambda name, dims: pm.StudentT(name, nu=3, sigma=1.0, dims=dims),
        deterministics=["product_reward", "q_values"],
    )
    point = {"machine_reward": np.array([0.0, 1.0, 0.0, 2.0])}
    (graph,) = model.replace_rvs_by_values([model["product_reward"]])
    reward = model.compile_fn(graph, inputs=model.value_vars)(point)
    assert np.allclose(reward, product_mdp(mdp, rm).reward())
    assert model.named_vars_to_dims["q_values"] == ("state", "action")


@pytest.mark.slow
def test_nuts_recovers_the_order_of_the_machine_rewards(reach_a_then_b):
    mdp, rm, demos = reach_a_then_b
    with build_reward_machine_model(mdp, rm, demos, beta=BETA):
        idata = pm.sample(draws=300, tune=300, chains=2, cores=1, random_seed=1, progressbar=False)
    mean = idata.posterior["machine_reward"].mean(("chain", "draw"))
    stay = mean.sel(machine_transition=["u0->u0", "u1->u1"]).values
    progress = mean.sel(machine_transition=["u0->u1", "u1->u2"]).values
    assert progress.min() > stay.max()
    assert float(idata.sample_stats["diverging"].sum()) < 10


@pytest.mark.slow
def test_numba_backend_agrees_with_c(reach_a_then_b):
    mdp, rm, demos = reach_a_then_b
    model = build_reward_machine_model(mdp, rm, demos, beta=BETA)
    point = {"machine_reward": np.array([-0.3, 0.8, 0.1, 1.7])}
    assert model.compile_logp(mode="NUMBA")(point) == pytest.approx(
        model.compile_logp()(point), rel=1e-10
    )
    assert np.allclose(model.compile_dlogp(mode="NUMBA")(point), model.compile_dlogp()(point))
