"""Solve time of the BROIL CVaR policy LP against the size of the MDP.

Usage: ``python benchmarks/bench_cvar.py [JSON_PATH] [--sizes 1000 5000 10000] [--draws 200]
[--repeat 3] [--reward state|state-action] [--full-lp-up-to 1000]``

For each size it builds a slippery gridworld of about that many states (sparse transitions,
discount 0.95, uniform start), draws ``--draws`` random state rewards around a random mean
(``R_k = m + e_k``, all standard normal), and times :func:`pymc_birl.analysis.policy.cvar_policy`
with
``alpha = 0.95`` and ``lam = 0.5``: the median over ``--repeat`` runs of the wall time of the
whole call, with the LP build and HiGHS solve times it reports. Sizes up to
``--full-lp-up-to`` are also solved as one LP with every draw constraint
(``lazy_constraints=False``), and the two optima are compared.

Brown, Niekum & Petrik (2020) report about 4.4 s for 1000 states and 301 s for 5000 states
with 200 posterior draws, on their machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import _common
import numpy as np

from pymc_birl import envs
from pymc_birl.analysis.policy import cvar_policy

_GRIDS = {1000: (25, 40), 2000: (40, 50), 5000: (50, 100), 10000: (100, 100)}
_BROIL_REPORTED = {1000: 4.4, 5000: 301.0}


def _grid_shape(n_states: int) -> tuple[int, int]:
    if n_states in _GRIDS:
        return _GRIDS[n_states]
    rows = int(np.floor(np.sqrt(n_states)))
    return rows, int(np.ceil(n_states / rows))


def _problem(n_states: int, n_draws: int, reward: str, seed: int):
    mdp = envs.gridworld(*_grid_shape(n_states), slip=0.2, discount=0.95, sparse=True)
    rng = np.random.default_rng(seed)
    if reward == "state":
        draws = rng.normal(size=mdp.n_states) + rng.normal(size=(n_draws, mdp.n_states))
    else:
        shape = (mdp.n_states, mdp.n_actions)
        draws = rng.normal(size=shape) + rng.normal(size=(n_draws, *shape))
    return mdp, draws


def _run(mdp, draws, *, lazy: bool, repeat: int) -> dict:
    walls, builds, solves = [], [], []
    pi = None
    for _ in range(repeat):
        start = time.perf_counter()
        pi = cvar_policy(mdp, draws, alpha=0.95, lam=0.5, lazy_constraints=lazy)
        walls.append(time.perf_counter() - start)
        builds.append(pi.attrs["build_time"])
        solves.append(pi.attrs["solve_time"])
    return {
        "wall_s": statistics.median(walls),
        "wall_all_s": walls,
        "build_s": statistics.median(builds),
        "solve_s": statistics.median(solves),
        "objective": pi.attrs["objective"],
        "lp_objective": pi.attrs["lp_objective"],
        "draw_rows": pi.attrs["n_draw_constraints"],
        "rounds": pi.attrs["constraint_rounds"],
        "method": pi.attrs["lp_method"],
        "stochastic_states": int(((pi.values > 1e-9).sum(axis=1) > 1).sum()),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", nargs="?", default="benchmarks/results/cvar.json")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 5000, 10000])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--reward", choices=["state", "state-action"], default="state")
    parser.add_argument("--full-lp-up-to", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    rows = []
    for size in args.sizes:
        mdp, draws = _problem(size, args.draws, args.reward, args.seed)
        lazy = _run(mdp, draws, lazy=True, repeat=args.repeat)
        row = {
            "states": mdp.n_states,
            "actions": mdp.n_actions,
            "draws": args.draws,
            "reward": args.reward,
            "lazy_wall_s": lazy["wall_s"],
            "lazy_build_s": lazy["build_s"],
            "lazy_solve_s": lazy["solve_s"],
            "draw_rows": lazy["draw_rows"],
            "rounds": lazy["rounds"],
            "method": lazy["method"],
            "objective": lazy["objective"],
            "lp_gap": abs(lazy["objective"] - lazy["lp_objective"]),
            "stochastic_states": lazy["stochastic_states"],
            "lazy_wall_all_s": lazy["wall_all_s"],
            "broil_reported_s": _BROIL_REPORTED.get(size),
        }
        if size <= args.full_lp_up_to:
            full = _run(mdp, draws, lazy=False, repeat=args.repeat)
            row["full_wall_s"] = full["wall_s"]
            row["full_solve_s"] = full["solve_s"]
            row["full_objective_diff"] = abs(full["objective"] - lazy["objective"])
        rows.append(row)
        print(f"done: {mdp.n_states} states", flush=True)

    columns = [
        "states",
        "draws",
        "reward",
        "method",
        "draw_rows",
        "rounds",
        "lazy_build_s",
        "lazy_solve_s",
        "lazy_wall_s",
        "full_wall_s",
        "full_objective_diff",
        "lp_gap",
        "stochastic_states",
        "broil_reported_s",
    ]
    _common.print_table(rows, columns)
    path = _common.write_json(
        args.json,
        {
            "benchmark": "cvar_policy",
            "alpha": 0.95,
            "lam": 0.5,
            "repeat": args.repeat,
            "load_average_at_end": os.getloadavg(),
            "note": "times are medians over repeat runs, in seconds; broil_reported_s is "
            "from Brown, Niekum & Petrik (2020), on their machine",
            "rows": rows,
        },
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
