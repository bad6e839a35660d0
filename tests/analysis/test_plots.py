"""Every plot renders with Agg, and draws what the data say."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import arviz as az  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.image import AxesImage  # noqa: E402
from matplotlib.patches import Circle, FancyArrow  # noqa: E402

from pymc_birl import Demonstrations, TabularMDP, envs  # noqa: E402
from pymc_birl.analysis.plots import (  # noqa: E402
    plot_action_match,
    plot_cvar_tradeoff,
    plot_learning_curves,
    plot_policy,
    plot_reward_machine,
    plot_reward_map,
)
from pymc_birl.mdp.reward_machines import RewardMachine  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _grid_mdp():
    # 3 x 4 with a wall at (1, 1): 11 states; (2, 3) is terminal
    return envs.gridworld(3, 4, slip=0.1, walls=[(1, 1)], terminal_cells=[(2, 3)])


def _on_grid(values, mdp, shape=(3, 4)):
    img = np.full(shape, np.nan)
    for v, (r, c) in zip(values, mdp.state_labels, strict=True):
        img[r, c] = v
    return img


def _images(ax):
    return [im for im in ax.get_images() if isinstance(im, AxesImage)]


def _render(fig):
    fig.canvas.draw()  # make sure the figure really renders


def test_reward_map_panels_and_colour_limits(rng):
    mdp = _grid_mdp()
    draws = rng.normal(size=(2, 30, mdp.n_states)) * np.linspace(0.1, 2, mdp.n_states)
    idata = az.from_dict(posterior={"reward": draws}, dims={"reward": ["state"]})
    fig, axes = plot_reward_map(mdp, idata)
    _render(fig)
    assert len(axes) == 2
    flat = draws.reshape(60, -1)
    for ax, values in zip(axes, (flat.mean(0), flat.std(0, ddof=1)), strict=True):
        im = _images(ax)[0]
        data = np.ma.filled(im.get_array().astype(float), np.nan)
        np.testing.assert_allclose(data, _on_grid(values, mdp), equal_nan=True)
        assert im.get_clim() == pytest.approx((values.min(), values.max()))
        assert np.isnan(data[1, 1])  # the wall
        assert len(ax.texts) == mdp.n_states  # one annotation per cell
    assert axes[0].get_title() == "Posterior mean reward"


def test_reward_map_hdi_and_demonstrations(rng):
    mdp = _grid_mdp()
    draws = rng.normal(size=(50, mdp.n_states, 4))  # state-action rewards: averaged
    demos = Demonstrations.from_trajectories([[(0, 3), (1, 3), (2, 1)], [(4, 1), (7, 1)], [(5, 0)]])
    fig, axes = plot_reward_map(
        mdp, draws, demonstrations=demos, uncertainty="hdi", hdi_prob=0.8, annotate=False
    )
    _render(fig)
    r = draws.mean(axis=2)
    width = np.empty(mdp.n_states)
    for s in range(mdp.n_states):  # narrowest window holding 40 of the 50 sorted draws
        x = np.sort(r[:, s])
        width[s] = min(x[i + 39] - x[i] for i in range(11))
    im = _images(axes[1])[0]
    data = np.ma.filled(im.get_array().astype(float), np.nan)
    np.testing.assert_allclose(data, _on_grid(width, mdp), equal_nan=True)
    assert im.get_clim() == pytest.approx((width.min(), width.max()))
    assert axes[1].get_title() == "80% HDI width"
    for ax in axes:
        assert len(ax.get_lines()) == 3  # one line per trajectory
        assert not ax.texts
        x, y = ax.get_lines()[0].get_data()  # trajectory 0 visits states 0, 1, 2
        cells = np.array(mdp.state_labels)[[0, 1, 2]]
        np.testing.assert_allclose(np.round(y), cells[:, 0])
        np.testing.assert_allclose(np.round(x), cells[:, 1])


def test_policy_arrows_follow_the_probabilities():
    mdp = _grid_mdp()
    probs = np.zeros((mdp.n_states, 4))
    probs[:, 3] = 1.0  # right everywhere...
    probs[0] = [0.0, 0.25, 0.0, 0.75]  # ...except a split in state 0
    probs[1] = [0.01, 0.01, 0.01, 0.97]  # arrows below min_prob are not drawn
    fig, ax = plot_policy(mdp, xr.DataArray(probs, dims=("state", "action")))
    _render(fig)
    arrows = [p for p in ax.patches if isinstance(p, FancyArrow)]
    assert len(arrows) == mdp.n_states + 1
    # state 0 sits at (row 0, col 0); its arrows come first: down (0.25), then right (0.75)
    down, right = arrows[0].get_xy(), arrows[1].get_xy()
    assert right[:, 0].max() == pytest.approx(0.44 * 0.75)  # length grows with probability
    assert down[:, 1].max() == pytest.approx(0.44 * 0.25)  # rows grow downwards
    assert np.ptp(right[:, 1]) < 0.2 and np.ptp(down[:, 0]) < 0.2
    alphas = [arrows[0].get_alpha(), arrows[1].get_alpha()]
    assert alphas == pytest.approx([0.3 + 0.7 * 0.25, 0.3 + 0.7 * 0.75])


def test_policy_from_posterior_and_background(rng):
    mdp = envs.gridworld(2, 3, slip=0.0)
    goal = np.zeros(6)
    goal[5] = 1.0
    draws = np.array([goal] * 3 + [np.roll(goal, -5)])  # the goal is (1, 2) or (0, 0)
    fig, ax = plot_policy(mdp, draws, background=draws.mean(0))
    _render(fig)
    assert ax.get_title() == "Posterior probability of the optimal action"
    arrows = [p for p in ax.patches if isinstance(p, FancyArrow)]
    alphas = np.array([p.get_alpha() for p in arrows])
    # every drawn arrow's probability is a multiple of 1/4 (or half of one, for ties)
    probs = (alphas - 0.3) / 0.7
    assert np.all(np.isclose(probs * 8, np.round(probs * 8)))
    im = _images(ax)[0]
    assert im.get_clim() == pytest.approx((0.0, 0.75))


def test_policy_stay_action_draws_a_dot():
    t = np.zeros((2, 2, 2))
    t[:, 0, :] = np.eye(2)  # stay
    t[0, 1, 1] = t[1, 1, 0] = 1.0  # right from (0, 0), left from (0, 1)
    mdp = TabularMDP(t, 0.9, state_labels=[(0, 0), (0, 1)], action_labels=["stay", "right"])
    fig, ax = plot_policy(mdp, np.array([0, 1]))
    _render(fig)
    assert sum(isinstance(p, Circle) for p in ax.patches) == 1
    assert sum(isinstance(p, FancyArrow) for p in ax.patches) == 1


def test_gridworld_plots_need_row_col_labels():
    with pytest.raises(ValueError, match=r"\(row, col\)"):
        plot_policy(envs.chain(3), np.array([0, 1, 0]))
    with pytest.raises(ValueError, match=r"\(row, col\)"):
        plot_reward_map(envs.chain(3), np.zeros((4, 3)))
    t = np.ones((1, 1, 1))
    odd = TabularMDP(t, 0.9, state_labels=[(0, 0)], action_labels=["jump"])
    with pytest.raises(ValueError, match="jump"):
        plot_policy(odd, np.array([0]))


def test_action_match_map(rng):
    mdp = _grid_mdp()
    demos = Demonstrations([0, 0, 3, 5, 3], [3, 1, 1, 0, 1])
    pp = rng.integers(0, 4, size=(2, 20, 5))
    pp[0] = demos.actions  # chain 0 always matches
    idata = az.from_dict(
        posterior={"reward": np.zeros((2, 20, mdp.n_states))},
        posterior_predictive={"actions": pp},
        observed_data={"actions": demos.actions},
        constant_data={"states": demos.states},
        dims={"actions": ["step"], "states": ["step"], "reward": ["state"]},
    )
    fig, ax = plot_action_match(mdp, idata)
    _render(fig)
    flat = pp.reshape(40, 5)
    expected = np.full(mdp.n_states, np.nan)
    for s in (0, 3, 5):
        idx = np.flatnonzero(demos.states == s)
        expected[s] = np.mean([(flat[:, i] == demos.actions[i]).mean() for i in idx])
    im = _images(ax)[0]
    data = np.ma.filled(im.get_array().astype(float), np.nan)
    np.testing.assert_allclose(data, _on_grid(expected, mdp), equal_nan=True)
    assert im.get_clim() == (0.0, 1.0)
    assert len(ax.texts) == 3  # annotated only where there are demonstrations


def test_cvar_tradeoff_plot():
    curve = xr.Dataset(
        {"expected_value": ("lam", [0.1, 0.2, 0.2, 0.5]), "cvar": ("lam", [0.0, -0.1, -0.1, -2])},
        coords={"lam": [0.0, 0.5, 0.6, 1.0]},
        attrs={"alpha": 0.9},
    )
    fig, ax = plot_cvar_tradeoff(curve)
    _render(fig)
    (line,) = ax.get_lines()
    x, y = line.get_data()
    np.testing.assert_array_equal(x, curve["cvar"].values)
    np.testing.assert_array_equal(y, curve["expected_value"].values)
    labels = [t.get_text() for t in ax.texts]
    assert labels == ["λ=0", "λ=0.5–0.6", "λ=1"]  # coinciding points share one label
    assert "0.9" in ax.get_xlabel()
    with pytest.raises(TypeError, match="cvar_tradeoff"):
        plot_cvar_tradeoff(curve[["cvar"]])


def test_plots_draw_on_given_axes(rng):
    mdp = _grid_mdp()
    fig, axes = plt.subplots(1, 3)
    out_fig, out_axes = plot_reward_map(mdp, rng.normal(size=(5, mdp.n_states)), ax=axes[:2])
    assert out_fig is fig and list(out_axes) == list(axes[:2])
    _, ax = plot_policy(mdp, np.zeros(mdp.n_states, dtype=int), ax=axes[2])
    assert ax is axes[2]
    with pytest.raises(ValueError, match="sequence of 2"):
        plot_reward_map(mdp, rng.normal(size=(5, mdp.n_states)), ax=axes[0])


def _action_idata(mdp, rng):
    demos = Demonstrations([0, 3, 5], [3, 1, 0])
    return az.from_dict(
        posterior={"reward": np.zeros((1, 10, mdp.n_states))},
        posterior_predictive={"actions": rng.integers(0, 4, size=(1, 10, 3))},
        observed_data={"actions": demos.actions},
        constant_data={"states": demos.states},
        dims={"actions": ["step"], "states": ["step"], "reward": ["state"]},
    )


@pytest.mark.parametrize("name", ["plot_reward_map", "plot_policy", "plot_action_match"])
def test_old_argument_order_warns_and_draws_the_same(rng, name):
    mdp = _grid_mdp()
    data = {
        "plot_reward_map": rng.normal(size=(6, mdp.n_states)),
        "plot_policy": rng.integers(0, mdp.n_actions, size=mdp.n_states),
        "plot_action_match": _action_idata(mdp, rng),
    }[name]
    function = globals()[name]
    new_fig, _ = function(mdp, data)
    with pytest.warns(FutureWarning, match=rf"call {name}\(mdp, ") as record:
        old_fig, _ = function(data, mdp)
    assert [w.filename for w in record if w.category is FutureWarning] == [__file__]
    for new_ax, old_ax in zip(new_fig.axes, old_fig.axes, strict=True):
        assert new_ax.get_title() == old_ax.get_title()
        assert len(new_ax.patches) == len(old_ax.patches)
        for a, b in zip(_images(new_ax), _images(old_ax), strict=True):
            np.testing.assert_array_equal(
                np.ma.filled(a.get_array().astype(float), np.nan),
                np.ma.filled(b.get_array().astype(float), np.nan),
            )
    with pytest.raises(TypeError, match="TabularMDP"):
        function(data, data)


# ---------------------------------------------------------------------- learning curves
def _curve(loss):
    loss = np.asarray(loss, dtype=float)
    rounds = np.arange(loss.size)
    return xr.Dataset(
        {"policy_loss": ("round", loss), "value_at_risk_bound": ("round", 2 * loss)},
        coords={"round": rounds, "n_queries": ("round", rounds)},
    )


def test_learning_curves_lines_and_bands(rng):
    runs = {
        "random": [_curve(rng.uniform(1, 2, 6)) for _ in range(4)],
        "entropy": [_curve(rng.uniform(0, 1, 6)) for _ in range(4)],
        "one seed": _curve(np.linspace(1, 0, 6)),
    }
    fig, ax = plot_learning_curves(runs)
    _render(fig)
    assert fig is ax.figure
    assert len(ax.lines) == 3
    assert len(ax.collections) == 2  # no band for a single seed
    # the line is the mean over seeds, the band +- one standard error
    values = np.stack([r["policy_loss"].values for r in runs["random"]])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), values.mean(0))
    np.testing.assert_allclose(ax.lines[0].get_xdata(), np.arange(6))
    se = values.std(0, ddof=1) / 2
    path = ax.collections[0].get_paths()[0].vertices
    assert np.isclose(path[:, 1].max(), (values.mean(0) + se).max())
    assert np.isclose(path[:, 1].min(), (values.mean(0) - se).min())
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "random (n=4)",
        "entropy (n=4)",
        "one seed (n=1)",
    ]


def test_learning_curves_quantiles_metric_and_given_axes(rng):
    fig0, ax0 = plt.subplots()
    runs = {"var": [_curve(rng.uniform(0, 1, 5)) for _ in range(5)]}
    fig, ax = plot_learning_curves(
        runs, metric="value_at_risk_bound", band="quantile", quantiles=(0.1, 0.9), ax=ax0
    )
    assert (fig, ax) == (fig0, ax0)
    values = np.stack([r["value_at_risk_bound"].values for r in runs["var"]])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.median(values, 0))
    assert len(ax.collections) == 1

    # runs of different lengths are cut to the shortest; objects with to_dataset() count
    class _Result:
        def to_dataset(self):
            return _curve([1.0, 0.5])

    _, ax = plot_learning_curves({"a": [_curve([1, 0.5, 0.2]), _Result()]}, band="none")
    assert ax.lines[0].get_xdata().size == 2 and not ax.collections


def test_learning_curves_bad_input():
    with pytest.raises(ValueError, match="results_by_strategy"):
        plot_learning_curves({})
    with pytest.raises(ValueError, match="band"):
        plot_learning_curves({"a": _curve([1.0])}, band="hdi")
    with pytest.raises(ValueError, match="quantiles"):
        plot_learning_curves({"a": _curve([1.0])}, band="quantile", quantiles=(0.9, 0.1))
    with pytest.raises(TypeError, match="results_by_strategy"):
        plot_learning_curves({"a": [np.ones(3)]})
    with pytest.raises(TypeError, match="policy_loss"):
        plot_learning_curves({"a": xr.Dataset({"x": ("round", [1.0])})})


def test_reward_machine_graph():
    rm = RewardMachine(
        {(0, "A"): 1, (1, "B"): 2, (1, "C"): 0},
        {3: "A", 12: "B", 5: "C"},
        terminal_states=[2],
        rewards={(0, 0): -0.1, (1, 2): 1.0},
    )
    fig, ax = plot_reward_machine(rm)
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == ["A / 0", "B / 1", "C / 0", "stay / -0.1", "stay / 0", "u0", "u1", "u2"]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 4  # three states, the terminal one doubled
    _, given = plt.subplots()
    fig, ax = plot_reward_machine(rm, ax=given, rewards=[0.0, 2.0, 0.0, -1.0, 3.0])
    assert ax is given and "A / 2" in [t.get_text() for t in ax.texts]
    with pytest.raises(ValueError, match="rewards"):
        plot_reward_machine(rm, rewards=[1.0])
    with pytest.raises(TypeError, match="machine"):
        plot_reward_machine("u0 -> u1")
