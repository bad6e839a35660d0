"""Preference likelihoods and the preference model against numpy references and quadrature."""

import itertools

import numpy as np
import pymc as pm
import pytest
from scipy import stats
from scipy.special import expit, log_expit, logsumexp

from pymc_birl import Demonstrations, TabularMDP, build_birl_model, envs
from pymc_birl.mdp.preferences import FIRST, SECOND, TIE, Preferences
from pymc_birl.model.preferences import (
    BradleyTerry,
    PlackettLuce,
    bradley_terry_logits,
    build_preference_model,
    plackett_luce_logp,
)

# ---------------------------------------------------------------------- numpy references


def _bt_logp_reference(g, beta, pairs, labels, nu=None):
    """log P(label) for each comparison, written out case by case (Davidson with nu)."""
    out = []
    for (i, j), lab in zip(pairs, labels, strict=True):
        pi, pj = np.exp(beta * g[i]), np.exp(beta * g[j])
        tie = 0.0 if nu is None else nu * np.sqrt(pi * pj)
        total = pi + pj + tie
        out.append(np.log({FIRST: pi, SECOND: pj, TIE: tie}[lab] / total))
    return np.array(out)


def _pl_logp_reference(g, beta, ranking):
    """Choose the best among all, then the best among the rest, ..."""
    rest = list(ranking)
    total = 0.0
    while rest:
        u = beta * np.asarray([g[k] for k in rest])
        total += u[0] - logsumexp(u)
        rest = rest[1:]
    return total


def _logp_of(var, point, model):
    return float(model.compile_logp(vars=[var])(point))


# ---------------------------------------------------------------------- likelihoods


def test_bradley_terry_equals_hand_computed_value():
    # G = (1, 0), beta = 2, trajectory 0 preferred: sigmoid(2) = 0.8807970779778823
    with pm.Model() as model:
        g = pm.Normal("g", shape=2)
        out = BradleyTerry("c", returns=g, beta=2.0, pairs=[[0, 1]], observed=[FIRST])
    assert np.exp(_logp_of(out, {"g": [1.0, 0.0]}, model)) == pytest.approx(0.8807970779778823)
    # Davidson, nu = 0.5, a tie: 0.5 e^(1/2) / (e + 1 + 0.5 e^(1/2)) = 0.18150...
    with pm.Model() as model:
        g = pm.Normal("g", shape=2)
        out = BradleyTerry(
            "c", returns=g, beta=1.0, pairs=[[0, 1]], tie_strength=0.5, observed=[TIE]
        )
    expected = 0.5 * np.exp(0.5) / (np.e + 1 + 0.5 * np.exp(0.5))
    assert np.exp(_logp_of(out, {"g": [1.0, 0.0]}, model)) == pytest.approx(expected)


@pytest.mark.parametrize("nu", [None, 0.7])
def test_bradley_terry_logp_matches_numpy(rng, nu):
    g = rng.normal(size=6)
    pairs = np.array([p for p in itertools.combinations(range(6), 2)])
    labels = rng.integers(0, 2 if nu is None else 3, size=len(pairs))
    with pm.Model() as model:
        gv = pm.Normal("g", shape=6)
        out = BradleyTerry("c", returns=gv, beta=1.7, pairs=pairs, tie_strength=nu, observed=labels)
    got = model.compile_logp(vars=[out], sum=False)({"g": g})[0]
    np.testing.assert_allclose(got, _bt_logp_reference(g, 1.7, pairs, labels, nu), rtol=1e-10)
    if nu is None:
        # P(i > j) = sigmoid(beta (G_i - G_j))
        logits = bradley_terry_logits(g, 1.7, pairs).eval()
        np.testing.assert_allclose(
            np.exp(logits[:, 0]) / np.exp(logits).sum(axis=1),
            expit(1.7 * (g[pairs[:, 0]] - g[pairs[:, 1]])),
        )


