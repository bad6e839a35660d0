import pickle

import numpy as np
import pytest
import scipy.sparse as sp

from pymc_birl import TabularMDP, envs


def _two_state():
    t = np.zeros((2, 2, 2))
    t[:, 0, 0] = 1.0
    t[:, 1, 1] = 1.0
    return t


def test_basic_properties_and_coords():
    mdp = TabularMDP(_two_state(), 0.9, state_labels=["a", "b"], action_labels=["l", "r"])
    assert (mdp.n_states, mdp.n_actions, mdp.discount) == (2, 2, 0.9)
    assert mdp.coords() == {"state": ["a", "b"], "action": ["l", "r"]}
    np.testing.assert_allclose(mdp.initial_state_dist, [0.5, 0.5])
    assert TabularMDP(_two_state(), 0.5).coords() == {"state": [0, 1], "action": [0, 1]}


def test_dense_and_sparse_forms_are_equivalent():
    dense = envs.gridworld(3, 4, sparse=False)
    sparse = envs.gridworld(3, 4, sparse=True)
    assert sparse.is_sparse and not dense.is_sparse
    np.testing.assert_array_equal(
        sparse.transition_matrix.toarray().reshape(12, 4, 12), dense.transition_matrix
    )


def test_immutable_and_hashable_by_content():
    a = TabularMDP(_two_state(), 0.9)
    b = TabularMDP(_two_state(), 0.9)
    c = TabularMDP(_two_state(), 0.8)
    assert a == b and hash(a) == hash(b)
    assert a != c
    with pytest.raises(AttributeError):
        a.foo = 1
    with pytest.raises(ValueError):
        a.transition_matrix[0, 0, 0] = 0.5  # read-only array


def test_pickle_round_trip():
    mdp = envs.gridworld(3, 3, walls=[(1, 1)], terminal_cells=[(2, 2)])
    again = pickle.loads(pickle.dumps(mdp))
    assert again == mdp
    assert again.state_labels == mdp.state_labels


def test_terminal_states_become_self_loops_with_no_continuation():
    t = np.full((3, 2, 3), 1 / 3)
    mdp = TabularMDP(t, 0.9, terminal_states=[2])
    np.testing.assert_allclose(mdp.transition_matrix[2], np.eye(3)[[2, 2]])
    cont = mdp.continuation_matrix.reshape(3, 2, 3)
    np.testing.assert_array_equal(cont[2], 0.0)
    np.testing.assert_allclose(cont[:2], 1 / 3)
    # default start distribution avoids terminal states
    np.testing.assert_allclose(mdp.initial_state_dist, [0.5, 0.5, 0.0])


def test_terminal_states_sparse_match_dense():
    dense = envs.gridworld(3, 3, terminal_cells=[(2, 2)], sparse=False)
    sparse = envs.gridworld(3, 3, terminal_cells=[(2, 2)], sparse=True)
    np.testing.assert_allclose(sparse.continuation_matrix.toarray(), dense.continuation_matrix)


# ---------------------------------------------------------------- validation errors
def test_error_negative_entry():
    t = _two_state()
    t[1, 0, 0] = 1.5
    t[1, 0, 1] = -0.5
    with pytest.raises(ValueError, match=r"transition_matrix has a negative entry.*s=1, a=0"):
        TabularMDP(t, 0.9)


def test_error_non_finite_entry():
    t = _two_state()
    t[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match=r"transition_matrix has a non-finite entry.*s=0, a=1"):
        TabularMDP(t, 0.9)


def test_error_row_does_not_sum_to_one_names_the_row():
    t = _two_state()
    t[1, 1, 1] = 0.9
    with pytest.raises(ValueError, match=r"row \(s=1, a=1\) sums to 0.9"):
        TabularMDP(t, 0.9)


def test_error_row_sum_sparse():
    t = sp.csr_matrix(_two_state().reshape(4, 2))
    t = t.tolil()
    t[3, 1] = 0.5
    with pytest.raises(ValueError, match=r"row \(s=1, a=1\)"):
        TabularMDP(t.tocsr(), 0.9)


def test_row_sum_tolerance_is_1e_8():
    t = _two_state()
    t[0, 0, 0] = 1 + 5e-9
    TabularMDP(t, 0.9)  # within tolerance
    t[0, 0, 0] = 1 + 5e-8
    with pytest.raises(ValueError, match="transition_matrix row"):
        TabularMDP(t, 0.9)


@pytest.mark.parametrize("shape", [(2, 2), (2, 2, 3), (0, 1, 0)])
def test_error_shape_mismatch(shape):
    with pytest.raises(ValueError, match="transition_matrix must have shape"):
        TabularMDP(np.ones(shape), 0.9)


def test_error_sparse_shape():
    with pytest.raises(ValueError, match=r"shape \(S \* A, S\)"):
        TabularMDP(sp.csr_matrix(np.ones((5, 2)) / 2), 0.9)


@pytest.mark.parametrize("discount", [-0.1, 1.0, 1.5, np.nan])
def test_error_discount(discount):
    with pytest.raises(ValueError, match="discount must lie in"):
        TabularMDP(_two_state(), discount)


def test_error_label_lengths():
    with pytest.raises(ValueError, match="state_labels must have 2 entries"):
        TabularMDP(_two_state(), 0.9, state_labels=["a"])
    with pytest.raises(ValueError, match="action_labels must have 2 entries"):
        TabularMDP(_two_state(), 0.9, action_labels=["a", "b", "c"])


