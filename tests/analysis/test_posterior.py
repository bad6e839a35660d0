"""reward_draws and the shared helpers of pymc_birl.analysis.posterior."""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
import xarray as xr

from pymc_birl import TabularMDP, envs
from pymc_birl.analysis.posterior import (
    cvar_of_values,
    policy_dataarray,
    policy_values,
    posterior_mean_reward,
    reward_draws,
    start_distribution,
    state_dataarray,
)
from pymc_birl.mdp.planning import as_policy_matrix


def _mdp(n_states=4, n_actions=3, features=None, seed=0):
    rng = np.random.default_rng(seed)
    t = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))
    return TabularMDP(t, 0.9, feature_matrix=features)


def _idata(values, dims, coords):
    return az.from_dict(posterior={"reward": values}, dims={"reward": dims}, coords=coords)


def test_state_reward_idata_flattens_chains_and_repeats_actions(rng):
    mdp = _mdp()
    values = rng.normal(size=(2, 5, 4))  # chain, draw, state
    idata = _idata(values, ["state"], {"state": list(range(4))})
    out = reward_draws(mdp, idata)
    assert out.shape == (10, 4, 3)
    expected = values.reshape(10, 4)  # chain 0's draws first
    for a in range(3):
        np.testing.assert_array_equal(out[:, :, a], expected)


def test_state_action_dims_in_any_order(rng):
    mdp = _mdp()
    values = rng.normal(size=(1, 6, 3, 4))  # chain, draw, action, state
    da = xr.DataArray(values, dims=("chain", "draw", "action", "state"))
    out = reward_draws(mdp, da)
    np.testing.assert_array_equal(out, np.swapaxes(values[0], 1, 2))
    ds = xr.Dataset({"r": da})
    np.testing.assert_array_equal(reward_draws(mdp, ds, var_name="r"), out)


def test_feature_weights_become_rewards(rng):
    phi = rng.normal(size=(4, 2))
    mdp = _mdp(features=phi)
    w = rng.normal(size=(3, 7, 2))
    idata = _idata(w, ["feature"], {"feature": [0, 1]})
    out = reward_draws(mdp, idata)
    ref = np.array([[phi @ wk for _ in range(3)] for wk in w.reshape(21, 2)])  # (n, A, S)
    np.testing.assert_allclose(out, np.swapaxes(ref, 1, 2))
    # a plain array of weights is recognised by its length (F != S)
    np.testing.assert_allclose(reward_draws(mdp, w.reshape(21, 2)), out)


def test_state_action_features(rng):
    phi = rng.normal(size=(4, 3, 5))
    mdp = _mdp(features=phi)
    w = rng.normal(size=(6, 5))
    out = reward_draws(mdp, w)
    for k in range(6):
        np.testing.assert_allclose(out[k], phi @ w[k])


def test_extracted_sample_dim_and_numpy_arrays(rng):
    mdp = _mdp()
    values = rng.normal(size=(2, 5, 4))
    idata = _idata(values, ["state"], {"state": list(range(4))})
    sample = az.extract(idata, var_names="reward")  # dims (state, sample)
    out = reward_draws(mdp, sample)
    assert out.shape == (10, 4, 3)
    np.testing.assert_array_equal(np.sort(out[:, :, 0], axis=0), np.sort(values.reshape(10, 4), 0))
    sa = rng.normal(size=(5, 4, 3))
    np.testing.assert_array_equal(reward_draws(mdp, sa), sa)
    np.testing.assert_array_equal(reward_draws(mdp, sa.tolist()), sa)


def test_max_draws_thins_evenly_or_at_random(rng):
    mdp = _mdp()
    values = np.arange(40.0).reshape(10, 4)  # draw k has values 4k..4k+3
    even = reward_draws(mdp, values, max_draws=4)
    np.testing.assert_array_equal(even[:, 0, 0] / 4, [0, 3, 6, 9])
    picked = reward_draws(mdp, values, max_draws=4, rng=1)[:, 0, 0] / 4
    assert picked.size == 4 and np.all(np.diff(picked) > 0)
    np.testing.assert_array_equal(
        picked, reward_draws(mdp, values, max_draws=4, rng=1)[:, 0, 0] / 4
    )
    assert reward_draws(mdp, values, max_draws=50).shape[0] == 10


@pytest.mark.parametrize(
    "posterior, kwargs, error, match",
    [
        (np.zeros((3, 5)), {}, ValueError, r"\(4,\) state rewards"),
        (np.zeros(4), {}, ValueError, "shape"),
        (np.full((2, 4), np.nan), {}, ValueError, "non-finite"),
        ("reward", {}, TypeError, "InferenceData"),
        (np.zeros((3, 4)), {"max_draws": 0}, ValueError, "max_draws"),
        (np.zeros((3, 4)), {"max_draws": 1.5}, TypeError, "max_draws"),
        (np.zeros((0, 4)), {}, ValueError, "no draws"),
    ],
)
def test_clear_errors(posterior, kwargs, error, match):
    with pytest.raises(error, match=match):
        reward_draws(_mdp(), posterior, **kwargs)


