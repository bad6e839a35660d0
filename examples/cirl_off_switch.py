"""The off-switch game (Hadfield-Menell et al., IJCAI 2017): Figures 2 and 3.

Writes ``off_switch_fig2.png`` (incentive to defer Delta for a rational human, over the
robot's uncertainty sigma and E[U_a]) and ``off_switch_fig3.png`` (Delta for a noisy human
over sigma and the human's temperature, the paper's beta, for E[U_a] in {-1/4, 0, 1/4},
with the Delta = 0 boundary) into the directory given on the command line (default: the
current directory), and prints a few values with their checks.

The game and its theorems are in :mod:`pymc_birl.cirl.off_switch`; this script only draws
the paper's figures (``plot_delta_rational``, ``plot_delta_noisy``).

Usage: python examples/cirl_off_switch.py [OUTPUT_DIR]
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl import (
    off_switch_delta,
    off_switch_delta_mc,
    off_switch_delta_theorem2,
    off_switch_values,
)


def plot_delta_rational(
    *,
    sigmas: ArrayLike | None = None,
    means: ArrayLike | None = None,
    curve_means: Sequence[float] = (-1.0, -0.5, 0.0, 0.5, 1.0),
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
    top = float(np.max(dd))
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
    sigmas: ArrayLike | None = None,
    temperatures: ArrayLike | None = None,
    means: Sequence[float] = (-0.25, 0.0, 0.25),
    ax: Any = None,
) -> tuple[Any, Any]:
    """Figure 3 of the paper: Delta for a noisy human over ``sigma`` and H's temperature.

    One panel per ``E[U_a]`` in ``means`` (default -1/4, 0, 1/4), with the ``Delta = 0``
    boundary: above it (noisy human, confident robot) R prefers not to defer.

    Parameters
    ----------
    sigmas : array_like, optional
        Default ``linspace(0.01, 1, 50)``.
    temperatures : array_like, optional
        H's temperature (the paper's beta). Default ``linspace(0.01, 1, 50)``.
    means : sequence of float
    ax : sequence of matplotlib Axes, optional

    Returns
    -------
    fig, ax
    """
    import matplotlib.pyplot as plt

    sigmas = np.linspace(0.01, 1.0, 50) if sigmas is None else np.asarray(sigmas, float)
    temps = np.linspace(0.01, 1.0, 50) if temperatures is None else np.asarray(temperatures, float)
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
        grids.append(
            np.array([[off_switch_delta(m, s, temperature=t) for s in sigmas] for t in temps])
        )
    lim = max(float(np.abs(g).max()) for g in grids) or 1.0
    for a, m, g in zip(ax, means, grids, strict=True):
        im = a.pcolormesh(sigmas, temps, g, shading="auto", cmap="RdBu", vmin=-lim, vmax=lim)
        if g.min() < 0 < g.max():
            cs = a.contour(sigmas, temps, g, levels=[0.0], colors="black", linewidths=1.5)
            a.clabel(cs, fmt={0.0: "Delta = 0"}, fontsize="small")
        a.set_xlabel("sigma (sd of R's belief)")
        a.set_ylabel("temperature (H's noise)")
        a.set_title(f"E[U_a] = {m:g}")
    fig.colorbar(im, ax=list(ax), label="Delta")
    return fig, ax


def main(out_dir: str = ".") -> None:
    """Print a few values of Delta with their checks and write Figures 2 and 3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    print(
        f"{'E[U_a]':>7} {'sigma':>6} {'temp.':>5} {'Delta (eq. 1)':>14} {'Theorem 2':>12} "
        f"{'Monte Carlo':>12}  best"
    )
    for mu, sigma, temp in [
        (0.25, 1.0, 0.0),
        (-0.25, 1.0, 0.0),
        (0.25, 0.0, 0.0),
        (0.25, 0.0, 0.5),
        (0.25, 0.3, 0.5),
        (0.25, 1.0, 0.5),
        (0.0, 0.5, 1.0),
    ]:
        d = off_switch_delta(mu, sigma, temperature=temp)
        th2 = off_switch_delta_theorem2(mu, sigma, temperature=temp)
        mc = off_switch_delta_mc(mu, sigma, temperature=temp, n_samples=200_000, rng=0)
        best = off_switch_values(mu, sigma, temperature=temp).best
        print(f"{mu:>7g} {sigma:>6g} {temp:>5g} {d:>14.8f} {th2:>12.8f} {mc:>12.5f}  {best}")

    fig, _ = plot_delta_rational()
    fig.savefig(out / "off_switch_fig2.png", dpi=120)
    plt.close(fig)
    fig, _ = plot_delta_noisy(
        sigmas=np.linspace(0.01, 1.0, 60), temperatures=np.linspace(0.01, 1.0, 60)
    )
    fig.savefig(out / "off_switch_fig3.png", dpi=120)
    plt.close(fig)
    print(f"wrote {out / 'off_switch_fig2.png'} and {out / 'off_switch_fig3.png'}")
    print(f"({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else ".")
