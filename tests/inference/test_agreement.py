"""PolicyWalk, ValueWalk and reward-space NUTS sample the same posterior (5x5 gridworld)."""

import arviz as az
import numpy as np
import pymc as pm
import pytest

from pymc_birl import build_birl_model, envs, simulate_demonstrations
from pymc_birl.inference import PolicyWalk


@pytest.mark.slow
def test_three_samplers_agree_on_a_gridworld():
    mdp = envs.gridworld(5, 5, slip=0.1, discount=0.9)
    true = np.zeros(25)
    true[24] = 1.0
    true[12] = -1.0
    demos = simulate_demonstrations(mdp, true, beta=2.0, n_trajectories=8, horizon=5, rng=3)
    opts = {"beta": 2.0, "bellman": "soft", "prior_scale": 1.0}
    sample = {"chains": 2, "cores": 1, "progressbar": False, "compute_convergence_checks": False}
    with build_birl_model(mdp, demos, **opts):
        nuts = pm.sample(1000, tune=700, random_seed=1, **sample)
    with build_birl_model(mdp, demos, parametrization="value", **opts):
        value = pm.sample(1000, tune=700, random_seed=2, init="jitter+adapt_full", **sample)
    model = build_birl_model(mdp, demos, **opts)
    with model:
        walk = pm.sample(
            40000,
            tune=2000,
            random_seed=3,
            step=PolicyWalk([model["reward"]], delta=0.25, r_max=3.0),
            **sample,
        )
    summaries = {
        name: az.summary(idata, var_names=["reward"])
        for name, idata in (("nuts", nuts), ("value", value), ("walk", walk))
    }
    ref = summaries["nuts"]
    for name in ("value", "walk"):
        other = summaries[name]
        se = np.hypot(ref["mcse_mean"].to_numpy(), other["mcse_mean"].to_numpy())
        z = (other["mean"].to_numpy() - ref["mean"].to_numpy()) / se
        # 25 dimensions x 2 comparisons: 4.5 keeps the family-wise false alarm rate tiny
        assert np.abs(z).max() < 4.5, (name, z)
        np.testing.assert_allclose(other["sd"].to_numpy(), ref["sd"].to_numpy(), rtol=0.2)
