"""Backends benchmark: Op cost against the physical limit, posterior quality per second, scaling.

Usage::

    python benchmarks/bench_backends.py op        [--sides 5 10 20 40 100 316]
                                                  [--discounts 0.95 0.99]
                                                  [--backends c numba jax] [--runs 3]
    python benchmarks/bench_backends.py posterior [--sides 5 10 20]
                                                  [--samplers pymc pymc_numba nutpie
                                                   nutpie_lowrank numpyro blackjax
                                                   metropolis valuewalk policywalk]
                                                  [--bellman soft] [--runs 3] [--first-run 0]
    python benchmarks/bench_backends.py all       (both, then the scaling fits)

Writes ``benchmarks/results/backends.json`` (``--json``) with every number printed; running
``op`` or ``posterior`` alone keeps the other part of an earlier file.

1. Op cost: one logp + gradient evaluation of a BIRL model (square gridworld, sparse
   transitions, 50 Boltzmann(beta=5) demonstrations, state rewards) per backend, warm (the
   point moves by 1e-3 per coordinate between calls, as NUTS leapfrog steps do) and cold
   (every warm-start cache cleared before the call; pure JAX is always cold). Beside it:
   one Bellman sweep at memory bandwidth (the bytes a CSR sweep must read, over the
   bandwidth measured by a large array reduction), a measured native sweep, and how many
   sweeps' worth the evaluation costs.
2. Posterior quality per second: minimum bulk ESS over the reward dimensions per second of
   sampling and per second including compilation, max r_hat and divergences, for PyMC's
   NUTS (on the C backend, ``pymc``, and compiled by numba, ``pymc_numba``), nutpie
   (diagonal and low-rank mass matrix), numpyro (vectorised chains), blackjax and
   Metropolis (PyMC's, which updates one coordinate at a time, on the numba Op; four times
   the NUTS draws).
3. Against the field's baseline: PolicyWalk (``pymc_birl.PolicyWalk``, the grid-walk MH of
   Ramachandran & Amir 2007 with warm-started policy iteration, on the numba Op) on the
   same problems in the same run, and ``x_policywalk``, the ratio of each sampler's ESS/s
   to PolicyWalk's (median over runs of the per-run ratio). ValueWalk (PyMC NUTS on the
   value parametrisation) is a row too.
4. Scaling: least-squares exponents of time per gradient and of ESS/s against the number
   of states.

Timing rules: OPENBLAS_NUM_THREADS=1 (set by _common); the median over ``--runs`` runs is
reported, and ratios between backends come from the same run. JAX samplers run 5 draws
twice before the full run: the first's wall time is ``compile_s``, the second's (tracing,
any recompilation, post-processing: what every run costs besides sampling) is subtracted
from the full run's wall time to give the sampling time; ``total_s`` is the first and the
full run's wall time. The machine may be shared: the load average at the start and the end
is recorded.
"""

from __future__ import annotations

import argparse
import functools
import gc
import json
import os
import statistics
import sys
import time
from pathlib import Path

import _common
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pymc_birl.ops.backends  # noqa: E402,F401  (registers the numba/JAX implementations)
from pymc_birl import build_birl_model, envs, simulate_demonstrations  # noqa: E402

# ---------------------------------------------------------------------- problems


