import numpy as np
import pytest


@pytest.fixture
def rng():
    """A seeded generator, fresh for every test (local to the CIRL tests)."""
    return np.random.default_rng(20261214)
