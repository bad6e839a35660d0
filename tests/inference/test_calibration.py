"""Simulation-based calibration (Talts et al. 2018) of the samplers on a tiny BIRL model.

If a sampler draws from the posterior of the model that generated the data, then for a
reward drawn from the prior, demonstrations simulated from the likelihood with that reward,
and ``N`` independent posterior draws, the rank of the true value among the draws is uniform
on ``0 .. N``. Each slow test repeats this ``L`` times and tests the ranks for uniformity;
the fast tests show that the same check, at the same ``L`` and ``N``, rejects posteriors
that are wrong as a bug would make them (twice the demonstrator's beta, an over- or
under-dispersed or a shifted posterior). docs/calibration.md says what this guarantees and
what it does not.

Design (the numbers are the constants below):

- The MDP is the slippery 3-state chain of ``reference_posteriors.tiny_problem`` (2
  actions, discount 0.9) plus a fourth, *null* state: absorbing, unreachable, its two
  actions identical. State rewards, ``beta`` fixed at 2; the prior ``N(0, 1)`` for NUTS and
  ValueWalk, uniform on PolicyWalk's box for PolicyWalk.
- Each replication observes every chain state ``N_VISITS`` times and draws the actions from
  ``softmax(beta Q*(s, .; R))``, with ``Q*`` from the independent value iteration of
  ``reference_posteriors`` (the model's Bellman operator and beta).
- The model is built and its step method compiled *once* per case. ``build_birl_model``
  bakes the observed actions into the graph but keeps the states a ``pm.Data``, so the
  demonstrations are ``2 * 3 * N_VISITS`` slots with fixed actions (half 0, half 1) whose
  states are swapped with ``pm.set_data``: a chain state that drew action ``a`` ``k`` times
  takes ``k`` slots of action ``a``; the slots left over go to the null state, where both
  actions have the same Q, so each contributes the constant factor 1/2 and the posterior
  is exactly that of the simulated demonstrations (the null reward's posterior is its
  prior). Rebuilding instead costs a numba compilation per replication (about 10 s).
- Each fit is one chain through ``pymc_birl.inference.fit``; the kept draws are every
  ``thin``-th of ``n_draws * thin`` after the tuning (burn-in), with ``thin`` chosen from
  measured effective sample sizes; the tests assert the kept draws' median ESS is above
  half their number.
- Ranks are taken of 6 quantities: the 4 rewards and the differences ``R(1) - R(0)`` and
  ``R(2) - R(1)``, which the demonstrations inform most. Ranks are binned into bins of
  ``BIN_WIDTH`` and each quantity's counts get a chi-square test of uniformity; a test fails
  when a p-value is below ``ALPHA / 6`` (Bonferroni), so a correct sampler fails it with
  probability at most ``ALPHA``. Seeds are fixed: every run draws the same rewards, data
  and chains.
"""

from __future__ import annotations

import warnings

import arviz as az
import numpy as np
import pymc as pm
import pytest
from reference_posteriors import batched_q, tiny_problem
from scipy import stats

from pymc_birl import Demonstrations, TabularMDP, build_birl_model
from pymc_birl.inference import PolicyWalk, fit
from pymc_birl.inference.sampling import pymc_compile_kwargs

BETA = 2.0
N_VISITS = 4  # observed steps per chain state
BIN_WIDTH = 10  # ranks 0-9, 10-19, ...: 10 bins for 99 kept draws, 5 for 49
ALPHA = 0.001  # per test, Bonferroni-split over the ranked quantities
N_CHAIN_STATES = 3
NULL_STATE = 3
# PolicyWalk's grid and its uniform prior on [-R_MAX, R_MAX]: 4 cells per reward
R_MAX, DELTA = 1.0, 0.5


