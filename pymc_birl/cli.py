"""The ``pymc-birl`` command line: ``pymc-birl demo`` runs the gridworld example end to end."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "run_demo"]

_log = logging.getLogger("pymc_birl")


def run_demo(
    output_dir: str | Path = "demo_output",
    *,
    n_rows: int = 5,
    n_cols: int = 5,
    draws: int = 500,
    tune: int = 500,
    chains: int = 2,
    n_trajectories: int = 40,
    horizon: int = 6,
    beta: float = 5.0,
    random_seed: int = 0,
    progressbar: bool = True,
) -> dict[str, Any]:
    """Simulate an expert in a gridworld, sample the BIRL posterior with NUTS, report it.

    The posterior comes from :func:`pymc_birl.inference.fit` with ``method="nuts"`` (PyMC's
    NUTS on the numba backend), like ``BIRL.fit(method="nuts")``.

    Parameters
    ----------
    output_dir : str or Path
        Where the netcdf file and the plots are written (created if missing).
    n_rows, n_cols : int
        The gridworld's size; the goal is the bottom-right cell, a penalty the centre.
    draws, tune, chains : int
        NUTS settings (chains run one after another).
    n_trajectories, horizon : int
        The simulated demonstrations.
    beta : float
        The expert's rationality, which the model also assumes.
    random_seed : int
        For the demonstrations and the sampler.
    progressbar : bool

    Returns
    -------
    dict
        ``"idata"`` (InferenceData), ``"summary"`` (the ArviZ summary of the reward),
        ``"match"`` (the share of states where the posterior-mean reward's greedy policy is
        optimal for the true reward), ``"seconds"`` (sampling time), ``"mdp"``,
        ``"demonstrations"`` and ``"paths"`` (the files written, by kind).
    """
    import arviz as az

    from pymc_birl import build_birl_model, envs, simulate_demonstrations
    from pymc_birl.inference import fit
    from pymc_birl.mdp.planning import greedy_policy, policy_iteration

    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    mdp = envs.gridworld(n_rows, n_cols, slip=0.1, discount=0.9)
    true_reward = np.zeros(mdp.n_states)
    true_reward[mdp.state_labels.index((n_rows - 1, n_cols - 1))] = 1.0
    true_reward[mdp.state_labels.index((n_rows // 2, n_cols // 2))] = -1.0
    demos = simulate_demonstrations(
        mdp,
        true_reward,
        beta=beta,
        n_trajectories=n_trajectories,
        horizon=horizon,
        rng=random_seed,
    )
    from threadpoolctl import threadpool_limits

    model = build_birl_model(mdp, demos, beta=beta)
    start = time.perf_counter()
    # small dense solves: one BLAS thread is much faster than two competing ones
    with threadpool_limits(1):
        # the package's one inference path, with its defaults for PyMC's NUTS
        idata = fit(
            model,
            method="nuts",
            draws=draws,
            tune=tune,
            chains=chains,
            cores=1,
            random_seed=random_seed,
            progressbar=progressbar,
        )
    elapsed = time.perf_counter() - start
    summary = az.summary(idata, var_names=["reward"])
    r_mean = idata.posterior["reward"].mean(("chain", "draw")).to_numpy()
    q_true = policy_iteration(mdp, true_reward)
    optimal = q_true >= q_true.max(axis=1, keepdims=True) - 1e-9
    chosen = greedy_policy(policy_iteration(mdp, r_mean))
    match = float(optimal[np.arange(mdp.n_states), chosen].mean())
    nc_path = out / "birl_gridworld.nc"
    idata.to_netcdf(str(nc_path))
    paths = {"netcdf": nc_path, **_write_plots(idata, mdp, demos, out)}
    return {
        "idata": idata,
        "summary": summary,
        "match": match,
        "seconds": elapsed,
        "mdp": mdp,
        "demonstrations": demos,
        "paths": paths,
    }


def _write_plots(idata, mdp, demos, out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pymc_birl.analysis.plots import plot_policy, plot_reward_map

    fig, _ = plot_reward_map(idata, mdp, demonstrations=demos)
    reward_png = out / "reward_map.png"
    fig.savefig(reward_png, dpi=120, bbox_inches="tight")
    plt.close(fig)
    fig, _ = plot_policy(idata, mdp)
    policy_png = out / "policy.png"
    fig.savefig(policy_png, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return {"reward map": reward_png, "policy": policy_png}


def _demo_command(args: argparse.Namespace) -> int:
    result = run_demo(
        args.output,
        n_rows=args.size,
        n_cols=args.size,
        draws=args.draws,
        tune=args.tune,
        chains=args.chains,
        random_seed=args.seed,
        progressbar=not args.no_progress,
    )
    demos, mdp = result["demonstrations"], result["mdp"]
    print(f"\n{mdp}\n{demos}")
    print(f"\nPosterior of the state reward (NUTS, {result['seconds']:.1f} s of sampling):")
    print(result["summary"].to_string())
    summary = result["summary"]
    print(
        f"\nmax r_hat = {summary['r_hat'].max():.3f}, "
        f"min bulk ESS = {summary['ess_bulk'].min():.0f}"
    )
    print(
        "Greedy policy of the posterior-mean reward matches the expert's optimal policy in "
        f"{100 * result['match']:.0f}% of states."
    )
    for kind, path in result["paths"].items():
        print(f"Wrote {kind}: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pymc-birl`` console script.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    parser = argparse.ArgumentParser(
        prog="pymc-birl",
        description="Bayesian inverse reinforcement learning with PyMC.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        help="run the gridworld example end to end",
        description=(
            "Simulate a Boltzmann-rational expert in a gridworld (goal in the bottom-right "
            "corner, a penalty in the centre), sample the posterior over the state reward "
            "with NUTS (with a progress bar), print the ArviZ summary and the policy match, "
            "and write the reward-map and policy plots (PNG) and the InferenceData (netcdf)."
        ),
    )
    demo.add_argument("--output", default="demo_output", help="directory for the outputs")
    demo.add_argument("--size", type=int, default=5, help="grid side length (default 5)")
    demo.add_argument("--draws", type=int, default=500, help="draws per chain (default 500)")
    demo.add_argument("--tune", type=int, default=500, help="tuning steps (default 500)")
    demo.add_argument("--chains", type=int, default=2, help="chains (default 2)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demo.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    demo.set_defaults(func=_demo_command)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
