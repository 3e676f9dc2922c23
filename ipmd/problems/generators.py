"""Generated multi-task MDPs in the sparse layout, reproducible from a seed.

``garnet`` builds the random sparse MDPs of Archibald et al. (1995), "Generalized Average
Reward Non-stationary Environment Test-bench": every (s, a) has ``branching`` distinct
successors with random probabilities; here each of N tasks gets its own rewards. The thesis'
mazes at any size are :func:`ipmd.gridworld.random_mazes`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps

from .._core.validate import integer, real
from .mdp import MultiTaskMDP

__all__ = ["garnet"]


def garnet(n_states: int, n_actions: int, branching: int, n_tasks: int, seed=None, *,
           gamma: float = 0.9) -> MultiTaskMDP:
    """A Garnet multi-task MDP: ``branching`` distinct successors per (s, a), chosen uniformly,
    with probabilities from a flat Dirichlet; rewards ℛⁱ(s, a) uniform in [0, 1] (the thesis'
    assumption), independent across tasks; ρ uniform. P is (S·A, S) CSR with S·A·branching
    non-zeros: about 12 bytes each, plus 8·N·S·A bytes for R."""
    n_states = integer("n_states", n_states, minimum=1)
    n_actions = integer("n_actions", n_actions, minimum=1)
    branching = integer("branching", branching, minimum=1, maximum=n_states)
    n_tasks = integer("n_tasks", n_tasks, minimum=1)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    rng = np.random.default_rng(seed)
    rows = n_states * n_actions
    successors = rng.integers(n_states, size=(rows, branching))
    while True:  # redraw the rows that picked a successor twice (rare unless branching ~ S)
        ordered = np.sort(successors, axis=1)
        repeated = np.flatnonzero((ordered[:, 1:] == ordered[:, :-1]).any(axis=1)) if branching > 1 else []
        if len(repeated) == 0:
            break
        successors[repeated] = np.stack([rng.choice(n_states, branching, replace=False) for _ in repeated])
    weights = rng.exponential(size=(rows, branching))  # normalised: a flat Dirichlet
    weights /= weights.sum(axis=1, keepdims=True)
    order = np.argsort(successors, axis=1)
    P = sps.csr_array((np.take_along_axis(weights, order, axis=1).ravel(),
                       np.take_along_axis(successors, order, axis=1).ravel(),
                       np.arange(0, rows * branching + 1, branching)), shape=(rows, n_states))
    R = rng.random((n_tasks, n_states, n_actions))
    return MultiTaskMDP(P, R, gamma, np.full(n_states, 1.0 / n_states))