@pytest.mark.parametrize(
    ("pairs", "kwargs", "match"),
    [
        ([[0, 0]], {}, r"pairs\[0\] compares trajectory 0 with itself"),
        ([[0, 3]], {}, r"pairs\[0\] = \(0, 3\) is outside \[0, 3\)"),
        ([[0, -1]], {}, r"pairs\[0\]"),
        ([0, 1], {}, r"pairs must have shape \(M, 2\)"),
        ([], {}, "pairs is empty"),
        ([[0, 1]], {"observed": [TIE]}, r"observed\[0\] = 2.*pass tie_strength"),
    ],
)
def test_bradley_terry_refuses_bad_data(pairs, kwargs, match):
    with pm.Model(), pytest.raises(ValueError, match=match):
        BradleyTerry("c", returns=np.zeros(3), beta=1.0, pairs=pairs, **kwargs)


def test_plackett_luce_matches_numpy_and_normalises(rng):
    g = rng.normal(size=4)
    rankings = np.array([[3, 0, 2, 1], [1, 2, -1, -1], [0, 3, 1, -1]])
    got = plackett_luce_logp(rankings, g, 1.3).eval()
    expected = [_pl_logp_reference(g, 1.3, [k for k in r if k >= 0]) for r in rankings]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # the probabilities of all orderings of a set sum to one; a pair is Bradley-Terry
    perms = np.array(list(itertools.permutations([0, 2, 3])))
    assert np.exp(plackett_luce_logp(perms, g, 1.3).eval()).sum() == pytest.approx(1.0)
    assert plackett_luce_logp([[2, 1]], g, 1.3).eval()[0] == pytest.approx(
        log_expit(1.3 * (g[2] - g[1]))
    )


def test_plackett_luce_sampler_follows_its_logp():
    g = np.array([0.0, 1.0, -0.5])
    with pm.Model() as model:
        PlackettLuce("r", returns=g, beta=1.0, observed=np.array([[0, 1, 2]] * 6000))
    draws = pm.draw(model["r"], random_seed=1)
    perms = list(itertools.permutations(range(3)))
    freq = np.array([np.all(draws == p, axis=1).mean() for p in perms])
    prob = np.exp(plackett_luce_logp(np.array(perms), g, 1.0).eval())
    # 6000 draws: the standard error of each frequency is below 0.0065
    np.testing.assert_allclose(freq, prob, atol=0.026)


def test_plackett_luce_refuses_bad_rankings():
    with pm.Model():
        with pytest.raises(ValueError, match="ranking 0 orders fewer than two"):
            PlackettLuce("r", returns=np.zeros(3), beta=1.0, observed=[[1, -1]])
        with pytest.raises(ValueError, match="ranking 1 names a trajectory twice"):
            PlackettLuce("r", returns=np.zeros(3), beta=1.0, observed=[[0, 1], [2, 2]])
        with pytest.raises(ValueError, match=r"position 5, outside \[0, 3\)"):
            PlackettLuce("r", returns=np.zeros(3), beta=1.0, observed=[[0, 5]])
        with pytest.raises(ValueError, match="needs items or observed"):
            PlackettLuce("r", returns=np.zeros(3), beta=1.0)


# ---------------------------------------------------------------------- the tiny problem

TRUE_W = np.array([1.0, -0.5])
BETA = 1.5


def _tiny():
    """A 4-state chain with 2 features, 6 trajectories and 7 comparisons (ties included)."""
    base = envs.chain(4, discount=0.9)
    features = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [1.0, 1.0]])
    mdp = TabularMDP(base.transition_matrix_2d.reshape(4, 2, 4), 0.9, feature_matrix=features)
    trajs = [[0, 1, 2], [3, 3], [2, 2, 2], [1, 0], [0], [2, 3, 1, 0]]
    comparisons = [(0, 1), (1, 2), (3, 2), (4, 5), (0, 5), (3, 4), (1, 4)]
    labels = [FIRST, FIRST, FIRST, SECOND, FIRST, FIRST, SECOND]
    return mdp, Preferences(trajs, comparisons=comparisons, labels=labels), trajs


