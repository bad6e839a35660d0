"""The off-switch game (Hadfield-Menell et al., IJCAI 2017): Figures 2 and 3.

Writes ``off_switch_fig2.png`` (incentive to defer Delta for a rational human, over the
robot's uncertainty sigma and E[U_a]) and ``off_switch_fig3.png`` (Delta for a noisy human
over sigma and the human's noise beta, for E[U_a] in {-1/4, 0, 1/4}, with the Delta = 0
boundary) into the directory given on the command line (default: the current directory),
and prints a few values with their checks.

Usage: python examples/cirl_off_switch.py [OUTPUT_DIR]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pymc_birl.cirl import (  # noqa: E402
    off_switch_delta,
    off_switch_delta_mc,
    off_switch_delta_theorem2,
    off_switch_values,
    plot_delta_noisy,
    plot_delta_rational,
)


def main(out_dir: str = ".") -> None:
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    print(
        f"{'E[U_a]':>7} {'sigma':>6} {'beta':>5} {'Delta (eq. 1)':>14} {'Theorem 2':>12} "
        f"{'Monte Carlo':>12}  best"
    )
    for mu, sigma, beta in [
        (0.25, 1.0, 0.0),
        (-0.25, 1.0, 0.0),
        (0.25, 0.0, 0.0),
        (0.25, 0.0, 0.5),
        (0.25, 0.3, 0.5),
        (0.25, 1.0, 0.5),
        (0.0, 0.5, 1.0),
    ]:
        d = off_switch_delta(mu, sigma, beta=beta)
        th2 = off_switch_delta_theorem2(mu, sigma, beta=beta)
        mc = off_switch_delta_mc(mu, sigma, beta=beta, n_samples=200_000, rng=0)
        best = off_switch_values(mu, sigma, beta=beta).best
        print(f"{mu:>7g} {sigma:>6g} {beta:>5g} {d:>14.8f} {th2:>12.8f} {mc:>12.5f}  {best}")

    fig, _ = plot_delta_rational()
    fig.savefig(out / "off_switch_fig2.png", dpi=120)
    plt.close(fig)
    fig, _ = plot_delta_noisy(sigmas=np.linspace(0.01, 1.0, 60), betas=np.linspace(0.01, 1.0, 60))
    fig.savefig(out / "off_switch_fig3.png", dpi=120)
    plt.close(fig)
    print(f"wrote {out / 'off_switch_fig2.png'} and {out / 'off_switch_fig3.png'}")
    print(f"({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else ".")
