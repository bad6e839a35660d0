"""Independent reference computations for the CIRL tests (no alpha vectors, no pruning)."""

from __future__ import annotations

import itertools

import numpy as np


def _key(t, s, b):
    return (t, s, tuple(np.round(b, 12)))


def brute_force_value(game, *, horizon=None):
    """Optimal value by exact belief recursion over every coordinator action (delta_H, a_R).

    ``V_t(s, b) = max_{delta, a_R} sum_theta b R(s, delta(theta), a_R; theta)
    + gamma sum_{a_H, s'} P(a_H | b, delta) T(s' | s, a_H, a_R) V_{t+1}(s', b_{a_H})`` with
    ``b_{a_H}(theta) ∝ b(theta) 1[delta(theta) = a_H]``.
    """
    h = game.horizon if horizon is None else horizon
    n_k = game.n_thetas
    memo = {}

    def v(t, s, b):
        if t == h:
            return 0.0
        key = _key(t, s, b)
        if key in memo:
            return memo[key]
        avail_h = np.flatnonzero(game.human_action_mask[s])
        avail_r = np.flatnonzero(game.robot_action_mask[s])
        best = -np.inf
        for a_r in avail_r:
            for rule in itertools.product(avail_h, repeat=n_k):
                rule = np.asarray(rule)
                total = sum(b[k] * game.rewards[s, rule[k], a_r, k] for k in range(n_k))
                for a_h in set(rule.tolist()):
                    w = b * (rule == a_h)
                    p = w.sum()
                    if p <= 0:
                        continue
                    b2 = w / p
                    for s2 in range(game.n_states):
                        ps = game.transitions[s, a_h, a_r, s2]
                        if ps > 0:
                            total += game.discount * p * ps * v(t + 1, s2, b2)
                best = max(best, total)
        memo[key] = best
        return best

    init = game.initial_state_dist
    return sum(init[s] * v(0, s, game.prior) for s in range(game.n_states) if init[s] > 0)


def fixed_human_value(game, human_policy, *, horizon=None):
    """The robot's best-response value to a fixed human by exact belief recursion."""
    h = game.horizon if horizon is None else horizon
    pi_all = np.asarray(human_policy, dtype=float)
    memo = {}

    def pol(t, s):
        return pi_all[t, s] if pi_all.ndim == 4 else pi_all[s]

    def v(t, s, b):
        if t == h:
            return 0.0
        key = _key(t, s, b)
        if key in memo:
            return memo[key]
        pi = pol(t, s)
        best = -np.inf
        for a_r in np.flatnonzero(game.robot_action_mask[s]):
            total = 0.0
            for a_h in range(game.n_human_actions):
                w = b * pi[a_h]
                p = w.sum()
                if p <= 0:
                    continue
                total += float(w @ game.rewards[s, a_h, a_r])
                b2 = w / p
                for s2 in range(game.n_states):
                    ps = game.transitions[s, a_h, a_r, s2]
                    if ps > 0:
                        total += game.discount * p * ps * v(t + 1, s2, b2)
            best = max(best, total)
        memo[key] = best
        return best

    init = game.initial_state_dist
    return sum(init[s] * v(0, s, game.prior) for s in range(game.n_states) if init[s] > 0)


def plan_enumeration_value(game, *, beta=np.inf, horizon=None):
    """Optimal value by enumerating every robot conditional plan explicitly.

    A plan at ``(t, s)`` is a robot action and one sub-plan per observation ``(a_H, s')``;
    its value for each ``theta`` comes from the human acting, at each step, rationally
    (``beta = inf``: the max) or Boltzmann-rationally on the plan's action values.
    """
    h = game.horizon if horizon is None else horizon
    n_h, n_k = game.n_human_actions, game.n_thetas

    def plans(t, s):
        """All plan value vectors (list of (K,) arrays) at (t, s)."""
        if t == h:
            return [np.zeros(n_k)]
        avail_h = np.flatnonzero(game.human_action_mask[s])
        out = []
        for a_r in np.flatnonzero(game.robot_action_mask[s]):
            obs = [
                (a_h, s2)
                for a_h in avail_h
                for s2 in range(game.n_states)
                if game.transitions[s, a_h, a_r, s2] > 0
            ]
            subs = {s2: plans(t + 1, s2) for s2 in {o[1] for o in obs}}
            for choice in itertools.product(*[range(len(subs[s2])) for _, s2 in obs]):
                q = np.full((n_h, n_k), -np.inf)
                for a_h in avail_h:
                    q[a_h] = game.rewards[s, a_h, a_r]
                for (a_h, s2), c in zip(obs, choice, strict=True):
                    q[a_h] = (
                        q[a_h] + game.discount * game.transitions[s, a_h, a_r, s2] * subs[s2][c]
                    )
                qa = q[avail_h]
                if np.isinf(beta):
                    out.append(qa.max(axis=0))
                else:
                    z = beta * (qa - qa.max(axis=0))
                    p = np.exp(z) / np.exp(z).sum(axis=0)
                    out.append((p * qa).sum(axis=0))
        return out

    init = game.initial_state_dist
    return sum(
        init[s] * max(game.prior @ v for v in plans(0, s))
        for s in range(game.n_states)
        if init[s] > 0
    )
