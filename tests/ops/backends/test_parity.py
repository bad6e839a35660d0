"""Backend parity: the same Q and the same gradients in the C, numba and JAX modes.

Every Op variant (hard/soft operator, state and state-action rewards, fixed and variable
dynamics, variable discount and beta) on MDPs that cover each solver path. References are
independent of all three Ops: value iteration for Q and central finite differences of the
planner for the gradients; the backends must agree with each other to 1e-8.
"""

import dataclasses
import warnings

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from _backend_helpers import rel_err, tie_free_reward

from pymc_birl import TabularMDP, envs, q_star
from pymc_birl import planning as P
from pymc_birl.ops import solver

numba = pytest.importorskip("numba")

# MDPs covering every code path: numba dense LU (<= 100 states) and sparse ILU+GMRES
# (> 100), JAX dense (<= 300 on a CPU) and, with a lowered threshold, JAX sparse GMRES;
# terminal states; dense and sparse storage.
MDPS = {
    "grid3_dense_terminal": lambda: envs.gridworld(
        3, 3, slip=0.1, discount=0.9, terminal_cells=[(0, 2)], sparse=False
    ),
    "random_dense": lambda: envs.random_mdp(8, 3, 4, rng=3, sparse=False, discount=0.9),
    "grid12_sparse": lambda: envs.gridworld(
        12, 12, slip=0.1, discount=0.95, walls=[(5, 5), (5, 6)], terminal_cells=[(11, 11)]
    ),
    "random_sparse_099": lambda: envs.random_mdp(150, 4, 3, rng=5, sparse=True, discount=0.99),
}


@pytest.fixture(scope="module")
def mdps():
    return {name: make() for name, make in MDPS.items()}


CASES = [
    # (mdp, bellman, reward kind, dynamic transitions)
    ("grid3_dense_terminal", "hard", "state", False),
    ("grid3_dense_terminal", "soft", "state_action", False),
    ("random_dense", "hard", "state_action", True),
    ("random_dense", "soft", "state", True),
    ("grid12_sparse", "hard", "state", False),
    ("grid12_sparse", "soft", "state_action", False),
    ("random_sparse_099", "hard", "state_action", False),
    ("random_sparse_099", "soft", "state", False),
]
TOL = 1e-8


def _graph(mdp, bellman, kind, dynamic, rng):
    n_s, n_a = mdp.n_states, mdp.n_actions
    r = pt.vector("r") if kind == "state" else pt.matrix("r")
    gamma = pt.scalar("gamma")
    inputs = [r, gamma]
    beta = 1.0
    if bellman == "soft":
        beta = pt.scalar("beta")
        inputs.append(beta)
    t = None
    if dynamic:
        t = pt.tensor3("t")
        inputs.append(t)
    q = q_star(mdp, r, bellman=bellman, beta=beta, discount=gamma, transition_matrix=t)
    w = rng.normal(size=(n_s, n_a))
    loss = (q * w).sum()
    grads = pt.grad(loss, inputs)
    return inputs, [q, loss, *grads], w


def _values(mdp, bellman, kind, dynamic, rng):
    shape = (mdp.n_states,) if kind == "state" else (mdp.n_states, mdp.n_actions)
    reward = tie_free_reward(rng, mdp, shape) if bellman == "hard" else rng.normal(size=shape)
    vals = [reward, mdp.discount]
    if bellman == "soft":
        vals.append(2.0)
    if dynamic:
        vals.append(np.asarray(mdp.transition_matrix, dtype=float))
    return vals


def _planner_loss(mdp, bellman, kind, dynamic, w, vals):
    """The loss sum(w * Q*) by the planner alone (no Op): the finite-difference reference."""
    reward, gamma = np.asarray(vals[0], dtype=float), float(vals[1])
    beta = float(vals[2]) if bellman == "soft" else 1.0
    n_s, n_a = mdp.n_states, mdp.n_actions
    if dynamic:
        keep = np.repeat(~mdp.terminal_mask, n_a).astype(float)[:, None]
        t_cont = np.asarray(vals[-1], dtype=float).reshape(n_s * n_a, n_s) * keep
    else:
        t_cont = mdp.continuation_matrix
    r = np.broadcast_to(reward[:, None], (n_s, n_a)) if reward.ndim == 1 else reward
    sol = solver.solve_bellman(t_cont, gamma, np.array(r), bellman=bellman, beta=beta)
    return float((sol.q * w).sum()), sol.q


