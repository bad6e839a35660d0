"""Structure search over reward machines on the "reach A, then B" 4x4 grid: time to finish.

Usage: ``python benchmarks/bench_reward_machine_search.py [--runs 3] [--max-states 2]
[--steps 150] [--restarts 10] [--seed 0] [--output PATH]``

Issue #26's speed check. A 4x4 gridworld (slip 0.1, discount 0.9), the true machine
"reach A (cell (0, 3)), then B (cell (3, 0))" (two live states and a terminal one, edge
rewards 1 and 2) and 20 trajectories of a Boltzmann expert (beta 5, horizon 25) on the
product MDP. Two searches, each timed ``--runs`` times from a cold cache (every structure
refitted):

- ``enumerate``: every machine with at most ``--max-states`` live states and a reachable
  terminal state (:func:`~pymc_birl.inference.reward_machine_search.enumerate_machines`),
  each scored by its Laplace log evidence (:func:`score_machines`);
- ``anneal``: simulated annealing over the same family (:func:`anneal_machine`,
  ``--steps`` proposals, temperature 20 to 0.5) from ``--restarts`` random starts that
  share one score cache (each structure is fitted once per run).

``truth_found`` counts the runs (enumeration) or the restarts (annealing) whose best
structure is the true one.

Per search the table gives the median time, the number of structures scored, and whether
the best structure is the true one (up to relabelling). The JSON (``--output``) records
the configuration and the rows.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import time

import _common

from pymc_birl import Demonstrations, envs, simulate_demonstrations
from pymc_birl.inference.reward_machine_search import (
    anneal_machine,
    enumerate_machines,
    machine_key,
    score_machines,
)
from pymc_birl.mdp.reward_machines import RewardMachine, product_mdp

LABELS = {3: "A", 12: "B"}
BETA = 5.0


def _problem():
    mdp = envs.gridworld(4, 4, slip=0.1, discount=0.9)
    truth = RewardMachine(
        {(0, "A"): 1, (1, "B"): 2}, LABELS, terminal_states=[2], rewards={(0, 1): 1, (1, 2): 2}
    )
    prod = product_mdp(mdp, truth)
    on = simulate_demonstrations(
        prod.mdp, prod.reward(), beta=BETA, n_trajectories=20, horizon=25, rng=0
    )
    return mdp, truth, Demonstrations(prod.mdp_state[on.states], on.actions, on.trajectory)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--max-states", type=int, default=2)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--restarts", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default="benchmarks/results/reward_machine_search.json")
    args = parser.parse_args()
    logging.getLogger("pymc").setLevel(logging.ERROR)
    mdp, truth, demos = _problem()
    want = machine_key(truth)
    options = {"beta": BETA}
    load_start = list(os.getloadavg())
    rows = []

    times, found, scored = [], [], 0
    for _ in range(args.runs):
        start = time.perf_counter()
        machines = enumerate_machines(LABELS, max_states=args.max_states, terminal="required")
        table = score_machines(mdp, machines, demos, model_options=options, progressbar=False)
        times.append(time.perf_counter() - start)
        found.append(machine_key(table.machine.values[0]) == want)
        scored = table.sizes["rank"]
    rows.append(
        {
            "search": "enumerate",
            "max_states": args.max_states,
            "structures_scored": scored,
            "seconds_median": statistics.median(times),
            "seconds_max": max(times),
            "truth_found": f"{sum(found)}/{len(found)}",
        }
    )
    times, found, counts = [], [], []
    for run in range(args.runs):
        start, cache = time.perf_counter(), {}
        for restart in range(args.restarts):
            res = anneal_machine(
                mdp,
                LABELS,
                demos,
                max_states=args.max_states,
                terminal="required",
                n_steps=args.steps,
                initial_temperature=20.0,
                final_temperature=0.5,
                model_options=options,
                rng=args.seed + 1000 * run + restart,
                cache=cache,
                progressbar=False,
            )
            found.append(machine_key(res.machine) == want)
        times.append(time.perf_counter() - start)
        counts.append(len(cache))
    rows.append(
        {
            "search": f"anneal ({args.restarts} x {args.steps} steps)",
            "max_states": args.max_states,
            "structures_scored": statistics.median(counts),
            "seconds_median": statistics.median(times),
            "seconds_max": max(times),
            "truth_found": f"{sum(found)}/{len(found)}",
        }
    )
    _common.print_table(rows, list(rows[0]))
    path = _common.write_json(
        args.output,
        {
            "benchmark": "reward_machine_search",
            "runs": args.runs,
            "max_states": args.max_states,
            "steps": args.steps,
            "restarts": args.restarts,
            "seed": args.seed,
            "load_average_start": load_start,
            "load_average_end": list(os.getloadavg()),
            "notes": (
                "Reward-machine structure search on the 4x4 'reach A, then B' grid (issue "
                "#26): Laplace log evidence per structure, every structure refitted per run."
            ),
            "rows": rows,
        },
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