@functools.lru_cache(maxsize=4)
def problem(side: int, discount: float, *, seed: int = 0, sparse: bool = True):
    """A square gridworld and 50 Boltzmann(beta=5) demonstration trajectories (cached).

    The expert acts on the hard Q* up to 10^4 states. Above, it acts on the soft Q (Newton,
    about 10 s at 10^5 states), because policy iteration from scratch for the hard Q* takes
    more than 20 minutes there; the demonstrations only set which rows the likelihood reads.
    """
    mdp = envs.gridworld(side, side, slip=0.1, discount=discount, sparse=sparse)
    true = np.zeros(mdp.n_states)
    true[-1] = 1.0
    true[mdp.state_labels.index((side // 2, side // 2))] = -1.0
    expert = "soft" if mdp.n_states > 20_000 else "hard"
    demos = simulate_demonstrations(
        mdp, true, beta=5.0, n_trajectories=50, horizon=10, rng=seed, bellman=expert
    )
    return mdp, demos


def memory_bandwidth(n_bytes: int = 256 * 2**20) -> float:
    """Bytes per second of a streaming reduction over a large array (best of 5)."""
    a = np.ones(n_bytes // 8)
    a.sum()
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        a.sum()
        best = min(best, time.perf_counter() - start)
    return n_bytes / best


def sweep_bytes(mdp) -> int:
    """Bytes one CSR Bellman sweep reads and writes: values and column indices of T
    (8 bytes each), row pointers, V and Q."""
    t = mdp.continuation_matrix
    nnz = t.nnz if hasattr(t, "nnz") else np.count_nonzero(t)
    n_sa = mdp.n_states * mdp.n_actions
    return int(nnz * 16 + (n_sa + 1) * 8 + mdp.n_states * 8 + n_sa * 8)


def native_sweep_time(mdp, repeat: int = 20) -> float:
    """Seconds of one native (numba) CSR sweep ``T @ v``, best of ``repeat``."""
    import scipy.sparse as sp

    from pymc_birl.ops.backends.numba import kernels as K

    t = sp.csr_matrix(mdp.continuation_matrix)
    indptr = t.indptr.astype(np.int64)
    indices = t.indices.astype(np.int64)
    data = t.data.astype(np.float64)
    v = np.random.default_rng(0).normal(size=mdp.n_states)
    out = np.empty(t.shape[0])
    K.csr_matvec(indptr, indices, data, v, out)
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        K.csr_matvec(indptr, indices, data, v, out)
        best = min(best, time.perf_counter() - start)
    return best


# ---------------------------------------------------------------------- 1. Op cost
def _evaluator(model, backend: str):
    """(function x -> (logp, grad) with results materialised, cache-clearing function)."""
    if backend in ("c", "numba"):
        # the compiled logp + gradient of one raveled vector, called the way samplers call it
        # (nutpie calls the numba function directly; PyMC adds its own Python overhead)
        import pytensor
        from pymc.pytensorf import join_nonshared_inputs

        logp = model.logp()
        grad = pytensor.grad(logp, model.value_vars)
        (logp_j, *grad_j), x_in = join_nonshared_inputs(
            model.initial_point(), [logp, *grad], model.value_vars
        )
        fn = pytensor.function(
            [x_in],
            [logp_j, grad_j[0] if len(grad_j) == 1 else pytensor.tensor.concatenate(grad_j)],
            mode="NUMBA" if backend == "numba" else None,
            trust_input=True,
        )

        def clear():
            pymc_birl.ops.backends.clear_cache()

        return (lambda x: fn(x)), clear
    if backend == "jax":
        import jax
        from pymc.sampling.jax import get_jaxified_logp

        logp = get_jaxified_logp(model)
        vg = jax.jit(jax.value_and_grad(lambda x: logp([x])))

        def run(x):
            val, grad = vg(x)
            return float(val), np.asarray(grad)

        return run, lambda: None
    raise ValueError(f"unknown backend {backend!r}")


def bench_op_one(side: int, discount: float, backend: str, *, seed: int = 0) -> dict:
    mdp, demos = problem(side, discount, seed=seed)
    model = build_birl_model(mdp, demos, beta=5.0)
    n = mdp.n_states
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.3, size=n)
    start = time.perf_counter()
    fn, clear = _evaluator(model, backend)
    fn(x)
    compile_s = time.perf_counter() - start
    steps = rng.normal(scale=1e-3, size=(64, n))
    number = 20 if n <= 1600 else (8 if n <= 10_000 else 3)
    repeat = 3
    if backend == "c" and n > 10_000:
        # the C backend's cold solve at 10^5 states takes about a minute: one repeat
        number, repeat = 1, 1
    if backend == "jax" and n > 1600:
        number = 2
    # warm: a short random walk first, so that the warm-start state is in its steady regime
    state = {"x": x.copy(), "i": 0}

    def warm():
        state["x"] = state["x"] + steps[state["i"] % 64]
        state["i"] += 1
        fn(state["x"])

    for _ in range(3):
        warm()
    t_warm = _common.median_time(warm, repeat=repeat, number=number)
    if backend == "jax":
        t_cold = t_warm
    else:

        def cold():
            clear()
            fn(x + steps[0])

        t_cold = _common.median_time(cold, repeat=repeat, number=max(1, number // 4))
    return {"compile_s": compile_s, "warm_ms": 1e3 * t_warm, "cold_ms": 1e3 * t_cold}


def bench_op(args) -> list[dict]:
    bandwidth = memory_bandwidth()
    print(f"memory bandwidth (streaming sum): {bandwidth / 1e9:.1f} GB/s")
    rows = []
    for discount in args.discounts:
        for side in args.sides:
            mdp, _ = problem(side, discount)
            n = mdp.n_states
            nbytes = sweep_bytes(mdp)
            sweep_bw = nbytes / bandwidth
            sweep_native = native_sweep_time(mdp)
            per_run = []
            for run in range(args.runs):
                res = {}
                for backend in args.backends:
                    if backend == "jax" and n > args.jax_max_states:
                        continue
                    gc.collect()
                    res[backend] = bench_op_one(side, discount, backend, seed=run)
                per_run.append(res)
            for backend in args.backends:
                vals = [r[backend] for r in per_run if backend in r]
                if not vals:
                    rows.append(
                        {
                            "states": n,
                            "discount": discount,
                            "backend": backend,
                            "skipped": f"JAX skipped above {args.jax_max_states} states "
                            "(sparse GMRES without warm starts: seconds per call on a CPU)",
                        }
                    )
                    continue
                warm = statistics.median(v["warm_ms"] for v in vals)
                row = {
                    "states": n,
                    "discount": discount,
                    "backend": backend,
                    "warm_ms": warm,
                    "cold_ms": statistics.median(v["cold_ms"] for v in vals),
                    "compile_s": statistics.median(v["compile_s"] for v in vals),
                    "sweep_bw_ms": 1e3 * sweep_bw,
                    "sweep_native_ms": 1e3 * sweep_native,
                    "sweeps_equiv": warm / (1e3 * sweep_bw),
                    "sweep_bytes": nbytes,
                }
                if backend != "c" and all("c" in r for r in per_run):
                    row["speedup_vs_c"] = statistics.median(
                        r["c"]["warm_ms"] / r[backend]["warm_ms"] for r in per_run
                    )
                rows.append(row)
                print(_common._fmt(row["states"]), backend, f"warm {warm:.3f} ms", flush=True)
    cols = [
        "states",
        "discount",
        "backend",
        "warm_ms",
        "cold_ms",
        "compile_s",
        "sweep_bw_ms",
        "sweep_native_ms",
        "sweeps_equiv",
        "speedup_vs_c",
    ]
    _common.print_table([r for r in rows if "skipped" not in r], cols)
    for r in rows:
        if "skipped" in r:
            print(f"{r['states']} states, {r['backend']}: {r['skipped']}")
    return rows


# ---------------------------------------------------------------------- 2. posterior quality
def _summaries(idata) -> dict:
    import arviz as az

    ess = float(az.ess(idata, var_names=["reward"], method="bulk")["reward"].min())
    rhat = float(az.rhat(idata, var_names=["reward"])["reward"].max())
    div = int(idata.sample_stats["diverging"].sum()) if "diverging" in idata.sample_stats else 0
    return {"ess_min": ess, "rhat_max": rhat, "divergences": div}


def _sample(model, sampler: str, draws: int, tune: int, chains: int, seed: int):
    """Run one sampler; returns (idata, total wall s, sampling s, compile s)."""
    import pymc as pm

    common = {"draws": draws, "tune": tune, "chains": chains, "random_seed": seed}
    common["progressbar"] = False
    if sampler in ("pymc", "pymc_numba"):
        # pymc: PyMC's NUTS on the default (C) backend, where the Op's solve runs in Python;
        # pymc_numba: the same NUTS with the model compiled by numba (the native Op; the
        # default backend from pytensor 3 on)
        extra = {"compile_kwargs": {"mode": "NUMBA"}} if sampler == "pymc_numba" else {}
        start = time.perf_counter()
        with model:
            idata = pm.sample(
                cores=min(chains, os.cpu_count() or 1),
                **common,
                **extra,
                compute_convergence_checks=False,
            )
        total = time.perf_counter() - start
        sampling = float(idata.posterior.attrs.get("sampling_time", total))
        return idata, total, sampling, total - sampling
    if sampler == "metropolis":
        # PyMC's Metropolis updates a vector one coordinate at a time (two logp evaluations
        # per coordinate and draw); on the native numba Op, since a Python-level solve per
        # evaluation made each draw 9x slower (25 states: 166 ms against 18 ms per draw)
        import importlib.util

        mode = "NUMBA" if importlib.util.find_spec("numba") else None
        start = time.perf_counter()
        with model:
            idata = pm.sample(
                step=pm.Metropolis(compile_kwargs={"mode": mode} if mode else None),
                cores=min(chains, os.cpu_count() or 1),
                **common,
                compute_convergence_checks=False,
            )
        total = time.perf_counter() - start
        sampling = float(idata.posterior.attrs.get("sampling_time", total))
        return idata, total, sampling, total - sampling
    if sampler in ("policywalk", "valuewalk"):
        # PolicyWalk (Ramachandran & Amir 2007; pymc_birl.PolicyWalk, warm-started policy
        # iteration, MH on the posterior ratio with the model's own prior) on the box
        # [-3, 3]^n of grid step 0.25; ValueWalk: PyMC NUTS on the value parametrisation
        # with a dense mass matrix (see docs/samplers.md). Both on the native numba Op, as
        # BIRL.fit runs them: the baseline gets the same fast solver (PolicyWalk measured
        # 2.4-5x faster per step than with the C backend's Python-level solve)
        from pymc_birl import PolicyWalk
        from pymc_birl.inference.sampling import pymc_compile_kwargs

        compile_kwargs = pymc_compile_kwargs()
        start = time.perf_counter()
        with model:
            if sampler == "policywalk":
                step = PolicyWalk(
                    [model["reward"]], delta=0.25, r_max=3.0, compile_kwargs=compile_kwargs
                )
                extra = {"step": step}
            else:
                extra = {"init": "jitter+adapt_full", "compile_kwargs": compile_kwargs}
            idata = pm.sample(
                cores=min(chains, os.cpu_count() or 1),
                **common,
                **extra,
                compute_convergence_checks=False,
            )
        total = time.perf_counter() - start
        sampling = float(idata.posterior.attrs.get("sampling_time", total))
        return idata, total, sampling, total - sampling
    if sampler in ("nutpie", "nutpie_lowrank"):
        import nutpie

        start = time.perf_counter()
        compiled = nutpie.compile_pymc_model(model)
        compile_s = time.perf_counter() - start
        start = time.perf_counter()
        idata = nutpie.sample(
            compiled,
            draws=draws,
            tune=tune,
            chains=chains,
            seed=seed,
            cores=min(chains, os.cpu_count() or 1),
            progress_bar=False,
            low_rank_modified_mass_matrix=sampler == "nutpie_lowrank",
        )
        sampling = time.perf_counter() - start
        return idata, compile_s + sampling, sampling, compile_s
    if sampler in ("numpyro", "blackjax"):
        # the chain method pymc_birl.inference.sample gives (chains as pmap over CPU devices
        # where there are enough, vectorised otherwise): on two cores numpyro's vectorised
        # chains took 4.6x its parallel ones (10x10, seed 0: 286 against 62 s of sampling)
        from pymc_birl.inference.sampling import default_chain_method

        method = default_chain_method(sampler, chains)
        kwargs = {"chain_method": method} if method else {}
        print(f"{sampler}: chain_method {method or 'parallel'}", flush=True)

        def run(d, t):
            start = time.perf_counter()
            with model:
                out = pm.sample(
                    nuts_sampler=sampler,
                    nuts_sampler_kwargs=kwargs,
                    **{**common, "draws": d, "tune": t},
                )
            np.asarray(out.posterior["reward"].values)  # materialised
            return out, time.perf_counter() - start

        # A first 5-draw run pays JAX's one-time start and compiles the model (`compile_s`);
        # a second one measures what every run costs besides sampling (tracing, whatever
        # is compiled again, post-processing); sampling is the full run's wall time minus
        # that. PyMC's own `sampling_time` is no measure: blackjax returns before JAX has
        # computed the draws (asynchronous dispatch), and a single short run also holds the
        # one-time start, so full minus short went negative.
        _, compile_s = run(5, 5)
        _, overhead = run(5, 5)
        idata, wall = run(draws, tune)
        return idata, compile_s + wall, max(wall - overhead, 1e-3), compile_s
    raise ValueError(f"unknown sampler {sampler!r}")


def bench_posterior(args) -> list[dict]:
    """Every sampler on the same problems; runs are interleaved (run -> sampler), so that the
    ratios against PolicyWalk come from the same run of the same problem."""
    rows = []
    limits = dict(item.split("=") for item in args.sampler_max_states)
    for side in args.sides:
        samplers = []
        for sampler in args.samplers:
            if side * side > int(limits.get(sampler, 10**9)):
                reason = f"skipped above {limits[sampler]} states (--sampler-max-states)"
                print(f"{side}x{side} {sampler}: {reason}")
                rows.append({"states": side * side, "sampler": sampler, "skipped": reason})
            else:
                samplers.append(sampler)
        per_run: dict[str, list[dict]] = {s: [] for s in samplers}
        for run in range(args.first_run, args.first_run + args.runs):
            mdp, demos = problem(side, 0.9, seed=run)
            for sampler in list(samplers):
                parametrization = "value" if sampler == "valuewalk" else "reward"
                model = build_birl_model(
                    mdp, demos, beta=5.0, bellman=args.bellman, parametrization=parametrization
                )
                draws, tune = args.draws, args.tune
                if sampler == "metropolis":
                    draws, tune = 4 * draws, 4 * tune
                if sampler == "policywalk":
                    draws, tune = args.walk_steps, args.walk_steps // 10
                try:
                    idata, total, sampling, compile_s = _sample(
                        model, sampler, draws, tune, args.chains, seed=run
                    )
                except ImportError as err:
                    print(f"{sampler}: skipped ({err})")
                    samplers.remove(sampler)
                    continue
                s = _summaries(idata)
                per_run[sampler].append(
                    {
                        **s,
                        "draws": draws,
                        "total_s": total,
                        "sampling_s": sampling,
                        "compile_s": compile_s,
                        "ess_per_s": s["ess_min"] / sampling,
                        "ess_per_s_total": s["ess_min"] / total,
                    }
                )
                print(f"{side}x{side} {sampler} run {run}: {per_run[sampler][-1]}", flush=True)
        baseline = per_run.get("policywalk", [])
        for sampler in samplers:
            runs = per_run[sampler]
            if not runs:
                continue
            row = {
                "states": side * side,
                "sampler": sampler,
                "bellman": args.bellman,
                "chains": args.chains,
                "runs": len(runs),
            }
            for key in runs[0]:
                row[key] = statistics.median(r[key] for r in runs)
            if baseline and sampler != "policywalk":
                row["x_policywalk"] = statistics.median(
                    r["ess_per_s"] / b["ess_per_s"] for r, b in zip(runs, baseline, strict=False)
                )
            rows.append(row)
    cols = [
        "states",
        "sampler",
        "draws",
        "ess_min",
        "ess_per_s",
        "ess_per_s_total",
        "x_policywalk",
        "sampling_s",
        "compile_s",
        "rhat_max",
        "divergences",
    ]
    _common.print_table([r for r in rows if "skipped" not in r], cols)
    return rows


# ---------------------------------------------------------------------- 4. scaling
def fit_exponent(xs, ys) -> float | None:
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    ok = (xs > 0) & (ys > 0) & np.isfinite(ys)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(xs[ok]), np.log(ys[ok]), 1)[0])


def scaling(op_rows, post_rows) -> list[dict]:
    out = []
    keys = {(r["backend"], r["discount"]) for r in op_rows if "warm_ms" in r}
    for backend, discount in sorted(keys):
        pts = [
            r
            for r in op_rows
            if r.get("backend") == backend and r["discount"] == discount and "warm_ms" in r
        ]
        pts.sort(key=lambda r: r["states"])
        big = [r for r in pts if r["states"] >= 400] or pts
        out.append(
            {
                "what": "time per gradient (warm)",
                "who": backend,
                "discount": discount,
                "exponent_all": fit_exponent(
                    [r["states"] for r in pts], [r["warm_ms"] for r in pts]
                ),
                "exponent_400_plus": fit_exponent(
                    [r["states"] for r in big], [r["warm_ms"] for r in big]
                ),
                "sizes": [r["states"] for r in pts],
            }
        )
    post_rows = [r for r in post_rows if "skipped" not in r]
    for sampler in sorted({r["sampler"] for r in post_rows}):
        pts = sorted((r for r in post_rows if r["sampler"] == sampler), key=lambda r: r["states"])
        out.append(
            {
                "what": "ESS/s (sampling)",
                "who": sampler,
                "discount": 0.9,
                "exponent_all": fit_exponent(
                    [r["states"] for r in pts], [r["ess_per_s"] for r in pts]
                ),
                "exponent_400_plus": None,
                "sizes": [r["states"] for r in pts],
            }
        )
    _common.print_table(out, ["what", "who", "discount", "exponent_all", "exponent_400_plus"])
    return out


# ---------------------------------------------------------------------- main
def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("what", choices=["op", "posterior", "all"], nargs="?", default="all")
    parser.add_argument(
        "--sides",
        type=int,
        nargs="+",
        default=None,
        help="gridworld sides (op: 5 10 20 40 100 316; posterior: 5 10 20)",
    )
    parser.add_argument("--discounts", type=float, nargs="+", default=[0.95, 0.99])
    parser.add_argument("--backends", nargs="+", default=["c", "numba", "jax"])
    parser.add_argument(
        "--jax-max-states", type=int, default=1600, help="skip JAX above this many states"
    )
    parser.add_argument(
        "--samplers",
        nargs="+",
        default=[
            "pymc",
            "pymc_numba",
            "nutpie",
            "nutpie_lowrank",
            "numpyro",
            "blackjax",
            "metropolis",
            "valuewalk",
            "policywalk",
        ],
    )
    parser.add_argument(
        "--sampler-max-states",
        nargs="*",
        default=["numpyro=100", "blackjax=100", "metropolis=100", "policywalk=100"],
        help="SAMPLER=N: skip a sampler above N states (JAX has no warm starts: on a CPU "
        "its 20x20 posterior takes hours; Metropolis needs far more draws)",
    )
    parser.add_argument("--bellman", default="soft", choices=["hard", "soft"])
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--tune", type=int, default=1000)
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument(
        "--first-run",
        type=int,
        default=0,
        help="seed of the first run (demonstrations and sampler); runs are first-run, "
        "first-run + 1, ... so that runs made apart can be pooled",
    )
    parser.add_argument(
        "--walk-steps", type=int, default=20000, help="PolicyWalk steps per chain (tune: 10%%)"
    )
    parser.add_argument("--json", default="benchmarks/results/backends.json")
    args = parser.parse_args()
    load_start = os.getloadavg()
    payload: dict = {"benchmark": "backends", "load_average_start": load_start, "args": vars(args)}
    op_rows: list[dict] = []
    post_rows: list[dict] = []
    if args.what in ("op", "all"):
        op_args = argparse.Namespace(**vars(args))
        op_args.sides = args.sides or [5, 10, 20, 40, 100, 316]
        op_rows = bench_op(op_args)
        payload["op"] = op_rows
    if args.what in ("posterior", "all"):
        post_args = argparse.Namespace(**vars(args))
        post_args.sides = args.sides or [5, 10, 20]
        post_rows = bench_posterior(post_args)
        payload["posterior"] = post_rows
    # keep the other part of an earlier run, so that `op` and `posterior` can run apart
    previous = {}
    if Path(args.json).exists():
        try:
            previous = json.loads(Path(args.json).read_text())
        except ValueError:
            previous = {}
    for part, rows in (("op", op_rows), ("posterior", post_rows)):
        if not rows and part in previous:
            payload[part] = previous[part]
            payload[f"{part}_from_earlier_run"] = {
                "load_average_start": previous.get("load_average_start"),
                "args": previous.get("args"),
            }
    payload["scaling"] = scaling(payload.get("op", []), payload.get("posterior", []))
    payload["load_average_end"] = os.getloadavg()
    print(f"load average: start {load_start}, end {payload['load_average_end']}")
    print("wrote", _common.write_json(args.json, payload))


if __name__ == "__main__":
    main()