def _brute_returns(mdp, trajs, w):
    f = mdp.feature_matrix
    return np.array([sum(0.9**t * f[s] @ w for t, s in enumerate(tr)) for tr in trajs])


def _reference_log_density(mdp, prefs, trajs, w1, w2):
    """Unnormalised log posterior on a grid: N(0, 1) prior plus Bradley-Terry, from scratch."""
    out = np.empty(np.broadcast(w1, w2).shape)
    for idx in np.ndindex(out.shape):
        w = np.array([w1[idx], w2[idx]])
        g = _brute_returns(mdp, trajs, w)
        lik = _bt_logp_reference(g, BETA, prefs.pairs, prefs.labels).sum()
        out[idx] = stats.norm.logpdf(w).sum() + lik
    return out


def test_model_logp_equals_the_quadrature_reference_on_a_grid():
    mdp, prefs, trajs = _tiny()
    model = build_preference_model(mdp, prefs, reward_kind="feature", beta=BETA)
    logp = model.compile_logp()
    w1, w2 = np.meshgrid(np.linspace(-3, 3, 7), np.linspace(-3, 3, 7))
    ref = _reference_log_density(mdp, prefs, trajs, w1, w2)
    got = np.array([logp({"reward": [a, b]}) for a, b in zip(w1.ravel(), w2.ravel(), strict=True)])
    # the same unnormalised density: equal up to no constant (PyMC's prior is normalised too)
    np.testing.assert_allclose(got, ref.ravel(), rtol=1e-10, atol=1e-10)
    fn = model.compile_fn(model["returns"], inputs=[model["reward"]], on_unused_input="ignore")
    np.testing.assert_allclose(fn({"reward": TRUE_W}), _brute_returns(mdp, trajs, TRUE_W))


def _quadrature_moments(mdp, prefs, trajs, n=161, half_width=5.0):
    grid = np.linspace(-half_width, half_width, n)
    w1, w2 = np.meshgrid(grid, grid, indexing="ij")
    logd = _reference_log_density(mdp, prefs, trajs, w1, w2)
    p = np.exp(logd - logd.max())
    p /= p.sum()
    mean = np.array([(p * w1).sum(), (p * w2).sum()])
    sd = np.sqrt(np.array([(p * w1**2).sum(), (p * w2**2).sum()]) - mean**2)
    return mean, sd


@pytest.mark.slow
def test_nuts_matches_the_exact_posterior_by_quadrature():
    mdp, prefs, trajs = _tiny()
    mean, sd = _quadrature_moments(mdp, prefs, trajs)
    with build_preference_model(mdp, prefs, reward_kind="feature", beta=BETA):
        idata = pm.sample(1500, tune=700, chains=2, cores=1, random_seed=3, progressbar=False)
    draws = idata.posterior["reward"].values.reshape(-1, 2)
    # about 3000 draws at ESS ~ 1500+: the mean's Monte Carlo error is below 0.03 sd
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=0.12 * sd.max())
    np.testing.assert_allclose(draws.std(axis=0), sd, rtol=0.1)


