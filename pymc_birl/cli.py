"""The ``pymc-birl`` command line: ``pymc-birl demo`` runs the gridworld example end to end."""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

__all__ = ["main", "run_demo", "DemoSampler", "RHAT_MAX", "ESS_MIN"]

_log = logging.getLogger("pymc_birl")


#: The demo calls its posterior converged when every reward's r_hat is below this ...
RHAT_MAX = 1.01
#: ... and every reward's bulk ESS above this (issue 22).
ESS_MIN = 400
# The demo's defaults: PyMC's NUTS, the sampler of a plain ``pip install .`` (numba comes with
# pytensor), with 4 chains of 1000 draws after 500 tuning steps. On the 5x5 gridworld that
# gave r_hat < 1.01 and bulk ESS > 400 on every reward for every seed tried; 2 chains of 500
# draws did not (min bulk ESS near 220, r_hat up to 1.02).
#: The samplers :func:`run_demo` takes (the NUTS methods of :func:`pymc_birl.inference.fit`).
DemoSampler = Literal["nuts", "auto", "nutpie", "numpyro", "blackjax"]
_SAMPLERS: tuple[str, ...] = get_args(DemoSampler)
_MIN_SIZE = 3  # below 3 the goal (bottom-right) and the penalty (centre) are the same cell


def run_demo(
    output_dir: str | Path = "demo_output",
    *,
    n_rows: int = 5,
    n_cols: int = 5,
    draws: int = 1000,
    tune: int = 500,
    chains: int = 4,
    n_trajectories: int = 40,
    horizon: int = 6,
    beta: float = 5.0,
    random_seed: int = 0,
    method: DemoSampler = "nuts",
    progressbar: bool = True,
) -> dict[str, Any]:
    """Simulate an expert in a gridworld, sample the BIRL posterior with NUTS, report it.

    The posterior comes from :func:`pymc_birl.inference.fit` with ``method="nuts"`` by
    default: PyMC's NUTS compiled by numba (``mode="NUMBA"``), the fast path of a plain
    install, since numba comes with pytensor. The arguments are checked before anything is
    sampled or written, and ``output_dir`` is created only when the results are written.

    Parameters
    ----------
    output_dir : str or Path
        Where the netcdf file and the plots are written (created if missing).
    n_rows, n_cols : int
        The gridworld's size (at least 3 each); the goal is the bottom-right cell, a penalty
        the centre.
    draws, tune, chains : int
        NUTS settings (chains run one after another): ``draws >= 1``, ``tune >= 0``,
        ``chains >= 1`` (r_hat needs 2).
    n_trajectories, horizon : int
        The simulated demonstrations (at least 1 each).
    beta : float
        The expert's rationality (> 0), which the model also assumes.
    random_seed : int
        For the demonstrations and the sampler (>= 0).
    method : {"nuts", "auto", "nutpie", "numpyro", "blackjax"}
        The NUTS of :func:`pymc_birl.inference.fit`; ``"auto"`` is the fastest installed.
    progressbar : bool

    Returns
    -------
    dict
        ``"idata"`` (InferenceData), ``"summary"`` (the ArviZ summary of the reward),
        ``"r_hat"`` (the largest r_hat of the reward, NaN with one chain), ``"ess_bulk"``
        (the smallest bulk ESS), ``"method"`` (the sampler run), ``"match"`` (the share of
        states where the posterior-mean reward's greedy policy is optimal for the true
        reward), ``"seconds"`` (sampling time, compilation included), ``"mdp"``,
        ``"demonstrations"`` and ``"paths"`` (the files written, by kind).

    Raises
    ------
    ValueError
        If an argument is out of range (the message names it).
    NotADirectoryError
        If ``output_dir`` or one of its parents is a file.
    """
    _check_demo_arguments(
        n_rows=n_rows,
        n_cols=n_cols,
        draws=draws,
        tune=tune,
        chains=chains,
        n_trajectories=n_trajectories,
        horizon=horizon,
        beta=beta,
        random_seed=random_seed,
        method=method,
    )
    out = Path(output_dir)
    problem = _output_problem(out)
    if problem is not None:
        raise NotADirectoryError(f"output_dir {out}: {problem}")
    import arviz as az
    from threadpoolctl import threadpool_limits

    from pymc_birl import build_birl_model, envs, simulate_demonstrations
    from pymc_birl.inference import fit
    from pymc_birl.mdp.planning import greedy_policy, policy_iteration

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
    model = build_birl_model(mdp, demos, beta=beta)
    options: dict[str, Any] = {"draws": draws, "tune": tune, "chains": chains}
    if method in ("nuts", "auto"):
        # chains one after another: on 2 shared cores, two chain processes (each compiling
        # its own numba function) took twice as long as one process
        options["cores"] = 1
    start = time.perf_counter()
    # small dense solves: one BLAS thread is much faster than two competing ones
    with threadpool_limits(1):
        # the package's one inference path, with its defaults for each NUTS
        idata = fit(
            model,
            method=method,
            random_seed=random_seed,
            progressbar=progressbar,
            **options,
        )
    elapsed = time.perf_counter() - start
    summary = az.summary(idata, var_names=["reward"])
    r_hat = (
        float(az.rhat(idata, var_names=["reward"])["reward"].max())
        if idata.posterior.sizes["chain"] > 1
        else math.nan
    )
    ess_bulk = float(az.ess(idata, var_names=["reward"], method="bulk")["reward"].min())
    r_mean = idata.posterior["reward"].mean(("chain", "draw")).to_numpy()
    q_true = policy_iteration(mdp, true_reward)
    optimal = q_true >= q_true.max(axis=1, keepdims=True) - 1e-9
    chosen = greedy_policy(policy_iteration(mdp, r_mean))
    match = float(optimal[np.arange(mdp.n_states), chosen].mean())
    out.mkdir(parents=True, exist_ok=True)
    nc_path = out / "birl_gridworld.nc"
    idata.to_netcdf(str(nc_path))
    paths = {"netcdf": nc_path, **_write_plots(mdp, idata, demos, out)}
    return {
        "idata": idata,
        "summary": summary,
        "r_hat": r_hat,
        "ess_bulk": ess_bulk,
        "method": idata.posterior.attrs.get("birl_fit_method", method),
        "match": match,
        "seconds": elapsed,
        "mdp": mdp,
        "demonstrations": demos,
        "paths": paths,
    }


