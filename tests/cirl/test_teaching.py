"""The gridworld teaching experiment: MaxEnt pieces against brute-force enumeration."""

import itertools

import numpy as np
import pytest
from scipy.special import logsumexp

from pymc_birl.cirl import (
    deployment_regret,
    enumerate_feature_counts,
    instructive_trajectory,
    maxent_irl,
    maxent_statistics,
    optimal_trajectory,
    teaching_world,
    trajectory_kl,
)


def _all_sequences(world):
    """Feature counts of every one of the 5^T action sequences (brute force)."""
    feats = []
    for seq in itertools.product(range(5), repeat=world.horizon):
        s, phi = world.start, np.zeros(world.n_features)
        for a in seq:
            s = world.next_state[s, a]
            phi = phi + world.features[s]
        feats.append(phi)
    return np.asarray(feats)


@pytest.fixture(scope="module")
def small_world():
    return teaching_world(grid_size=4, n_features=3, horizon=4, rbf_width=1.2, rng=3)


def test_world_layout():
    w = teaching_world(grid_size=5, horizon=2)
    assert w.start == 12 and w.cell(w.start) == (2, 2)
    # N from the top row and W from the left column stay put
    assert w.next_state[0, 0] == 0 and w.next_state[0, 3] == 0 and w.next_state[0, 1] == 5
    c = w.centres[0]
    s = int(c[0]) * 5 + int(c[1])
    assert w.features[s, 0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="grid_size"):
        teaching_world(grid_size=1)
    with pytest.raises(ValueError, match="rbf_width"):
        teaching_world(rbf_width=0)


def test_soft_value_iteration_matches_enumeration(small_world, rng):
    phi_all = _all_sequences(small_world)
    for lam in (0.5, 2.0):
        theta = rng.uniform(-1, 1, 3)
        log_z, expected = maxent_statistics(small_world, theta, lam=lam)
        logits = lam * phi_all @ theta
        assert log_z == pytest.approx(logsumexp(logits), abs=1e-10)
        p = np.exp(logits - logsumexp(logits))
        np.testing.assert_allclose(expected, p @ phi_all, atol=1e-10)


def test_kl_matches_enumeration(small_world, rng):
    phi_all = _all_sequences(small_world)
    theta, theta_hat = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    lp = phi_all @ theta - logsumexp(phi_all @ theta)
    lq = phi_all @ theta_hat - logsumexp(phi_all @ theta_hat)
    kl = np.sum(np.exp(lp) * (lp - lq))
    assert trajectory_kl(small_world, theta, theta_hat) == pytest.approx(kl, abs=1e-10)
    assert trajectory_kl(small_world, theta, theta) == pytest.approx(0.0, abs=1e-12)


def test_optimal_and_instructive_trajectories_against_enumeration(small_world, rng):
    phi_all = _all_sequences(small_world)
    distinct, _ = enumerate_feature_counts(small_world)
    assert distinct.shape[0] < phi_all.shape[0]
    for _ in range(5):
        theta = rng.uniform(-1, 1, 3)
        states, phi = optimal_trajectory(small_world, theta)
        assert states.size == small_world.horizon + 1
        assert phi @ theta == pytest.approx((phi_all @ theta).max(), abs=1e-12)
        eta = 0.7
        _, target = maxent_statistics(small_world, theta)
        score = phi_all @ theta - eta * ((phi_all - target) ** 2).sum(axis=1)
        inst = instructive_trajectory(small_world, theta, eta=eta)
        got = inst @ theta - eta * ((inst - target) ** 2).sum()
        assert got == pytest.approx(score.max(), abs=1e-9)


def test_maxent_irl_recovers_theta_from_matching_features(small_world):
    theta = np.array([0.6, -0.3, 0.2])
    _, expected = maxent_statistics(small_world, theta, lam=1.0)
    np.testing.assert_allclose(maxent_irl(small_world, expected), theta, atol=1e-5)
    # a demonstration at the edge of the feature polytope pushes the estimate to the box
    _, phi = optimal_trajectory(small_world, theta)
    assert np.abs(maxent_irl(small_world, phi)).max() == pytest.approx(1.0)


def test_regret_is_never_negative_and_zero_for_the_truth(small_world, rng):
    for _ in range(50):
        theta, theta_hat = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        assert deployment_regret(small_world, theta, theta_hat) >= 0.0
        assert deployment_regret(small_world, theta, theta_hat, starts=[0, 5]) >= 0.0
        assert deployment_regret(small_world, theta, theta) == 0.0