def test_missing_variable_and_group_are_named(rng):
    mdp = _mdp()
    idata = _idata(rng.normal(size=(1, 3, 4)), ["state"], {"state": list(range(4))})
    with pytest.raises(KeyError, match="'weights'"):
        reward_draws(mdp, idata, var_name="weights")
    with pytest.raises(ValueError, match="'posterior' group"):
        reward_draws(mdp, az.from_dict(observed_data={"x": np.zeros(3)}))
    with pytest.raises(TypeError, match="TabularMDP"):
        reward_draws("mdp", np.zeros((2, 4)))
    named = xr.DataArray(np.zeros((1, 3, 5)), dims=("chain", "draw", "state"))
    with pytest.raises(ValueError, match="dims"):
        reward_draws(mdp, named)


def test_posterior_mean_reward(rng):
    mdp = _mdp()
    values = rng.normal(size=(8, 4))
    np.testing.assert_allclose(posterior_mean_reward(mdp, values)[:, 1], values.mean(0))


def test_as_policy_matrix_and_dataarray():
    mdp = envs.chain(3)
    np.testing.assert_array_equal(as_policy_matrix(mdp, np.array([1, 0, 1]))[:, 1], [1, 0, 1])
    probs = np.array([[0.2, 0.8], [1.0, 0.0], [0.5, 0.5]])
    da = policy_dataarray(mdp, probs)
    assert da.dims == ("state", "action") and list(da["action"].values) == ["left", "right"]
    np.testing.assert_array_equal(as_policy_matrix(mdp, da.transpose("action", "state")), probs)
    with pytest.raises(ValueError, match="sums to"):
        as_policy_matrix(mdp, np.array([[0.2, 0.2], [1.0, 0.0], [0.5, 0.5]]))
    with pytest.raises(ValueError, match="integer actions"):
        as_policy_matrix(mdp, np.array([0.5, 0.5, 0.5]))
    with pytest.raises(ValueError, match=r"lie in \[0, 2\)"):
        as_policy_matrix(mdp, np.array([0, 2, 1]))
    with pytest.raises(ValueError, match="initial_state_dist"):
        start_distribution(mdp, [0.5, 0.5])


def _cvar_reference(y, alpha):
    # sup_sigma (sigma - E[(sigma - y)_+] / (1 - alpha)) is concave piecewise linear in sigma
    # with kinks at the values, so the sup is attained at one of them.
    y = np.asarray(y, dtype=float)
    cand = y[:, None]
    return float(np.max(cand[:, 0] - np.maximum(cand - y[None], 0).mean(axis=1) / (1 - alpha)))


@pytest.mark.parametrize("n", [1, 7, 40, 200])
@pytest.mark.parametrize("alpha", [0.0, 0.5, 0.9, 0.95, 0.99, 0.973])
def test_cvar_matches_the_variational_formula(rng, n, alpha):
    y = rng.normal(size=n)
    assert cvar_of_values(y, alpha) == pytest.approx(_cvar_reference(y, alpha), abs=1e-12)


def test_cvar_edge_cases():
    assert cvar_of_values([3.0, 1.0, 2.0], 0.0) == pytest.approx(2.0)
    assert cvar_of_values([3.0, 1.0, 2.0], 0.999) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="alpha"):
        cvar_of_values([1.0], 1.0)


def test_policy_values_match_direct_solves(rng):
    mdp = _mdp(5, 2, seed=3)
    draws = rng.normal(size=(6, 5, 2))
    pi = rng.dirichlet(np.ones(2), size=5)
    mu = rng.dirichlet(np.ones(5))
    t = np.asarray(mdp.transition_matrix)
    p = np.einsum("sa,sat->st", pi, t)
    ref = [mu @ np.linalg.solve(np.eye(5) - 0.9 * p, (pi * r).sum(1)) for r in draws]
    np.testing.assert_allclose(policy_values(mdp, draws, pi, mu), ref, rtol=1e-10)


def test_cvar_of_values_refuses_nan():
    # A NaN used to sort last and drop out of the tail: CVaR_0.5 of (1, nan, 3, 2) was 1.5.
    with pytest.raises(ValueError, match=r"cvar_of_values: values contains 1 NaN value \(of 4\)"):
        cvar_of_values([1.0, np.nan, 3.0, 2.0], 0.5)


def _old_and_new(function, mdp, data, *rest, **kwargs):
    new = function(mdp, data, *rest, **kwargs)
    with pytest.warns(FutureWarning, match=rf"call {function.__name__}\(mdp, ") as record:
        old = function(data, mdp, *rest, **kwargs)
    assert [w.filename for w in record if w.category is FutureWarning] == [__file__]
    return new, old


@pytest.mark.parametrize(
    "function, data, rest, kwargs",
    [
        (reward_draws, np.arange(12.0).reshape(3, 4), (), {"max_draws": 2}),
        (posterior_mean_reward, np.arange(12.0).reshape(3, 4), (), {}),
        (policy_dataarray, np.full((4, 3), 1.0 / 3.0), (), {"name": "pi"}),
        (state_dataarray, np.arange(4.0), (), {"name": "v"}),
        (
            policy_values,
            np.arange(24.0).reshape(2, 4, 3),
            (np.full((4, 3), 1.0 / 3.0), np.full(4, 0.25)),
            {},
        ),
    ],
)
def test_old_argument_order_warns_and_gives_the_same_result(function, data, rest, kwargs):
    new, old = _old_and_new(function, _mdp(), data, *rest, **kwargs)
    if isinstance(new, xr.DataArray):
        xr.testing.assert_identical(new, old)
    else:
        np.testing.assert_array_equal(new, old)
    with pytest.raises(TypeError, match="TabularMDP"):
        function(data, data, *rest, **kwargs)
