"""Chains and Garnet MDPs: options are checked before anything is built (issue #22)."""

import numpy as np
import pytest

from pymc_birl import envs


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"n_states": 2.7}, TypeError, "n_states"),
        ({"n_states": True}, TypeError, "n_states"),
        ({"n_states": -3}, ValueError, "n_states"),
        ({"n_states": "4"}, TypeError, "n_states"),
        ({"n_actions": 1.5}, TypeError, "n_actions"),
        ({"n_actions": 0}, ValueError, "n_actions"),
        ({"branching": 2.0}, TypeError, "branching"),
        ({"branching": False}, TypeError, "branching"),
        ({"sparse": "no"}, TypeError, "sparse"),
        ({"discount": "0.9"}, TypeError, "discount"),
    ],
)
def test_random_mdp_rejects_bad_options(kwargs, error, name):
    options = {"n_states": 4, "n_actions": 2, "branching": 2, "rng": 0} | kwargs
    n_s, n_a, b = options.pop("n_states"), options.pop("n_actions"), options.pop("branching")
    with pytest.raises(error, match=name):
        envs.random_mdp(n_s, n_a, b, **options)


def test_random_mdp_accepts_numpy_integers():
    mdp = envs.random_mdp(np.int64(4), np.int32(2), np.uint8(2), rng=0, sparse=np.bool_(False))
    assert (mdp.n_states, mdp.n_actions, mdp.is_sparse) == (4, 2, False)


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "name"),
    [
        ((2.5,), {}, TypeError, "n_states"),
        ((True,), {}, TypeError, "n_states"),
        ((0,), {}, ValueError, "n_states"),
        ((3,), {"slip": "0.1"}, TypeError, "slip"),
        ((3,), {"slip": np.nan}, ValueError, "slip"),
    ],
)
def test_chain_rejects_bad_options(args, kwargs, error, name):
    with pytest.raises(error, match=name):
        envs.chain(*args, **kwargs)