@pytest.mark.parametrize(
    ("dist", "msg"),
    [([1.0], "must have shape"), ([0.7, 0.7], "must sum to 1"), ([1.5, -0.5], "non-negative")],
)
def test_error_initial_state_dist(dist, msg):
    with pytest.raises(ValueError, match=f"initial_state_dist {msg}|initial_state_dist.*{msg}"):
        TabularMDP(_two_state(), 0.9, initial_state_dist=dist)


def test_error_terminal_index():
    with pytest.raises(ValueError, match="terminal_states contains index 5"):
        TabularMDP(_two_state(), 0.9, terminal_states=[5])


def test_error_feature_shape():
    with pytest.raises(ValueError, match="feature_matrix must have shape"):
        TabularMDP(_two_state(), 0.9, feature_matrix=np.ones((3, 2)))


def test_policy_transitions_dense_sparse(rng):
    mdp_s = envs.random_mdp(20, 3, 4, rng=1)
    mdp_d = TabularMDP(mdp_s.transition_matrix.toarray().reshape(20, 3, 20), 0.9)
    pi = rng.dirichlet(np.ones(3), size=20)
    np.testing.assert_allclose(
        mdp_s.policy_transitions(pi).toarray(), mdp_d.policy_transitions(pi), atol=1e-14
    )
    acts = rng.integers(0, 3, size=20)
    np.testing.assert_allclose(
        mdp_s.policy_transitions(acts).toarray(), mdp_d.policy_transitions(acts)
    )


@pytest.mark.parametrize(
    ("discount", "error"),
    [("0.9", TypeError), (False, TypeError), (np.array([0.5]), TypeError), (0.5j, TypeError)],
)
def test_discount_rejects_non_real_scalars(discount, error):
    with pytest.raises(error, match="discount"):
        TabularMDP(_two_state(), discount)


def test_policy_transitions_rejects_float_actions():
    mdp = TabularMDP(_two_state(), 0.9)
    with pytest.raises(TypeError, match="policy"):
        mdp.policy_transitions(np.array([0.7, 1.2]))
    with pytest.raises(ValueError, match="policy"):
        mdp.policy_transitions(np.array([0, 2]))
    with pytest.raises(ValueError, match="policy"):
        mdp.policy_transitions(np.ones((3, 2)) / 2)
    with pytest.raises(TypeError, match="continuation"):
        mdp.policy_transitions(np.array([0, 1]), continuation="no")
    with pytest.raises(ValueError, match="values"):
        mdp.expected_next(np.ones(3))


def test_labels_must_be_hashable():
    with pytest.raises(TypeError, match="state_labels"):
        TabularMDP(_two_state(), 0.9, state_labels=[{0}, {1}])


# issue #22, item 7: the edges of the MDP
def _float32_rows(rng, n_states=5, n_actions=3):
    t = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions)).astype(np.float32)
    sums = t.astype(float).sum(axis=2)
    assert np.abs(sums - 1).max() > 1e-8  # float32 rounding is beyond the float64 tolerance
    return t


def test_float32_transitions_that_are_distributions_are_accepted(rng):
    t = _float32_rows(rng)
    mdp = TabularMDP(t, 0.9)
    # stored in float64 and renormalised: the planners see stochastic rows
    assert mdp.transition_matrix.dtype == np.float64
    np.testing.assert_allclose(mdp.transition_matrix.sum(axis=2), 1.0, atol=1e-15, rtol=0)
    np.testing.assert_allclose(mdp.transition_matrix, t, rtol=1e-6)
    sparse = TabularMDP(sp.csr_matrix(t.reshape(15, 5)), 0.9)
    np.testing.assert_allclose(sparse.transition_matrix.toarray(), mdp.transition_matrix_2d)
    # the tolerance grows with the rounding of float32, not to anything
    t[0, 0, 0] += np.float32(1e-3)
    with pytest.raises(ValueError, match=r"transition_matrix row \(s=0, a=0\)"):
        TabularMDP(t, 0.9)


def test_float32_initial_state_dist_is_accepted(rng):
    dist = rng.dirichlet(np.ones(7)).astype(np.float32)
    t = np.full((7, 1, 7), 1 / 7)
    mdp = TabularMDP(t, 0.9, initial_state_dist=dist)
    assert mdp.initial_state_dist.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("sparse", [False, True])
def test_complex_or_half_precision_transitions_are_rejected(sparse):
    t = _two_state().astype(complex)
    with pytest.raises(TypeError, match="transition_matrix"):
        TabularMDP(sp.csr_matrix(t.reshape(4, 2)) if sparse else t, 0.9)
    if not sparse:  # scipy.sparse has no float16
        with pytest.raises(TypeError, match="transition_matrix"):
            TabularMDP(_two_state().astype(np.float16), 0.9)
    with pytest.raises(TypeError, match="transition_matrix"):
        TabularMDP(np.full((2, 2, 2), "0.5"), 0.9)


def test_empty_sparse_transitions_and_features_are_rejected():
    with pytest.raises(ValueError, match="transition_matrix"):
        TabularMDP(sp.csr_matrix((0, 3)), 0.9)
    with pytest.raises(ValueError, match="feature_matrix"):
        TabularMDP(_two_state(), 0.9, feature_matrix=np.zeros((2, 0)))
    with pytest.raises(ValueError, match="feature_matrix"):
        TabularMDP(_two_state(), 0.9, feature_matrix=np.zeros((2, 2, 0)))
    with pytest.raises(TypeError, match="feature_matrix"):
        TabularMDP(_two_state(), 0.9, feature_matrix=np.ones((2, 1)) * 1j)
    with pytest.raises(TypeError, match="initial_state_dist"):
        TabularMDP(_two_state(), 0.9, initial_state_dist=[0.5 + 0j, 0.5])