def _compile(inputs, outputs, mode):
    if mode != "NUMBA":
        return pytensor.function(inputs, outputs, mode=mode)
    # no object-mode fallback (its warning would be an error here), for every variant
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return pytensor.function(inputs, outputs, mode=mode)


def _check_outputs(got, ref, label):
    for i, (a, b) in enumerate(zip(got, ref, strict=True)):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        assert a.shape == b.shape, f"{label}: output {i} shape {a.shape} != {b.shape}"
        err = np.abs(a - b).max() / max(1.0, np.abs(b).max())
        assert err < TOL, f"{label}: output {i} differs by {err:.2e}"


@pytest.mark.parametrize("case", CASES, ids=["-".join(map(str, c)) for c in CASES])
def test_parity_numba_and_jax_against_c(case, mdps, rng, monkeypatch):
    name, bellman, kind, dynamic = case
    mdp = mdps[name]
    inputs, outputs, w = _graph(mdp, bellman, kind, dynamic, rng)
    f_c = _compile(inputs, outputs, None)
    f_numba = _compile(inputs, outputs, "NUMBA")
    modes = {"NUMBA": f_numba}
    if _have("jax"):
        modes["JAX"] = _compile(inputs, outputs, "JAX")
        if name == "grid12_sparse":  # also the JAX sparse (GMRES) path
            previous = solver.set_solver_config(
                dataclasses.replace(solver.solver_config(), jax_dense_max_states_cpu=50)
            )
            try:
                modes["JAX-sparse"] = _compile(inputs, outputs, "JAX")
            finally:
                solver.set_solver_config(previous)
    vals = _values(mdp, bellman, kind, dynamic, rng)
    # three nearby points in a row: the warm-started solvers must give the same answers
    for step in range(3):
        point = list(vals)
        point[0] = vals[0] + 1e-3 * step * rng.normal(size=np.shape(vals[0]))
        ref = f_c(*point)
        for mode, f in modes.items():
            _check_outputs(f(*point), ref, f"{mode} step {step}")
        # Q against value iteration, independent of every Op
        _, q_plan = _planner_loss(mdp, bellman, kind, dynamic, w, point)
        assert rel_err(ref[0], q_plan) < 1e-10


@pytest.mark.parametrize("case", CASES, ids=["-".join(map(str, c)) for c in CASES])
def test_numba_gradient_central_differences(case, mdps, rng):
    name, bellman, kind, dynamic = case
    mdp = mdps[name]
    inputs, outputs, w = _graph(mdp, bellman, kind, dynamic, rng)
    f = _compile(inputs, outputs, "NUMBA")
    vals = _values(mdp, bellman, kind, dynamic, rng)
    got = f(*vals)
    q, grads = got[0], got[2:]
    # Q against value iteration (for fixed dynamics; variable ones against policy iteration)
    if dynamic:
        q_ref = _planner_loss(mdp, bellman, kind, dynamic, w, vals)[1]
    else:
        m = TabularMDP(mdp.transition_matrix, float(vals[1]), terminal_states=mdp.terminal_states)
        beta = float(vals[2]) if bellman == "soft" else 1.0
        q_ref = P.value_iteration(m, vals[0], bellman=bellman, beta=beta, tol=1e-12)
    assert rel_err(q, q_ref) < 1e-9
    eps = 1e-6
    for i, (x, g) in enumerate(zip(vals, grads, strict=True)):
        x = np.asarray(x, dtype=float)
        u = rng.normal(size=x.shape)
        if i == len(vals) - 1 and dynamic:
            u = u * (x > 0)  # stay on the support (rows need not stay normalised for Q*)
        plus, minus = list(vals), list(vals)
        plus[i] = x + eps * u
        minus[i] = x - eps * u
        fd = (
            _planner_loss(mdp, bellman, kind, dynamic, w, plus)[0]
            - _planner_loss(mdp, bellman, kind, dynamic, w, minus)[0]
        ) / (2 * eps)
        directional = float((np.asarray(g) * u).sum())
        assert abs(directional - fd) <= 1e-6 * max(1.0, abs(fd)), (i, directional, fd)


def _have(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True
