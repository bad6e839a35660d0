import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
import scipy.sparse as sp

from pymc_birl import TabularMDP, envs, q_star
from pymc_birl import planning as P
from pymc_birl.ops.q_star_op import QStar, QStarGrad, clear_cache


def _mdp(sparse, n=10, seed=1):
    return envs.random_mdp(n, 3, 4, rng=seed, sparse=sparse, discount=0.9)


def _central_diff(f, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        d = np.zeros_like(x)
        d[idx] = eps
        g[idx] = (f(x + d) - f(x - d)) / (2 * eps)
    return g


def _rel_err(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-12)


def _away_from_ties(rng, mdp, shape):
    # a reward whose greedy policy has a clear margin, so finite differences stay on one
    # piece of the piecewise-linear hard Q*
    for _ in range(100):
        r = rng.normal(size=shape)
        q = P.policy_iteration(mdp, r)
        qs = np.sort(q, axis=1)
        if (qs[:, -1] - qs[:, -2]).min() > 1e-3:
            return r
    raise RuntimeError("no tie-free reward found")


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("bellman", ["hard", "soft"])
def test_forward_matches_planner(sparse, bellman, rng):
    mdp = _mdp(sparse)
    r = pt.matrix("r")
    f = pytensor.function([r], q_star(mdp, r, bellman=bellman, beta=2.0))
    for _ in range(3):  # repeated calls exercise the warm start
        reward = rng.normal(size=(10, 3))
        got = f(reward)
        if bellman == "hard":
            ref = P.value_iteration(mdp, reward, tol=1e-12)
        else:
            ref = P.value_iteration(mdp, reward, bellman="soft", beta=2.0, tol=1e-12)
        np.testing.assert_allclose(got, ref, atol=1e-10, rtol=0)
        assert P.bellman_residual(mdp, reward, got, bellman=bellman, beta=2.0) < 1e-10


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("bellman", ["hard", "soft"])
@pytest.mark.parametrize("kind", ["state", "state_action"])
def test_reward_gradient_central_differences(sparse, bellman, kind, rng):
    mdp = _mdp(sparse)
    shape = (10,) if kind == "state" else (10, 3)
    r = pt.vector("r") if kind == "state" else pt.matrix("r")
    w = rng.normal(size=(10, 3))
    loss = (q_star(mdp, r, bellman=bellman, beta=1.5) * w).sum()
    f = pytensor.function([r], loss)
    g = pytensor.function([r], pt.grad(loss, r))
    x = _away_from_ties(rng, mdp, shape)
    assert _rel_err(g(x), _central_diff(f, x)) < 1e-6


@pytest.mark.parametrize("bellman", ["hard", "soft"])
def test_verify_grad(bellman, rng):
    # pytensor's own checker (one-sided differences); the solvers are exact enough for it.
    mdp = _mdp(False, n=6)
    x = _away_from_ties(rng, mdp, (6, 3))
    pytensor.gradient.verify_grad(
        lambda r: q_star(mdp, r, bellman=bellman, beta=1.0),
        [x],
        rng=rng,
        abs_tol=1e-5,
        rel_tol=1e-5,
    )


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("bellman", ["hard", "soft"])
def test_discount_and_beta_gradients(sparse, bellman, rng):
    mdp = _mdp(sparse)
    reward = _away_from_ties(rng, mdp, (10, 3))
    w = rng.normal(size=(10, 3))
    gamma, beta = pt.scalar("gamma"), pt.scalar("beta")
    loss = (q_star(mdp, reward, bellman=bellman, beta=beta, discount=gamma) * w).sum()
    inputs = [gamma, beta] if bellman == "soft" else [gamma]
    f = pytensor.function(inputs, loss, on_unused_input="ignore")
    g = pytensor.function(inputs, pt.grad(loss, inputs), on_unused_input="ignore")
    point = [0.85, 1.7][: len(inputs)]
    grads = g(*point)
    num_gamma = _central_diff(lambda x: f(x.item(), *point[1:]), np.array(point[0]))
    assert _rel_err(grads[0], num_gamma) < 1e-6
    if bellman == "soft":
        num_beta = _central_diff(lambda x: f(point[0], x.item()), np.array(point[1]))
        assert _rel_err(grads[1], num_beta) < 1e-6


@pytest.mark.parametrize("bellman", ["hard", "soft"])
def test_dense_transition_gradient(bellman, rng):
    base = _mdp(False, n=5)
    mdp = TabularMDP(base.transition_matrix, 0.9, terminal_states=[4])
    reward = _away_from_ties(rng, mdp, (5, 3))
    w = rng.normal(size=(5, 3))
    t = pt.tensor3("t")
    loss = (q_star(mdp, reward, bellman=bellman, beta=1.3, transition_matrix=t) * w).sum()
    f = pytensor.function([t], loss)
    g = pytensor.function([t], pt.grad(loss, t))
    t0 = rng.dirichlet(np.ones(5), size=(5, 3))
    # q_star refuses rows that are not distributions (#22), so the central differences move
    # along the simplex: row (s, a) towards vertex j, d = e_j - t0[s, a], whose entries sum
    # to 0; these directions span every row's tangent space
    grad, eps = g(t0), 1e-6
    num, ana = [], []
    for s, a, j in np.ndindex(t0.shape):
        d = np.zeros_like(t0)
        d[s, a] = -t0[s, a]
        d[s, a, j] += 1.0
        num.append((f(t0 + eps * d) - f(t0 - eps * d)) / (2 * eps))
        ana.append((grad * d).sum())
    assert _rel_err(np.array(ana), np.array(num)) < 1e-6
    # and the forward equals the planner on that T
    ref_mdp = TabularMDP(t0, 0.9, terminal_states=[4])
    q_fn = pytensor.function(
        [t], q_star(mdp, reward, bellman=bellman, beta=1.3, transition_matrix=t)
    )
    ref = (
        P.policy_iteration(ref_mdp, reward)
        if bellman == "hard"
        else P.soft_policy_iteration(ref_mdp, reward, beta=1.3)
    )
    np.testing.assert_allclose(q_fn(t0), ref, atol=1e-10)


def test_infer_shape_leaves_no_solver_in_shape_graph():
    mdp = _mdp(True)
    r = pt.vector("r")
    q = q_star(mdp, r)
    shape_fn = pytensor.function([r], q.shape, on_unused_input="ignore")
    ops = {type(node.op) for node in shape_fn.maker.fgraph.apply_nodes}
    assert QStar not in ops
    np.testing.assert_array_equal(shape_fn(np.zeros(10)), [10, 3])
    grad = pt.grad(q.sum(), r)
    gshape = pytensor.function([r], grad.shape, on_unused_input="ignore")
    ops = {type(node.op) for node in gshape.maker.fgraph.apply_nodes}
    assert not ops & {QStar, QStarGrad}


def test_different_mdps_are_not_merged():
    a = envs.chain(4, slip=0.1)
    b = envs.chain(4, slip=0.3)
    r = pt.vector("r")
    f = pytensor.function([r], [q_star(a, r), q_star(b, r)])
    qa, qb = f(np.array([0.0, 0, 0, 1]))
    assert not np.allclose(qa, qb)
    assert QStar(a) == QStar(envs.chain(4, slip=0.1))
    assert hash(QStar(a)) == hash(QStar(envs.chain(4, slip=0.1)))


def test_gradient_after_the_cache_was_cleared(rng):
    # a gradient evaluated in a fresh thread-cache still matches finite differences
    mdp = _mdp(True)
    r = pt.matrix("r")
    loss = q_star(mdp, r).sum()
    g = pytensor.function([r], pt.grad(loss, r))
    f = pytensor.function([r], loss)
    x = _away_from_ties(rng, mdp, (10, 3))
    f(x)
    clear_cache()
    assert _rel_err(g(x), _central_diff(f, x)) < 1e-6


def test_non_finite_reward_gives_nan_not_an_exception():
    mdp = envs.chain(3)
    r = pt.vector("r")
    out = q_star(mdp, r).eval({r: np.array([0.0, np.inf, 1.0])})
    assert np.isnan(out).all()


def test_bad_inputs():
    mdp = envs.chain(3)
    with pytest.raises(ValueError, match=r"reward must have shape \(3,\) or \(3, 2\)"):
        q_star(mdp, np.zeros(4))
    with pytest.raises(ValueError, match="reward must have shape"):
        q_star(mdp, np.zeros((3, 2, 1)))
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        q_star(np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="bellman must be"):
        q_star(mdp, np.zeros(3), bellman="max")
    with pytest.raises(ValueError, match="beta must be positive"):
        q_star(mdp, np.zeros(3), bellman="soft", beta=-1.0)
    with pytest.raises(ValueError, match="discount must lie in"):
        q_star(mdp, np.zeros(3), discount=1.2)


def test_sparse_large_mdp_runs():
    mdp = envs.gridworld(30, 30)
    assert sp.issparse(mdp.transition_matrix)
    r = pt.vector("r")
    reward = np.zeros(900)
    reward[-1] = 1.0
    q = q_star(mdp, r).eval({r: reward})
    np.testing.assert_allclose(q, P.value_iteration(mdp, reward), atol=1e-8)


def test_warm_started_low_rank_path_stays_exact(rng):
    # 900 sparse states: successive nearby rewards take the low-rank-update path
    mdp = envs.gridworld(30, 30, discount=0.9)
    r = pt.vector("r")
    f = pytensor.function([r], q_star(mdp, r))
    reward = rng.normal(scale=0.3, size=900)
    for _ in range(4):
        reward = reward + rng.normal(scale=0.02, size=900)
        q = f(reward)
        assert P.bellman_residual(mdp, reward, q) < 1e-10


def test_old_argument_order_warns_and_gives_the_same_q():
    mdp = envs.chain(3)
    r = np.array([0.0, 0.0, 1.0])
    with pytest.warns(FutureWarning, match=r"call q_star\(mdp, reward"):
        old = q_star(r, mdp).eval()
    np.testing.assert_allclose(old, q_star(mdp, r).eval())


# --------------------------------------------------------------------------- issue #22, item 2
def _valid_t(rng, n_s=3, n_a=2):
    return rng.dirichlet(np.ones(n_s), size=(n_s, n_a))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.__setitem__((1, 0), t[1, 0] * 0.5), r"row \(s=1, a=0\) sums to 0\.5"),
        (lambda t: t.__setitem__((2, 1), t[2, 1] * 2.0), r"row \(s=2, a=1\) sums to 2"),
        (
            lambda t: t.__setitem__((0, 1), np.array([1.5, -0.5, 0.0])),
            r"negative entry -0\.5 at \(s=0, a=1, s'=1\)",
        ),
        (lambda t: t.__setitem__((0, 0, 2), np.nan), r"non-finite entry nan at \(s=0, a=0, s'=2\)"),
    ],
)
def test_constant_invalid_transitions_are_refused(rng, edit, match):
    mdp = envs.chain(3)
    t = _valid_t(rng)
    edit(t)
    with pytest.raises(ValueError, match="transition_matrix.*" + match):
        q_star(mdp, np.zeros(3), transition_matrix=t)


