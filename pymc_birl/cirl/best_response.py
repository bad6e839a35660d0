"""Best responses and iterated best response in finite-horizon CIRL games.

Policies here live on the game's *history tree*: a node is a start state followed by a
sequence of observed ``(a_H, a_R, s')`` steps, so a policy may depend on everything a player
has seen. That is what a best response needs: the robot's best response to a fixed human
conditions on the whole history (its belief is a function of it), and the human's best
response to that robot must anticipate how the robot reacts to every history.

- :func:`dbe_policy`: demonstration by expert, the human acting as if the robot did not
  exist (a Markov policy ``pi_H[t, s, a_H, theta]``).
- :func:`robot_best_response`: the robot's Bayes-optimal policy against a fixed human (IRL
  when the human plays DBE), by backward induction on the tree with exact posteriors.
- :func:`human_best_response`: the human's optimal policy, per ``theta``, against a fixed robot.
- :func:`iterated_best_response`: DBE, robot best response, human best response, repeat.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from pymc_birl.cirl.alpha import CIRLSolution
from pymc_birl.cirl.game import CIRLGame
from pymc_birl.cirl.reductions import check_human_policy
from pymc_birl.mdp.planning import boltzmann_policy

__all__ = [
    "GameTree",
    "dbe_policy",
    "robot_best_response",
    "human_best_response",
    "joint_value",
    "iterated_best_response",
    "IBRResult",
]

_log = logging.getLogger("pymc_birl")
_TIE = 1e-12


# ---------------------------------------------------------------------- DBE
def dbe_policy(
    game: CIRLGame,
    *,
    robot_policy: ArrayLike | None = None,
    beta: float = np.inf,
    horizon: int | None = None,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> np.ndarray:
    """Demonstration by expert: the human's optimal policy as if the robot did not exist.

    For each ``theta`` the human solves the single-agent MDP over world states in which the
    robot's behaviour is fixed to ``robot_policy`` (by default its no-op where it has one,
    else uniformly random), and acts greedily (``beta = inf``, ties split evenly) or
    Boltzmann-rationally on the optimal Q-values of that MDP, ``pi ∝ exp(beta Q*)`` (the
    likelihood BIRL assumes).

    Parameters
    ----------
    game : CIRLGame
    robot_policy : array_like, shape (S, A_R), optional
        The robot's (assumed) behaviour in the human's MDP.
    beta : float
        The human's inverse temperature (``inf``: rational).
    horizon : int, optional
        Defaults to the game's; infinite-horizon games get a stationary policy by value
        iteration to ``tol``.
    tol : float
        Stopping tolerance of that value iteration (sup-norm change of ``V``).
    max_iter : int
        Its most sweeps.

    Returns
    -------
    ndarray
        ``(H, S, A_H, K)`` for finite horizons (``[t, s, a_H, k] = pi(a_H | t, s, theta_k)``),
        ``(S, A_H, K)`` for infinite ones.

    Examples
    --------
    >>> from pymc_birl.cirl import dbe_policy, paperclip_game
    >>> game = paperclip_game([0.25, 0.75])
    >>> dbe_policy(game)[0, 0, :3].tolist()   # H at t=0: staples if theta < 1/2, else clips
    [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]
    """
    n_s, n_h, n_r, n_k = game.n_states, game.n_human_actions, game.n_robot_actions, game.n_thetas
    if robot_policy is None:
        rho = np.zeros((n_s, n_r))
        for s in range(n_s):
            noop = game.robot_noop
            if noop is not None and game.robot_action_mask[s, noop]:
                rho[s, noop] = 1.0
            else:
                avail = game.robot_action_mask[s]
                rho[s, avail] = 1.0 / avail.sum()
    else:
        rho = np.asarray(robot_policy, dtype=float)
        if rho.shape != (n_s, n_r):
            raise ValueError(f"robot_policy must have shape ({n_s}, {n_r}), got {rho.shape}")
        if np.any(rho < 0) or np.any(np.abs(rho.sum(axis=1) - 1) > 1e-8):
            raise ValueError("robot_policy rows must be probabilities")
        if np.any((rho > 0) & ~game.robot_action_mask):
            raise ValueError("robot_policy puts mass on an unavailable robot action")
    beta = float(beta)
    if np.isnan(beta) or beta < 0:
        raise ValueError(f"beta must be non-negative, got {beta}")
    # the human's MDP: reward and transitions averaged over the robot's behaviour
    r_h = np.einsum("shrk,sr->shk", game.rewards, rho)  # (S, A_H, K)
    t_h = np.einsum("shrt,sr->sht", game.transitions, rho)  # (S, A_H, S')
    mask = game.human_action_mask

    def step(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = r_h + game.discount * np.einsum("sht,tk->shk", t_h, v)  # (S, A_H, K)
        q = np.where(mask[:, :, None], q, -np.inf)
        v_new = q.max(axis=1)
        return q, v_new

    def policy(q: np.ndarray) -> np.ndarray:
        flat = np.transpose(q, (0, 2, 1)).reshape(n_s * n_k, n_h)
        # boltzmann_policy needs finite values: unavailable actions get a very low value
        finite = np.where(np.isfinite(flat), flat, np.nan)
        low = np.nanmin(finite, axis=1, keepdims=True) - 1e6 * (1 + np.nanmax(np.abs(finite)))
        flat = np.where(np.isfinite(flat), flat, low)
        p = boltzmann_policy(flat, beta)
        p = np.where(np.isfinite(np.transpose(q, (0, 2, 1)).reshape(n_s * n_k, n_h)), p, 0.0)
        p /= p.sum(axis=1, keepdims=True)
        return p.reshape(n_s, n_k, n_h).transpose(0, 2, 1)

    finite_h = horizon is not None or game.horizon is not None
    if finite_h:
        h = game.check_horizon(horizon)
        out = np.zeros((h, n_s, n_h, n_k))
        v = np.zeros((n_s, n_k))
        for t in range(h - 1, -1, -1):
            q, v = step(v)
            out[t] = policy(q)
        return out
    v = np.zeros((n_s, n_k))
    for _ in range(max_iter):
        q, v_new = step(v)
        if np.abs(v_new - v).max() <= tol:
            return policy(q)
        v = v_new
    raise RuntimeError(f"DBE value iteration did not converge in {max_iter} iterations")


# ---------------------------------------------------------------------- the history tree
class GameTree:
    """The history tree of a finite-horizon CIRL game.

    Node ``n`` has a step ``t[n]`` and a world state ``s[n]``; its children are indexed by the
    observed step ``(a_H, a_R, s')`` with available actions and ``T(s' | s, a_H, a_R) > 0``.
    Roots are the possible start states; leaves sit at ``t = horizon``.

    Parameters
    ----------
    game : CIRLGame
    horizon : int, optional
        Defaults to the game's.
    max_nodes : int
        Refuse larger trees.

    Attributes
    ----------
    t, s, parent : ndarray of int, shape (N,)
    step : ndarray of int, shape (N, 3)
        ``(a_H, a_R, s')`` that led to the node (-1 at roots).
    children : ndarray of int, shape (N, A_H, A_R, S)
        Child index, -1 where the step is impossible (and at leaves).
    roots : ndarray of int
    """

    def __init__(
        self, game: CIRLGame, *, horizon: int | None = None, max_nodes: int = 200_000
    ) -> None:
        self.game = game
        self.horizon = game.check_horizon(horizon)
        n_h, n_r, n_s = game.n_human_actions, game.n_robot_actions, game.n_states
        ts: list[int] = []
        ss: list[int] = []
        parents: list[int] = []
        steps: list[tuple[int, int, int]] = []
        children: list[np.ndarray] = []
        frontier = []
        for s0 in np.flatnonzero(game.initial_state_dist > 0):
            frontier.append(len(ts))
            ts.append(0)
            ss.append(int(s0))
            parents.append(-1)
            steps.append((-1, -1, -1))
            children.append(np.full((n_h, n_r, n_s), -1, dtype=np.int64))
        self.roots = np.asarray(frontier, dtype=np.int64)
        while frontier:
            new = []
            for n in frontier:
                if ts[n] == self.horizon:
                    continue
                s = ss[n]
                for a_h in np.flatnonzero(game.human_action_mask[s]):
                    for a_r in np.flatnonzero(game.robot_action_mask[s]):
                        for s2 in np.flatnonzero(game.transitions[s, a_h, a_r] > 0):
                            if len(ts) >= max_nodes:
                                raise ValueError(
                                    f"the history tree has more than max_nodes={max_nodes} nodes"
                                )
                            children[n][a_h, a_r, s2] = len(ts)
                            new.append(len(ts))
                            ts.append(ts[n] + 1)
                            ss.append(int(s2))
                            parents.append(n)
                            steps.append((int(a_h), int(a_r), int(s2)))
                            children.append(np.full((n_h, n_r, n_s), -1, dtype=np.int64))
            frontier = new
        self.t = np.asarray(ts, dtype=np.int64)
        self.s = np.asarray(ss, dtype=np.int64)
        self.parent = np.asarray(parents, dtype=np.int64)
        self.step = np.asarray(steps, dtype=np.int64)
        self.children = np.stack(children)
        # nodes ordered from the deepest level up, for backward induction
        self._backward = np.argsort(-self.t, kind="stable")

    @property
    def n_nodes(self) -> int:
        """Number of nodes ``N``."""
        return int(self.t.size)

    def markov_human(self, human_policy: ArrayLike) -> np.ndarray:
        """A Markov human policy ``(S, A_H, K)`` or ``(H, S, A_H, K)`` on the tree's nodes.

        Parameters
        ----------
        human_policy : array_like, shape (S, A_H, K) or (H, S, A_H, K)
            ``pi_H(a_H | s, theta)``, stationary or time-indexed.

        Returns
        -------
        ndarray, shape (N, A_H, K)
            Leaves get zeros.
        """
        pi = check_human_policy(self.game, human_policy, horizon=self.horizon)
        out = np.zeros((self.n_nodes, self.game.n_human_actions, self.game.n_thetas))
        inner = self.t < self.horizon
        if pi.ndim == 3:
            out[inner] = pi[self.s[inner]]
        else:
            out[inner] = pi[self.t[inner], self.s[inner]]
        return out

    def _solution_beliefs(self, solution: CIRLSolution) -> np.ndarray:
        game = self.game
        beliefs = np.zeros((self.n_nodes, game.n_thetas))
        for n in np.argsort(self.t, kind="stable"):
            p = self.parent[n]
            if p < 0:
                beliefs[n] = game.prior
            else:
                a_h = self.step[n, 0]
                beliefs[n] = solution.update_belief(self.t[p], self.s[p], beliefs[p], a_h)
        return beliefs

    def robot_from_solution(self, solution: CIRLSolution) -> np.ndarray:
        """The robot policy of a :class:`~pymc_birl.cirl.CIRLSolution` on the tree's nodes.

        The robot tracks its belief along each history with the solution's own human model
        (the likelihood of the vector it acts on) and plays ``solution.robot_action``.

        Parameters
        ----------
        solution : CIRLSolution
            A solution of the tree's game.

        Returns
        -------
        ndarray, shape (N, A_R)
            One-hot rows (zeros at leaves).
        """
        beliefs = self._solution_beliefs(solution)
        out = np.zeros((self.n_nodes, self.game.n_robot_actions))
        for n in np.flatnonzero(self.t < self.horizon):
            out[n, solution.robot_action(self.t[n], self.s[n], beliefs[n])] = 1.0
        return out

    def human_from_solution(self, solution: CIRLSolution) -> np.ndarray:
        """The human policy of a :class:`~pymc_birl.cirl.CIRLSolution` on the tree's nodes.

        Parameters
        ----------
        solution : CIRLSolution
            A solution of the tree's game.

        Returns
        -------
        ndarray, shape (N, A_H, K)
            ``solution.human_policy`` at the robot's belief of each node (zeros at leaves).
        """
        beliefs = self._solution_beliefs(solution)
        out = np.zeros((self.n_nodes, self.game.n_human_actions, self.game.n_thetas))
        for n in np.flatnonzero(self.t < self.horizon):
            out[n] = solution.human_policy(self.t[n], self.s[n], beliefs[n])
        return out


def _check_tree_policy(
    tree: GameTree, policy: ArrayLike, n_a: int, name: str, k: int | None
) -> np.ndarray:
    p = np.asarray(policy, dtype=float)
    want = (tree.n_nodes, n_a) if k is None else (tree.n_nodes, n_a, k)
    if p.shape != want:
        raise ValueError(f"{name} must have shape {want} (nodes first), got {p.shape}")
    return p


def _expected_step(
    tree: GameTree, n: int, v: np.ndarray, pi_h: np.ndarray, rho: np.ndarray
) -> np.ndarray:
    """sum over (a_H, a_R) of pi_H rho [R + gamma sum_s' T V(child)], per theta."""
    game = tree.game
    s = tree.s[n]
    out = np.zeros(game.n_thetas)
    for a_h in np.flatnonzero(pi_h.sum(axis=1) > 0):
        for a_r in np.flatnonzero(rho > 0):
            q = game.rewards[s, a_h, a_r].copy()
            for s2 in np.flatnonzero(game.transitions[s, a_h, a_r] > 0):
                q += (
                    game.discount
                    * game.transitions[s, a_h, a_r, s2]
                    * v[tree.children[n, a_h, a_r, s2]]
                )
            out += rho[a_r] * pi_h[a_h] * q
    return out


def joint_value(tree: GameTree, human_policy: ArrayLike, robot_policy: ArrayLike) -> float:
    """Expected return of a policy pair on the history tree, averaged over the prior.

    Parameters
    ----------
    tree : GameTree
        The game's history tree.
    human_policy : array_like, shape (N, A_H, K)
        ``pi_H(a_H | node, theta)``.
    robot_policy : array_like, shape (N, A_R)
        ``pi_R(a_R | node)``.

    Returns
    -------
    float
        ``E_theta~P0 E[sum_t gamma^t R]`` from the start distribution.
    """
    game = tree.game
    pi_h = _check_tree_policy(
        tree, human_policy, game.n_human_actions, "human_policy", game.n_thetas
    )
    rho = _check_tree_policy(tree, robot_policy, game.n_robot_actions, "robot_policy", None)
    v = np.zeros((tree.n_nodes, game.n_thetas))
    for n in tree._backward:
        if tree.t[n] < tree.horizon:
            v[n] = _expected_step(tree, n, v, pi_h[n], rho[n])
    init = game.initial_state_dist
    return float(sum(init[tree.s[r]] * game.prior @ v[r] for r in tree.roots))


def robot_best_response(tree: GameTree, human_policy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The robot's Bayes-optimal policy against a fixed human policy on the history tree.

    At each node the robot's belief is the exact posterior given the history,
    ``b(theta) ∝ P0(theta) prod pi_H(a_H | node, theta)`` (an off-path history, of
    probability zero, keeps the last belief), and backward induction picks the action
    maximising the expected return under it (ties: the lowest index).

    Parameters
    ----------
    tree : GameTree
    human_policy : array_like, shape (N, A_H, K)
        For instance ``tree.markov_human(dbe_policy(game))``.

    Returns
    -------
    robot_policy : ndarray, shape (N, A_R)
        One-hot rows.
    beliefs : ndarray, shape (N, K)
        The robot's belief at each node.
    """
    game = tree.game
    pi_h = _check_tree_policy(
        tree, human_policy, game.n_human_actions, "human_policy", game.n_thetas
    )
    beliefs = np.zeros((tree.n_nodes, game.n_thetas))
    for n in np.argsort(tree.t, kind="stable"):
        p = tree.parent[n]
        if p < 0:
            beliefs[n] = game.prior
            continue
        w = beliefs[p] * pi_h[p, tree.step[n, 0]]
        beliefs[n] = w / w.sum() if w.sum() > 0 else beliefs[p]
    rho = np.zeros((tree.n_nodes, game.n_robot_actions))
    v = np.zeros((tree.n_nodes, game.n_thetas))
    for n in tree._backward:
        if tree.t[n] >= tree.horizon:
            continue
        best, best_q = None, None
        for a_r in np.flatnonzero(game.robot_action_mask[tree.s[n]]):
            one = np.zeros(game.n_robot_actions)
            one[a_r] = 1.0
            q = _expected_step(tree, n, v, pi_h[n], one)
            val = beliefs[n] @ q
            if best is None or val > best + _TIE * max(1.0, abs(best)):
                best, best_q, a_best = val, q, a_r
        rho[n, a_best] = 1.0
        v[n] = best_q
    return rho, beliefs


def human_best_response(
    tree: GameTree, robot_policy: ArrayLike, *, beta: float = np.inf
) -> np.ndarray:
    """The human's optimal policy, for each ``theta``, against a fixed robot policy.

    Parameters
    ----------
    tree : GameTree
    robot_policy : array_like, shape (N, A_R)
        For instance from :func:`robot_best_response` or ``tree.robot_from_solution``.
    beta : float
        ``inf`` (default): the exact best response (ties: the lowest action index); a
        finite value gives the Boltzmann response ``∝ exp(beta Q)`` to the robot, with ``Q``
        the human's action values under that same Boltzmann behaviour later on.

    Returns
    -------
    ndarray, shape (N, A_H, K)
    """
    game = tree.game
    rho = _check_tree_policy(tree, robot_policy, game.n_robot_actions, "robot_policy", None)
    n_h, n_k = game.n_human_actions, game.n_thetas
    out = np.zeros((tree.n_nodes, n_h, n_k))
    v = np.zeros((tree.n_nodes, n_k))
    for n in tree._backward:
        if tree.t[n] >= tree.horizon:
            continue
        avail = np.flatnonzero(game.human_action_mask[tree.s[n]])
        q = np.zeros((avail.size, n_k))
        for j, a_h in enumerate(avail):
            one = np.zeros((n_h, n_k))
            one[a_h] = 1.0
            q[j] = _expected_step(tree, n, v, one, rho[n])
        if np.isinf(beta):
            p = np.zeros_like(q)
            p[np.argmax(q, axis=0), np.arange(n_k)] = 1.0
        else:
            p = boltzmann_policy(q.T, beta).T
        out[n, avail] = p
        v[n] = (p * q).sum(axis=0)
    return out


# ---------------------------------------------------------------------- IBR
@dataclass
class IBRResult:
    """The outcome of :func:`iterated_best_response`.

    Attributes
    ----------
    human_policy, robot_policy : ndarray
        The final pair on the tree's nodes.
    values : list of dict
        Per round: ``robot_br`` (value of the current human with the robot's best response)
        and ``human_br`` (after the human's best response to that robot).
    converged : bool
        Whether the human's policy stopped changing.
    tree : GameTree
    """

    human_policy: np.ndarray = field(repr=False)
    robot_policy: np.ndarray = field(repr=False)
    values: list[dict[str, float]]
    converged: bool
    tree: GameTree = field(repr=False)

    @property
    def value(self) -> float:
        """The joint value of the final pair."""
        return self.values[-1]["human_br"]


def iterated_best_response(
    game: CIRLGame,
    *,
    human_start: ArrayLike | None = None,
    max_iter: int = 20,
    horizon: int | None = None,
    tree: GameTree | None = None,
) -> IBRResult:
    """Iterated best response: DBE, robot best response, human best response, repeat.

    Every best response weakly raises the common payoff, so the values never decrease;
    the iteration stops when the human's policy repeats.

    Parameters
    ----------
    game : CIRLGame
        Finite horizon.
    human_start : array_like, optional
        The first human policy: Markov ``(S, A_H, K)`` / ``(H, S, A_H, K)`` or on the tree's
        nodes ``(N, A_H, K)``; default :func:`dbe_policy`.
    max_iter : int
        Rounds at most.
    horizon : int, optional
        Defaults to the game's (ignored when ``tree`` is given).
    tree : GameTree, optional
        Reuse an existing tree.

    Returns
    -------
    IBRResult

    Examples
    --------
    >>> from pymc_birl.cirl import iterated_best_response, paperclip_game
    >>> res = iterated_best_response(paperclip_game(5))     # theta in {0.1, 0.3, ..., 0.9}
    >>> [(round(v["robot_br"], 2), round(v["human_br"], 2)) for v in res.values]
    [(68.41, 69.08), (69.08, 69.08)]
    >>> res.converged
    True
    """
    tree = GameTree(game, horizon=horizon) if tree is None else tree
    if human_start is None:
        human_start = dbe_policy(game, horizon=tree.horizon)
    hs = np.asarray(human_start, dtype=float)
    if hs.shape[0] == tree.n_nodes and hs.ndim == 3:
        pi_h = hs
    else:
        pi_h = tree.markov_human(hs)
    values: list[dict[str, float]] = []
    converged = False
    rho = None
    for it in range(max_iter):
        rho, _ = robot_best_response(tree, pi_h)
        v_r = joint_value(tree, pi_h, rho)
        new_h = human_best_response(tree, rho)
        v_h = joint_value(tree, new_h, rho)
        values.append({"robot_br": v_r, "human_br": v_h})
        _log.debug("IBR round %d: %.6g -> %.6g", it, v_r, v_h)
        same = np.array_equal(new_h, pi_h)
        pi_h = new_h
        if same:
            converged = True
            break
    assert rho is not None
    return IBRResult(pi_h, rho, values, converged, tree)
