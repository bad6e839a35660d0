"""Small synthetic MDPs for tests and benchmarks: chains and Garnet-style random MDPs."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pymc_birl.mdp.tabular import TabularMDP, _check_bool, _check_int, _check_real, _make_rng

__all__ = ["chain", "random_mdp"]


def chain(n_states: int, *, slip: float = 0.1, discount: float = 0.9) -> TabularMDP:
    """A chain of states with actions ``left`` and ``right``.

    The intended move succeeds with probability ``1 - slip``; otherwise the agent moves the
    other way. Moves off either end stay put.

    Parameters
    ----------
    n_states : int
        The length of the chain, at least 1.
    slip : float
        The probability, in ``[0, 1]``, of moving the other way.
    discount : float
        gamma.

    Returns
    -------
    TabularMDP
        Dense, with actions ``["left", "right"]``.

    Examples
    --------
    >>> from pymc_birl import envs
    >>> envs.chain(5).transition_matrix[0, 1].round(2).tolist()
    [0.1, 0.9, 0.0, 0.0, 0.0]
    """
    n_states = _check_int(n_states, "n_states", minimum=1)
    slip = _check_real(slip, "slip")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must lie in [0, 1], got {slip}")
    t = np.zeros((n_states, 2, n_states))
    for s in range(n_states):
        left, right = max(s - 1, 0), min(s + 1, n_states - 1)
        t[s, 0, left] += 1.0 - slip
        t[s, 0, right] += slip
        t[s, 1, right] += 1.0 - slip
        t[s, 1, left] += slip
    return TabularMDP(t, discount, action_labels=["left", "right"])


def random_mdp(
    n_states: int,
    n_actions: int,
    branching: int,
    *,
    rng: np.random.Generator | int | None = None,
    discount: float = 0.9,
    sparse: bool = True,
) -> TabularMDP:
    """A Garnet-style random MDP: each (s, a) reaches ``branching`` distinct next states.

    Next states are drawn uniformly without replacement and their probabilities from a flat
    Dirichlet, so the transition matrix has ``S * A * branching`` nonzeros.

    Parameters
    ----------
    n_states, n_actions : int
        The sizes ``S`` and ``A``.
    branching : int
        The number of next states of each ``(s, a)``, in ``[1, S]``.
    rng : numpy Generator or seed, optional
        Randomness of the next states and their probabilities.
    discount : float
        gamma.
    sparse : bool
        Store the transitions as a sparse matrix (else dense ``(S, A, S)``).

    Returns
    -------
    TabularMDP
        The random MDP.

    Examples
    --------
    >>> from pymc_birl import envs
    >>> mdp = envs.random_mdp(50, 3, 4, rng=0)
    >>> mdp.n_transitions
    600
    """
    n_states = _check_int(n_states, "n_states", minimum=1)
    n_actions = _check_int(n_actions, "n_actions", minimum=1)
    branching = _check_int(branching, "branching")
    sparse = _check_bool(sparse, "sparse")
    if not 1 <= branching <= n_states:
        raise ValueError(f"branching must lie in [1, n_states={n_states}], got {branching}")
    # the discount is checked before any drawing (TabularMDP would check it only at the end)
    discount = _check_real(discount, "discount")
    if not 0.0 <= discount < 1.0:
        raise ValueError(f"discount must lie in [0, 1), got {discount}")
    gen = _make_rng(rng)
    n_rows = n_states * n_actions
    cols = np.stack([gen.choice(n_states, size=branching, replace=False) for _ in range(n_rows)])
    probs = gen.dirichlet(np.ones(branching), size=n_rows)
    t = sp.csr_matrix(
        (probs.ravel(), (np.repeat(np.arange(n_rows), branching), cols.ravel())),
        shape=(n_rows, n_states),
    )
    if not sparse:
        t = t.toarray().reshape(n_states, n_actions, n_states)
    return TabularMDP(t, discount)