def test_transitions_of_the_wrong_shape_are_refused():
    mdp = envs.chain(3)
    with pytest.raises(
        ValueError, match=r"transition_matrix must have shape \(S, A, S\) = \(3, 2, 3\)"
    ):
        q_star(mdp, np.zeros(3), transition_matrix=np.full((3, 3, 3), 1 / 3))
    with pytest.raises(ValueError, match="transition_matrix must have shape"):
        q_star(mdp, np.zeros(3), transition_matrix=pt.matrix("t"))


def _bad_rows(rng):
    t = _valid_t(rng)
    half, double, negative = t.copy(), t.copy(), t.copy()
    half[1, 0] *= 0.5
    double[2, 1] *= 2.0
    negative[0, 1] = [1.5, -0.5, 0.0]
    nan = t.copy()
    nan[0, 0, 2] = np.nan
    return t, {"half": half, "double": double, "negative": negative, "nan": nan}


@pytest.mark.parametrize("mode", [None, "NUMBA"], ids=["C", "NUMBA"])
def test_variable_invalid_transitions_raise_at_run_time(rng, mode):
    mdp = envs.chain(3)
    r, t = pt.vector("r"), pt.tensor3("t")
    q = q_star(mdp, r, transition_matrix=t)
    f = pytensor.function([r, t], [q, pt.grad(q.sum(), t)], mode=mode)
    good, bad = _bad_rows(rng)
    reward = np.array([0.0, 0.0, 1.0])
    assert np.isfinite(f(reward, good)[0]).all()
    for name, t_bad in bad.items():
        with pytest.raises(ValueError, match="transition_matrix"):
            f(reward, t_bad)
            pytest.fail(f"{name} accepted")


