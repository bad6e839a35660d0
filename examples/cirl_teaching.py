"""Instructive demonstrations versus demonstration by expert (CIRL paper, section 4).

For sampled reward parameters theta ~ U([-1, 1]^N_phi) the human demonstrates once from the
middle of a gridworld, either expertly (DBE) or instructively
(argmax_tau phi(tau).theta - eta ||phi_theta - phi(tau)||^2); the robot fits theta by MaxEnt
IRL and plans exactly for its estimate. Prints, per condition, the mean regret, KL between
trajectory distributions and ||theta - theta_hat||^2 with paired tests, then the
instructive policy's regret against the MaxEnt rationality lambda.

The world, the demonstrations, MaxEnt IRL and the measures are in
:mod:`pymc_birl.cirl.teaching`; this script runs the paper's experiment with them
(:func:`run_teaching_experiment`) and prints its table (:class:`TeachingResult`).

Usage: python examples/cirl_teaching.py [--n-thetas 500] [--seed 0]
"""

from __future__ import annotations

import os

# Tiny L-BFGS and linear-algebra calls are much slower with many BLAS threads; a script can
# choose this before numpy loads (the library itself never does).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from typing import Any, Literal  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from pymc_birl.cirl import (  # noqa: E402
    TeachingWorld,
    deployment_regret,
    enumerate_feature_counts,
    instructive_trajectory,
    maxent_irl,
    optimal_trajectory,
    teaching_world,
    trajectory_kl,
)


@dataclass
class TeachingResult:
    """Per-``theta`` measures of the teaching experiment for both demonstration policies.

    Attributes
    ----------
    thetas : ndarray, shape (n, N_phi)
    regret, kl, theta_error : dict of ndarray
        Keyed by ``"dbe"`` and ``"instructive"``, shape (n,) each.
    theta_hat : dict of ndarray, shape (n, N_phi)
    settings : dict
        Every setting used.
    """

    thetas: np.ndarray
    regret: dict[str, np.ndarray]
    kl: dict[str, np.ndarray]
    theta_error: dict[str, np.ndarray]
    theta_hat: dict[str, np.ndarray] = field(repr=False)
    settings: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> list[dict[str, float]]:
        """One row per measure: means, standard errors, the paired mean difference
        (instructive - DBE), the fraction of ``theta`` where instructive is better, and the
        p-values of a paired t-test and of a Wilcoxon signed-rank test (two-sided)."""
        rows = []
        for name, data in (
            ("regret", self.regret),
            ("kl", self.kl),
            ("theta_error", self.theta_error),
        ):
            d, i = data["dbe"], data["instructive"]
            diff = i - d
            n = diff.size
            nonzero = diff[diff != 0]
            rows.append(
                {
                    "measure": name,
                    "dbe_mean": float(d.mean()),
                    "dbe_se": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else np.nan,
                    "instructive_mean": float(i.mean()),
                    "instructive_se": float(i.std(ddof=1) / np.sqrt(n)) if n > 1 else np.nan,
                    "mean_difference": float(diff.mean()),
                    "fraction_better": float(np.mean(diff < 0)),
                    "t_pvalue": float(stats.ttest_rel(i, d).pvalue) if n > 1 else np.nan,
                    "wilcoxon_pvalue": (
                        float(stats.wilcoxon(nonzero).pvalue) if nonzero.size > 0 else 1.0
                    ),
                }
            )
        return rows

    def table(self) -> str:
        """The summary as a fixed-width text table."""
        head = (
            f"{'measure':<12} {'DBE':>16} {'instructive':>16} {'diff':>9} "
            f"{'better':>7} {'t p':>9} {'wilcoxon p':>11}"
        )
        lines = [head, "-" * len(head)]
        for r in self.summary():
            lines.append(
                f"{r['measure']:<12} {r['dbe_mean']:>9.4f} ±{r['dbe_se']:<6.4f}"
                f"{r['instructive_mean']:>9.4f} ±{r['instructive_se']:<6.4f}"
                f"{r['mean_difference']:>9.4f} {r['fraction_better']:>7.2f} "
                f"{r['t_pvalue']:>9.2g} {r['wilcoxon_pvalue']:>11.2g}"
            )
        return "\n".join(lines)


