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


# issue #22, item 4: a belief or likelihood that is not one fails early, naming the argument
@pytest.mark.parametrize(
    ("belief", "error", "match"),
    [
        ([-0.2, 1.2], ValueError, "belief"),
        ([np.nan, 1.0], ValueError, "belief"),
        ([np.inf, 0.0], ValueError, "belief"),
        ([0.3, 0.3], ValueError, "belief must sum to 1"),
        ([0.0, 0.0], ValueError, "belief must sum to 1"),
        ([], ValueError, "belief"),
        ([0.5 + 0j, 0.5], TypeError, "belief"),
        (["a", "b"], TypeError, "belief"),
    ],
)
def test_update_belief_rejects_invalid_beliefs(belief, error, match):
    with pytest.raises(error, match=match):
        update_belief(belief, np.ones(len(belief)))


@pytest.mark.parametrize(
    ("likelihood", "error"),
    [
        ([np.nan, 1.0], ValueError),
        ([-1.0, 1.0], ValueError),
        ([1j, 1.0], TypeError),
        ([[1.0, 1.0]], ValueError),
    ],
)
def test_update_belief_rejects_invalid_likelihoods(likelihood, error):
    with pytest.raises(error, match="likelihood"):
        update_belief([0.5, 0.5], likelihood)


def test_update_belief_rejects_bad_on_impossible():
    with pytest.raises(ValueError, match="on_impossible"):
        update_belief([0.5, 0.5], [1.0, 1.0], on_impossible="ignore")
    with pytest.raises(TypeError, match="on_impossible"):
        update_belief([0.5, 0.5], [1.0, 1.0], on_impossible=None)


def test_update_belief_accepts_rounding_and_unnormalised_likelihoods():
    # a belief summing to 1 up to rounding, and a likelihood known up to a constant
    post = update_belief(np.full(3, 1 / 3), [2.0, 4.0, 2.0])
    np.testing.assert_allclose(post, [0.25, 0.5, 0.25])
    np.testing.assert_allclose(update_belief(np.float32([0.1, 0.9]), [1.0, 1.0]), [0.1, 0.9])


def test_human_action_likelihood_rejects_invalid_values():
    with pytest.raises(ValueError, match="q_human"):
        human_action_likelihood(np.array([[np.nan, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="q_human"):
        human_action_likelihood(np.zeros((0, 2)))
    with pytest.raises(TypeError, match="q_human"):
        human_action_likelihood(np.array([[1j, 0.0], [1.0, 0.0]]))
    with pytest.raises(TypeError, match="available"):
        human_action_likelihood(np.zeros((2, 2)), available=[0.5, 2.0])
    with pytest.raises(TypeError, match="available"):
        human_action_likelihood(np.zeros((2, 2)), available=["yes", "no"])
    with pytest.raises(ValueError, match="beta"):
        human_action_likelihood(np.zeros((2, 2)), beta=-1.0)


def test_belief_update_from_values_rejects_non_integer_actions():
    q = np.array([[1.0, 0.0], [0.0, 1.0]])
    for bad in (True, 1.0, "1"):
        with pytest.raises(TypeError, match="human_action"):
            belief_update_from_values([0.5, 0.5], q, bad)
    np.testing.assert_allclose(belief_update_from_values([0.5, 0.5], q, np.int64(1)), [0, 1])
    with pytest.raises(ValueError, match="belief"):
        belief_update_from_values([-0.5, 1.5], q, 1)
