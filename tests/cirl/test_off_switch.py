"""The off-switch game: Theorems 1 and 2, Corollary 1, symmetry, samples."""

import numpy as np
import pytest
from scipy.special import expit

from pymc_birl.cirl import (
    correction_probability,
    off_switch_delta,
    off_switch_delta_mc,
    off_switch_delta_samples,
    off_switch_delta_theorem2,
    off_switch_values,
    off_switch_values_samples,
)


def _eq1_by_trapezoid(mu, sigma, temperature, n=400_001):
    """Equation 1 by brute-force trapezoid quadrature in z = (u - mu) / sigma."""
    z = np.linspace(-40.0, 40.0, n)
    u = mu + sigma * z
    pi = (u >= 0).astype(float) if temperature == 0 else expit(u / temperature)
    dens = np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi)
    return np.trapezoid(pi * u * dens, z) - max(mu, 0.0)


CASES = [
    (mu, sigma, temperature)
    for mu in (-1.0, -0.25, 0.0, 0.1, 0.25, 2.0)
    for sigma in (0.05, 0.3, 1.0, 2.5)
    for temperature in (0.02, 0.3, 1.0, 4.0)
]


def test_logistic_delta_is_accurate_to_1e8():
    for mu, sigma, temperature in CASES[::3]:
        ref = _eq1_by_trapezoid(mu, sigma, temperature)
        assert off_switch_delta(mu, sigma, temperature=temperature) == pytest.approx(ref, abs=1e-9)


def test_theorem2_against_quadrature_of_equation1():
    for mu, sigma, temperature in CASES[1::3]:
        ref = _eq1_by_trapezoid(mu, sigma, temperature)
        assert off_switch_delta_theorem2(mu, sigma, temperature=temperature) == pytest.approx(
            ref, abs=1e-6
        )


def test_theorem2_rational_closed_form():
    for mu in (-1.3, -0.2, 0.0, 0.4, 2.0):
        for sigma in (0.1, 1.0, 3.0):
            ref = _eq1_by_trapezoid(mu, sigma, 0.0)
            assert off_switch_delta(mu, sigma) == pytest.approx(ref, abs=1e-6)
            assert off_switch_delta_theorem2(mu, sigma) == pytest.approx(ref, abs=1e-6)


def test_theorem1_rational_human_never_discourages_waiting(rng):
    mus = np.linspace(-3, 3, 41)
    sigmas = np.linspace(0.0, 3, 31)
    d = off_switch_delta(mus[:, None], sigmas[None, :])
    assert np.all(d >= 0)
    assert np.all(d[:, 1:] > 0)  # a Gaussian with sigma > 0 has mass on both signs
    # sample beliefs: strictly positive iff both signs occur
    for _ in range(20):
        u = rng.normal(rng.normal(), 1.0, size=50)
        both = (u > 0).any() and (u < 0).any()
        assert off_switch_delta_samples(u) > 0 if both else off_switch_delta_samples(u) == 0
    assert off_switch_delta_samples(np.abs(u) + 0.1) == 0.0
    assert off_switch_delta_samples(-np.abs(u) - 0.1) == 0.0


@pytest.mark.parametrize("temperature", [0.0, 0.2, 1.5])
def test_symmetry_in_the_mean(temperature):
    for mu in (0.05, 0.25, 1.0):
        for sigma in (0.1, 0.7, 2.0):
            assert off_switch_delta(mu, sigma, temperature=temperature) == pytest.approx(
                off_switch_delta(-mu, sigma, temperature=temperature), abs=1e-10
            )


