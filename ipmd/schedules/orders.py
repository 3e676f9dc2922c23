"""Task orders for step [1] of Algorithm 3.1 ("Draw i ∈ {1, …, N}"), and Assumption 1.

Assumption 1: for a given τ ≥ N, every task is drawn at least once in every window [k − τ, k).
Tasks are numbered 0, …, N − 1 in the package (the thesis numbers them 1, …, N).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

from .._core.types import IntArray
from .._core.validate import integer

__all__ = ["ORDERS", "TAU_ORDERS", "task_sequence", "realised_tau"]

ORDERS = ("cyclic", "random", "shuffled", "bounded", "block")
#: The orders that take ``tau``.
TAU_ORDERS = ("bounded", "block")

#: What the solvers take as a task order: one of :data:`ORDERS`, or K task indices.
OrderLike: TypeAlias = str | Sequence[int] | npt.ArrayLike


def task_sequence(order: OrderLike, n_tasks: int, iterations: int,
                  rng: np.random.Generator, tau: int | None = None) -> IntArray:
    """The task drawn at each iteration k = 0, …, K − 1, as an int array (K,).

    ``order`` is one of

    - ``"cyclic"``: 0, 1, …, N−1, 0, 1, … (the thesis' experiment; satisfies Assumption 1 with τ = N);
    - ``"random"``: i.i.d. uniform (satisfies Assumption 1 for no finite τ, only with high probability);
    - ``"shuffled"``: a fresh uniformly random permutation of the N tasks in each pass (τ ≤ 2N − 1);
    - ``"bounded"``: random, but every task at least once in every window of ``tau`` iterations
      (Assumption 1 with that τ). At each k the task is uniform over the tasks whose choice keeps
      the schedule feasible (earliest-deadline-first feasibility), so the constraint never binds
      more than it must;
    - ``"block"``: blocks of ``tau`` iterations (a multiple of N), each a fresh uniformly random
      arrangement of every task exactly tau/N times: the block orders of the repaired Theorem
      3.6 (``bounds.repaired(..., order="block")``, ``docs/theorem_3_6.md``). τ = N is
      ``"shuffled"``; a task may wait up to 2τ − 2τ/N iterations across a block boundary;
    - an explicit sequence of K task indices.

    ``rng`` must be a ``numpy.random.Generator`` (build it from a seed, checked by name, with
    ``default_rng``); ``n_tasks`` and ``iterations`` positive integers.
    """
    n_tasks = integer("n_tasks", n_tasks, minimum=1)
    iterations = integer("iterations", iterations, minimum=1)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(order, str):
        if order not in ORDERS:
            raise ValueError(f"order must be one of {ORDERS} or a sequence of task indices, got {order!r}")
        if tau is not None and order not in TAU_ORDERS:
            raise ValueError(f"tau is only used with order in {TAU_ORDERS}, got tau={tau!r} with order={order!r}")
        if order == "cyclic":
            return np.arange(iterations) % n_tasks
        if order == "random":
            return rng.integers(n_tasks, size=iterations)
        if order == "shuffled":
            passes = -(-iterations // n_tasks)
            return rng.permuted(np.tile(np.arange(n_tasks), (passes, 1)), axis=1).ravel()[:iterations]
        if order == "block":
            return _block(n_tasks, iterations, rng, tau)
        return _bounded(n_tasks, iterations, rng, tau)
    if isinstance(order, Sequence) or isinstance(order, np.ndarray):
        tasks = np.asarray(order)
        if tasks.ndim != 1 or tasks.shape[0] != iterations:
            raise ValueError(
                f"an explicit order must be a 1-D sequence of {iterations} task indices "
                f"(one per iteration), got shape {tasks.shape}"
            )
        if tasks.size and not np.issubdtype(tasks.dtype, np.integer):
            raise TypeError(f"an explicit order must hold integer task indices, got dtype {tasks.dtype}")
        if tasks.size and (tasks.min() < 0 or tasks.max() >= n_tasks):
            raise ValueError(f"task indices in order must lie in [0, {n_tasks - 1}], got {tasks.min()}..{tasks.max()}")
        return tasks.astype(np.intp)
    raise TypeError(f"order must be a string or a sequence of task indices, got {type(order).__name__}")


def _bounded(n_tasks: int, iterations: int, rng: np.random.Generator, tau: int | None) -> IntArray:
    if tau is None:
        raise ValueError("order='bounded' needs tau, the window of Assumption 1")
    tau = integer("tau", tau)
    if tau < n_tasks:
        raise ValueError(f"tau must be >= n_tasks = {n_tasks} (Assumption 1), got {tau}")
    tau = min(int(tau), iterations + 1)  # a window longer than the run constrains nothing more
    # deadline[i]: the last iteration at which task i may next be drawn.
    deadline = np.full(n_tasks, tau - 1)
    positions = np.arange(n_tasks)
    tasks = np.empty(iterations, dtype=np.intp)
    uniforms = rng.random(iterations)
    for k in range(iterations):
        by_deadline = np.sort(deadline)
        # Feasible now iff sorted deadlines d_(j) ≥ k + j (j = 0-based); drawing a task frees
        # one slot, so any task with deadline ≤ the first tight deadline keeps it feasible.
        tight = np.flatnonzero(by_deadline == k + positions)
        limit = by_deadline[tight[0]] if tight.size else by_deadline[-1]
        candidates = np.flatnonzero(deadline <= limit)
        task = candidates[int(uniforms[k] * candidates.size)]
        tasks[k] = task
        deadline[task] = k + tau
    return tasks


def _block(n_tasks: int, iterations: int, rng: np.random.Generator, tau: int | None) -> IntArray:
    if tau is None:
        raise ValueError("order='block' needs tau, the block length (a multiple of n_tasks)")
    tau = integer("tau", tau, minimum=n_tasks)
    if tau % n_tasks:
        raise ValueError(f"tau must be a multiple of n_tasks = {n_tasks} for order='block', got {tau}")
    blocks = -(-iterations // tau)
    block = np.repeat(np.arange(n_tasks), tau // n_tasks)
    return rng.permuted(np.tile(block, (blocks, 1)), axis=1).ravel()[:iterations]


def realised_tau(tasks: np.ndarray, n_tasks: int) -> int:
    """The smallest τ for which ``tasks`` satisfies Assumption 1 on its own horizon.

    That is one more than the longest run of consecutive iterations (counting from the start
    and up to the end of the run) in which some task is not drawn. A task never drawn gives
    K + 1. Cyclic order gives N.
    """
    tasks = np.asarray(tasks)
    K = tasks.shape[0]
    longest = 0
    for task in range(n_tasks):
        draws = np.flatnonzero(tasks == task)
        edges = np.concatenate(([-1], draws, [K]))
        longest = max(longest, int(np.max(np.diff(edges))) - 1)
    return longest + 1