@pytest.mark.slow
def test_held_out_preference_accuracy_of_the_posterior_predictive():
    rng = np.random.default_rng(11)
    n_features = 3
    base = envs.gridworld(4, 4, slip=0.1)
    feats = rng.normal(size=(16, n_features))
    mdp = TabularMDP(base.transition_matrix_2d.reshape(16, 4, 16), 0.9, feature_matrix=feats)
    w_true = np.array([1.0, -1.0, 0.5])
    trajs = [rng.integers(0, 16, size=int(rng.integers(3, 8))).tolist() for _ in range(40)]
    g_true = Preferences(trajs).returns(mdp, w_true, reward_kind="feature")
    all_pairs = np.array([p for p in itertools.combinations(range(40), 2)])
    rng.shuffle(all_pairs)
    train, held_out = all_pairs[:60], all_pairs[60:400]
    beta = 2.0
    p_first = expit(beta * (g_true[train[:, 0]] - g_true[train[:, 1]]))
    labels = np.where(rng.random(len(train)) < p_first, FIRST, SECOND)
    prefs = Preferences(trajs, comparisons=train, labels=labels)
    with build_preference_model(mdp, prefs, reward_kind="feature", beta=beta):
        idata = pm.sample(500, tune=500, chains=2, cores=1, random_seed=5, progressbar=False)
    g_draws = idata.posterior["returns"].values.reshape(-1, 40)
    # posterior predictive P(i > j | data), averaged over draws, for the held-out pairs
    p_pred = expit(beta * (g_draws[:, held_out[:, 0]] - g_draws[:, held_out[:, 1]])).mean(0)
    truth = g_true[held_out[:, 0]] > g_true[held_out[:, 1]]
    accuracy = np.mean((p_pred > 0.5) == truth)
    assert accuracy > 0.85, accuracy
    # and the predictive is calibrated to the simulated preferences, not just their sign
    p_true = expit(beta * (g_true[held_out[:, 0]] - g_true[held_out[:, 1]]))
    assert np.mean(np.abs(p_pred - p_true)) < 0.1


# ---------------------------------------------------------------------- the model builder


def test_rankings_comparisons_and_demonstrations_in_one_model():
    mdp = envs.gridworld(3, 3, slip=0.1)
    trajs = [[(0, 1), (3, 1), (6, 3)], [(8, 0)], [(4, 2), (3, 0)], [(0, 3), (1, 3), (2, 1)]]
    prefs = Preferences(trajs, comparisons=[(1, 0), (1, 2)], rankings=[[1, 3, 0], [2, 0]])
    demos = Demonstrations.from_trajectories([[(0, 3), (1, 3), (2, 1), (5, 1)]])
    both = build_preference_model(mdp, prefs, demonstrations=demos, beta=2.0)
    only_prefs = build_preference_model(mdp, prefs, beta=2.0)
    only_demos = build_birl_model(mdp, demos, beta=2.0)
    assert sorted(v.name for v in both.observed_RVs) == ["actions", "comparisons", "rankings"]
    assert both.named_vars_to_dims["rankings"] == ("ranking", "rank")
    reward = np.linspace(-1.0, 1.0, 9)
    point = {"reward": reward}
    prior = stats.norm.logpdf(reward).sum()
    # one reward variable: log p = prior + preferences + demonstrations
    assert both.compile_logp()(point) == pytest.approx(
        only_prefs.compile_logp()(point) + only_demos.compile_logp()(point) - prior
    )
    g = prefs.returns(mdp, reward)
    expected = _bt_logp_reference(g, 2.0, prefs.pairs, prefs.labels).sum() + sum(
        _pl_logp_reference(g, 2.0, r) for r in prefs.rankings
    )
    assert only_prefs.compile_logp()(point) == pytest.approx(prior + expected)
    # gradients are finite through the padded rankings and agree with central differences
    dlogp = only_prefs.compile_dlogp()(point)
    logp = only_prefs.compile_logp()
    eps = 1e-6
    fd = [
        (logp({"reward": reward + eps * e}) - logp({"reward": reward - eps * e})) / (2 * eps)
        for e in np.eye(9)
    ]
    np.testing.assert_allclose(dlogp, fd, rtol=1e-5, atol=1e-6)
    with only_prefs:
        prior_pred = pm.sample_prior_predictive(draws=3, random_seed=0)
    ranks = prior_pred.prior_predictive["rankings"].values
    assert ranks.shape == (1, 3, 2, 3) and (ranks[..., 1, 2] == -1).all()


