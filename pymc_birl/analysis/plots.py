"""Matplotlib figures for reward posteriors, policies and their evaluation.

The gridworld plots (:func:`plot_reward_map`, :func:`plot_policy`,
:func:`plot_action_match`) need an MDP whose ``state_labels`` are ``(row, col)`` pairs, as
:func:`pymc_birl.mdp.envs.gridworld` makes; cells that are not states (walls) are drawn dark grey.
Every function takes the MDP first (where it needs one), then its data, options by keyword
only, draws on the given axes (or
new ones) and returns ``(fig, ax)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, cast

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib import colors as mcolors
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.colors import Colormap
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Circle, FancyArrow, Rectangle
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike

from pymc_birl.analysis._checks import check_mdp
from pymc_birl.analysis.metrics import action_match_rate
from pymc_birl.analysis.policy import optimal_action_probabilities
from pymc_birl.analysis.posterior import Posterior, reward_draws
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp._argument_order import mdp_first
from pymc_birl.mdp.demonstrations import Demonstrations
from pymc_birl.mdp.planning import as_policy_matrix
from pymc_birl.mdp.reward_machines import RewardMachine

if TYPE_CHECKING:  # arviz is slow to import, and only the hints need it here
    from arviz import InferenceData

__all__ = [
    "plot_reward_map",
    "plot_policy",
    "plot_action_match",
    "plot_cvar_tradeoff",
    "plot_learning_curves",
    "plot_reward_machine",
]

_WALL_COLOR = "#3a3a3a"
_NO_DATA_COLOR = "#d9d9d9"
_DIRECTIONS = {
    "up": (0.0, -1.0),
    "north": (0.0, -1.0),
    "n": (0.0, -1.0),
    "down": (0.0, 1.0),
    "south": (0.0, 1.0),
    "s": (0.0, 1.0),
    "left": (-1.0, 0.0),
    "west": (-1.0, 0.0),
    "w": (-1.0, 0.0),
    "right": (1.0, 0.0),
    "east": (1.0, 0.0),
    "e": (1.0, 0.0),
    "stay": (0.0, 0.0),
    "noop": (0.0, 0.0),
    "none": (0.0, 0.0),
    "wait": (0.0, 0.0),
}


# ---------------------------------------------------------------------- grid helpers
def _grid(mdp: TabularMDP, caller: str) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Rows and columns of every state, and the grid shape, from ``(row, col)`` labels."""
    mdp = check_mdp(mdp)
    cells = []
    for label in mdp.state_labels:
        ok = (
            isinstance(label, tuple | list)
            and len(label) == 2
            and all(isinstance(v, int | np.integer) and v >= 0 for v in label)
        )
        if not ok:
            raise ValueError(
                f"{caller} needs a gridworld MDP whose state_labels are (row, col) pairs of "
                f"non-negative ints (as envs.gridworld makes); got the label {label!r}"
            )
        cells.append((int(label[0]), int(label[1])))
    rc = np.array(cells, dtype=np.int64).reshape(-1, 2)
    return rc[:, 0], rc[:, 1], (int(rc[:, 0].max()) + 1, int(rc[:, 1].max()) + 1)