# ---------------------------------------------------------------------- the helpers
def sbc_ranks(truth: np.ndarray, draws: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rank of each coordinate of ``truth`` (shape ``(d,)``) among ``draws`` (``(N, d)``).

    Ties (a discrete posterior such as PolicyWalk's grid) are broken uniformly at random,
    which keeps the rank uniform on ``0 .. N`` for a calibrated posterior.
    """
    below = (draws < truth).sum(axis=0)
    ties = (draws == truth).sum(axis=0)
    return below + rng.integers(0, ties + 1)


def rank_uniformity_pvalues(ranks: np.ndarray, n_draws: int) -> np.ndarray:
    """Chi-square p-value of the uniformity of each column of ``ranks`` (shape ``(L, d)``).

    The ``n_draws + 1`` possible ranks fall into bins of ``BIN_WIDTH`` ranks each.
    """
    ranks = np.asarray(ranks)
    if (n_draws + 1) % BIN_WIDTH:
        raise ValueError(f"n_draws + 1 must be a multiple of {BIN_WIDTH}, got {n_draws + 1}")
    if ranks.min() < 0 or ranks.max() > n_draws:
        raise ValueError(f"ranks must lie in [0, {n_draws}]")
    return stats.chisquare(_rank_histograms(ranks, n_draws), axis=1).pvalue


def _rank_histograms(ranks: np.ndarray, n_draws: int) -> np.ndarray:
    n_bins = (n_draws + 1) // BIN_WIDTH
    return np.stack(
        [np.bincount(ranks[:, j] // BIN_WIDTH, minlength=n_bins) for j in range(ranks.shape[1])]
    )


def assert_uniform_ranks(ranks: np.ndarray, n_draws: int, *, alpha: float = ALPHA) -> np.ndarray:
    """Fail when some column of ``ranks`` is not uniform at level ``alpha`` (Bonferroni over
    the columns); return the p-values."""
    pvalues = rank_uniformity_pvalues(ranks, n_draws)
    if pvalues.min() < alpha / ranks.shape[1]:
        hist = _rank_histograms(ranks, n_draws).tolist()
        raise AssertionError(f"rank histograms {hist} are not uniform: p-values {pvalues}")
    return pvalues


# ---------------------------------------------------------------------- the problem
def calibration_mdp() -> TabularMDP:
    """The chain of ``tiny_problem`` plus an absorbing, unreachable null state."""
    chain, _ = tiny_problem()
    t = np.zeros((4, 2, 4))
    t[:3, :, :3] = chain.transition_matrix
    t[NULL_STATE, :, NULL_STATE] = 1.0
    return TabularMDP(t, chain.discount)


def slot_actions() -> np.ndarray:
    """The fixed actions of the demonstration slots: half action 0, then half action 1."""
    n = N_CHAIN_STATES * N_VISITS
    return np.repeat([0, 1], n)


def slot_states(actions: np.ndarray) -> np.ndarray:
    """States of the slots for simulated ``actions`` (shape ``(3, N_VISITS)``)."""
    n = N_CHAIN_STATES * N_VISITS
    out = np.full(2 * n, NULL_STATE)
    for a in (0, 1):
        visited = np.repeat(np.arange(N_CHAIN_STATES), (actions == a).sum(axis=1))
        out[a * n : a * n + len(visited)] = visited
    return out


def simulate_actions(
    mdp: TabularMDP, reward: np.ndarray, bellman: str, rng: np.random.Generator, beta=BETA
) -> np.ndarray:
    """``N_VISITS`` Boltzmann-rational actions in each chain state, shape ``(3, N_VISITS)``."""
    q = batched_q(mdp.transition_matrix, mdp.discount, reward[None], bellman, beta)[0]
    logits = beta * q[:N_CHAIN_STATES]
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    p /= p.sum(axis=1, keepdims=True)
    u = rng.random((N_CHAIN_STATES, N_VISITS))
    return (u > p[:, :1]).astype(int)  # two actions: action 1 with probability p[:, 1]


def quantities(reward: np.ndarray) -> np.ndarray:
    """What the ranks are taken of: the 4 rewards and the 2 differences of neighbouring
    chain states (the directions the demonstrations inform most), shape ``(..., 6)``."""
    reward = np.asarray(reward)
    diffs = reward[..., 1:N_CHAIN_STATES] - reward[..., : N_CHAIN_STATES - 1]
    return np.concatenate([reward, diffs], axis=-1)


def policywalk_grid() -> np.ndarray:
    """PolicyWalk's cell centres: -0.75, -0.25, 0.25, 0.75."""
    return -R_MAX + DELTA * (np.arange(round(2 * R_MAX / DELTA)) + 0.5)


def run_sbc(model, *, n_reps, n_draws, thin, bellman, draw_truth, fit_kwargs, seed, grid=None):
    """SBC ranks ``(n_reps, 6)`` of ``fit(model, ...)`` and the ESS ``(n_reps, 4)`` of the
    kept draws of each reward; draws are snapped to ``grid`` when one is given."""
    mdp = calibration_mdp()
    ranks, ess = [], []
    for rep in range(n_reps):
        rng = np.random.default_rng([seed, rep])
        truth = draw_truth(rng)
        actions = simulate_actions(mdp, truth, bellman, rng)
        with model:
            pm.set_data({"states": slot_states(actions)})
        idata = fit(
            model,
            draws=n_draws * thin,
            chains=1,
            cores=1,
            random_seed=seed * 10_000 + rep,
            progressbar=False,
            compute_convergence_checks=False,
            idata_kwargs={"log_likelihood": False},
            **fit_kwargs,
        )
        draws = idata.posterior["reward"].to_numpy()[0, ::thin]
        assert draws.shape == (n_draws, 4)
        if grid is not None:
            # PolicyWalk's draws come back through the uniform prior's interval transform,
            # off the grid in the last bits (-0.25000000000000006): without snapping, a tie
            # with the true reward would be decided by rounding, the same way every time
            snapped = grid[np.abs(draws[..., None] - grid).argmin(axis=-1)]
            np.testing.assert_allclose(draws, snapped, atol=1e-9)
            draws = snapped
        ranks.append(sbc_ranks(quantities(truth), quantities(draws), rng))
        ess.append([float(az.ess(draws[None, :, j])) for j in range(4)])
    return np.array(ranks), np.array(ess)


def placeholder_model(**kwargs) -> pm.Model:
    """The model once for a case: slots all on the null state until ``pm.set_data``."""
    actions = slot_actions()
    demos = Demonstrations(np.full(actions.size, NULL_STATE), actions)
    return build_birl_model(calibration_mdp(), demos, beta=BETA, **kwargs)


def normal_truth(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(size=4)


def grid_truth(rng: np.random.Generator) -> np.ndarray:
    return rng.choice(policywalk_grid(), size=4)


# ---------------------------------------------------------------------- the slow cases
# (replications L, kept draws N, thinning, tuning or burn-in). Measured median ESS of the
# kept draws: about 0.9 of N for both NUTS cases, 0.65 for PolicyWalk (whose steps cost
# little but move one coordinate by one cell).
NUTS_DESIGN = {"n_reps": 100, "n_draws": 99, "thin": 3, "tune": 150}
VALUE_DESIGN = {"n_reps": 100, "n_draws": 99, "thin": 2, "tune": 150}
POLICYWALK_DESIGN = {"n_reps": 100, "n_draws": 49, "thin": 20, "tune": 100}


def _run_case(model, step, design, *, method, bellman, draw_truth, seed, grid=None):
    ranks, ess = run_sbc(
        model,
        n_reps=design["n_reps"],
        n_draws=design["n_draws"],
        thin=design["thin"],
        bellman=bellman,
        draw_truth=draw_truth,
        fit_kwargs={"method": method, "step": step, "tune": design["tune"]},
        seed=seed,
        grid=grid,
    )
    # kept draws far from independent would make the ranks over-dispersed by themselves
    assert np.median(ess) > design["n_draws"] / 2, np.median(ess, axis=0)
    pvalues = assert_uniform_ranks(ranks, design["n_draws"])
    # shown by `pytest -rP`: the numbers docs/calibration.md quotes
    print(f"median ESS of the kept draws {np.median(ess, axis=0).round(1)}; p-values {pvalues}")
    return pvalues


@pytest.mark.slow
def test_sbc_nuts_reward_parametrisation():
    # PyMC's NUTS on the numba backend, as fit(method="nuts") runs it. Not method="auto"
    # (nutpie here): fit would compile a nutpie model per replication, and nutpie's
    # agreement with PyMC's NUTS is tested in test_samplers_backends.py.
    model = placeholder_model(bellman="hard")
    with model:
        step = pm.NUTS(compile_kwargs=pymc_compile_kwargs())
    _run_case(
        model, step, NUTS_DESIGN, method="nuts", bellman="hard", draw_truth=normal_truth, seed=1
    )


@pytest.mark.slow
def test_sbc_valuewalk():
    # The value parametrisation needs the soft operator. With a diagonal mass matrix the
    # correlated values gave a median kept-draw ESS of 27-42 of 99 per reward, with the full
    # one (as docs/samplers.md advises) about 90.
    from pymc.step_methods.hmc.quadpotential import QuadPotentialFullAdapt

    model = placeholder_model(bellman="soft", parametrization="value")
    with model, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "QuadPotentialFullAdapt is an experimental")
        potential = QuadPotentialFullAdapt(4, np.zeros(4), np.eye(4), 10)
        step = pm.NUTS(potential=potential, compile_kwargs=pymc_compile_kwargs())
    _run_case(
        model, step, VALUE_DESIGN, method="nuts", bellman="soft", draw_truth=normal_truth, seed=2
    )


@pytest.mark.slow
def test_sbc_policywalk():
    # Ramachandran & Amir's (2007) setting: the hard operator and a uniform prior on the box,
    # whose restriction to the grid is what PolicyWalk samples; so the true rewards are
    # uniform on the grid, and ties are broken at random. (With the N(0, 1) prior on a grid
    # of step 0.5 on [-3, 3], PolicyWalk gave half the effective draws per step.)
    model = placeholder_model(bellman="hard", prior="uniform", prior_scale=R_MAX)
    with model:
        step = PolicyWalk(
            [model["reward"]], delta=DELTA, r_max=R_MAX, compile_kwargs=pymc_compile_kwargs()
        )
    _run_case(
        model,
        step,
        POLICYWALK_DESIGN,
        method="policywalk",
        bellman="hard",
        draw_truth=grid_truth,
        seed=3,
        grid=policywalk_grid(),
    )


# ---------------------------------------------------------------------- the check can fail
# The same ranks, bins and threshold at the slow cases' numbers of replications and draws
# reject posteriors that are wrong as a bug would make them: these tests are what makes a
# pass of the slow ones mean something.
DESIGNS = [
    pytest.param(NUTS_DESIGN, id="L100-N99"),
    pytest.param(POLICYWALK_DESIGN, id="L100-N49"),
]


def test_ties_are_broken_uniformly():
    rng = np.random.default_rng(0)
    ranks = np.array([sbc_ranks(np.zeros(1), np.zeros((49, 1)), rng) for _ in range(5000)])
    assert stats.chisquare(np.bincount(ranks[:, 0], minlength=50)).pvalue > 1e-3
    below = sbc_ranks(np.array([0.5, 0.0]), np.array([[0.0, 1.0], [1.0, 2.0], [0.2, 3.0]]), rng)
    assert below.tolist() == [2, 0]


def _gaussian_ranks(design, *, prior_sd=1.0, sd_factor=1.0, shift=0.0, seed=0):
    """Ranks from the conjugate model theta ~ N(0, 1), y ~ N(theta, 1), with draws from the
    posterior computed with prior ``N(0, prior_sd^2)``, its sd times ``sd_factor`` and its
    mean moved by ``shift`` posterior sds."""
    rng = np.random.default_rng(seed)
    n_reps, n_draws = design["n_reps"], design["n_draws"]
    theta = rng.normal(size=(n_reps, 4))
    y = theta + rng.normal(size=theta.shape)
    precision = 1.0 / prior_sd**2 + 1.0
    sd = np.sqrt(1.0 / precision)
    mean = y / precision + shift * sd
    draws = mean[:, None] + sd_factor * sd * rng.normal(size=(n_reps, n_draws, 4))
    return np.array([sbc_ranks(t, d, rng) for t, d in zip(theta, draws, strict=True)])


@pytest.mark.parametrize("design", DESIGNS)
def test_rank_check_rejects_miscalibrated_gaussian_posteriors(design):
    n_draws = design["n_draws"]
    assert_uniform_ranks(_gaussian_ranks(design), n_draws)
    # (a prior twice as wide, sd 0.89 instead of 0.71 here, was not detected: p >= 0.05)
    for wrong in ({"sd_factor": 0.5}, {"sd_factor": 1.5}, {"shift": 0.5}):
        with pytest.raises(AssertionError, match="not uniform"):
            assert_uniform_ranks(_gaussian_ranks(design, **wrong), n_draws)


def _exact_birl_ranks(design, centres, *, prior_sd, beta=BETA, model_prior_sd=None, seed=0):
    """SBC ranks of the quantities of the chain states' rewards under the exact posterior on
    the grid ``centres**3`` (the slow tests' simulator and design). The true rewards come
    from the prior ``N(0, prior_sd^2)`` restricted to the grid (``prior_sd=inf``: uniform)
    and the data from ``BETA``; the posterior is computed with ``beta`` and
    ``model_prior_sd`` (default ``prior_sd``)."""
    model_prior_sd = prior_sd if model_prior_sd is None else model_prior_sd
    chain, _ = tiny_problem()
    grid = np.stack(np.meshgrid(*[centres] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    # the hard operator's Q does not depend on beta
    q = batched_q(chain.transition_matrix, chain.discount, grid, "hard", 1.0)
    advantage = q[..., 1] - q[..., 0]
    log_p1, log_p0 = -np.logaddexp(0, -beta * advantage), -np.logaddexp(0, beta * advantage)
    log_prior = -0.5 * (grid**2).sum(axis=1) / model_prior_sd**2
    true_prior = np.exp(-0.5 * centres**2 / prior_sd**2)
    mdp = calibration_mdp()
    ranks = []
    for rep in range(design["n_reps"]):
        rng = np.random.default_rng([seed, rep])
        truth = np.append(rng.choice(centres, size=3, p=true_prior / true_prior.sum()), 0.0)
        ones = simulate_actions(mdp, truth, "hard", rng).sum(axis=1)
        log_w = log_prior + log_p1 @ ones + log_p0 @ (N_VISITS - ones)
        w = np.exp(log_w - log_w.max())
        draws = grid[rng.choice(len(grid), size=design["n_draws"], p=w / w.sum())]
        draws = np.column_stack([draws, np.zeros(len(draws))])  # the null reward: not ranked
        ranks.append(sbc_ranks(quantities(truth), quantities(draws), rng))
    return np.delete(np.array(ranks), NULL_STATE, axis=1)


NORMAL_GRID = -3.0 + 0.5 * (np.arange(12) + 0.5)  # -2.75, -2.25, ..., 2.75


@pytest.mark.parametrize(
    ("design", "centres", "prior_sd", "wrong_posteriors"),
    [
        pytest.param(
            NUTS_DESIGN,
            NORMAL_GRID,
            1.0,
            [{"beta": 2 * BETA}],
            id="normal-prior-L100-N99",
        ),
        pytest.param(
            POLICYWALK_DESIGN,
            policywalk_grid(),
            np.inf,
            [{"beta": 2 * BETA}],
            id="policywalk-grid-L100-N49",
        ),
    ],
)
def test_rank_check_rejects_wrong_birl_posteriors(design, centres, prior_sd, wrong_posteriors):
    # The real likelihood on the slow tests' problem, sampled exactly on a grid: the right
    # posterior passes, one computed with twice the demonstrator's beta fails. The check is
    # not that sensitive everywhere: with half the beta, or a prior twice as wide, the
    # smallest p-values were 0.08 and 0.002 here (docs/calibration.md).
    n_draws = design["n_draws"]
    assert_uniform_ranks(_exact_birl_ranks(design, centres, prior_sd=prior_sd), n_draws)
    for wrong in wrong_posteriors:
        with pytest.raises(AssertionError, match="not uniform"):
            ranks = _exact_birl_ranks(design, centres, prior_sd=prior_sd, **wrong)
            assert_uniform_ranks(ranks, n_draws)
