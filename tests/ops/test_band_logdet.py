"""Banded LU + selected inversion for ValueWalk's log-determinant, against dense references."""

import numpy as np
import pytest

pytest.importorskip("numba")

from pymc_birl import envs  # noqa: E402
from pymc_birl.ops import logdet_op as VP  # noqa: E402
from pymc_birl.ops._band_logdet import band_logdet, band_logdet_and_grad, band_plan  # noqa: E402


def _dense_reference(mdp, policy):
    """log det M and d/d pi(s, a) = -gamma sum_s' T[(s, a), s'] (M^{-1})[s', s], densely."""
    n, n_a = mdp.n_states, mdp.n_actions
    t = mdp.continuation_matrix
    t = t.toarray() if hasattr(t, "toarray") else np.asarray(t)
    t3 = t.reshape(n, n_a, n)
    m = np.eye(n) - mdp.discount * np.einsum("sa,sat->st", policy, t3)
    m_inv = np.linalg.inv(m)
    return np.linalg.slogdet(m)[1], -mdp.discount * np.einsum("sat,ts->sa", t3, m_inv)


@pytest.mark.parametrize(
    "make",
    [
        lambda rng: envs.gridworld(6, 5, slip=0.1, discount=0.95),
        lambda rng: envs.gridworld(5, 5, slip=0.2, discount=0.9, walls=[(1, 1), (2, 3)]),
        lambda rng: envs.gridworld(4, 4, discount=0.9, terminal_cells=[(3, 3)]),
        lambda rng: envs.random_mdp(25, 3, 4, rng=rng, sparse=True, discount=0.99),
        lambda rng: envs.random_mdp(12, 2, 12, rng=rng, sparse=False, discount=0.5),
    ],
)
def test_banded_logdet_and_gradient_match_dense(make, rng):
    mdp = make(rng)
    plan = band_plan(mdp.continuation_matrix, mdp.n_states, mdp.n_actions)
    assert 0 <= plan.bandwidth < mdp.n_states
    for policy in (
        rng.dirichlet(np.ones(mdp.n_actions), size=mdp.n_states),
        np.eye(mdp.n_actions)[rng.integers(mdp.n_actions, size=mdp.n_states)],  # deterministic
    ):
        ref_ld, ref_g = _dense_reference(mdp, policy)
        ld, g = band_logdet_and_grad(plan, mdp.discount, policy)
        assert ld == pytest.approx(ref_ld, abs=1e-10)
        assert band_logdet(plan, mdp.discount, policy) == pytest.approx(ref_ld, abs=1e-10)
        np.testing.assert_allclose(g, ref_g, atol=1e-10)


def test_gridworld_band_is_about_its_side():
    mdp = envs.gridworld(30, 30, slip=0.1, discount=0.9)
    plan = band_plan(mdp.continuation_matrix, mdp.n_states, mdp.n_actions)
    assert plan.bandwidth <= 2 * 30


def test_ops_use_the_band_and_the_scipy_path_agrees(rng, monkeypatch):
    """PolicyLogDet / PolicyLogDetGrad's perform: banded with numba, scipy without; equal."""
    import pytensor
    import pytensor.tensor as pt

    mdp = envs.gridworld(5, 5, slip=0.1, discount=0.9)
    policy = rng.dirichlet(np.ones(4), size=25)
    pi = pt.matrix("pi")
    out = VP.policy_logdet(mdp, pi)
    fn = pytensor.function([pi], [out, pt.grad(out, pi)])
    assert VP._band_plan(mdp) is not None
    banded = fn(policy)
    monkeypatch.setattr(VP, "_band_plan", lambda mdp: None)
    scipy_path = pytensor.function([pi], [out, pt.grad(out, pi)])(policy)
    assert banded[0] == pytest.approx(float(scipy_path[0]), abs=1e-10)
    np.testing.assert_allclose(banded[1], scipy_path[1], atol=1e-10)


def test_wrong_policy_shape_is_an_error():
    mdp = envs.gridworld(3, 3, discount=0.9)
    plan = band_plan(mdp.continuation_matrix, 9, 4)
    with pytest.raises(ValueError, match="policy must have shape"):
        band_logdet(plan, 0.9, np.ones((9, 3)) / 3)
