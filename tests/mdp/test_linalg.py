import numpy as np
import scipy.sparse as sp

from pymc_birl import envs
from pymc_birl.mdp.linalg import LowRankUpdatedFactor, PolicyFactor


def test_low_rank_update_matches_direct_solves(rng):
    mdp = envs.gridworld(16, 16)  # 256 states: sparse LU path
    n_a, gamma = mdp.n_actions, 0.95
    t = mdp.continuation_matrix
    acts = rng.integers(0, n_a, size=mdp.n_states)
    new = acts.copy()
    changed = rng.choice(mdp.n_states, size=7, replace=False)
    new[changed] = (new[changed] + 1) % n_a
    base = PolicyFactor(mdp.policy_transitions(acts), gamma)
    assert base.is_sparse
    delta = gamma * (t[changed * n_a + new[changed]] - t[changed * n_a + acts[changed]])
    upd = LowRankUpdatedFactor(base, changed, delta)
    m_new = (sp.identity(mdp.n_states) - gamma * mdp.policy_transitions(new)).toarray()
    b = rng.normal(size=mdp.n_states)
    np.testing.assert_allclose(upd.solve(b), np.linalg.solve(m_new, b), atol=1e-11)
    np.testing.assert_allclose(
        upd.solve(b, transpose=True), np.linalg.solve(m_new.T, b), atol=1e-11
    )


def test_dense_and_sparse_factors_agree(rng):
    mdp = envs.random_mdp(250, 2, 3, rng=rng)
    pi = rng.dirichlet(np.ones(2), size=250)
    p = mdp.policy_transitions(pi)
    sparse_f = PolicyFactor(p, 0.9)
    dense_f = PolicyFactor(p.toarray(), 0.9)
    assert sparse_f.is_sparse and not dense_f.is_sparse
    b = rng.normal(size=250)
    for tr in (False, True):
        np.testing.assert_allclose(
            sparse_f.solve(b, transpose=tr), dense_f.solve(b, transpose=tr), atol=1e-12
        )
