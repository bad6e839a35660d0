"""Time for NUTS to converge on a Bayesian-REX posterior: 10^4 comparisons over 100 features.

Usage: ``python benchmarks/bench_preferences.py [JSON_PATH] [--comparisons 10000]
[--features 100] [--trajectories 2000] [--length 20] [--method nutpie] [--chains 4]
[--tune 500] [--draws 500] [--runs 3]``

Issue #28's speed check. No MDP is solved for pure preferences: the returns are linear in
the feature weights through each trajectory's discounted feature counts. The trajectories
are synthetic: a one-action MDP with 500 states whose features are
standard normal, and ``--trajectories`` random state sequences of ``--length`` steps (so the
counts are sums of random feature vectors). ``--comparisons`` random pairs are labelled by
Bradley-Terry with beta 1 under random true weights scaled so that the return differences
have standard deviation 2 (no ties). The model is
:class:`pymc_birl.BIRL` with ``preferences=`` (``reward_kind="feature"``, N(0, 1) prior,
beta fixed at 1), fitted with ``--method``; each run reports the wall time of the whole
``fit`` (model compilation included), the largest r_hat and the smallest bulk ESS over the
100 weights, and whether r_hat < 1.01. The table gives medians over ``--runs`` runs (seeds
0, 1, ...), and the spread of the times.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import _common
import arviz as az
import numpy as np

from pymc_birl import BIRL, TabularMDP
from pymc_birl.mdp.preferences import Preferences

_STATES = 500


def _problem(n_comparisons: int, n_features: int, n_traj: int, length: int, seed: int):
    rng = np.random.default_rng(seed)
    transitions = np.full((_STATES, 1, _STATES), 1.0 / _STATES)
    features = rng.normal(size=(_STATES, n_features))
    mdp = TabularMDP(transitions, 0.99, feature_matrix=features)
    trajectories = [rng.integers(0, _STATES, size=length).tolist() for _ in range(n_traj)]
    first = rng.integers(0, n_traj, size=n_comparisons)
    second = (first + rng.integers(1, n_traj, size=n_comparisons)) % n_traj
    pairs = np.stack([first, second], axis=1)
    prefs = Preferences(trajectories, comparisons=pairs)
    weights = rng.normal(size=n_features)
    g = prefs.returns(mdp, weights, reward_kind="feature")
    # scaled so that the return differences have standard deviation 2: the labels are
    # informative but noisy (with unscaled weights they were nearly deterministic, the
    # posterior a thin non-Gaussian ridge and NUTS far from r_hat 1.01 in scouting runs)
    scale = 2.0 / np.std(g[first] - g[second])
    weights, g = weights * scale, g * scale
    p_first = 1.0 / (1.0 + np.exp(-(g[first] - g[second])))
    labels = (rng.random(n_comparisons) >= p_first).astype(np.int64)  # 0: first preferred
    return mdp, Preferences(trajectories, comparisons=pairs, labels=labels), weights


def _run(args, seed: int) -> dict:
    mdp, prefs, weights = _problem(
        args.comparisons, args.features, args.trajectories, args.length, seed
    )
    start = time.perf_counter()
    birl = BIRL(mdp, preferences=prefs, reward_kind="feature", beta=1.0)
    built = time.perf_counter()
    idata = birl.fit(
        method=args.method,
        random_seed=seed,
        progressbar=False,
        chains=args.chains,
        tune=args.tune,
        draws=args.draws,
    )
    wall = time.perf_counter() - start
    summary = az.summary(idata, var_names=["reward"], kind="diagnostics", round_to="none")
    mean = idata.posterior["reward"].mean(("chain", "draw")).values
    return {
        "seed": seed,
        "fit_wall_s": wall,
        "build_s": built - start,
        "rhat_max": float(summary["r_hat"].max()),
        "ess_bulk_min": float(summary["ess_bulk"].min()),
        "weights_corr": float(np.corrcoef(mean, weights)[0, 1]),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", nargs="?", default="benchmarks/results/preferences.json")
    parser.add_argument("--comparisons", type=int, default=10_000)
    parser.add_argument("--features", type=int, default=100)
    parser.add_argument("--trajectories", type=int, default=2000)
    parser.add_argument("--length", type=int, default=20)
    parser.add_argument("--method", default="nutpie")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--tune", type=int, default=500)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)

    load_start = list(os.getloadavg())
    runs = []
    for seed in range(args.runs):
        runs.append(_run(args, seed))
        print(f"run {seed}: {runs[-1]}", flush=True)
    walls = [r["fit_wall_s"] for r in runs]
    row = {
        "comparisons": args.comparisons,
        "features": args.features,
        "trajectories": args.trajectories,
        "method": args.method,
        "chains": args.chains,
        "tune": args.tune,
        "draws": args.draws,
        "runs": args.runs,
        "fit_wall_s_median": statistics.median(walls),
        "fit_wall_s_min": min(walls),
        "fit_wall_s_max": max(walls),
        "rhat_max": max(r["rhat_max"] for r in runs),
        "converged_all": all(r["rhat_max"] < 1.01 for r in runs),
        "ess_bulk_min": min(r["ess_bulk_min"] for r in runs),
        "weights_corr_median": statistics.median(r["weights_corr"] for r in runs),
    }
    _common.print_table([row], list(row))
    path = _common.write_json(
        args.json,
        {
            "benchmark": "preferences",
            "args": vars(args),
            "load_average_start": load_start,
            "load_average_end": list(os.getloadavg()),
            "notes": (
                "Bayesian-REX posterior (Bradley-Terry, beta 1, N(0, 1) prior on the feature "
                "weights) fitted with BIRL(mdp, preferences=...); fit_wall_s is the whole "
                "fit including compilation, median over the runs (seeds 0, 1, ...); "
                "rhat_max is the largest r_hat over the weights and runs; weights_corr the "
                "correlation of the posterior mean with the true weights. Issue #28 asks for "
                "r_hat < 1.01 in under 60 s."
            ),
            "rows": [row],
            "runs_detail": runs,
        },
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
