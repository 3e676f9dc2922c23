"""Generated multi-task MDPs in the sparse layout, reproducible from a seed.

``garnet`` builds the random sparse MDPs of Archibald et al. (1995), "Generalized Average
Reward Non-stationary Environment Test-bench": every (s, a) has ``branching`` distinct
successors with random probabilities; here each of N tasks gets its own rewards. The thesis'
mazes at any size are :func:`ipmd.gridworld.random_mazes`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from .._core.types import Seed
from .._core.validate import check_memory, integer, random_seed, real
from .mdp import MultiTaskMDP

__all__ = ["garnet"]


def garnet(n_states: int, n_actions: int, branching: int, n_tasks: int, seed: Seed = None, *,
           gamma: float = 0.9) -> MultiTaskMDP:
    """A Garnet multi-task MDP: ``branching`` distinct successors per (s, a), chosen uniformly,
    with probabilities from a flat Dirichlet; rewards ℛⁱ(s, a) uniform in [0, 1] (the thesis'
    assumption), independent across tasks; ρ uniform. P is (S·A, S) CSR with S·A·branching
    non-zeros: about 12 bytes each, plus 8·N·S·A bytes for R. While it is built, about ten
    (S·A, branching) arrays of 8 bytes (the successors, their sorted copy, the weights, the
    order, the CSR's data and indices and the problem's copies of them) and three N·S·A float
    arrays (R, the problem's own copy and a temporary) are held at once: a problem whose build
    would not fit in this machine's memory is refused up front with that estimate
    (``ValueError``; ``tests/test_input_integrity.py`` holds it to the peak measured)."""
    n_states = integer("n_states", n_states, minimum=1)
    n_actions = integer("n_actions", n_actions, minimum=1)
    branching = integer("branching", branching, minimum=1, maximum=n_states)
    n_tasks = integer("n_tasks", n_tasks, minimum=1)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    seed = random_seed("seed", seed)
    rows = n_states * n_actions
    check_memory(f"garnet(n_states={n_states}, n_actions={n_actions}, branching={branching}, n_tasks={n_tasks})",
                 80.0 * rows * branching + 16.0 * rows + 24.0 * n_tasks * rows + 8.0 * n_states)
    rng = np.random.default_rng(seed)
    successors = rng.integers(n_states, size=(rows, branching))
    while True:  # redraw the rows that picked a successor twice (rare unless branching ~ S)
        ordered = np.sort(successors, axis=1)
        repeated: npt.NDArray[np.intp] | list[int] = (
            np.flatnonzero((ordered[:, 1:] == ordered[:, :-1]).any(axis=1)) if branching > 1 else [])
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
