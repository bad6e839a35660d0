"""Helpers shared by the backend tests (imported by name: tests/ is not a package)."""

import numpy as np

from pymc_birl import planning as P


def rel_err(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-12))


def tie_free_reward(rng, mdp, shape, margin=1e-3):
    """A reward whose optimal policy has a clear margin (hard Q* is smooth around it)."""
    for _ in range(200):
        r = rng.normal(size=shape)
        q = P.policy_iteration(mdp, r)
        qs = np.sort(q[~mdp.terminal_mask], axis=1)  # terminal states tie by definition
        if (qs[:, -1] - qs[:, -2]).min() > margin:
            return r
    raise RuntimeError("no tie-free reward found")
