"""The paperclip-staple game of the CIRL supplement: DBE, best responses, the optimum.

Prints the robot's best response to a demonstration by expert (DBE), the human's best
response to that robot (exact thresholds, in rational arithmetic), and the joint values of
the DBE pair, of the new pair and of the CIRL optimum (modified Bellman update).

Usage: python examples/cirl_paperclip.py [N_CELLS]   (default 92 cells of theta ~ U[0, 1])
"""

from __future__ import annotations

import sys
import time

from pymc_birl.cirl import (
    HUMAN_OPTIONS,
    ROBOT_OPTIONS,
    iterated_best_response,
    paperclip_analysis,
    paperclip_exact,
    paperclip_game,
)


def main(n_cells: int = 92) -> None:
    start = time.perf_counter()
    exact = paperclip_exact(n_cells)
    ana = paperclip_analysis(n_cells)
    ibr = iterated_best_response(paperclip_game(n_cells))
    print(f"Paperclip-staple game, theta on the {n_cells} cell midpoints of [0, 1]\n")

    print("Robot's best response to DBE (posterior mean of theta after each human option)")
    print(
        f"  {'H makes':<10} {'E[theta | H]':>14}  {'R makes (exact)':>16}  {'R makes (solver)':>17}"
    )
    for h in range(3):
        mean = exact.posterior_means[h]
        mean_s = "off-path" if mean is None else f"{mean} = {float(mean):.4f}"
        print(
            f"  {str(HUMAN_OPTIONS[h]):<10} {mean_s:>14}  "
            f"{str(ROBOT_OPTIONS[exact.robot_response[h]]):>16}  "
            f"{str(ROBOT_OPTIONS[ana.robot_response[h]]):>17}"
        )

    print("\nHuman's best response to that robot (exact intervals of theta)")
    for h in range(3):
        iv = exact.intervals[h]
        text = (
            "never"
            if iv is None
            else f"[{iv[0]}, {iv[1]}] = [{float(iv[0]):.4f}, {float(iv[1]):.4f}]"
        )
        print(f"  {str(HUMAN_OPTIONS[h]):<10} {text}")
    lo, hi = ana.one_of_each_interval()
    print(f"  on the grid, (1, 1) for theta from {lo:.4f} to {hi:.4f}")

    print("\nJoint value E[reward of H + reward of R]")
    rows = [
        ("DBE + robot best response", float(exact.dbe_value), ana.dbe_value, str(exact.dbe_value)),
        (
            "human BR + robot BR",
            float(exact.best_response_value),
            ana.best_response_value,
            str(exact.best_response_value),
        ),
        ("CIRL optimum (solve_exact)", float("nan"), ana.optimal_value, ""),
        ("iterated best response", float("nan"), ibr.value, ""),
    ]
    print(f"  {'pair':<28} {'exact':>10} {'fraction':>10} {'solver':>10}")
    for name, ex, fl, frac in rows:
        ex_s = "" if ex != ex else f"{ex:.6f}"
        print(f"  {name:<28} {ex_s:>10} {frac:>10} {fl:>10.6f}")
    print(
        f"\nIBR rounds: {[(round(v['robot_br'], 4), round(v['human_br'], 4)) for v in ibr.values]}"
    )
    print(f"({time.perf_counter() - start:.2f} s)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 92)