def _check_demo_arguments(
    *,
    n_rows: int,
    n_cols: int,
    draws: int,
    tune: int,
    chains: int,
    n_trajectories: int,
    horizon: int,
    beta: float,
    random_seed: int,
    method: str,
) -> None:
    """Raise a ValueError naming the first of :func:`run_demo`'s arguments out of range."""
    minimum = {
        "n_rows": (n_rows, _MIN_SIZE),
        "n_cols": (n_cols, _MIN_SIZE),
        "draws": (draws, 1),
        "tune": (tune, 0),
        "chains": (chains, 1),
        "n_trajectories": (n_trajectories, 1),
        "horizon": (horizon, 1),
        "random_seed": (random_seed, 0),
    }
    for name, (value, least) in minimum.items():
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    if not (isinstance(beta, int | float | np.number) and math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a finite number > 0, got {beta!r}")
    if method not in _SAMPLERS:
        raise ValueError(f"method must be one of {list(_SAMPLERS)}, got {method!r}")


def _output_problem(out: Path) -> str | None:
    """Why the folder ``out`` could not be created or written to, or None if it can."""
    if out.exists():
        if not out.is_dir():
            return "exists and is not a folder"
        if not os.access(out, os.W_OK | os.X_OK):
            return "is not writable"
        return None
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot be created: {parent} is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot be created: {parent} is not writable"
    return None


def _write_plots(mdp, idata, demos, out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pymc_birl.analysis.plots import plot_policy, plot_reward_map

    fig, _ = plot_reward_map(mdp, idata, demonstrations=demos)
    reward_png = out / "reward_map.png"
    fig.savefig(reward_png, dpi=120, bbox_inches="tight")
    plt.close(fig)
    fig, _ = plot_policy(mdp, idata)
    policy_png = out / "policy.png"
    fig.savefig(policy_png, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return {"reward map": reward_png, "policy": policy_png}


_SAMPLER_NAMES = {
    "nuts": "PyMC's NUTS",
    "nutpie": "nutpie",
    "numpyro": "numpyro's NUTS",
    "blackjax": "blackjax's NUTS",
}


def _demo_command(args: argparse.Namespace) -> int:
    from pymc_birl.inference import pymc_compile_kwargs

    start = time.perf_counter()
    result = run_demo(
        args.output,
        n_rows=args.size,
        n_cols=args.size,
        draws=args.draws,
        tune=args.tune,
        chains=args.chains,
        random_seed=args.seed,
        method=args.sampler,
        progressbar=not args.no_progress,
    )
    total = time.perf_counter() - start
    demos, mdp = result["demonstrations"], result["mdp"]
    sampler = _SAMPLER_NAMES.get(result["method"], result["method"])
    if result["method"] == "nuts":
        mode = pymc_compile_kwargs().get("mode")
        sampler += f" compiled by {'numba' if mode == 'NUMBA' else mode or 'the C backend'}"
    print(f"\n{mdp}\n{demos}")
    print(
        f"\nPosterior of the state reward ({sampler}, {args.chains} chains x {args.draws} "
        f"draws after {args.tune} tuning steps):"
    )
    print(result["summary"].to_string())
    r_hat, ess = result["r_hat"], result["ess_bulk"]
    r_hat_text = "n/a (one chain)" if math.isnan(r_hat) else f"{r_hat:.4f}"
    print(f"\nmax r_hat = {r_hat_text}, min bulk ESS = {ess:.0f}")
    if math.isnan(r_hat) or r_hat >= RHAT_MAX or ess <= ESS_MIN:
        print(
            f"Not converged by the demo's standard (r_hat < {RHAT_MAX}, bulk ESS > "
            f"{ESS_MIN}): run more --chains or --draws."
        )
    else:
        print(f"Converged: r_hat < {RHAT_MAX} and bulk ESS > {ESS_MIN} for every reward.")
    print(
        "Greedy policy of the posterior-mean reward matches the expert's optimal policy in "
        f"{100 * result['match']:.0f}% of states."
    )
    for kind, path in result["paths"].items():
        print(f"Wrote {kind}: {path}")
    print(
        f"Sampling took {result['seconds']:.1f} s (compilation included); "
        f"the demo {total:.1f} s in all."
    )
    return 0


def _integer(least: int, why: str = "") -> Callable[[str], int]:
    """An argparse ``type``: an integer ``>= least``; the error names the option."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < least:
            raise argparse.ArgumentTypeError(f"must be an integer >= {least}{why}, got {text!r}")
        return value

    return parse


def _output_folder(text: str) -> Path:
    """An argparse ``type``: a folder that exists and is writable, or can be created."""
    out = Path(text)
    problem = _output_problem(out)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return out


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
    # Checked here, so that a bad value ends in one line naming the option (exit status 2)
    # before anything is sampled or created.
    demo.add_argument(
        "--output",
        type=_output_folder,
        default="demo_output",
        help="directory for the outputs, created if missing (default demo_output)",
    )
    demo.add_argument(
        "--size",
        type=_integer(_MIN_SIZE, " (the goal and the penalty need distinct cells)"),
        default=5,
        help="grid side length, at least 3 (default 5)",
    )
    demo.add_argument(
        "--draws", type=_integer(1), default=1000, help="draws per chain (default 1000)"
    )
    demo.add_argument("--tune", type=_integer(0), default=500, help="tuning steps (default 500)")
    demo.add_argument(
        "--chains", type=_integer(1), default=4, help="chains, run one after another (default 4)"
    )
    demo.add_argument("--seed", type=_integer(0), default=0, help="random seed (default 0)")
    demo.add_argument(
        "--sampler",
        choices=_SAMPLERS,
        default="nuts",
        help=(
            "the NUTS: nuts (default) is PyMC's, compiled by numba as a plain install has "
            "it; auto the fastest installed (see pymc_birl.inference.default_sampler)"
        ),
    )
    demo.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    demo.set_defaults(func=_demo_command)
    args = parser.parse_args(argv)
    # No logging.basicConfig: PyMC gives its logger a handler of its own, and one on the
    # root logger as well printed every sampling line twice. Warnings of pymc_birl, which
    # has no handler, reach the user through logging's last-resort handler.
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
