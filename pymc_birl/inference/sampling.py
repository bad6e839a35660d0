"""Sampler choice and :func:`sample`: ``pm.sample`` with the fastest NUTS for a BIRL model.

Choosing a sampler
------------------
Every sampler runs :func:`pymc_birl.build_birl_model` models unchanged::

    pm.sample(nuts_sampler="nutpie")     # numba backend, chains as threads
    pm.sample(nuts_sampler="numpyro")    # JAX backend (CPU or GPU)
    pm.sample(nuts_sampler="blackjax")   # JAX backend
    pm.sample(compile_kwargs={"mode": "NUMBA"})  # PyMC's NUTS on the native numba Op
    pm.sample()                          # PyMC's NUTS, C backend, chains as processes

or :func:`sample`, which picks the fastest available one (:func:`default_sampler`) and
compiles PyMC's own NUTS with numba (:func:`pymc_compile_kwargs`).

Trade-offs (2-core CPU; ``benchmarks/bench_backends.py`` measures them):

- **nutpie** (numba): the least overhead per gradient. The solver keeps warm starts and
  sparse factorisations per chain thread, so a leapfrog step usually costs one or two exact
  policy evaluations done natively. Compiling a model takes seconds the first time and much
  less afterwards (kernels are cached on disk). Its low-rank mass-matrix adaptation
  (``low_rank_modified_mass_matrix=True``) helps the strongly correlated reward posteriors
  of small MDPs (up to :data:`LOW_RANK_MAX_DIM` reward dimensions); :func:`sample` turns it
  on there. The default below :data:`PYMC_NUTS_MIN_STATES` states.
- **PyMC NUTS**: with ``compile_kwargs={"mode": "NUMBA"}`` it runs the native Op too
  (measured on a 5x5 gridworld: 8.5 times the ESS per second of the C backend, for about
  12 s more compilation; :func:`sample` and ``BIRL.fit`` ask for it whenever numba is
  installed, which pytensor requires). On the default C backend the solver runs in
  Python/scipy, several times slower per gradient. The default from
  :data:`PYMC_NUTS_MIN_STATES` states on, where it gave 1.3-1.4 times nutpie's ESS per
  second (chains as processes; fewer gradients per draw than nutpie's adaptation took).
- **numpyro / blackjax** (JAX): the route to GPUs and to many vectorised chains
  (``chain_method="vectorized"``). Pure JAX has no warm start across calls (every
  gradient solves from scratch) and no sparse direct solver: up to a few hundred states
  (a few thousand on a GPU) it uses dense LU; above, GMRES on sparse mat-vecs. On one CPU
  it is slower than nutpie; its compile time is larger too.
- **Metropolis** (``pm.sample(step=pm.Metropolis())``): no gradients, so it runs anywhere,
  but its ESS per second is far lower on more than a handful of reward dimensions.
"""

from __future__ import annotations

import logging
import sys
from importlib.util import find_spec
from typing import Any

from pymc_birl.ops.backends import clear_cache

__all__ = [
    "available_samplers",
    "default_sampler",
    "sample",
    "default_chain_method",
    "pymc_compile_kwargs",
    "LOW_RANK_MAX_DIM",
    "PYMC_NUTS_MIN_STATES",
]

_log = logging.getLogger("pymc_birl")


def available_samplers() -> list[str]:
    """NUTS samplers usable here, fastest first (``"pymc"`` is always available)."""
    out = []
    if find_spec("nutpie") is not None and find_spec("numba") is not None:
        out.append("nutpie")
    if find_spec("jax") is not None:
        if find_spec("numpyro") is not None:
            out.append("numpyro")
        if find_spec("blackjax") is not None:
            out.append("blackjax")
    out.append("pymc")
    return out


def _jax_on_gpu() -> bool:
    if "jax" not in sys.modules:  # do not import jax (and initialise devices) just to ask
        return False
    import jax

    try:
        return jax.default_backend() in ("gpu", "cuda", "rocm")
    except RuntimeError:
        return False


# From this many states on, default_sampler() prefers PyMC's NUTS compiled by numba (chains
# as processes) to nutpie. Measured on 2 cores (benchmarks/bench_backends.py posterior, soft
# gridworlds, 2 chains of 500 + 1000 draws): 100 states, nutpie with its low-rank mass
# matrix 31.1 ESS/s (before nutpie's threads ran in parallel) against PyMC's 20.5 (medians
# of 3); 225 states, PyMC's 14.7 against nutpie's 10.3 (low-rank) and 8.4 (diagonal); 400
# states, PyMC's 7.8 (median of 3) against nutpie's 6.2 (diagonal) and 2.9 (low-rank).
# nutpie took more gradients per draw.
PYMC_NUTS_MIN_STATES = 200


def default_sampler(n_states: int | None = None) -> str:
    """The sampler :func:`sample` uses for an MDP of ``n_states`` states.

    nutpie if installed (else numpyro, else PyMC's NUTS); from
    :data:`PYMC_NUTS_MIN_STATES` states on, PyMC's NUTS when numba is installed (it then
    runs the native Op, and was faster per effective sample there); with JAX already running
    on a GPU and a large MDP (``n_states >= 2000``), numpyro (vectorised chains on the GPU).

    Examples
    --------
    >>> from pymc_birl.ops.backends import available_samplers, default_sampler
    >>> default_sampler(25) == available_samplers()[0]
    True
    """
    avail = available_samplers()
    if n_states is not None and n_states >= 2000 and "numpyro" in avail and _jax_on_gpu():
        return "numpyro"
    if n_states is not None and n_states >= PYMC_NUTS_MIN_STATES and find_spec("numba"):
        return "pymc"
    return avail[0]


