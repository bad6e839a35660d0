"""Slippery gridworlds with walls."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import scipy.sparse as sp
from numpy.typing import ArrayLike

from pymc_birl.mdp.tabular import TabularMDP, _check_bool, _check_int, _check_real

__all__ = ["GRID_ACTIONS", "gridworld"]

GRID_ACTIONS = ("up", "down", "left", "right")
_MOVES = {"up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)}
_PERPENDICULAR = {
    "up": ("left", "right"),
    "down": ("left", "right"),
    "left": ("up", "down"),
    "right": ("up", "down"),
}
# Dense transitions are faster for small grids (no sparse bookkeeping); beyond this many
# states the (S, A, S) array grows quadratically and sparse wins.
_AUTO_SPARSE_ABOVE = 100


def gridworld(
    n_rows: int,
    n_cols: int,
    *,
    slip: float = 0.2,
    discount: float = 0.95,
    walls: Iterable[Sequence[int]] | None = None,
    terminal_cells: Iterable[Sequence[int]] | None = None,
    initial_state_dist: ArrayLike | None = None,
    feature_matrix: ArrayLike | None = None,
    sparse: bool | None = None,
) -> TabularMDP:
    """A gridworld with actions up, down, left, right.

    With probability ``1 - slip`` the agent makes the intended move; with probability
    ``slip / 2`` each it moves in one of the two perpendicular directions. A move into a wall
    or off the grid leaves the agent where it is.

    Parameters
    ----------
    n_rows, n_cols : int
    slip : float
        In ``[0, 1]``.
    discount : float
    walls : iterable of (row, col), optional
        Blocked cells. They are not states: the state space is the free cells, in row-major
        order, and ``state_labels`` are their ``(row, col)``.
    terminal_cells : iterable of (row, col), optional
        Free cells that end the episode (see :class:`~pymc_birl.TabularMDP`).
    initial_state_dist, feature_matrix : optional
        Passed to :class:`~pymc_birl.TabularMDP`.
    sparse : bool, optional
        Store transitions sparse; by default sparse above 100 states.

    Returns
    -------
    TabularMDP
        With ``state_labels`` ``(row, col)`` and ``action_labels`` ``GRID_ACTIONS``.

    Examples
    --------
    >>> from pymc_birl import envs
    >>> mdp = envs.gridworld(2, 3, slip=0.0, walls=[(0, 1)])
    >>> mdp.n_states, mdp.state_labels[:2]
    (5, [(0, 0), (0, 2)])
    """
    n_rows = _check_int(n_rows, "n_rows", minimum=1)
    n_cols = _check_int(n_cols, "n_cols", minimum=1)
    slip = _check_real(slip, "slip")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must lie in [0, 1], got {slip}")
    if sparse is not None:
        sparse = _check_bool(sparse, "sparse")
    blocked = set()
    for cell in walls or ():
        r, c = _check_cell(cell, "walls")
        if not (0 <= r < n_rows and 0 <= c < n_cols):
            raise ValueError(f"walls: cell {(r, c)} is outside the {n_rows} x {n_cols} grid")
        blocked.add((r, c))
    cells = [(r, c) for r in range(n_rows) for c in range(n_cols) if (r, c) not in blocked]
    if not cells:
        raise ValueError("walls cover the whole grid")
    index = {cell: i for i, cell in enumerate(cells)}
    n_states, n_actions = len(cells), len(GRID_ACTIONS)

    def target(cell: tuple[int, int], move: str) -> int:
        dr, dc = _MOVES[move]
        nxt = (cell[0] + dr, cell[1] + dc)
        return index.get(nxt, index[cell])

    rows, cols, vals = [], [], []
    for s, cell in enumerate(cells):
        for a, move in enumerate(GRID_ACTIONS):
            outcomes = [(move, 1.0 - slip)] + [(m, slip / 2) for m in _PERPENDICULAR[move]]
            for m, p in outcomes:
                if p > 0:
                    rows.append(s * n_actions + a)
                    cols.append(target(cell, m))
                    vals.append(p)
    t = sp.csr_matrix((vals, (rows, cols)), shape=(n_states * n_actions, n_states))
    t.sum_duplicates()
    if sparse is None:
        sparse = n_states > _AUTO_SPARSE_ABOVE
    transitions = t if sparse else t.toarray().reshape(n_states, n_actions, n_states)

    terminal = []
    for raw in terminal_cells or ():
        cell = _check_cell(raw, "terminal_cells")
        if cell not in index:
            raise ValueError(f"terminal_cells: {cell} is a wall or outside the grid")
        terminal.append(index[cell])
    return TabularMDP(
        transitions,
        discount,
        initial_state_dist=initial_state_dist,
        feature_matrix=feature_matrix,
        terminal_states=terminal or None,
        state_labels=cells,
        action_labels=list(GRID_ACTIONS),
    )


def _check_cell(cell: Sequence[int], name: str) -> tuple[int, int]:
    """A ``(row, col)`` pair of integers, or an error naming ``name``."""
    if isinstance(cell, str | bytes) or not hasattr(cell, "__len__"):
        raise TypeError(f"{name}: a cell must be a (row, col) pair of integers, got {cell!r}")
    if len(cell) != 2:
        raise ValueError(f"{name}: a cell must be a (row, col) pair, got {cell!r}")
    try:
        return (_check_int(cell[0], name), _check_int(cell[1], name))
    except TypeError:
        raise TypeError(
            f"{name}: a cell must be a (row, col) pair of integers, got {cell!r}"
        ) from None
