"""Posterior quality per second: NUTS (PyMC, C backend) on gridworld BIRL posteriors.

Usage: ``python benchmarks/bench_nuts.py [--sizes 5 10] [--bellman hard soft] [--runs 3]``

For each gridworld side and Bellman operator: 50 demonstrations of a Boltzmann(beta=5)
expert, state rewards with a N(0, 1) prior, 2 chains of ``--draws`` after ``--tune``. Reports
the minimum bulk ESS over reward dimensions per second of sampling, per second including
compilation, max r_hat and divergences; medians over ``--runs`` seeds.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _common
import arviz as az
import numpy as np
import pymc as pm

from pymc_birl import build_birl_model, envs, simulate_demonstrations


def problem(side: int, seed: int):
    mdp = envs.gridworld(side, side, slip=0.1, discount=0.9)
    true = np.zeros(mdp.n_states)
    true[-1] = 1.0
    true[mdp.state_labels.index((side // 2, side // 2))] = -1.0
    demos = simulate_demonstrations(mdp, true, beta=5.0, n_trajectories=10, horizon=5, rng=seed)
    return mdp, demos


def one_run(side: int, bellman: str, seed: int, draws: int, tune: int) -> dict:
    mdp, demos = problem(side, seed)
    start = time.perf_counter()
    model = build_birl_model(mdp, demos, beta=5.0, bellman=bellman)
    with model:
        idata = pm.sample(
            draws,
            tune=tune,
            chains=2,
            cores=1,
            random_seed=seed,
            progressbar=False,
            compute_convergence_checks=False,
        )
    total = time.perf_counter() - start
    sampling = float(idata.posterior.attrs.get("sampling_time", total))
    ess = float(az.ess(idata, var_names=["reward"])["reward"].min())
    return {
        "ess_min": ess,
        "ess_per_s": ess / sampling,
        "ess_per_s_total": ess / total,
        "sampling_s": sampling,
        "total_s": total,
        "rhat_max": float(az.rhat(idata, var_names=["reward"])["reward"].max()),
        "divergences": int(idata.sample_stats["diverging"].sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10])
    parser.add_argument("--bellman", nargs="+", default=["hard", "soft"])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--tune", type=int, default=500)
    parser.add_argument("--json", default="benchmarks/results/nuts.json")
    args = parser.parse_args()
    rows = []
    for side in args.sizes:
        for bellman in args.bellman:
            runs = [
                one_run(side, bellman, seed, args.draws, args.tune) for seed in range(args.runs)
            ]
            row = {"grid": f"{side}x{side}", "bellman": bellman}
            for key in runs[0]:
                row[key] = statistics.median(r[key] for r in runs)
            rows.append(row)
            _common.print_table([row], list(row))
    print()
    _common.print_table(rows, list(rows[0]))
    print("wrote", _common.write_json(args.json, {"benchmark": "nuts", "rows": rows}))


if __name__ == "__main__":
    main()