# Up to this many free dimensions sample() asks nutpie for its low-rank mass matrix (on 225
# dimensions it gave 10.3 ESS/s against the diagonal one's 8.4, on 400 2.9 against 6.2).
LOW_RANK_MAX_DIM = 300


def sample(model=None, *, nuts_sampler: str | None = None, **kwargs: Any):
    """``pm.sample`` with the fastest available NUTS implementation for a BIRL model.

    Parameters
    ----------
    model : pymc.Model, optional
        Defaults to the model on the context stack.
    nuts_sampler : {"nutpie", "numpyro", "blackjax", "pymc"}, optional
        Defaults to :func:`default_sampler`.
    **kwargs
        Passed to :func:`pymc.sample`. For nutpie, ``nuts_sampler_kwargs`` gets
        ``low_rank_modified_mass_matrix=True`` on models of at most
        :data:`LOW_RANK_MAX_DIM` dimensions unless given; for numpyro and blackjax,
        ``chain_method`` from :func:`default_chain_method` unless given; for PyMC's NUTS,
        ``compile_kwargs`` from :func:`pymc_compile_kwargs`.

    Returns
    -------
    arviz.InferenceData
    """
    import numpy as np
    import pymc as pm

    model = pm.modelcontext(model)
    n_dim = sum(int(np.size(v)) for v in model.initial_point().values())
    n_states = _n_states_of(model)
    sampler = nuts_sampler or default_sampler(n_states)
    sampler_kwargs = dict(kwargs.pop("nuts_sampler_kwargs", None) or {})
    if sampler == "nutpie" and n_dim <= LOW_RANK_MAX_DIM:
        sampler_kwargs.setdefault("low_rank_modified_mass_matrix", True)
    if sampler == "pymc":
        kwargs["compile_kwargs"] = pymc_compile_kwargs(kwargs.get("compile_kwargs"))
    chain_method = default_chain_method(sampler, kwargs.get("chains"))
    if chain_method is not None:
        sampler_kwargs.setdefault("chain_method", chain_method)
    if sampler_kwargs:
        kwargs["nuts_sampler_kwargs"] = sampler_kwargs
    _log.info("pymc_birl.inference.sample: nuts_sampler=%r", sampler)
    # Fresh solver state, so that a seed gives the same draws: a warm start changes a
    # solution in its last bits, which a NUTS trajectory amplifies, and nutpie's new threads
    # can reuse an earlier thread's id and with it that thread's warm starts.
    clear_cache()
    with model:
        return pm.sample(nuts_sampler=sampler, **kwargs)


def pymc_compile_kwargs(compile_kwargs: dict | None = None) -> dict:
    """``compile_kwargs`` for PyMC's own samplers (NUTS, Metropolis): ``mode="NUMBA"``.

    On the numba backend the Op's solver runs natively, with warm starts; on the C backend
    it runs in Python (measured on a 5x5 gridworld: 8.5 times the ESS per second for PyMC's
    NUTS, 9 times faster Metropolis draws; the graph then takes some 10 s more to compile).
    A ``mode`` already given is kept; without numba, the given kwargs come back unchanged.

    Examples
    --------
    >>> from pymc_birl.ops.backends import pymc_compile_kwargs
    >>> pymc_compile_kwargs()
    {'mode': 'NUMBA'}
    >>> pymc_compile_kwargs({"mode": "FAST_RUN"})
    {'mode': 'FAST_RUN'}
    """
    out = dict(compile_kwargs or {})
    if find_spec("numba") is not None:
        out.setdefault("mode", "NUMBA")
    return out


def default_chain_method(sampler: str, chains: int | None = None) -> str | None:
    """The ``chain_method`` a JAX sampler should get, or ``None`` to keep its default.

    ``"vectorized"`` for numpyro on a GPU (one device runs every chain), and for numpyro or
    blackjax whenever there are fewer JAX devices than chains: their default, ``"parallel"``,
    maps chains onto devices with ``jax.pmap``; blackjax then fails and numpyro falls back
    to running the chains one after another. PyMC provides enough (virtual) CPU devices
    only when ``pymc.sampling.jax`` is imported before JAX starts, which is often not the
    case once a JAX function has been compiled.
    """
    if sampler not in ("numpyro", "blackjax") or find_spec("jax") is None:
        return None
    if sampler == "numpyro" and _jax_on_gpu():
        return "vectorized"
    import jax
    import pymc.sampling.jax  # noqa: F401  (asks for CPU devices if JAX has not started)

    n_chains = 2 if chains is None else int(chains)
    return "vectorized" if jax.local_device_count() < n_chains else None


def _n_states_of(model) -> int | None:
    if "state" in model.coords and model.coords["state"] is not None:
        return len(model.coords["state"])
    return None
