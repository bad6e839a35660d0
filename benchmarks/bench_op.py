"""Cost of one logp + gradient evaluation of a BIRL model, against the size of the MDP.

Usage: ``python benchmarks/bench_op.py [--sizes 5 10 20 100] [--json PATH]``

For each square gridworld (sparse above 100 states) it compiles the model's logp and
gradient (C backend), then times evaluations at points that move a little between calls,
as NUTS leapfrog steps do (warm), and evaluations after the warm-start cache was cleared
(cold). It prints the cost of one Bellman sweep (a sparse mat-vec) beside it, and how many
sweeps the evaluation is worth.
"""

from __future__ import annotations

import argparse

import _common
import numpy as np

from pymc_birl import build_birl_model, envs, simulate_demonstrations
from pymc_birl.ops.q_star_op import clear_cache


def bench(side: int, discount: float, *, repeat: int, seed: int = 0) -> dict:
    mdp = envs.gridworld(side, side, slip=0.1, discount=discount)
    n = mdp.n_states
    true = np.zeros(n)
    true[-1] = 1.0
    demos = simulate_demonstrations(mdp, true, beta=5.0, n_trajectories=50, horizon=10, rng=seed)
    model = build_birl_model(mdp, demos, beta=5.0)
    fn = model.logp_dlogp_function(ravel_inputs=True)
    fn.set_extra_values({})
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.3, size=n)
    fn(x)
    steps = rng.normal(scale=1e-3, size=(64, n))

    state = {"i": 0, "x": x.copy()}

    def warm():
        state["x"] = state["x"] + steps[state["i"] % 64]
        state["i"] += 1
        fn(state["x"])

    def cold():
        clear_cache()
        fn(x + steps[0])

    number = 20 if n <= 1600 else 3
    t_warm = _common.median_time(warm, repeat=repeat, number=number)
    t_cold = _common.median_time(cold, repeat=repeat, number=max(1, number // 4))
    t_mat = mdp.continuation_matrix
    v = rng.normal(size=n)
    t_sweep = _common.median_time(lambda: t_mat @ v, repeat=repeat, number=50)
    return {
        "states": n,
        "discount": discount,
        "warm_ms": 1e3 * t_warm,
        "cold_ms": 1e3 * t_cold,
        "sweep_ms": 1e3 * t_sweep,
        "sweeps_equiv": t_warm / t_sweep,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20, 40, 100])
    parser.add_argument("--discounts", type=float, nargs="+", default=[0.95])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", default="benchmarks/results/op.json")
    args = parser.parse_args()
    rows = [bench(s, g, repeat=args.repeat) for g in args.discounts for s in args.sizes]
    _common.print_table(
        rows, ["states", "discount", "warm_ms", "cold_ms", "sweep_ms", "sweeps_equiv"]
    )
    print("wrote", _common.write_json(args.json, {"benchmark": "op", "rows": rows}))


if __name__ == "__main__":
    main()
