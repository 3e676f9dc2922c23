"""GridWorlds, and the six 10×10 mazes of the thesis' Chapter 4 (Appendix A, ``IPMD.py``).

Semantics follow Appendix A (``maze_env.py``):

- coordinates are [x, y] = [column, row], row 0 at the top; state = width·row + column
  (Appendix A writes ``MAZE_H·row + column``; its mazes are square);
- actions 0 up, 1 down, 2 right, 3 left; a move off the grid leaves the agent in place;
- entering the goal pays +1, entering an obstacle pays −1 (also when a blocked move "re-enters"
  the obstacle the agent stands on), every other move 0;
- the goal is absorbing with reward 0 (``compute_Vi`` sets P[goal, goal] = 1, R = 0);
  obstacles are not absorbing in the exact model (the ``done`` flag of ``step`` is not used by
  ``compute_Vi``);
- ρ is the start state, so f(π) = Σᵢ Vⁱ_π(s₀) as ``IPMD.py`` evaluates it.

With ``continuing=True`` the goal instead sends the agent back to the start (every action,
reward 0), so the chain under any policy keeps visiting the whole path: the variant on which
the stationary distribution ρ* of Theorem 3.6 is informative.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from .._core.types import Seed
from .._core.validate import boolean, check_memory, integer, random_seed, real
from .mdp import MultiTaskMDP

__all__ = [
    "ACTIONS",
    "MOVES",
    "HELL_COORD",
    "HELL_COORD_TOTAL",
    "GOAL_COORD",
    "START_COORD",
    "state_of",
    "coords_of",
    "multitask",
    "thesis_tasks",
    "thesis_union",
    "random_mazes",
    "greedy_path",
]

ACTIONS = ("up", "down", "right", "left")
#: (dx, dy) of each action; y grows downwards as in the Tk canvas of Appendix A.
MOVES = ((0, -1), (0, 1), (1, 0), (-1, 0))

# Appendix A, IPMD.py: obstacle ("hell") coordinates [x, y] of the six tasks, and their union.
HELL_COORD = (
    ((2, 0), (2, 2), (2, 3), (2, 7), (7, 9), (7, 6), (7, 4), (7, 3), (7, 1)),
    ((2, 1), (2, 0), (2, 5), (2, 8), (7, 8), (7, 5), (7, 4), (7, 2), (7, 3)),
    ((2, 2), (2, 1), (2, 4), (2, 8), (7, 7), (7, 9), (7, 6), (7, 1), (7, 3)),
    ((2, 3), (2, 0), (2, 5), (2, 6), (2, 7), (7, 6), (7, 8), (7, 5), (7, 2)),
    ((2, 4), (2, 1), (2, 3), (2, 7), (2, 6), (7, 5), (7, 9), (7, 7), (7, 2)),
    ((2, 5), (2, 2), (2, 4), (2, 8), (2, 6), (7, 4), (7, 8), (7, 7), (7, 1)),
)
HELL_COORD_TOTAL = (
    (2, 0), (2, 1), (2, 2), (2, 3), (2, 4), (2, 5), (2, 6), (2, 7), (2, 8),
    (7, 9), (7, 8), (7, 7), (7, 6), (7, 5), (7, 4), (7, 3), (7, 2), (7, 1),
)  # fmt: skip
GOAL_COORD = (9, 9)
START_COORD = (0, 0)
THESIS_SIZE = 10


def state_of(x: int, y: int, width: int = THESIS_SIZE) -> int:
    """State index of cell [x, y] = [column, row]: width·y + x."""
    return width * y + x


def coords_of(state: int, width: int = THESIS_SIZE) -> tuple[int, int]:
    """Cell [x, y] of a state index."""
    return state % width, state // width


def _cells(name: str, cells: Iterable[Sequence[int]], width: int, height: int) -> tuple[tuple[int, int], ...]:
    out = []
    for cell in cells:
        try:
            x, y = (int(c) for c in cell)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must hold [x, y] pairs of integers, got {cell!r}") from None
        if not (0 <= x < width and 0 <= y < height):
            raise ValueError(f"{name} cell {[x, y]} lies outside the {width}×{height} grid")
        out.append((x, y))
    return tuple(out)


def multitask(
    size: int | tuple[int, int],
    obstacles: Sequence[Iterable[Sequence[int]]],
    goals: Iterable[Sequence[int]] = (GOAL_COORD,),
    start: Sequence[int] = START_COORD,
    gamma: float = 0.99,
    continuing: bool = False,
) -> MultiTaskMDP:
    """A multi-task GridWorld: shared grid, goals and start; one obstacle set per task.

    Parameters
    ----------
    size : int or (width, height)
    obstacles : sequence of N collections of [x, y] cells
        The obstacles of each task (their rewards differ; the transitions are shared).
    goals : collection of [x, y] cells
        Goal cells, shared by all tasks (they shape the shared transitions).
    start : [x, y]
        Start cell; ρ puts all its mass there.
    gamma : float
    continuing : bool
        If true the goal returns the agent to the start instead of absorbing it.
    """
    continuing = boolean("continuing", continuing)
    if np.ndim(size) == 0:  # an int (numpy's too)
        width = height = cast(int, size)
    else:
        width, height = tuple(cast(Sequence[int], size))
    if width < 1 or height < 1:
        raise ValueError(f"size must be positive, got {size!r}")
    goals = _cells("goals", goals, width, height)
    (start,) = _cells("start", [start], width, height)
    if not goals:
        raise ValueError("goals must name at least one cell")
    if start in goals:
        raise ValueError(f"start {list(start)} must not be a goal")
    task_obstacles = [set(_cells(f"obstacles[{i}]", cells, width, height)) for i, cells in enumerate(obstacles)]
    if not task_obstacles:
        raise ValueError("obstacles must give one collection of cells per task (at least one task)")
    for i, cells in enumerate(task_obstacles):
        if cells & set(goals):
            raise ValueError(f"obstacles[{i}] overlaps a goal: {sorted(cells & set(goals))}")

    n_states, n_actions = width * height, len(MOVES)
    goal_states = {state_of(x, y, width) for x, y in goals}
    start_state = state_of(*start, width)
    P = np.zeros((n_states, n_actions, n_states))
    R = np.zeros((len(task_obstacles), n_states, n_actions))
    for s in range(n_states):
        x, y = coords_of(s, width)
        for a, (dx, dy) in enumerate(MOVES):
            if s in goal_states:
                P[s, a, start_state if continuing else s] = 1.0
                continue
            nx, ny = min(max(x + dx, 0), width - 1), min(max(y + dy, 0), height - 1)
            P[s, a, state_of(nx, ny, width)] = 1.0
            for i, cells in enumerate(task_obstacles):
                R[i, s, a] = 1.0 if (nx, ny) in goals else (-1.0 if (nx, ny) in cells else 0.0)
    rho = np.zeros(n_states)
    rho[start_state] = 1.0
    return MultiTaskMDP(P, R, gamma, rho)


def thesis_tasks(gamma: float = 0.99, continuing: bool = False) -> MultiTaskMDP:
    """The six 10×10 mazes of Chapter 4 (``HELL_COORD``), start (0, 0), goal (9, 9)."""
    return multitask(THESIS_SIZE, HELL_COORD, (GOAL_COORD,), START_COORD, gamma, continuing)


def thesis_union(gamma: float = 0.99, continuing: bool = False) -> MultiTaskMDP:
    """The union maze (``HELL_COORD_TOTAL``, the last panel of Figure 4.1) as a single task."""
    return multitask(THESIS_SIZE, [HELL_COORD_TOTAL], (GOAL_COORD,), START_COORD, gamma, continuing)


def _grid(side: int, obstacles: np.ndarray, slip: float, continuing: bool, gamma: float,
          rho: str = "start") -> MultiTaskMDP:
    """The thesis' maze semantics on a side×side grid in the sparse layout: start (0, 0), goal
    (side−1, side−1), ``obstacles`` an (N, S) boolean mask per task. With probability ``slip``
    a move leaves the agent in place; the reward of (s, a) is the expected reward of the cell
    entered: (1 − slip)·r(next) + slip·r(s), with r = +1 at the goal, −1 on the task's
    obstacles, 0 elsewhere. ``rho``: "start" (all mass on (0, 0), the thesis) or "uniform"."""
    S, A = side * side, len(MOVES)
    states = np.arange(S)
    x, y = states % side, states // side
    goal, start = S - 1, 0
    rows, columns, values = [], [], []
    next_cell = np.empty((S, A), dtype=np.int64)
    for a, (dx, dy) in enumerate(MOVES):
        nx, ny = np.clip(x + dx, 0, side - 1), np.clip(y + dy, 0, side - 1)
        next_cell[:, a] = ny * side + nx
    next_cell[goal] = start if continuing else goal
    row = states[:, None] * A + np.arange(A)[None, :]
    moving = np.ones((S, A), dtype=bool)
    moving[goal] = False
    rows.append(row.ravel())
    columns.append(next_cell.ravel())
    values.append(np.where(moving, 1.0 - slip, 1.0).ravel())
    if slip > 0:
        rows.append(row[moving].ravel())
        columns.append(np.broadcast_to(states[:, None], (S, A))[moving].ravel())
        values.append(np.full(int(moving.sum()), slip))
    P = sps.coo_array((np.concatenate(values), (np.concatenate(rows), np.concatenate(columns))),
                      shape=(S * A, S)).tocsr()  # duplicates (a blocked move that slips) are summed
    cell_reward = np.where(obstacles, -1.0, 0.0)
    cell_reward[:, goal] = 1.0
    R = (1.0 - slip) * cell_reward[:, next_cell] + slip * cell_reward[:, states][:, :, None]
    R[:, goal, :] = 0.0
    if rho == "uniform":
        distribution = np.full(S, 1.0 / S)
    else:
        distribution = np.zeros(S)
        distribution[start] = 1.0
    return MultiTaskMDP(P, R, gamma, distribution)


def random_mazes(side: int, n_tasks: int, density: float = 0.15, seed: Seed = None, slip: float = 0.0,
                 continuing: bool = False, *, gamma: float = 0.99, rho: str = "start") -> MultiTaskMDP:
    """N random mazes on a side×side grid with the thesis' semantics, in the sparse layout.

    The start is (0, 0) and the goal (side−1, side−1); each task draws its own obstacles, each
    cell independently with probability ``density`` and never the start or the goal; entering
    the goal pays +1 and an obstacle −1, as in Chapter 4. ``slip`` is the probability that a
    move leaves the agent where it is (rewards are then the expected reward of the cell
    entered). ``continuing`` sends the goal back to the start. ``rho`` is the initial
    distribution: ``"start"`` (all mass on (0, 0), as in the thesis) or ``"uniform"`` over all
    states (every state then weighs in f; the scaling study uses it). Reproducible from ``seed``.
    Memory: about 16·S·A bytes for P and 8·N·S·A for R (≈ 260 MB at side = 1000, N = 6); while
    it is built, three N·S·A float arrays at once (R, a temporary and the problem's own copy), the
    N·S uniforms that place the obstacles and about 160·S·A bytes of P's triplets (240 with slip). A problem whose
    build would not fit in this machine's memory is refused up front with that estimate
    (``ValueError``; ``tests/test_input_integrity.py`` holds it to the peak measured).
    """
    side = integer("side", side, minimum=2, maximum=10**4)
    n_tasks = integer("n_tasks", n_tasks, minimum=1)
    density = real("density", density, 0.0, 1.0, open_maximum=True)
    slip = real("slip", slip, 0.0, 1.0, open_maximum=True)
    continuing = boolean("continuing", continuing)
    seed = random_seed("seed", seed)
    if not isinstance(rho, str) or rho not in ("start", "uniform"):
        raise ValueError(f"rho must be 'start' or 'uniform', got {rho!r}")
    S, A = side * side, len(MOVES)
    check_memory(f"random_mazes(side={side}, n_tasks={n_tasks})",
                 24.0 * n_tasks * S * A + 17.0 * n_tasks * S + (240.0 if slip > 0 else 160.0) * S * A)
    rng = np.random.default_rng(seed)
    obstacles = rng.random((n_tasks, S)) < density
    obstacles[:, [0, S - 1]] = False
    return _grid(side, obstacles, slip, continuing, gamma, rho)


def greedy_path(mdp: MultiTaskMDP, pi: npt.ArrayLike, start: int | None = None,
                max_steps: int | None = None) -> list[int]:
    """States visited from ``start`` (default: the mode of ρ) following argmax π and the most
    likely next state, until a state repeats or an absorbing state is reached."""
    pi = np.asarray(pi)
    state = int(np.argmax(mdp.rho)) if start is None else int(start)
    max_steps = mdp.n_states if max_steps is None else max_steps
    path = [state]
    for _ in range(max_steps):
        row = state * mdp.n_actions + int(np.argmax(pi[state]))
        if mdp.is_sparse:
            start_, end_ = mdp.P.indptr[row], mdp.P.indptr[row + 1]
            columns, values = mdp.P.indices[start_:end_], mdp.P.data[start_:end_]
            nxt = int(columns[np.lexsort((columns, -values))[0]])  # likeliest, lowest index on ties
        else:
            nxt = int(np.argmax(mdp.P_flat[row]))
        if nxt in path:
            break
        path.append(nxt)
        state = nxt
    return path
