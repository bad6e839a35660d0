"""Shared helpers of the backend tests.

The numba and JAX implementations register themselves when pytensor imports its numba or
JAX dispatch; importing :mod:`pymc_birl.op` installs that hook (it imports
:mod:`pymc_birl.backends`).
"""

import pytest

import pymc_birl.backends  # noqa: F401  (installs the registration hooks)
from pymc_birl import envs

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


@pytest.fixture(scope="session")
def mdps():
    return {name: make() for name, make in MDPS.items()}
