"""The numba solver's dense / sparse switch: warm ``q_star`` calls on both paths around
``SolverConfig.numba_dense_max_states`` (hard) and ``numba_dense_max_states_soft`` (soft).

Usage: ``python benchmarks/bench_numba_solver.py [--sides 6 8 9 10 11 12] [--repeat 7]
[--json PATH]``

For each square gridworld and Bellman operator it compiles ``q_star`` with mode="NUMBA"
twice, once with the dense LU forced (threshold above the size) and once with ILUT + GMRES
forced (threshold 1), and times warm calls at points that move a little between calls, as
NUTS leapfrog steps do. Each time is the median of ``--repeat`` runs of ``--number`` calls;
the ratio sparse / dense is taken within the same run, so a loaded machine moves both. The
thresholds are right where the ratio crosses 1 near them. This replaces a timed assertion
that would be flaky on a shared CI machine (tests/ops/backends/test_numba_solver.py checks
which path each size takes, and that both give the exact Q*).

The first call of each function compiles (minutes on a cold numba cache); it is not timed.
"""

from __future__ import annotations

import argparse
import dataclasses

import _common
import numpy as np
import pytensor
import pytensor.tensor as pt

from pymc_birl import envs, q_star
from pymc_birl import planning as P
from pymc_birl.ops.backends.numba import state as numba_state
from pymc_birl.ops.solver import set_solver_config, solver_config

BETA = 5.0


def _timed(mdp, bellman: str, *, dense: bool, repeat: int, number: int, seed: int) -> float:
    default = solver_config()
    field = "numba_dense_max_states" if bellman == "hard" else "numba_dense_max_states_soft"
    # 1: every size above it takes ILUT + GMRES (the config refuses 0)
    forced = dataclasses.replace(default, **{field: 10**9 if dense else 1})
    set_solver_config(forced)
    try:
        # an Op's spec (dense or not) is fixed when it is first seen, per MDP: forget it
        with numba_state._LOCK:
            numba_state._SPECS.clear()
        r = pt.vector("r")
        f = pytensor.function([r], q_star(mdp, r, bellman=bellman, beta=BETA), mode="NUMBA")
        numba_state.clear_cache()
        rng = np.random.default_rng(seed)
        x = rng.normal(scale=0.3, size=mdp.n_states)
        q = f(x)  # compile, cold solve
        assert P.bellman_residual(mdp, x, q, bellman=bellman, beta=BETA) < 1e-9

        def warm_call():
            nonlocal x
            x = x + rng.normal(scale=3e-2, size=x.size)
            f(x)

        seconds = _common.median_time(warm_call, repeat=repeat, number=number)
        key = f"{bellman}:{mdp.n_states}x"
        (stats,) = [st for k, st in numba_state.solver_stats().items() if key in k]
        took_dense = stats["krylov_iterations"] == 0
        assert took_dense == dense, (bellman, mdp.n_states, dense, stats)
        return seconds
    finally:
        set_solver_config(default)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sides", type=int, nargs="+", default=[6, 8, 9, 10, 11, 12])
    parser.add_argument("--bellman", nargs="+", default=["hard", "soft"])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--number", type=int, default=20)
    parser.add_argument("--json", default=None, help="write the rows here (under results/)")
    args = parser.parse_args(argv)

    rows = []
    for bellman in args.bellman:
        limit = numba_state._dense_max_states(bellman)
        for side in args.sides:
            mdp = envs.gridworld(side, side, slip=0.1, discount=0.9)
            dense = _timed(mdp, bellman, dense=True, repeat=args.repeat, number=args.number, seed=0)
            sparse = _timed(
                mdp, bellman, dense=False, repeat=args.repeat, number=args.number, seed=0
            )
            rows.append(
                {
                    "bellman": bellman,
                    "states": mdp.n_states,
                    "threshold": limit,
                    "default path": "dense" if mdp.n_states <= limit else "sparse",
                    "dense ms": 1e3 * dense,
                    "sparse ms": 1e3 * sparse,
                    "sparse / dense": sparse / dense,
                }
            )
    _common.print_table(rows, list(rows[0]))
    if args.json:
        path = _common.write_json(
            args.json,
            {"benchmark": "numba_solver", "repeat": args.repeat, "number": args.number,
             "rows": rows},
        )  # fmt: skip
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
