"""Demo: a 5x5 gridworld, a simulated Boltzmann-rational expert, and its policy."""

from __future__ import annotations

import numpy as np

from pymc_birl import envs, simulate_demonstrations
from pymc_birl.mdp.planning import boltzmann_policy, policy_iteration

ARROWS = {"up": "^", "down": "v", "left": "<", "right": ">"}


def main() -> None:
    mdp = envs.gridworld(5, 5, slip=0.1, discount=0.9)
    reward = np.zeros(mdp.n_states)
    reward[mdp.state_labels.index((4, 4))] = 1.0
    reward[mdp.state_labels.index((2, 2))] = -1.0
    demos = simulate_demonstrations(mdp, reward, beta=5.0, n_trajectories=20, horizon=10, rng=0)
    q = policy_iteration(mdp, reward)
    policy = boltzmann_policy(q, 5.0)
    print(f"{mdp}\n{demos}")
    print("Expert's most likely action per cell (probability):")
    for row in range(5):
        cells = []
        for col in range(5):
            s = mdp.state_labels.index((row, col))
            a = int(np.argmax(policy[s]))
            cells.append(f"{ARROWS[mdp.action_labels[a]]} {policy[s, a]:.2f}")
        print("  " + "  ".join(cells))


if __name__ == "__main__":
    main()
