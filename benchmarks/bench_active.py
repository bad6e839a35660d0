"""Time to score every state with the active-learning scores of ``pymc_birl.analysis.active``.

Usage: ``python benchmarks/bench_active.py [JSON_PATH] [--side 10] [--draws 1000]
[--repeat 3] [--beta 5] [--horizon 10] [--n-outer 256] [--seed 0]``

The problem is issue #23's target: a ``side x side`` slippery gridworld (slip 0.2, discount
0.95, 4 actions) and ``--draws`` posterior draws of the state reward, ``R_k = m + 0.5 e_k``
with ``m`` and ``e_k`` standard normal. Each score is computed for every state from the
plain array of draws (so every call includes reading the draws and its own forward solves),
and the table gives the median wall time over ``--repeat`` runs:

- ``action_entropy``, ``value_at_risk_scores`` (alpha 0.95, the mean-reward policy) and
  ``action_information_gain`` with the hard and the soft Bellman operator (``beta``);
- ``trajectory_information_gain`` from every state, ``--horizon`` steps, ``--n-outer``
  simulated trajectories per state;
- for reference, the optimal Q-values of every draw by the batched solver the scores use,
  and by a loop of :func:`pymc_birl.mdp.planning.policy_iteration` calls (warm-started from
  the previous draw), which is what the per-draw analysis functions do.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import _common
import numpy as np

from pymc_birl import envs
from pymc_birl.analysis import active
from pymc_birl.mdp.planning import policy_iteration


def _times(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def _loop_q_star(mdp, draws: np.ndarray) -> np.ndarray:
    q = None
    out = []
    for r in draws:
        q = policy_iteration(mdp, r, q_init=q)
        out.append(q)
    return np.stack(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", nargs="?", default="benchmarks/results/active.json")
    parser.add_argument("--side", type=int, default=10)
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--beta", type=float, default=5.0)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--n-outer", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    mdp = envs.gridworld(args.side, args.side, slip=0.2, discount=0.95)
    rng = np.random.default_rng(args.seed)
    n_s = mdp.n_states
    draws = rng.normal(size=n_s) + 0.5 * rng.normal(size=(args.draws, n_s))
    states = np.arange(n_s)
    r_sa = np.repeat(draws[:, :, None], mdp.n_actions, axis=2)
    load_start = os.getloadavg()

    cases = [
        ("action_entropy", {}, lambda: active.action_entropy(mdp, draws)),
        (
            "value_at_risk_scores",
            {"alpha": 0.95},
            lambda: active.value_at_risk_scores(mdp, draws, alpha=0.95),
        ),
        (
            "action_information_gain",
            {"bellman": "hard"},
            lambda: active.action_information_gain(mdp, draws, beta=args.beta),
        ),
        (
            "action_information_gain",
            {"bellman": "soft"},
            lambda: active.action_information_gain(mdp, draws, beta=args.beta, bellman="soft"),
        ),
        (
            "trajectory_information_gain",
            {"bellman": "hard", "horizon": args.horizon, "n_outer": args.n_outer},
            lambda: active.trajectory_information_gain(
                mdp,
                draws,
                states,
                horizon=args.horizon,
                n_outer=args.n_outer,
                beta=args.beta,
                rng=args.seed,
            ),
        ),
        ("Q* of every draw, batched", {}, lambda: active._q_star_draws(mdp, r_sa)),
        ("Q* of every draw, policy_iteration loop", {}, lambda: _loop_q_star(mdp, r_sa)),
    ]
    rows = []
    for name, options, fn in cases:
        times = _times(fn, args.repeat)
        rows.append(
            {
                "score": name,
                "bellman": options.get("bellman"),
                "states": n_s,
                "draws": args.draws,
                "horizon": options.get("horizon"),
                "n_outer": options.get("n_outer"),
                "median_s": statistics.median(times),
                "min_s": min(times),
                "max_s": max(times),
                "all_s": times,
            }
        )
        print(f"done: {name} {options}", flush=True)
    eig = active.trajectory_information_gain(
        mdp, draws, states, horizon=args.horizon, n_outer=args.n_outer, beta=args.beta, rng=0
    )
    columns = ["score", "bellman", "horizon", "n_outer", "states", "draws", "median_s", "max_s"]
    _common.print_table(rows, columns)
    path = _common.write_json(
        args.json,
        {
            "benchmark": "active",
            "side": args.side,
            "beta": args.beta,
            "repeat": args.repeat,
            "seed": args.seed,
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
            "trajectory_eig_mean": float(eig["information_gain"].mean()),
            "trajectory_eig_max_standard_error": float(eig["standard_error"].max()),
            "notes": (
                f"Every state of a {args.side}x{args.side} slippery gridworld (slip 0.2, "
                f"gamma 0.95) scored from {args.draws} draws of the state reward, "
                f"beta {args.beta:g}; wall seconds per call, medians of {args.repeat} runs "
                "(min_s and max_s the fastest and slowest). The Q* rows time the forward "
                "solves alone: batched over the draws as the scores do, and one "
                "policy_iteration call per draw."
            ),
            "rows": rows,
        },
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
