"""The numba solver's warm calls: exact answers, and the stale-factor rule keeps GMRES short."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import envs, q_star
from pymc_birl import planning as P


def test_warm_hard_calls_renew_a_stale_factor(rng):
    """A NUTS-like random walk of state rewards flips a few dozen actions per step. The old
    policy's ILU factor would then cost many more GMRES iterations than a new one (measured:
    3 -> 11 iterations for 70 flipped rows at 10^4 states), so the solver renews it; each
    answer is still the exact Q*."""
    pytest.importorskip("numba")
    from pymc_birl.backends import numba_backend

    mdp = envs.gridworld(100, 100, slip=0.1, discount=0.95)  # 10^4 states: ILU + GMRES
    assert mdp.n_states > numba_backend.DENSE_MAX_STATES
    r = pt.vector("r")
    q = q_star(r, mdp)
    w = rng.normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([r], [q, pt.grad((q * w).sum(), r)], mode="NUMBA")
    x = rng.normal(scale=0.3, size=mdp.n_states)
    numba_backend.clear_cache()
    f(x)
    for _ in range(3):  # into the warm regime
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
    (before,) = numba_backend.solver_stats().values()
    n_calls, flips = 12, []
    last = np.argmax(got_q, axis=1)
    for _ in range(n_calls):
        x = x + rng.normal(scale=1e-3, size=x.size)
        got_q, _ = f(x)
        assert P.bellman_residual(mdp, x, got_q) < 1e-9
        policy = np.argmax(got_q, axis=1)
        flips.append(int((policy != last).sum()))
        last = policy
    (after,) = numba_backend.solver_stats().values()
    assert np.median(flips) >= 10  # the walk does flip actions: the rule is exercised
    per_solve = (after["krylov_iterations"] - before["krylov_iterations"]) / (
        after["solves"] - before["solves"]
    )
    # measured: 3.6 per solve; 5.3 with the old rule (renew only past 500 changed rows)
    assert per_solve < 4.5
