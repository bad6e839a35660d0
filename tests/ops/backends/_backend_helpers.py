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


def assert_means_agree(idata, ref, label, var_name="reward"):
    """Posterior means within 5 Monte Carlo standard errors (plus a small floor)."""
    import arviz as az

    a = az.summary(idata, var_names=[var_name], kind="all")
    b = az.summary(ref, var_names=[var_name], kind="all")
    se = np.sqrt(a["mcse_mean"].values ** 2 + b["mcse_mean"].values ** 2)
    diff = np.abs(a["mean"].values - b["mean"].values)
    assert np.all(diff <= 5 * se + 0.05), (label, diff.max(), se.max())
