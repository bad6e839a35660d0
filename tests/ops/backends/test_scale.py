"""10^5 states run on the numba backend, with an exact Q* and gradient (slow).

(It claimed memory linear in the number of transitions without measuring it; the claim is
dropped: measuring it needs the peak RSS of several sizes, each a run at this scale.)"""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from pymc_birl import envs, q_star
from pymc_birl import planning as P


@pytest.mark.slow
@pytest.mark.parametrize("bellman", ["hard", "soft"])
def test_numba_runs_1e5_states(bellman):
    pytest.importorskip("numba")
    mdp = envs.gridworld(316, 316, slip=0.1, discount=0.95)  # 99,856 states, sparse
    r = pt.vector("r")
    q = q_star(mdp, r, bellman=bellman, beta=5.0)
    w = np.random.default_rng(0).normal(size=(mdp.n_states, mdp.n_actions))
    loss = (q * w).sum()
    f = pytensor.function([r], [q, pt.grad(loss, r)], mode="NUMBA")
    x = np.random.default_rng(1).normal(scale=0.3, size=mdp.n_states)
    for step in range(3):  # cold, then warm
        xs = x + 1e-3 * step
        got_q, got_g = f(xs)
        assert P.bellman_residual(mdp, xs, got_q, bellman=bellman, beta=5.0) < 1e-9
    # the gradient against the planner's factorisation (the C backend's adjoint)
    ref = pytensor.function([r], pt.grad(loss, r))
    np.testing.assert_allclose(got_g, ref(xs), rtol=1e-7, atol=1e-7)
