"""The off-switch game (Hadfield-Menell, Dragan, Abbeel and Russell, IJCAI 2017).

The robot R can act (``a``, utility ``U_a``), switch itself off (``s``, utility 0) or wait
(``w(a)``) and let the human H decide; H lets ``a`` happen with probability ``pi_H(U_a)``. R
only has a belief over ``U_a``. Its incentive to defer is (equation 1)

    Delta = E[pi_H(U_a) U_a] - max{E[U_a], 0},

the value of waiting minus that of the best alternative. H is rational (equation 2,
``pi_H(u) = 1[u >= 0]``, ``beta = 0``) or noisy (equation 5, the logistic
``pi_H(u) = 1 / (1 + exp(-u / beta))``).

- Theorem 1: with a rational H, ``Delta >= 0``, and ``Delta > 0`` when the belief puts mass
  on both signs of ``U_a``.
- Corollary 1: with a point-mass belief, waiting is optimal iff H is rational.
- Theorem 2 (Gaussian belief ``N(mu, sigma^2)``):
  ``Delta = sigma^2 E[d pi_H / d u] - |mu| Pr(C)`` where ``C`` is "H corrects R" (equation 6)
  and ``E[d pi_H / d u] = (1 / beta) E[pi_H (1 - pi_H)]`` for the logistic H (equation 10).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from scipy import integrate, special

__all__ = [
    "human_policy",
    "off_switch_delta",
    "off_switch_delta_samples",
    "off_switch_delta_mc",
    "off_switch_delta_theorem2",
    "correction_probability",
    "OffSwitchValues",
    "off_switch_values",
    "off_switch_values_samples",
    "plot_delta_rational",
    "plot_delta_noisy",
]

_SQRT2PI = np.sqrt(2.0 * np.pi)
_QUAD = {"epsabs": 1e-14, "epsrel": 1e-12, "limit": 400}
_Y_MAX = 60.0  # sigma(-y) y < 1e-24 beyond: the logistic correction is gone


def _check_beta(beta: float) -> float:
    beta = float(beta)
    if not (beta >= 0 and np.isfinite(beta)):
        raise ValueError(f"beta must be a finite number >= 0 (0: rational human), got {beta}")
    return beta


def human_policy(u: Any, *, beta: float = 0.0) -> np.ndarray:
    """``pi_H(u)``: the probability that H lets the action happen.

    ``beta = 0``: the rational human, ``1[u >= 0]``; ``beta > 0``: the logistic human
    ``1 / (1 + exp(-u / beta))``.

    Examples
    --------
    >>> from pymc_birl.cirl import off_switch
    >>> off_switch.human_policy([-1.0, 0.0, 2.0]).tolist()
    [0.0, 1.0, 1.0]
    >>> float(off_switch.human_policy(0.0, beta=0.5))
    0.5
    """
    beta = _check_beta(beta)
    u = np.asarray(u, dtype=float)
    if beta == 0.0:
        return (u >= 0).astype(float)
    return special.expit(u / beta)


# ---------------------------------------------------------------------- Gaussian beliefs
def _rational_delta(mu: float, sigma: float) -> float:
    """E[U 1[U >= 0]] - max(mu, 0) for U ~ N(mu, sigma^2), in closed form."""
    if sigma == 0.0:
        return 0.0
    z = mu / sigma
    # sigma phi(z) - |mu| Phi(-|z|): the same expression for both signs, no cancellation
    return float(sigma * np.exp(-0.5 * z * z) / _SQRT2PI - abs(mu) * special.ndtr(-abs(z)))


def _logistic_correction(mu: float, sigma: float, beta: float) -> float:
    """E[U (sigma(U / beta) - 1[U >= 0])] for U ~ N(mu, sigma^2) (always <= 0).

    The integrand is -|u| sigma(-|u| / beta): with u = +-beta y,
    -beta^2 int_0^inf y sigma(-y) [p(beta y) + p(-beta y)] dy, p the normal density.
    """
    if sigma == 0.0:
        return float(-abs(mu) * special.expit(-abs(mu) / beta))

    def dens(x: float) -> float:
        return np.exp(-0.5 * ((x - mu) / sigma) ** 2) / (sigma * _SQRT2PI)

    def f(y: float) -> float:
        return y * special.expit(-y) * (dens(beta * y) + dens(-beta * y))

    c, w = abs(mu) / beta, sigma / beta
    pts = sorted({p for p in (c - 8 * w, c - w, c, c + w, c + 8 * w, 8 * w) if 0 < p < _Y_MAX})
    val, _ = integrate.quad(f, 0.0, _Y_MAX, points=pts or None, **_QUAD)
    return float(-(beta**2) * val)


def _delta_gaussian(mu: float, sigma: float, beta: float) -> float:
    if not np.isfinite(mu):
        raise ValueError(f"belief_mean must be finite, got {mu}")
    if not (sigma >= 0 and np.isfinite(sigma)):
        raise ValueError(f"belief_sd must be finite and >= 0, got {sigma}")
    base = _rational_delta(mu, sigma)
    if beta == 0.0:
        return base
    if sigma == 0.0:
        return float(mu * special.expit(mu / beta) - max(mu, 0.0))
    return base + _logistic_correction(mu, sigma, beta)


def off_switch_delta(belief_mean: Any, belief_sd: Any, *, beta: float = 0.0) -> Any:
    """The incentive to defer, Delta (equation 1), for a Gaussian belief over ``U_a``.

    Parameters
    ----------
    belief_mean, belief_sd : float or array_like
        ``mu = E[U_a]`` and ``sigma`` of the belief ``N(mu, sigma^2)`` (``sigma = 0``: a point
        mass); broadcast together.
    beta : float
        The human's noise: ``0`` (default) rational, ``> 0`` logistic.

    Returns
    -------
    float or ndarray
        ``Delta``. For a rational human it is the closed form
        ``sigma phi(mu / sigma) - |mu| Phi(-|mu| / sigma)``; for a logistic human that plus
        ``E[U (pi_H(U) - 1[U >= 0])]``, a smooth, exponentially decaying integral computed by
        adaptive quadrature to about 1e-12 (at least 1e-8 absolute accuracy).

    Examples
    --------
    >>> from pymc_birl.cirl import off_switch_delta
    >>> round(off_switch_delta(0.0, 1.0), 6)            # sigma phi(0) = 1 / sqrt(2 pi)
    0.398942
    >>> off_switch_delta(0.3, 0.0), off_switch_delta(0.3, 0.0, beta=0.1) < 0   # Corollary 1
    (0.0, True)
    """
    beta = _check_beta(beta)
    mu, sd = np.broadcast_arrays(np.asarray(belief_mean, float), np.asarray(belief_sd, float))
    out = np.array(
        [_delta_gaussian(m, s, beta) for m, s in zip(mu.ravel(), sd.ravel(), strict=True)]
    )
    return float(out[0]) if mu.ndim == 0 else out.reshape(mu.shape)


def _expectation(fun: Any, mu: float, sigma: float, beta: float) -> float:
    """E[fun(U)] for U ~ N(mu, sigma^2), fun smooth on the scale beta around 0."""
    if sigma == 0.0:
        return float(fun(mu))

    def f(z: float) -> float:
        return fun(mu + sigma * z) * np.exp(-0.5 * z * z) / _SQRT2PI

    z0 = -mu / sigma  # where the logistic switches, on the scale w
    w = beta / sigma
    lo, hi = -40.0, 40.0  # the normal density is below 1e-347 outside
    cand = [0.0, -1.0, 1.0, -5.0, 5.0] + [z0 + k * w for k in (0, -1, 1, -4, 4, -16, 16, -64, 64)]
    pts = sorted({p for p in cand if lo < p < hi})
    val, _ = integrate.quad(f, lo, hi, points=pts, **_QUAD)
    return float(val)


def correction_probability(belief_mean: Any, belief_sd: Any, *, beta: float = 0.0) -> Any:
    """``Pr(C)``, the probability that H corrects R (equation 6).

    ``1 - E[pi_H(U_a)]`` if ``E[U_a] >= 0`` (R would act; H stops it), ``E[pi_H(U_a)]``
    otherwise (R would switch off; H lets it act).
    """
    beta = _check_beta(beta)
    mu, sd = np.broadcast_arrays(np.asarray(belief_mean, float), np.asarray(belief_sd, float))
    out = []
    for m, s in zip(mu.ravel(), sd.ravel(), strict=True):
        if beta == 0.0:
            e_pi = 1.0 if s == 0 and m >= 0 else (0.0 if s == 0 else float(special.ndtr(m / s)))
        else:
            e_pi = _expectation(lambda u: special.expit(u / beta), m, s, beta)
        out.append(1.0 - e_pi if m >= 0 else e_pi)
    arr = np.asarray(out)
    return float(arr[0]) if mu.ndim == 0 else arr.reshape(mu.shape)


def off_switch_delta_theorem2(belief_mean: Any, belief_sd: Any, *, beta: float = 0.0) -> Any:
    """Delta by Theorem 2: ``sigma^2 E[d pi_H / d u] - |mu| Pr(C)``.

    For the rational human ``E[d pi_H / d u]`` is the belief's density at 0, which gives the
    closed form ``sigma phi(mu / sigma) - |mu| Phi(-|mu| / sigma)``; for the logistic human it
    is ``(1 / beta) E[pi_H (1 - pi_H)]`` (equation 10), integrated numerically. This is an
    independent route to :func:`off_switch_delta` (Stein's lemma).
    """
    beta = _check_beta(beta)
    mu, sd = np.broadcast_arrays(np.asarray(belief_mean, float), np.asarray(belief_sd, float))
    out = []
    for m, s in zip(mu.ravel(), sd.ravel(), strict=True):
        if beta == 0.0:
            if s == 0.0:
                out.append(0.0)
                continue
            e_dpi = np.exp(-0.5 * (m / s) ** 2) / (s * _SQRT2PI)
        else:
            e_dpi = _expectation(
                lambda u: special.expit(u / beta) * special.expit(-u / beta) / beta, m, s, beta
            )
        pr_c = correction_probability(m, s, beta=beta)
        out.append(float(s * s * e_dpi - abs(m) * pr_c))
    arr = np.asarray(out)
    return float(arr[0]) if mu.ndim == 0 else arr.reshape(mu.shape)


def off_switch_delta_mc(
    belief_mean: float,
    belief_sd: float,
    *,
    beta: float = 0.0,
    n_samples: int = 100_000,
    rng: np.random.Generator | int | None = None,
) -> float:
    """Delta for a Gaussian belief by Monte Carlo (``n_samples`` draws)."""
    if not belief_sd >= 0:
        raise ValueError(f"belief_sd must be >= 0, got {belief_sd}")
    u = np.random.default_rng(rng).normal(float(belief_mean), float(belief_sd), int(n_samples))
    return off_switch_delta_samples(u, beta=beta)


# ---------------------------------------------------------------------- sample beliefs
def off_switch_delta_samples(u_samples: Any, *, beta: float = 0.0) -> float:
    """Delta for a belief over ``U_a`` given as samples (equal weights).

    ``mean(pi_H(u) u) - max(mean(u), 0)``: exact for the empirical distribution, a Monte
    Carlo estimate for the distribution the samples come from.

    Examples
    --------
    >>> from pymc_birl.cirl import off_switch_delta_samples
    >>> off_switch_delta_samples([-1.0, 2.0])        # (0 + 2) / 2 - max(0.5, 0)
    0.5
    """
    beta = _check_beta(beta)
    u = np.asarray(u_samples, dtype=float).ravel()
    if u.size == 0:
        raise ValueError("u_samples must be non-empty")
    if not np.all(np.isfinite(u)):
        raise ValueError("u_samples must be finite")
    return float(np.mean(human_policy(u, beta=beta) * u) - max(float(u.mean()), 0.0))


class OffSwitchValues(NamedTuple):
    """Expected utilities of R's three options and the best one."""

    act: float
    wait: float
    switch_off: float

    @property
    def best(self) -> str:
        """``"wait"``, ``"act"`` or ``"switch_off"`` (ties: in that order)."""
        opts = {"wait": self.wait, "act": self.act, "switch_off": self.switch_off}
        top = max(opts.values())
        return next(k for k, v in opts.items() if v >= top)

    @property
    def delta(self) -> float:
        """The incentive to defer."""
        return self.wait - max(self.act, self.switch_off)


def off_switch_values(
    belief_mean: float, belief_sd: float, *, beta: float = 0.0
) -> OffSwitchValues:
    """Values of acting, waiting and switching off for a Gaussian belief.

    Examples
    --------
    >>> from pymc_birl.cirl import off_switch_values
    >>> off_switch_values(0.2, 1.0).best, off_switch_values(0.2, 0.0, beta=1.0).best
    ('wait', 'act')
    """
    mu = float(belief_mean)
    delta = float(off_switch_delta(mu, belief_sd, beta=beta))
    return OffSwitchValues(mu, delta + max(mu, 0.0), 0.0)


def off_switch_values_samples(u_samples: Any, *, beta: float = 0.0) -> OffSwitchValues:
    """Values of acting, waiting and switching off for a belief given as samples."""
    u = np.asarray(u_samples, dtype=float).ravel()
    return OffSwitchValues(
        float(u.mean()), float(np.mean(human_policy(u, beta=beta) * u)) if u.size else 0.0, 0.0
    )


# ---------------------------------------------------------------------- figures
def plot_delta_rational(
    *,
    sigmas: Any = None,
    means: Any = None,
    curve_means: Any = (-1.0, -0.5, 0.0, 0.5, 1.0),
    ax: Any = None,
) -> tuple[Any, Any]:
    """Figure 2 of the paper: Delta for a rational human over ``sigma`` and ``E[U_a]``.

    Left: ``Delta`` against ``sigma`` for a few means (``curve_means``); right: ``Delta`` over
    the ``(E[U_a], sigma)`` plane. ``Delta >= 0`` everywhere, is symmetric in ``E[U_a]``,
    vanishes as ``sigma -> 0`` and grows with ``sigma``.

    Parameters
    ----------
    sigmas : array_like, optional
        Default ``linspace(0, 2, 121)``.
    means : array_like, optional
        Default ``linspace(-2, 2, 161)``.
    curve_means : sequence of float
    ax : pair of matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    fig, ax
        The figure and its two axes.
    """
    import matplotlib.pyplot as plt

    sigmas = np.linspace(0.0, 2.0, 121) if sigmas is None else np.asarray(sigmas, float)
    means = np.linspace(-2.0, 2.0, 161) if means is None else np.asarray(means, float)
    if ax is None:
        fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    else:
        fig = ax[0].figure
    for m in curve_means:
        # negative means dashed: they coincide with their mirror images (symmetry)
        ax[0].plot(
            sigmas,
            off_switch_delta(m, sigmas),
            linestyle="--" if m < 0 else "-",
            linewidth=2.5 if m < 0 else 1.5,
            label=f"E[U_a] = {m:g}",
        )
    ax[0].set_xlabel("sigma (sd of R's belief over U_a)")
    ax[0].set_ylabel("Delta")
    ax[0].set_title("Rational H: incentive to defer")
    ax[0].legend(fontsize="small")
    mm, ss = np.meshgrid(means, sigmas)
    dd = off_switch_delta(mm, ss)
    im = ax[1].pcolormesh(mm, ss, dd, shading="auto", cmap="viridis")
    top = float(dd.max())
    if top > 0:
        levels = np.linspace(top / 8, top, 8)[:-1]  # no level at 0, where Delta is flat
        ax[1].contour(mm, ss, dd, levels=levels, colors="white", linewidths=0.5)
    fig.colorbar(im, ax=ax[1], label="Delta")
    ax[1].set_xlabel("E[U_a]")
    ax[1].set_ylabel("sigma")
    ax[1].set_title("Delta over (E[U_a], sigma)")
    return fig, ax


def plot_delta_noisy(
    *,
    sigmas: Any = None,
    betas: Any = None,
    means: Any = (-0.25, 0.0, 0.25),
    ax: Any = None,
) -> tuple[Any, Any]:
    """Figure 3 of the paper: Delta for a noisy human over ``sigma`` and ``beta``.

    One panel per ``E[U_a]`` in ``means`` (default -1/4, 0, 1/4), with the ``Delta = 0``
    boundary: above it (noisy human, confident robot) R prefers not to defer.

    Parameters
    ----------
    sigmas : array_like, optional
        Default ``linspace(0.01, 1, 50)``.
    betas : array_like, optional
        Default ``linspace(0.01, 1, 50)``.
    means : sequence of float
    ax : sequence of matplotlib Axes, optional

    Returns
    -------
    fig, ax
    """
    import matplotlib.pyplot as plt

    sigmas = np.linspace(0.01, 1.0, 50) if sigmas is None else np.asarray(sigmas, float)
    betas = np.linspace(0.01, 1.0, 50) if betas is None else np.asarray(betas, float)
    means = list(means)
    if ax is None:
        fig, ax = plt.subplots(
            1, len(means), figsize=(4.2 * len(means), 3.8), constrained_layout=True, squeeze=False
        )
        ax = ax[0]
    else:
        fig = ax[0].figure
    grids = []
    for m in means:
        grids.append(np.array([[off_switch_delta(m, s, beta=b) for s in sigmas] for b in betas]))
    lim = max(float(np.abs(g).max()) for g in grids) or 1.0
    for a, m, g in zip(ax, means, grids, strict=True):
        im = a.pcolormesh(sigmas, betas, g, shading="auto", cmap="RdBu", vmin=-lim, vmax=lim)
        if g.min() < 0 < g.max():
            cs = a.contour(sigmas, betas, g, levels=[0.0], colors="black", linewidths=1.5)
            a.clabel(cs, fmt={0.0: "Delta = 0"}, fontsize="small")
        a.set_xlabel("sigma (sd of R's belief)")
        a.set_ylabel("beta (H's noise)")
        a.set_title(f"E[U_a] = {m:g}")
    fig.colorbar(im, ax=list(ax), label="Delta")
    return fig, ax
