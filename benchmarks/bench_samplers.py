"""PolicyWalk and ValueWalk against reward-space NUTS: ESS per second on gridworlds.

Usage::

    python benchmarks/bench_samplers.py --case gridworld --sizes 5 10 20
    python benchmarks/bench_samplers.py --case valuewalk-paper --sizes 3 6 12

``gridworld``: Boltzmann(beta=5) demonstrations (10 trajectories x 5 steps = 50 state-action
pairs), gamma 0.9, N(0, 1) prior, soft Bellman (ValueWalk needs it for NUTS), goal in the
corner and a penalty in the centre.
``valuewalk-paper``: the setting of Bajgar et al. (2024): obstacle gridworlds (10% of the
cells are walls, seeded), gamma 0.9, beta 1, prior N(0, 10^2), 50 demonstrated state-action
pairs (10 x 5); it reports seconds per effective sample beside the paper's numbers (measured
on the authors' machine).
Every method runs in the same process on the same problem; medians over ``--runs`` seeds.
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
from pymc_birl.inference import PolicyWalk

PAPER_SECONDS_PER_ESS = {  # Bajgar et al. 2024, their machine
    3: {"valuewalk": 0.27, "policywalk": 0.86},
    6: {"valuewalk": 0.71, "policywalk": 9.0},
    12: {"valuewalk": 0.77, "policywalk": 246.0},
}


def make_problem(case: str, side: int, seed: int):
    rng = np.random.default_rng(seed)
    if case == "valuewalk-paper":
        cells = [(r, c) for r in range(side) for c in range(side)][1:-1]
        n_walls = int(0.1 * side * side)
        walls = [cells[i] for i in rng.choice(len(cells), size=n_walls, replace=False)]
        mdp = envs.gridworld(side, side, slip=0.1, discount=0.9, walls=walls)
        true = rng.normal(size=mdp.n_states)
        beta, prior_scale = 1.0, 10.0
    else:
        mdp = envs.gridworld(side, side, slip=0.1, discount=0.9)
        true = np.zeros(mdp.n_states)
        true[-1] = 1.0
        true[mdp.state_labels.index((side // 2, side // 2))] = -1.0
        beta, prior_scale = 5.0, 1.0
    demos = simulate_demonstrations(mdp, true, beta=beta, n_trajectories=10, horizon=5, rng=seed)
    return mdp, demos, beta, prior_scale


def run_method(method: str, mdp, demos, beta, prior_scale, seed, draws, walk_steps):
    opts = {"beta": beta, "bellman": "soft", "prior_scale": prior_scale}
    sample = {"chains": 2, "cores": 1, "progressbar": False, "compute_convergence_checks": False}
    start = time.perf_counter()
    if method == "nuts":
        with build_birl_model(mdp, demos, **opts):
            idata = pm.sample(draws, tune=draws, random_seed=seed, **sample)
    elif method in ("nutpie", "valuewalk_nutpie"):
        # nutpie (numba backend, low-rank mass matrix) in reward space, or on ValueWalk's
        # value parametrisation
        import nutpie

        space = "value" if method == "valuewalk_nutpie" else "reward"
        compiled = nutpie.compile_pymc_model(
            build_birl_model(mdp, demos, parametrization=space, **opts)
        )
        t0 = time.perf_counter()
        idata = nutpie.sample(
            compiled,
            draws=draws,
            tune=draws,
            chains=2,
            cores=2,
            seed=seed,
            progress_bar=False,
            low_rank_modified_mass_matrix=True,
        )
        idata.posterior.attrs["sampling_time"] = time.perf_counter() - t0
    elif method == "valuewalk":
        with build_birl_model(mdp, demos, parametrization="value", **opts):
            # values are strongly correlated: a dense mass matrix (see docs/samplers.md)
            idata = pm.sample(
                draws, tune=draws, random_seed=seed, init="jitter+adapt_full", **sample
            )
    else:
        model = build_birl_model(mdp, demos, **opts)
        r_max = 3.0 * prior_scale
        with model:
            step = PolicyWalk([model["reward"]], delta=r_max / 12, r_max=r_max)
            idata = pm.sample(
                walk_steps, tune=walk_steps // 10, random_seed=seed, step=step, **sample
            )
    total = time.perf_counter() - start
    sampling = float(idata.posterior.attrs.get("sampling_time", total))
    ess = float(az.ess(idata, var_names=["reward"])["reward"].min())
    return {
        "ess_min": ess,
        "ess_per_s": ess / sampling,
        "s_per_ess": sampling / max(ess, 1e-9),
        "total_s": total,
        "rhat_max": float(az.rhat(idata, var_names=["reward"])["reward"].max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--case", choices=["gridworld", "valuewalk-paper"], default="gridworld")
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10])
    parser.add_argument(
        "--methods",
        nargs="+",
        default=["nuts", "nutpie", "valuewalk", "valuewalk_nutpie", "policywalk"],
        help="nuts (PyMC, reward space), nutpie (reward space), valuewalk (PyMC NUTS, dense "
        "mass matrix), valuewalk_nutpie (nutpie, low-rank mass matrix), policywalk",
    )
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--walk-steps", type=int, default=20000)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows = []
    for side in args.sizes:
        for method in args.methods:
            runs = []
            for seed in range(args.runs):
                mdp, demos, beta, scale = make_problem(args.case, side, seed)
                runs.append(
                    run_method(method, mdp, demos, beta, scale, seed, args.draws, args.walk_steps)
                )
            row = {"grid": f"{side}x{side}", "method": method}
            for key in runs[0]:
                row[key] = statistics.median(r[key] for r in runs)
            if args.case == "valuewalk-paper" and side in PAPER_SECONDS_PER_ESS:
                row["paper_s_per_ess"] = PAPER_SECONDS_PER_ESS[side].get(method, float("nan"))
            rows.append(row)
            _common.print_table([row], list(row))
    print()
    _common.print_table(rows, list(rows[0]))
    path = args.json or f"benchmarks/results/samplers-{args.case}.json"
    print("wrote", _common.write_json(path, {"benchmark": "samplers", "rows": rows}))


if __name__ == "__main__":
    main()