def _image(
    values: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    img = np.full(shape, np.nan)
    img[rows, cols] = values
    return img


def _new_axes(
    ax: Axes | Sequence[Axes] | np.ndarray | None, n: int, figsize: tuple[float, float]
) -> tuple[Any, Any]:
    """The figure and the axes to draw on: one Axes for ``n == 1``, else an array of ``n``."""
    if ax is None:
        fig, axes = plt.subplots(1, n, figsize=figsize, squeeze=False, layout="constrained")
        axes = axes[0]
        return fig, (axes if n > 1 else axes[0])
    if n > 1:
        axes = np.asarray(ax, dtype=object).ravel()
        if axes.size != n:
            raise ValueError(f"ax must be a sequence of {n} matplotlib Axes, got {axes.size}")
        return axes[0].figure, axes
    if isinstance(ax, np.ndarray | list | tuple):
        raise ValueError("ax must be a single matplotlib Axes")
    # not a list, tuple or array: one Axes (duck-typed, as matplotlib itself does)
    return cast(Axes, ax).figure, ax


def _draw_cells(
    ax: Axes,
    img: np.ndarray,
    *,
    cmap: str | Colormap,
    vmin: float,
    vmax: float,
    wall_mask: np.ndarray,
) -> AxesImage:
    colormap = plt.get_cmap(cmap).with_extremes(bad=_NO_DATA_COLOR)
    n_rows, n_cols = img.shape
    im = ax.imshow(
        np.ma.masked_invalid(img),
        cmap=colormap,
        vmin=vmin,
        vmax=vmax,
        origin="upper",
        interpolation="nearest",
        extent=(-0.5, n_cols - 0.5, n_rows - 0.5, -0.5),
    )
    if wall_mask.any():
        walls = np.zeros((*img.shape, 4))
        walls[wall_mask] = mcolors.to_rgba(_WALL_COLOR)
        ax.imshow(
            walls,
            origin="upper",
            interpolation="nearest",
            extent=(-0.5, n_cols - 0.5, n_rows - 0.5, -0.5),
        )
    _style_grid(ax, img.shape)
    return im


def _style_grid(ax: Axes, shape: tuple[int, int]) -> None:
    n_rows, n_cols = shape
    ax.set_xlim(-0.5, n_cols - 0.5)
    ax.set_ylim(n_rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(n_cols))
    ax.set_yticks(np.arange(n_rows))
    ax.set_xticks(np.arange(-0.5, n_cols), minor=True)
    ax.set_yticks(np.arange(-0.5, n_rows), minor=True)
    ax.grid(which="minor", color="white", linewidth=0.8, alpha=0.6)
    ax.tick_params(which="minor", length=0)
    ax.tick_params(labelsize=8)
    ax.set_xlabel("column")
    ax.set_ylabel("row")


def _wall_mask(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.ones(shape, dtype=bool)
    mask[rows, cols] = False
    return mask


def _limits(values: np.ndarray) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 0.0, 1.0
    return float(finite.min()), float(finite.max())


def _annotate(
    ax: Axes,
    values: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    im: AxesImage,
    fmt: str,
    *,
    top: bool = False,
) -> None:
    """Write each value in its cell (in the cell's top part when ``top``)."""
    norm, cmap = im.norm, im.cmap
    for v, r, c in zip(values, rows, cols, strict=True):
        if not np.isfinite(v):
            continue
        rgba = cmap(norm(v))
        light = (0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]) > 0.55
        ax.text(
            c,
            r - 0.46 if top else r,
            format(v, fmt),
            ha="center",
            va="top" if top else "center",
            fontsize=6.5 if top else 7,
            color="black" if light else "white",
        )


def _mark_terminals(ax: Axes, mdp: TabularMDP, rows: np.ndarray, cols: np.ndarray) -> None:
    for s in mdp.terminal_states:
        ax.add_patch(
            Rectangle(
                (cols[s] - 0.5, rows[s] - 0.5),
                1.0,
                1.0,
                fill=False,
                edgecolor="black",
                linewidth=1.8,
                linestyle="--",
            )
        )


def _hdi_width(draws: np.ndarray, prob: float) -> np.ndarray:
    """Width of the narrowest interval holding ``ceil(prob * n)`` draws, per column."""
    n = draws.shape[0]
    k = max(1, int(np.ceil(prob * n)))
    ordered = np.sort(draws, axis=0)
    if k >= n:
        return ordered[-1] - ordered[0]
    widths = ordered[k - 1 :] - ordered[: n - k + 1]
    return widths.min(axis=0)


# ---------------------------------------------------------------------- reward map
def plot_reward_map(
    mdp: TabularMDP,
    posterior: Posterior,
    *,
    demonstrations: Demonstrations | None = None,
    uncertainty: Literal["sd", "hdi"] = "sd",
    hdi_prob: float = 0.94,
    var_name: str = "reward",
    annotate: bool | None = None,
    cmap: str = "viridis",
    uncertainty_cmap: str = "magma",
    ax: Sequence[Axes] | np.ndarray | None = None,
) -> tuple[Figure, np.ndarray]:
    """Posterior mean reward and its uncertainty on the grid, side by side.

    Parameters
    ----------
    mdp : TabularMDP
        A gridworld (``state_labels`` are ``(row, col)``). (The old order
        ``plot_reward_map(posterior, mdp, ...)`` still works, with a ``FutureWarning``.)
    posterior : InferenceData, Dataset, DataArray or array_like
        See :func:`pymc_birl.analysis.posterior.reward_draws`. State-action rewards are averaged
        over actions for the map.
    demonstrations : Demonstrations, optional
        Drawn over both panels, one line per trajectory (a dot marks its start).
    uncertainty : {"sd", "hdi"}
        Right panel: the posterior standard deviation, or the width of the ``hdi_prob``
        highest-density interval.
    hdi_prob : float
        The probability mass of the interval for ``uncertainty="hdi"``.
    var_name : str
        The posterior variable holding the reward.
    annotate : bool, optional
        Write the value in every cell (default: when there are at most 64 states).
    cmap, uncertainty_cmap : str
        Colour maps of the two panels. Each panel's colour limits are its data's min and max.
    ax : sequence of two Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    fig : matplotlib Figure
        The figure of the axes.
    axes : ndarray of two Axes
        The mean and the uncertainty panel.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.plots import plot_reward_map
    >>> mdp = envs.gridworld(3, 3)
    >>> draws = np.random.default_rng(0).normal(size=(50, 9))
    >>> fig, axes = plot_reward_map(mdp, draws)
    >>> [a.get_title() for a in axes]
    ['Posterior mean reward', 'Posterior sd']
    """
    mdp, posterior = mdp_first("plot_reward_map", mdp, posterior, "posterior")
    if uncertainty not in ("sd", "hdi"):
        raise ValueError(f"uncertainty must be 'sd' or 'hdi', got {uncertainty!r}")
    if not 0.0 < float(hdi_prob) <= 1.0:
        raise ValueError(f"hdi_prob must lie in (0, 1], got {hdi_prob}")
    rows, cols, shape = _grid(mdp, "plot_reward_map")
    draws = reward_draws(mdp, posterior, var_name=var_name).mean(axis=2)  # (n, S)
    mean = draws.mean(axis=0)
    if uncertainty == "sd":
        spread = draws.std(axis=0, ddof=1) if draws.shape[0] > 1 else np.zeros(mdp.n_states)
        spread_title = "Posterior sd"
    else:
        spread = _hdi_width(draws, float(hdi_prob))
        spread_title = f"{100 * float(hdi_prob):g}% HDI width"
    fig, axes = _new_axes(ax, 2, (10.0, 4.4 * shape[0] / max(shape[1], 1) + 0.8))
    annotate = mdp.n_states <= 64 if annotate is None else bool(annotate)
    walls = _wall_mask(rows, cols, shape)
    panels = [
        (axes[0], mean, "Posterior mean reward", cmap, "reward"),
        (axes[1], spread, spread_title, uncertainty_cmap, spread_title),
    ]
    for axis, values, title, cm, label in panels:
        vmin, vmax = _limits(values)
        im = _draw_cells(
            axis,
            _image(values, rows, cols, shape),
            cmap=cm,
            vmin=vmin,
            vmax=vmax,
            wall_mask=walls,
        )
        fig.colorbar(im, ax=axis, shrink=0.85, label=label)
        axis.set_title(title)
        _mark_terminals(axis, mdp, rows, cols)
        if annotate:
            _annotate(axis, values, rows, cols, im, ".2f", top=demonstrations is not None)
        if demonstrations is not None:
            _draw_demonstrations(axis, demonstrations, mdp, rows, cols)
    return fig, axes


def _draw_demonstrations(
    ax: Axes, demos: Demonstrations, mdp: TabularMDP, rows: np.ndarray, cols: np.ndarray
) -> None:
    demos.validate(mdp)
    ids = np.unique(demos.trajectory)
    offsets = np.linspace(-0.18, 0.18, len(ids)) if len(ids) > 1 else np.zeros(1)
    outline = [patheffects.withStroke(linewidth=3.0, foreground="black", alpha=0.6)]
    for off, k in zip(offsets, ids, strict=True):
        states = demos.states[demos.trajectory == k]
        x, y = cols[states] + off, rows[states] + off
        ax.plot(
            x,
            y,
            color="white",
            linewidth=1.5,
            alpha=0.85,
            marker=".",
            markersize=4,
            path_effects=outline,
            label="_demonstration",
        )
        ax.scatter(x[:1], y[:1], s=22, color="white", edgecolors="black", zorder=5, label="_start")


# ---------------------------------------------------------------------- policy arrows
def _is_policy(obj: object, mdp: TabularMDP) -> bool:
    if isinstance(obj, xr.DataArray):
        return set(obj.dims) == {"state", "action"}
    if isinstance(obj, np.ndarray | list | tuple):
        arr = np.asarray(obj)
        return arr.shape in ((mdp.n_states, mdp.n_actions),) or (
            arr.shape == (mdp.n_states,) and np.issubdtype(arr.dtype, np.integer)
        )
    return False


def plot_policy(
    mdp: TabularMDP,
    policy_or_posterior: Posterior,
    *,
    background: ArrayLike | None = None,
    min_prob: float = 0.02,
    color: str = "C3",
    cmap: str = "viridis",
    var_name: str = "reward",
    max_draws: int | None = None,
    ax: Axes | None = None,
) -> tuple[Figure, Axes]:
    """Arrows for the action probabilities of a policy, or of optimality under the posterior.

    In every cell, one arrow per action with probability above ``min_prob``, pointing the
    action's way; its length and opacity grow with the probability (a dot for a
    ``"stay"``/``"noop"`` action).

    Parameters
    ----------
    mdp : TabularMDP
        A gridworld whose action labels name directions (``up``, ``down``, ``left``,
        ``right``, or ``north``/``south``/``west``/``east``, and ``stay``/``noop``). (The
        old order ``plot_policy(policy_or_posterior, mdp, ...)`` still works, with a
        ``FutureWarning``.)
    policy_or_posterior : DataArray (state, action), array (S, A) or (S,) of int, or posterior
        A policy (what :mod:`pymc_birl.analysis.policy` returns; an ``(S, A)`` numpy array
        is read as a policy), or a posterior (InferenceData, Dataset, or draws of another
        shape), for which the arrows show
        :func:`pymc_birl.analysis.policy.optimal_action_probabilities`, the posterior
        probability that each action is optimal. (For the posterior mean of a Boltzmann
        policy recorded in the trace, pass
        ``idata.posterior["policy"].mean(("chain", "draw"))``.)
    background : array_like (S,), optional
        Values to colour the cells with (for example the posterior mean reward); colour limits
        are their min and max.
    min_prob : float
        Arrows for smaller probabilities are not drawn. (The policies of
        :func:`~pymc_birl.analysis.policy.cvar_policy` are uniform in states they never reach: four
        short arrows there.)
    color : str
        Arrow colour.
    cmap : str
        Colour map of ``background``.
    var_name, max_draws
        For a posterior; see :func:`pymc_birl.analysis.posterior.reward_draws`.
    ax : Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    fig, ax
        The figure and the axes drawn on.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from matplotlib.patches import FancyArrow
    >>> from pymc_birl import envs
    >>> from pymc_birl.analysis.plots import plot_policy
    >>> mdp = envs.gridworld(2, 2)
    >>> fig, ax = plot_policy(mdp, np.array([3, 1, 3, 0]))  # right, down, right, up
    >>> sum(isinstance(p, FancyArrow) for p in ax.patches)
    4
    """
    mdp, policy_or_posterior = mdp_first(
        "plot_policy", mdp, policy_or_posterior, "policy_or_posterior"
    )
    rows, cols, shape = _grid(mdp, "plot_policy")
    moves = []
    for label in mdp.action_labels:
        key = str(label).lower()
        if key not in _DIRECTIONS:
            raise ValueError(
                f"plot_policy: cannot draw the action {label!r}; action labels must name "
                f"directions ({sorted(set(_DIRECTIONS))})"
            )
        moves.append(_DIRECTIONS[key])
    if _is_policy(policy_or_posterior, mdp):
        probs = as_policy_matrix(mdp, policy_or_posterior)
        title = "Policy"
    else:
        probs = optimal_action_probabilities(
            mdp, policy_or_posterior, var_name=var_name, max_draws=max_draws
        ).values
        title = "Posterior probability of the optimal action"
    fig, ax = _new_axes(ax, 1, (0.8 * shape[1] + 1.8, 0.8 * shape[0] + 0.8))
    walls = _wall_mask(rows, cols, shape)
    if background is not None:
        bg = np.asarray(background, dtype=float)
        if bg.shape != (mdp.n_states,):
            raise ValueError(f"background must have shape ({mdp.n_states},), got {bg.shape}")
        vmin, vmax = _limits(bg)
        im = _draw_cells(
            ax, _image(bg, rows, cols, shape), cmap=cmap, vmin=vmin, vmax=vmax, wall_mask=walls
        )
        fig.colorbar(im, ax=ax, shrink=0.85, label="background")
    else:
        _draw_cells(
            ax,
            _image(np.zeros(mdp.n_states), rows, cols, shape),
            cmap=mcolors.ListedColormap(["#f4f4f4"]),
            vmin=0.0,
            vmax=1.0,
            wall_mask=walls,
        )
        ax.grid(which="minor", color="#bdbdbd", linewidth=0.8, alpha=1.0)
    _mark_terminals(ax, mdp, rows, cols)
    min_prob = float(min_prob)
    for s in range(mdp.n_states):
        for a, (dx, dy) in enumerate(moves):
            p = float(probs[s, a])
            if p <= min_prob:
                continue
            alpha = 0.3 + 0.7 * p
            if dx == 0.0 and dy == 0.0:
                ax.add_patch(
                    Circle((cols[s], rows[s]), 0.1 * np.sqrt(p) + 0.03, color=color, alpha=alpha)
                )
                continue
            length = 0.44 * p
            ax.add_patch(
                FancyArrow(
                    cols[s],
                    rows[s],
                    dx * length,
                    dy * length,
                    width=0.05,
                    head_width=0.16,
                    head_length=min(0.12, 0.9 * length),
                    length_includes_head=True,
                    color=color,
                    alpha=alpha,
                    linewidth=0,
                )
            )
    ax.set_title(title)
    return fig, ax


# ---------------------------------------------------------------------- predictive checks
def plot_action_match(
    mdp: TabularMDP,
    idata: InferenceData,
    demonstrations: Demonstrations | None = None,
    *,
    var_name: str = "actions",
    annotate: bool | None = None,
    cmap: str = "RdYlGn",
    ax: Axes | None = None,
) -> tuple[Figure, Axes]:
    """Per-state rate at which posterior-predictive actions match the demonstrated ones.

    See :func:`pymc_birl.analysis.metrics.action_match_rate`. The colour scale is fixed to
    ``[0, 1]``; light grey cells have no demonstrations.

    Parameters
    ----------
    mdp : TabularMDP
        A gridworld. (The old order ``plot_action_match(idata, mdp, ...)`` still works, with
        a ``FutureWarning``.)
    idata : arviz.InferenceData
        With a ``posterior_predictive`` group.
    demonstrations : Demonstrations, optional
        Default: ``idata.observed_data`` and ``idata.constant_data["states"]``.
    var_name : str
        The observed variable.
    annotate : bool, optional
        Write the rate and the number of steps in each cell (default: at most 64 states).
    cmap : str
        Colour map of the rates.
    ax : Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    fig, ax
        The figure and the axes drawn on.
    """
    mdp, idata = mdp_first("plot_action_match", mdp, idata, "idata")
    rows, cols, shape = _grid(mdp, "plot_action_match")
    rate = action_match_rate(mdp, idata, demonstrations, var_name=var_name)
    values = rate.values
    fig, ax = _new_axes(ax, 1, (0.8 * shape[1] + 2.2, 0.8 * shape[0] + 0.8))
    im = _draw_cells(
        ax,
        _image(values, rows, cols, shape),
        cmap=cmap,
        vmin=0.0,
        vmax=1.0,
        wall_mask=_wall_mask(rows, cols, shape),
    )
    fig.colorbar(im, ax=ax, shrink=0.85, label="P(predicted action = demonstrated)")
    _mark_terminals(ax, mdp, rows, cols)
    annotate = mdp.n_states <= 64 if annotate is None else bool(annotate)
    if annotate:
        counts = rate["n_steps"].values
        for v, n, r, c in zip(values, counts, rows, cols, strict=True):
            if np.isfinite(v):
                ax.text(c, r, f"{v:.2f}\nn={int(n)}", ha="center", va="center", fontsize=7)
    ax.set_title("Posterior predictive action match")
    return fig, ax


# ---------------------------------------------------------------------- BROIL trade-off
def plot_cvar_tradeoff(
    tradeoff: xr.Dataset,
    *,
    annotate: bool = True,
    color: str = "C0",
    ax: Axes | None = None,
) -> tuple[Figure, Axes]:
    """The expected value against the CVaR of the BROIL policies over ``lam``.

    Parameters
    ----------
    tradeoff : xarray.Dataset
        As returned by :func:`pymc_birl.analysis.policy.cvar_tradeoff`.
    annotate : bool
        Label each point with its ``lam``.
    color : str
        Colour of the line and the points.
    ax : Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    fig, ax
        The figure and the axes drawn on.
    """
    if not isinstance(tradeoff, xr.Dataset) or not {"cvar", "expected_value"} <= set(
        tradeoff.data_vars
    ):
        raise TypeError(
            "tradeoff must be the Dataset returned by cvar_tradeoff (with 'cvar' and "
            "'expected_value')"
        )
    fig, ax = _new_axes(ax, 1, (5.5, 4.2))
    x = tradeoff["cvar"].values
    y = tradeoff["expected_value"].values
    ax.plot(x, y, color=color, marker="o", linewidth=1.5, markersize=5)
    if annotate and "lam" in tradeoff.coords:
        # Consecutive lams whose points (nearly) coincide share one label.
        lams = tradeoff["lam"].values
        x_span = max(float(np.ptp(x)), 1e-12)
        y_span = max(float(np.ptp(y)), 1e-12)
        start = 0
        for i in range(1, len(x) + 1):
            near = (
                i < len(x)
                and np.hypot((x[i] - x[start]) / x_span, (y[i] - y[start]) / y_span) < 0.03
            )
            if near:
                continue
            text = f"λ={lams[start]:.2g}"
            if i - 1 > start:
                text += f"–{lams[i - 1]:.2g}"
            ax.annotate(
                text,
                (x[start], y[start]),
                textcoords="offset points",
                xytext=(6, -4),
                fontsize=7,
                color="0.3",
            )
            start = i
        ax.margins(x=0.12, y=0.08)
    alpha = tradeoff.attrs.get("alpha")
    if alpha is not None:
        label = f"CVaR$_{{{alpha:g}}}$ of the value (mean of the worst {100 * (1 - alpha):.3g}%)"
    else:
        label = "CVaR of the value"
    ax.set_xlabel(label)
    ax.set_ylabel("Posterior expected value")
    ax.set_title("Risk / return trade-off of BROIL policies")
    ax.grid(alpha=0.3)
    return fig, ax


def _learning_curve_rows(name: str, runs: Any, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """The ``(seeds, rounds)`` values of ``metric`` of one strategy, and the query counts."""
    if isinstance(runs, xr.Dataset) or hasattr(runs, "to_dataset"):
        runs = [runs]
    datasets = []
    for run in runs:
        ds = run.to_dataset() if hasattr(run, "to_dataset") else run
        if not isinstance(ds, xr.Dataset) or metric not in ds or "round" not in ds.dims:
            raise TypeError(
                f"results_by_strategy[{name!r}]: expected Datasets with a 'round' dim and a "
                f"{metric!r} variable (ActiveLearningResult.to_dataset()), got "
                f"{type(run).__name__}"
            )
        datasets.append(ds)
    if not datasets:
        raise ValueError(f"results_by_strategy[{name!r}] holds no runs")
    n_rounds = min(ds.sizes["round"] for ds in datasets)
    values = np.stack([ds[metric].values[:n_rounds].astype(float) for ds in datasets])
    first = datasets[0]
    x = first["n_queries"].values[:n_rounds] if "n_queries" in first.coords else np.arange(n_rounds)
    return values, np.asarray(x, dtype=float)


def plot_learning_curves(
    results_by_strategy: Mapping[str, Any],
    *,
    metric: str = "policy_loss",
    band: Literal["se", "quantile", "none"] = "se",
    quantiles: tuple[float, float] = (0.25, 0.75),
    log_y: bool = False,
    ax: Axes | None = None,
) -> tuple[Figure, Axes]:
    """Policy loss against the number of queries, one line per strategy, bands over seeds.

    Parameters
    ----------
    results_by_strategy : mapping of str to Dataset, ActiveLearningResult or a sequence of them
        For each strategy, its runs (one per seed): the results of
        :func:`pymc_birl.active_learning.run_active_learning` or their ``.to_dataset()``.
        Runs of different lengths are cut to the shortest.
    metric : str
        The variable on the y axis (``"policy_loss"``, ``"value_at_risk_bound"``, ...).
    band : {"se", "quantile", "none"}
        ``"se"``: the mean over seeds with a band of plus or minus one standard error;
        ``"quantile"``: the median with a band between ``quantiles``; ``"none"``: the mean.
    quantiles : (float, float)
        The band's quantiles for ``band="quantile"``.
    log_y : bool
        A logarithmic y axis.
    ax : Axes, optional
        Where to draw (default: a new figure).

    Returns
    -------
    fig, ax
        The figure and the axes drawn on; one line (``ax.lines``) and, with more than one
        seed and a band, one filled band (``ax.collections``) per strategy, in order.

    Raises
    ------
    ValueError
        For an empty ``results_by_strategy``, an unknown ``band`` or bad ``quantiles``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np, xarray as xr
    >>> from pymc_birl.analysis.plots import plot_learning_curves
    >>> run = lambda loss: xr.Dataset({"policy_loss": ("round", loss)},
    ...                               coords={"round": np.arange(len(loss))})
    >>> fig, ax = plot_learning_curves({"random": [run([3, 2, 2]), run([3, 3, 1])],
    ...                                 "entropy": [run([3, 1, 0]), run([3, 1, 1])]})
    >>> len(ax.lines), len(ax.collections)
    (2, 2)
    """
    if not isinstance(results_by_strategy, Mapping) or not results_by_strategy:
        raise ValueError("results_by_strategy must be a non-empty mapping of strategy to runs")
    if band not in ("se", "quantile", "none"):
        raise ValueError(f"band must be 'se', 'quantile' or 'none', got {band!r}")
    lo_q, hi_q = (float(q) for q in quantiles)
    if not 0.0 <= lo_q < hi_q <= 1.0:
        raise ValueError(
            f"quantiles must be (low, high) with 0 <= low < high <= 1, got {quantiles}"
        )
    fig, ax = _new_axes(ax, 1, (6.0, 4.0))
    for i, (name, runs) in enumerate(results_by_strategy.items()):
        values, x = _learning_curve_rows(str(name), runs, metric)
        n = values.shape[0]
        color = f"C{i % 10}"
        if band == "quantile":
            centre = np.nanmedian(values, axis=0)
            low, high = np.nanquantile(values, [lo_q, hi_q], axis=0)
        else:
            centre = np.nanmean(values, axis=0)
            se = np.nanstd(values, axis=0, ddof=1) / np.sqrt(n) if n > 1 else 0.0 * centre
            low, high = centre - se, centre + se
        ax.plot(x, centre, color=color, marker="o", markersize=3, label=f"{name} (n={n})")
        if band != "none" and n > 1:
            ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("Queries")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    what = {"se": "mean ± s.e.", "quantile": f"median, {lo_q:g}-{hi_q:g} quantiles", "none": "mean"}
    ax.set_ylabel(f"{metric.replace('_', ' ')} ({what[band]} over seeds)")
    if log_y:
        ax.set_yscale("log")
    ax.set_title("Active learning curves")
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    return fig, ax


def plot_reward_machine(
    machine: RewardMachine,
    *,
    ax: Axes | None = None,
    rewards: ArrayLike | None = None,
) -> tuple[Figure, Axes]:
    """Draw a reward machine as a graph: states on a circle, edges with labels and rewards.

    The initial state has an incoming arrow, terminal states a double circle; each edge
    ``u -> u'`` is labelled ``"labels / reward"`` (self-loops ``"stay / reward"`` above
    their state). Matplotlib only.

    Parameters
    ----------
    machine : RewardMachine
        The machine (see :mod:`pymc_birl.mdp.reward_machines`).
    ax : matplotlib Axes, optional
        Where to draw (default: a new figure).
    rewards : array_like of shape (K,), optional
        Rewards to show per edge, in the order of ``machine.edges`` (for example a posterior
        mean); default the machine's own.

    Returns
    -------
    (Figure, Axes)
        The figure and the axes drawn on.

    Examples
    --------
    >>> from pymc_birl.analysis.plots import plot_reward_machine
    >>> from pymc_birl.mdp.reward_machines import RewardMachine
    >>> rm = RewardMachine({(0, "A"): 1, (1, "B"): 2}, {3: "A", 12: "B"},
    ...                    terminal_states=[2], rewards={(1, 2): 1.0})
    >>> fig, ax = plot_reward_machine(rm)
    >>> sorted(t.get_text() for t in ax.texts if "/" in t.get_text())[:2]
    ['A / 0', 'B / 1']
    """
    from matplotlib.patches import FancyArrowPatch

    if not isinstance(machine, RewardMachine):
        raise TypeError(f"machine must be a RewardMachine, got {type(machine).__name__}")
    edges = machine.edges
    if rewards is None:
        values = np.asarray(machine.rewards)
    else:
        values = np.asarray(rewards, dtype=float)
        if values.shape != (len(edges),):
            raise ValueError(
                f"rewards must have one entry per machine edge ({len(edges)}), got shape "
                f"{values.shape}"
            )
    n = machine.n_states
    fig, ax = _new_axes(ax, 1, (1.6 + 1.4 * n, 3.2 + 0.4 * n))
    ax = cast(Axes, ax)
    if n == 1:
        pos = np.zeros((1, 2))
    else:
        angle = np.pi - 2 * np.pi * np.arange(n) / n
        pos = np.column_stack([np.cos(angle), np.sin(angle)])
    radius = 0.18 if n > 1 else 0.3
    names = machine.state_names
    for u in range(n):
        x, y = pos[u]
        ax.add_patch(Circle((x, y), radius, facecolor="white", edgecolor="black", zorder=2))
        if machine.terminal_mask[u]:
            ax.add_patch(
                Circle((x, y), radius * 0.82, facecolor="none", edgecolor="black", zorder=3)
            )
        ax.text(x, y, names[u], ha="center", va="center", zorder=4)
    x0, y0 = pos[machine.initial_state]
    ax.add_patch(
        FancyArrowPatch(
            (x0 - radius - 0.35, y0), (x0 - radius, y0), arrowstyle="-|>", mutation_scale=14
        )
    )
    labels: dict[tuple[int, int], list[str]] = {e: [] for e in edges}
    for (u, label), v in machine.transitions.items():
        if u != v:
            labels[(u, v)].append(str(label))
    for k, (u, v) in enumerate(edges):
        text = f"{'|'.join(labels[(u, v)]) if u != v else 'stay'} / {values[k]:.3g}"
        if u == v:
            x, y = pos[u]
            ax.add_patch(
                FancyArrowPatch(
                    (x - 0.07, y + radius),
                    (x + 0.07, y + radius),
                    connectionstyle="arc3,rad=-2.2",
                    arrowstyle="-|>",
                    mutation_scale=10,
                )
            )
            ax.text(x, y + radius + 0.2, text, ha="center", va="bottom", fontsize=9)
            continue
        # curved so that u -> v and v -> u stay apart
        ax.add_patch(
            FancyArrowPatch(
                tuple(pos[u]),
                tuple(pos[v]),
                connectionstyle="arc3,rad=0.2",
                arrowstyle="-|>",
                mutation_scale=14,
                shrinkA=radius * 72 * 1.5,
                shrinkB=radius * 72 * 1.5,
            )
        )
        mid = (pos[u] + pos[v]) / 2
        d = pos[v] - pos[u]
        normal = np.array([d[1], -d[0]])
        mid = mid + 0.12 * normal / max(float(np.linalg.norm(normal)), 1e-12)
        ax.text(
            mid[0],
            mid[1],
            text,
            ha="center",
            va="center",
            fontsize=9,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1},
        )
    ax.set_xlim(-1.6, 1.4)
    ax.set_ylim(-1.4, 1.6)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("Reward machine")
    return fig, ax
