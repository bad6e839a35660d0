"""Belief updates of the robot for rational and Boltzmann-rational humans."""

import numpy as np
import pytest

from pymc_birl.cirl import belief_update_from_values, human_action_likelihood, update_belief


def test_boltzmann_likelihood_matches_softmax_by_hand(rng):
    q = rng.normal(size=(3, 4))
    beta = 1.7
    lik = human_action_likelihood(q, beta=beta)
    by_hand = np.exp(beta * q) / np.exp(beta * q).sum(axis=0)
    np.testing.assert_allclose(lik, by_hand, rtol=1e-12)


def test_rational_likelihood_is_argmax_with_split_ties():
    q = np.array([[1.0, 0.0, 2.0], [1.0, 3.0, 0.0], [0.0, 3.0, 1.0]])
    np.testing.assert_allclose(
        human_action_likelihood(q), [[0.5, 0.0, 1.0], [0.5, 0.5, 0.0], [0.0, 0.5, 0.0]]
    )


def test_unavailable_actions_get_no_mass():
    q = np.array([[5.0, 5.0], [0.0, 1.0], [1.0, 0.0]])
    lik = human_action_likelihood(q, beta=2.0, available=[False, True, True])
    assert np.all(lik[0] == 0)
    np.testing.assert_allclose(lik.sum(axis=0), 1.0)
    with pytest.raises(ValueError, match="at least one"):
        human_action_likelihood(q, available=[False, False, False])


def test_bayes_rule_and_sequential_consistency(rng):
    prior = rng.dirichlet(np.ones(5))
    l1, l2 = rng.random(5), rng.random(5)
    post = update_belief(update_belief(prior, l1), l2)
    np.testing.assert_allclose(post, prior * l1 * l2 / (prior * l1 * l2).sum())


def test_off_path_observation_keeps_or_raises():
    b = np.array([0.0, 1.0])
    np.testing.assert_array_equal(update_belief(b, [1.0, 0.0]), b)
    with pytest.raises(ValueError, match="probability zero"):
        update_belief(b, [1.0, 0.0], on_impossible="raise")
    with pytest.raises(ValueError, match="likelihood must have shape"):
        update_belief(b, [1.0])


def test_update_from_values_rational_reveals_theta():
    q = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])  # action 1 under theta_1 and theta_2
    post = belief_update_from_values([0.2, 0.3, 0.5], q, 1)
    np.testing.assert_allclose(post, [0.0, 0.375, 0.625])
    with pytest.raises(ValueError, match="human_action must be in"):
        belief_update_from_values([0.2, 0.3, 0.5], q, 2)