def test_demonstration_beta_and_tie_strength_can_be_inferred():
    mdp = envs.chain(3)
    prefs = Preferences([[2, 2], [0, 1], [1]], comparisons=[(0, 1), (1, 2)], labels=[FIRST, TIE])
    demos = Demonstrations.from_pairs([(0, 1), (1, 1)])
    model = build_preference_model(
        mdp,
        prefs,
        demonstrations=demos,
        beta=pm.Gamma.dist(2.0, 1.0),
        tie_strength=lambda name: pm.HalfNormal(name, 1.0),
        demonstration_beta=3.0,
    )
    assert {v.name for v in model.free_RVs} == {"beta", "tie_strength", "reward"}
    point = model.initial_point()
    assert np.isfinite(model.compile_logp()(point))
    # the tie is Davidson's third outcome
    nu = float(np.exp(point["tie_strength_log__"]))
    beta = float(np.exp(point["beta_log__"]))
    g = prefs.returns(mdp, point["reward"])
    got = model.compile_logp(vars=[model["comparisons"]])(point)
    expected = _bt_logp_reference(g, beta, prefs.pairs, prefs.labels, nu).sum()
    assert got == pytest.approx(expected)


def test_ties_drop_leaves_the_tied_comparisons_out():
    mdp = envs.chain(3)
    prefs = Preferences(
        [[2], [0], [1]], comparisons=[(0, 1), (1, 2), (0, 2)], labels=["first", "tie", "first"]
    )
    model = build_preference_model(mdp, prefs, ties="drop")
    assert model.coords["comparison"] == (0, 2)
    assert "tie_strength" not in model.named_vars
    with pytest.raises(ValueError, match="no comparisons or rankings left after ties='drop'"):
        build_preference_model(
            mdp, Preferences([[0], [1]], comparisons=[(0, 1)], labels=["tie"]), ties="drop"
        )


@pytest.mark.parametrize(
    ("identification", "free"), [("zero_sum", "reward"), ("reference", "reward_free")]
)
def test_identification_options_are_build_birl_models(identification, free):
    mdp = envs.chain(3)
    prefs = Preferences([[2, 2], [0, 1]], comparisons=[(0, 1)])
    model = build_preference_model(mdp, prefs, identification=identification)
    assert free in {v.name for v in model.free_RVs}
    fn = model.compile_fn(model["reward"], inputs=model.value_vars, on_unused_input="ignore")
    reward = fn(model.initial_point())
    if identification == "zero_sum":
        assert reward.sum() == pytest.approx(0.0)
    else:
        assert reward[0] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"preferences": "prefs"}, TypeError, "preferences must be a pymc_birl.mdp.preferences"),
        ({"mdp": "mdp"}, TypeError, "mdp must be a TabularMDP"),
        ({"ties": "ignore"}, ValueError, "ties must be one of"),
        ({"reward_kind": "feature"}, ValueError, "needs an MDP with a feature_matrix"),
        ({"prior": "cauchy"}, ValueError, "prior must be one of"),
        ({"prior_scale": -1.0}, ValueError, "prior_scale must be a positive number"),
        ({"identification": "mean"}, ValueError, "identification must be one of"),
        ({"beta": -2.0}, ValueError, "beta must be a positive finite number"),
        ({"demonstrations": [(0, 1)]}, TypeError, "demonstrations must be a pymc_birl"),
        ({"bellman": "max"}, ValueError, "bellman must be"),
        ({"discount": 2.0}, ValueError, r"discount must lie in \[0, 1\]"),
    ],
)
def test_build_preference_model_names_the_bad_argument(kwargs, error, match):
    args = {"mdp": envs.chain(3), "preferences": Preferences([[0], [1]], comparisons=[(0, 1)])}
    args.update(kwargs)
    with pytest.raises(error, match=match):
        build_preference_model(args.pop("mdp"), args.pop("preferences"), **args)


def test_feature_reward_refuses_identification():
    mdp, prefs, _ = _tiny()
    with pytest.raises(ValueError, match="identification applies to state and state_action"):
        build_preference_model(mdp, prefs, reward_kind="feature", identification="zero_sum")