def test_corollary1_dirac_belief():
    for u in (-2.0, -0.3, 0.4, 1.0):
        assert off_switch_delta(u, 0.0) == 0.0  # rational: waiting is (weakly) optimal
        for temperature in (0.1, 1.0):
            d = off_switch_delta(u, 0.0, temperature=temperature)
            assert d < 0  # noisy: waiting is strictly worse
            assert d == pytest.approx(u * expit(u / temperature) - max(u, 0.0), abs=1e-15)
            assert off_switch_delta_samples(
                np.full(10, u), temperature=temperature
            ) == pytest.approx(d)
    assert off_switch_values(0.5, 0.0, temperature=0.3).best == "act"
    assert off_switch_values(-0.5, 0.0, temperature=0.3).best == "switch_off"
    assert off_switch_values(0.5, 0.0).best == "wait"


def test_monte_carlo_agrees_with_quadrature():
    for mu, sigma, temperature in [(0.25, 1.0, 0.0), (-0.25, 0.5, 0.3), (1.0, 2.0, 1.0)]:
        exact = off_switch_delta(mu, sigma, temperature=temperature)
        mc = off_switch_delta_mc(mu, sigma, temperature=temperature, n_samples=400_000, rng=1)
        assert mc == pytest.approx(exact, abs=0.01)


def test_correction_probability_and_values():
    # rational H, mu >= 0: H corrects when U < 0
    assert correction_probability(0.5, 1.0) == pytest.approx(0.3085375387259869, abs=1e-12)
    assert correction_probability(-0.5, 1.0) == pytest.approx(0.3085375387259869, abs=1e-12)
    v = off_switch_values(0.2, 1.0, temperature=0.5)
    assert v.delta == pytest.approx(off_switch_delta(0.2, 1.0, temperature=0.5))
    vs = off_switch_values_samples([1.0, -2.0, 3.0])
    assert (vs.act, vs.wait, vs.switch_off) == (pytest.approx(2 / 3), pytest.approx(4 / 3), 0.0)
    assert vs.best == "wait"


def test_errors():
    with pytest.raises(ValueError, match="temperature must be"):
        off_switch_delta(0.0, 1.0, temperature=-1.0)
    # H's noise is a temperature; beta is an inverse temperature everywhere else
    with pytest.raises(TypeError, match="beta"):
        off_switch_delta(0.0, 1.0, beta=0.5)
    with pytest.raises(ValueError, match="belief_sd must be finite and >= 0"):
        off_switch_delta(0.0, -1.0)
    with pytest.raises(ValueError, match="non-empty"):
        off_switch_delta_samples([])


@pytest.mark.parametrize(
    "fun", [off_switch_delta, correction_probability, off_switch_delta_theorem2]
)
@pytest.mark.parametrize("temperature", [0.0, 0.5])
def test_gaussian_belief_checks_are_the_same_everywhere(fun, temperature):
    # issue 22, item 4: correction_probability and theorem 2 returned numbers for sd < 0
    for sd in (-1.0, np.nan, np.inf, [1.0, -0.5]):
        with pytest.raises(ValueError, match="belief_sd must be finite and >= 0"):
            fun(0.3, sd, temperature=temperature)
    for mean in (np.nan, np.inf, [0.0, np.nan]):
        with pytest.raises(ValueError, match="belief_mean must be finite"):
            fun(mean, 1.0, temperature=temperature)


def test_monte_carlo_checks_the_belief():
    with pytest.raises(ValueError, match="belief_sd must be finite and >= 0"):
        off_switch_delta_mc(0.0, -1.0)
    with pytest.raises(ValueError, match="belief_mean must be finite"):
        off_switch_delta_mc(np.nan, 1.0)


@pytest.mark.parametrize("fun", [off_switch_values_samples, off_switch_delta_samples])
def test_sample_beliefs_must_be_non_empty_and_finite(fun):
    # issue 22, item 4: off_switch_values_samples([]) and NaN samples returned NaN
    with pytest.raises(ValueError, match="u_samples must be non-empty"):
        fun([])
    for bad in ([1.0, np.nan], [np.inf, 0.0], [[0.0], [-np.inf]]):
        with pytest.raises(ValueError, match="u_samples must be finite"):
            fun(bad)