def run_teaching_experiment(
    *,
    world: TeachingWorld | None = None,
    n_thetas: int = 100,
    eta: float = 1.0,
    lam: float = 1.0,
    deployment_starts: Literal["all"] | int = "all",
    rng: np.random.Generator | int | None = None,
    **world_kwargs: Any,
) -> TeachingResult:
    """Run the teaching experiment: DBE and instructive demonstrations over sampled ``theta``.

    For each ``theta ~ U([-1, 1]^N_phi)`` both demonstrations are given, the robot fits
    ``theta_hat`` by :func:`pymc_birl.cirl.maxent_irl` and deploys; the two conditions share
    ``theta`` and the deployment start states (a paired design).

    Parameters
    ----------
    world : TeachingWorld, optional
        Default ``teaching_world(**world_kwargs)``: grid 5 x 5, 3 features, RBF width 1,
        horizon 6, centres from seed 0.
    n_thetas : int
        Number of sampled parameters (default 100).
    eta : float
        Feature-matching weight of the instructive demonstration (default 1).
    lam : float
        MaxEnt rationality, for ``phi_theta``, the IRL model and the KL (default 1).
    deployment_starts : "all" or int
        ``"all"``: the regret averages over every start cell (default); an int ``m``: over
        ``m`` start cells drawn per ``theta`` with ``rng``, the same for both conditions.
    rng : numpy Generator or seed, optional
        For ``theta`` (and sampled starts).
    **world_kwargs
        Passed to :func:`pymc_birl.cirl.teaching_world` when ``world`` is None.

    Returns
    -------
    TeachingResult

    Examples
    --------
    >>> res = run_teaching_experiment(n_thetas=5, rng=0)
    >>> sorted(res.regret)
    ['dbe', 'instructive']
    """
    if world is None:
        world = teaching_world(**world_kwargs)
    elif world_kwargs:
        raise ValueError("pass either world or world settings, not both")
    n = int(n_thetas)
    if n < 1:
        raise ValueError(f"n_thetas must be positive, got {n_thetas}")
    rng = np.random.default_rng(rng)
    thetas = rng.uniform(-1.0, 1.0, size=(n, world.n_features))
    candidates, _ = enumerate_feature_counts(world)
    out = {key: {"dbe": np.zeros(n), "instructive": np.zeros(n)} for key in ("r", "k", "e")}
    hats = {"dbe": np.zeros((n, world.n_features)), "instructive": np.zeros((n, world.n_features))}
    for i, th in enumerate(thetas):
        if isinstance(deployment_starts, str):
            if deployment_starts != "all":
                raise ValueError("deployment_starts must be 'all' or a positive int")
            starts: Any = "all"
        else:
            starts = rng.integers(world.n_states, size=int(deployment_starts))
        demos = {
            "dbe": optimal_trajectory(world, th)[1],
            "instructive": instructive_trajectory(
                world, th, eta=eta, lam=lam, candidates=candidates
            ),
        }
        for key, phi in demos.items():
            th_hat = maxent_irl(world, phi, lam=lam)
            hats[key][i] = th_hat
            out["r"][key][i] = deployment_regret(world, th, th_hat, starts=starts)
            out["k"][key][i] = trajectory_kl(world, th, th_hat, lam=lam)
            out["e"][key][i] = float(((th - th_hat) ** 2).sum())
    settings = {
        "grid_size": world.grid_size,
        "n_features": world.n_features,
        "rbf_width": world.rbf_width,
        "horizon": world.horizon,
        "n_thetas": n,
        "eta": float(eta),
        "lam": float(lam),
        "deployment_starts": deployment_starts,
    }
    return TeachingResult(thetas, out["r"], out["k"], out["e"], hats, settings)


CONDITIONS = [
    # (label, world settings, eta, lam)
    ("3 RBF features, 5x5 grid, horizon 6", dict(grid_size=5, n_features=3, horizon=6), 1.0, 1.0),
    ("10 RBF features, 7x7 grid, horizon 8", dict(grid_size=7, n_features=10, horizon=8), 0.3, 1.0),
]
LAMBDAS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def main(argv: list[str] | None = None) -> None:
    """Run both conditions and the lambda sweep, and print their tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-thetas", type=int, default=500, help="thetas per condition")
    parser.add_argument("--n-thetas-sweep", type=int, default=100, help="thetas per lambda")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    for label, settings, eta, lam in CONDITIONS:
        world = teaching_world(rbf_width=1.0, rng=0, **settings)
        res = run_teaching_experiment(
            world=world, n_thetas=args.n_thetas, eta=eta, lam=lam, rng=args.seed
        )
        print(f"{label}; eta={eta}, lambda={lam}, {args.n_thetas} thetas (paired)")
        print(res.table())
        print()
    print(f"Instructive demonstrations: regret against lambda ({args.n_thetas_sweep} thetas each,")
    print("3 features, 5x5 grid, horizon 6, eta=1)")
    print(f"  {'lambda':>7} {'regret (instr.)':>16} {'regret (DBE)':>13} {'KL (instr.)':>12}")
    world = teaching_world(rng=0)
    for lam in LAMBDAS:
        res = run_teaching_experiment(
            world=world, n_thetas=args.n_thetas_sweep, lam=lam, rng=args.seed + 1
        )
        rows = {r["measure"]: r for r in res.summary()}
        print(
            f"  {lam:>7g} {rows['regret']['instructive_mean']:>16.4f} "
            f"{rows['regret']['dbe_mean']:>13.4f} {rows['kl']['instructive_mean']:>12.4f}"
        )
    print(f"\n({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