def test_variable_invalid_transitions_give_nan_under_jax(rng):
    pytest.importorskip("jax")
    mdp = envs.chain(3)
    r, t = pt.vector("r"), pt.tensor3("t")
    f = pytensor.function([r, t], q_star(mdp, r, transition_matrix=t), mode="JAX")
    good, bad = _bad_rows(rng)
    reward = np.array([0.0, 0.0, 1.0])
    assert np.isfinite(f(reward, good)).all()
    for name, t_bad in bad.items():
        assert np.isnan(f(reward, t_bad)).all(), name


def test_dirichlet_transitions_are_accepted_in_float64_and_float32(rng):
    import pymc as pm

    mdp = envs.chain(4, slip=0.2)
    with pm.Model() as model:
        t = pm.Dirichlet("t", a=np.ones((4, 2, 4)))
        pm.Potential("q", q_star(mdp, np.array([0.0, 0.0, 0.0, 1.0]), transition_matrix=t).sum())
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    point = model.initial_point()
    rng_pt = np.random.default_rng(3)
    for _ in range(20):  # points all over the simplices, far from the initial one
        x = {k: rng_pt.normal(scale=3.0, size=v.shape) for k, v in point.items()}
        assert np.isfinite(logp(x)) and np.isfinite(dlogp(x)).all()
    # float32 rows are distributions up to float32 rounding, also when cast by the user
    t32 = pt.tensor3("t32", dtype="float32")
    reward = np.array([0.0, 0.0, 0.0, 1.0])
    for t_in in (t32, t32.astype("float64")):
        g = pytensor.function([t32], q_star(mdp, reward, transition_matrix=t_in))
        for alpha in (0.05, 1.0, 20.0):
            draws = rng.dirichlet(np.full(4, alpha), size=(4, 2)).astype(np.float32)
            assert np.isfinite(g(draws)).all(), alpha
    # a constant float32 matrix likewise, also with many states (more rounding per row)
    big = envs.random_mdp(200, 2, 200, rng=0, discount=0.9)
    t_big = rng.dirichlet(np.full(200, 0.5), size=(200, 2)).astype(np.float32)
    q_star(big, np.zeros(200), transition_matrix=t_big)


