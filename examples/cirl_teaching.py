"""Instructive demonstrations versus demonstration by expert (CIRL paper, section 4).

For sampled reward parameters theta ~ U([-1, 1]^N_phi) the human demonstrates once from the
middle of a gridworld, either expertly (DBE) or instructively
(argmax_tau phi(tau).theta - eta ||phi_theta - phi(tau)||^2); the robot fits theta by MaxEnt
IRL and plans exactly for its estimate. Prints, per condition, the mean regret, KL between
trajectory distributions and ||theta - theta_hat||^2 with paired tests, then the
instructive policy's regret against the MaxEnt rationality lambda.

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

from pymc_birl.cirl import run_teaching_experiment, teaching_world  # noqa: E402

CONDITIONS = [
    # (label, world settings, eta, lam)
    ("3 RBF features, 5x5 grid, horizon 6", dict(grid_size=5, n_features=3, horizon=6), 1.0, 1.0),
    ("10 RBF features, 7x7 grid, horizon 8", dict(grid_size=7, n_features=10, horizon=8), 0.3, 1.0),
]
LAMBDAS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-thetas", type=int, default=500, help="thetas per condition")
    parser.add_argument("--n-thetas-sweep", type=int, default=100, help="thetas per lambda")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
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
