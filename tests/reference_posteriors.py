"""Exact BIRL posteriors of tiny problems by quadrature: the independent reference.

Value iteration is written here again, batched over the quadrature grid, so that the
reference shares no code with the library's solvers.
"""

from __future__ import annotations

import numpy as np

from pymc_birl import Demonstrations, TabularMDP


def tiny_problem() -> tuple[TabularMDP, Demonstrations]:
    """3 states, 2 actions (a slippery chain), 12 demonstrated steps."""
    t = np.zeros((3, 2, 3))
    for s in range(3):
        left, right = max(s - 1, 0), min(s + 1, 2)
        t[s, 0, left] += 0.8
        t[s, 0, right] += 0.2
        t[s, 1, right] += 0.8
        t[s, 1, left] += 0.2
    mdp = TabularMDP(t, 0.9, action_labels=["left", "right"])
    pairs = [
        (0, 1),
        (0, 1),
        (0, 0),
        (1, 1),
        (1, 1),
        (1, 1),
        (1, 0),
        (2, 1),
        (2, 1),
        (2, 0),
        (2, 1),
        (0, 1),
    ]
    return mdp, Demonstrations.from_pairs(pairs)


def batched_q(t: np.ndarray, gamma: float, rewards: np.ndarray, bellman: str, beta: float):
    """Q for many state rewards at once: rewards (G, S) -> Q (G, S, A)."""
    r = np.repeat(rewards[:, :, None], t.shape[1], axis=2)
    q = np.zeros_like(r)
    for _ in range(5000):
        if bellman == "hard":
            v = q.max(axis=2)
        else:
            m = q.max(axis=2)
            v = m + np.log(np.exp(beta * (q - m[..., None])).sum(axis=2)) / beta
        q_new = r + gamma * np.einsum("sat,gt->gsa", t, v)
        if np.abs(q_new - q).max() < 1e-12:
            return q_new
        q = q_new
    raise RuntimeError("reference value iteration did not converge")


def quadrature_posterior(
    mdp: TabularMDP,
    demos: Demonstrations,
    *,
    beta: float,
    bellman: str = "hard",
    prior_sd: float = 1.0,
    half_width: float = 4.5,
    n_grid: int = 61,
):
    """Posterior mean and sd of a state reward with a N(0, prior_sd^2) prior, on a grid."""
    axis = np.linspace(-half_width, half_width, n_grid)
    grid = np.stack(np.meshgrid(*([axis] * mdp.n_states), indexing="ij"), axis=-1)
    grid = grid.reshape(-1, mdp.n_states)
    q = batched_q(mdp.transition_matrix, mdp.discount, grid, bellman, beta)
    logits = beta * q[:, demos.states, :]
    m = logits.max(axis=2, keepdims=True)
    log_norm = m[..., 0] + np.log(np.exp(logits - m).sum(axis=2))
    loglik = (logits[:, np.arange(demos.n_steps), demos.actions] - log_norm).sum(axis=1)
    logpost = loglik - 0.5 * (grid**2).sum(axis=1) / prior_sd**2
    w = np.exp(logpost - logpost.max())
    w /= w.sum()
    mean = w @ grid
    sd = np.sqrt(w @ (grid - mean) ** 2)
    return mean, sd