def test_transition_data_checked_after_set_data(rng):
    import pymc as pm

    mdp = envs.chain(3)
    good, bad = _bad_rows(rng)
    with pm.Model() as model:
        t = pm.Data("t", good)
        r = pm.Normal("r", shape=3)
        pm.Potential("q", q_star(mdp, r, transition_matrix=t).sum())
    logp = model.compile_logp()
    point = model.initial_point()
    assert np.isfinite(logp(point))
    with model:
        pm.set_data({"t": bad["double"]})
    with pytest.raises(ValueError, match=r"transition_matrix.*sum to 1 \(tolerance 1e-08\)"):
        logp(point)


def test_jax_checks_compile_without_pytensors_skipping_warning(rng):
    # pytensor's own JAX form of CheckAndRaise drops the check with a warning; ours is a
    # where() that gives NaN
    pytest.importorskip("jax")
    import warnings

    mdp = envs.chain(3)
    r, t = pt.vector("r"), pt.tensor3("t")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        f = pytensor.function([r, t], q_star(mdp, r, transition_matrix=t), mode="JAX")
    assert not [w for w in caught if "Skipping" in str(w.message)]
    assert "CheckedOrNaN" not in str(f.maker.fgraph.toposort())
    assert np.isfinite(f(np.zeros(3), _valid_t(rng))).all()
