"""The explicit POMDP and its generic solvers against exact belief-tree recursion."""

import numpy as np
import pytest

from pymc_birl.cirl import POMDP, pomdp_point_based, pomdp_value_iteration


def _random_pomdp(rng, n=3, n_a=2, n_o=2, horizon=3, discount=0.9, time_varying=False):
    shape = (horizon, n, n_a) if time_varying else (n, n_a)
    p = rng.dirichlet(np.ones(n * n_o), size=shape).reshape(*shape, n, n_o)
    r = rng.normal(size=shape)
    return POMDP(p, r, discount=discount, horizon=horizon, initial_belief=rng.dirichlet(np.ones(n)))


def _tree_value(pomdp, b, t=0):
    """max_a b.R_a + gamma sum_o P(o | b, a) V_{t+1}(b'), by plain recursion."""
    if t == pomdp.horizon:
        return 0.0
    p, r = pomdp.model_at(t)
    best = -np.inf
    for a in range(pomdp.n_actions):
        val = b @ r[:, a]
        for o in range(pomdp.n_observations):
            post = b @ p[:, a, :, o]
            if post.sum() > 0:
                val += pomdp.discount * post.sum() * _tree_value(pomdp, post / post.sum(), t + 1)
        best = max(best, val)
    return best


@pytest.mark.parametrize("time_varying", [False, True])
def test_exact_value_iteration_matches_belief_recursion(rng, time_varying):
    for _ in range(4):
        pomdp = _random_pomdp(rng, time_varying=time_varying)
        sol = pomdp_value_iteration(pomdp)
        assert sol.value == pytest.approx(_tree_value(pomdp, pomdp.initial_belief), abs=1e-10)
        # at other beliefs and later steps too
        for t in range(pomdp.horizon):
            b = rng.dirichlet(np.ones(pomdp.n_states))
            assert sol.value_at(b, t) == pytest.approx(_tree_value(pomdp, b, t), abs=1e-10)
            q = sol.q_values(b, t)
            assert q.max() == pytest.approx(sol.value_at(b, t), abs=1e-10)


def test_point_based_is_a_lower_bound_and_tight_on_rich_sets(rng):
    for _ in range(4):
        pomdp = _random_pomdp(rng)
        exact = pomdp_value_iteration(pomdp).value
        pb = pomdp_point_based(pomdp, n_beliefs=200, rng=rng)
        assert pb.value <= exact + 1e-10
        assert pb.value >= exact - 0.05 * max(1.0, abs(exact))


def test_infinite_horizon_truncation(rng):
    p = rng.dirichlet(np.ones(4), size=(2, 2)).reshape(2, 2, 2, 2)
    r = rng.normal(size=(2, 2))
    pomdp = POMDP(p, r, discount=0.5, horizon=None, initial_belief=[0.5, 0.5])
    sol = pomdp_value_iteration(pomdp, tol=1e-8)
    assert len(sol.alphas) == 1
    finite = POMDP(p, r, discount=0.5, horizon=40, initial_belief=[0.5, 0.5])
    assert sol.value == pytest.approx(pomdp_value_iteration(finite).value, abs=1e-7)
    pb = pomdp_point_based(pomdp, rng=0, tol=1e-9)
    assert pb.value <= sol.value + 1e-7


def test_belief_update_is_bayes():
    p = np.zeros((2, 1, 2, 2))
    p[0, 0, 0] = [0.85, 0.15]
    p[1, 0, 1] = [0.15, 0.85]
    pomdp = POMDP(p, np.zeros((2, 1)), discount=1.0, horizon=1, initial_belief=[0.5, 0.5])
    np.testing.assert_allclose(
        pomdp.update_belief([0.3, 0.7], 0, 1),
        [0.3 * 0.15, 0.7 * 0.85] / np.float64(0.3 * 0.15 + 0.7 * 0.85),
    )
    np.testing.assert_allclose(pomdp.observation_probabilities([0.5, 0.5], 0), [0.5, 0.5])


def test_validation():
    p = np.full((2, 1, 2, 1), 0.5)
    with pytest.raises(ValueError, match="sums to"):
        POMDP(p * 0.5, np.zeros((2, 1)), discount=0.9, horizon=1, initial_belief=[1, 0])
    with pytest.raises(ValueError, match="rewards must have shape"):
        POMDP(p, np.zeros((2, 2)), discount=0.9, horizon=1, initial_belief=[1, 0])
    with pytest.raises(ValueError, match="infinite horizon needs discount < 1"):
        POMDP(p, np.zeros((2, 1)), discount=1.0, horizon=None, initial_belief=[1, 0])
    with pytest.raises(ValueError, match="initial_belief"):
        POMDP(p, np.zeros((2, 1)), discount=0.9, horizon=1, initial_belief=[1, 1])
