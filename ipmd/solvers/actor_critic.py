"""The actor-critic method (Algorithm 2.3) with tasks drawn by the IPMD order."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from tqdm.auto import tqdm

from .._core.compiled import COMPILED, actor_critic_steps, sequence, uniforms
from .._core.types import Seed
from .._core.validate import integer, progress_disable, random_seed
from ..evaluation.exact import Evaluator
from ..evaluation.mirror import LOG_FLOOR
from ..problems.mdp import MultiTaskMDP
from ..sampling.estimators import StepTable, TransitionModel, check_exploration, visit_schedule
from ..schedules import steps as _steps
from ..schedules.orders import OrderLike, realised_tau, task_sequence
from ..schedules.steps import StepLike
from .descent import solver_arguments
from .run import Run

__all__ = ["actor_critic", "default_records", "grid_record_every", "LOG_RECORDS", "TRANSITIONS_PER_RECORD",
           "MAX_RECORDS"]

#: By default f is recorded at most this many times per run, at updates spaced evenly in log k
#: (:func:`default_records`), as many as the sweeps keep with ``record = "log"``.
LOG_RECORDS = 200
#: ... and at most once per this many transitions: an exact evaluation of f costs about 260
#: transitions on the thesis' mazes (0.15 ms against 0.6 µs), so the default records take about 5%
#: of a run (benchmarks/bench_actor_critic.py).
TRANSITIONS_PER_RECORD = 5_000
#: The grid of :func:`grid_record_every` evaluates f at most this many times per run.
MAX_RECORDS = 10_000

#: Every this many updates the log-policy is normalised in place (on a schedule of its own, so
#: that what is recorded never changes the run): its entries stay within q_max·Σα of [LOG_FLOOR, 0].
_REBASE = 4096

#: The longest run of transitions in one call of the compiled loop: where to stop between two
#: records changes nothing in the run (tested), and ``critic_step``'s table β(1), β(2), … is
#: filled, one Python call per count, only up to the largest visit count plus this.
_SEGMENT = 65_536


def grid_record_every(iterations: int) -> int:
    """⌈K / 10⁴⌉ (:data:`MAX_RECORDS` = 10⁴), the ``record_every`` that records f at most 10⁴
    times on an even grid, and after every update up to K = 10⁴: the default of
    :func:`actor_critic` before its records were spaced in log k, and what the sweep engine asks
    for (its tables' ``k`` and ``k_to_*`` lie on this grid)."""
    iterations = integer("iterations", iterations, minimum=1)
    return -(-iterations // MAX_RECORDS)


def default_records(iterations: int) -> np.ndarray:
    """The updates after which :func:`actor_critic` records f by default, increasing, (J,) int:
    k_j = ⌊K^{j/(J−1)}⌋ for j = 0, …, J − 1, points spaced evenly in log k from 1 to K, with
    J = min(200, max(2, ⌈K/5,000⌉)), without repeats (fewer than J where K is small against
    J; every update when K ≤ J). The floors are exact (integer arithmetic, the same on every
    machine). At most :data:`LOG_RECORDS` evaluations of f per run and one per
    :data:`TRANSITIONS_PER_RECORD` transitions, so that recording costs a small share of the run
    (about 5% on the thesis' mazes at K = 10⁵ and 10⁶; benchmarks/bench_actor_critic.py)."""
    iterations = integer("iterations", iterations, minimum=1)
    points = min(LOG_RECORDS, max(2, -(-iterations // TRANSITIONS_PER_RECORD)))
    if iterations <= points:
        return np.arange(1, iterations + 1)
    degree = points - 1
    spaced = []
    for j in range(points):
        power = iterations**j  # k_j is the largest k with k^(J−1) ≤ K^j
        k = max(1, math.floor(iterations ** (j / degree)))  # within one or two of it, in floating point
        while (k + 1) ** degree <= power:
            k += 1
        while k**degree > power:
            k -= 1
        spaced.append(k)
    return np.unique(np.array(spaced, dtype=np.int64))


def _recorded_updates(iterations: int, record_every: int) -> np.ndarray:
    """The updates after which :func:`actor_critic` records f: r, 2r, …, and K if r does not
    divide K (the final policy is always recorded)."""
    updates = np.arange(record_every, iterations + 1, record_every)
    if updates.size == 0 or updates[-1] != iterations:
        updates = np.append(updates, iterations)
    return updates


def actor_critic(
    mdp: MultiTaskMDP,
    iterations: int,
    step: StepLike,
    order: OrderLike = "cyclic",
    seed: Seed = None,
    pi0: npt.ArrayLike | None = None,
    critic_step: float | Callable[[int], float] | None = None,
    progress: bool | None = False,
    *,
    epsilon: float = 0.0,
    tau: int | None = None,
    restart: str = "uniform",
    keep_policies: bool = False,
    record_every: int | None = None,
    solver: str = "auto",
) -> Run:
    """Algorithm 2.3 on one trajectory, one transition per iteration, tasks by the IPMD order.

    For k = 0, …, K − 1, with i = i_k the task drawn by ``order``:

    1. take a_k ∼ π_k(·|s_k) (with ``epsilon`` > 0: a uniformly random action with probability
       ε, the exploration constant Algorithm 2.3 lists as input but does not use), observe the
       task's reward r_k = ℛⁱ(s_k, a_k) and s_{k+1};
    2. draw a′ ∼ π_k(·|s_{k+1}) and update the critic of task i,
       Qⁱ(s_k, a_k) ← Qⁱ(s_k, a_k) + β(r_k + γ Qⁱ(s_{k+1}, a′) − Qⁱ(s_k, a_k));
    3. π_{k+1}(·|s) ∝ π_k(·|s)·exp(α_k Qⁱ_k(s, ·)) for every s (Eq. 2.4), with Qⁱ_k the critic
       before the update of step 2, as printed.

    Steps 1 and 2 are the transition and the TD update of Algorithm 2.2
    (:func:`ipmd.sampling.td_transition`). One critic table per task (tasks differ in reward
    only, so the trajectory is shared). After entering a state absorbing with reward 0 (the
    GridWorld goal) the trajectory restarts at a uniformly random state (``restart="uniform"``)
    or at s ∼ ρ (``"rho"``); Algorithm 2.3 is silent on episodes. ``critic_step`` β is a number in
    (0, 1] or a callable of the pair's visit count n (default n^(−0.7)).

    Step 3 is applied to every state, as printed, on the log-policy: log π_{k+1} = log π_k +
    α_k Qⁱ_k over the |𝒮|·|𝒜| entries, normalised per state only when a row is sampled from,
    when π is read out, and every 4,096 updates (the same π_k as
    :func:`ipmd.mirror.log_mirror_step` at every step, to rounding). The loop over transitions is
    compiled with numba (:func:`ipmd._core.compiled.actor_critic_steps`; ``IPMD_NO_NUMBA=1`` runs the
    same code in the interpreter, with the same numbers): a transition costs O(|𝒮|·|𝒜|).

    f(π) is evaluated exactly, for the record only, after the updates k_j = ``Run.recorded[j]``:
    ``Run.objective[j]`` = f(π_{k_j}); ``Run.samples`` and ``Run.q_evaluations`` are k_j too
    (one transition and one critic update per iteration), while ``Run.tasks`` and ``Run.steps``
    hold all K iterations. By default (``record_every=None``) the k_j are spaced evenly in log k
    from 1 to K (:func:`default_records`), at most min(200, max(2, ⌈K/5,000⌉)) of them, so that
    the exact evaluations cost about 5% of a run on the thesis' mazes (the former default, 10⁴
    evaluations on an even grid, took about four fifths of a run of 10⁶ transitions).
    ``record_every=r`` records after every r-th transition and after the last instead:
    k_j = (j + 1)·r, and K last if r does not divide K
    (:func:`grid_record_every` gives r = ⌈K/10⁴⌉, the sweeps' grid). What is recorded does not
    change the run: the same seed gives the same trajectory and policies for every choice.
    ``Run.settings["record_every"]`` is r, or None for the default records.
    ``keep_policies=True`` keeps all π₀, …, π_K (each normalised over every state: slow).
    ``solver`` is the linear solver of those exact evaluations (:mod:`ipmd.linsolve`),
    ``Run.settings["solver"]``. ``progress``: a tqdm bar over the transitions on stderr, True
    always, False (the default) never, None only when stderr is a terminal
    (``ipmd._core.validate.progress_disable``).

    Randomness, all from ``seed``: the task order first, then one uniform for s₀ ∼ ρ, then six
    per transition (:func:`ipmd.sampling.td_transition`).
    """
    pi0 = solver_arguments(mdp, iterations, pi0, "exact", keep_policies)
    check_exploration(epsilon, restart)
    critic_step = visit_schedule("critic_step", critic_step)
    if record_every is None:
        updates = default_records(iterations)
    else:
        record_every = integer("record_every", record_every, minimum=1)
        updates = _recorded_updates(iterations, record_every)
    disable = progress_disable(progress)
    rng = np.random.default_rng(random_seed("seed", seed))
    tasks = task_sequence(order, mdp.n_tasks, iterations, rng, tau=tau)
    alphas = _steps.resolve(step, iterations)
    S, A, N, gamma = mdp.n_states, mdp.n_actions, mdp.n_tasks, mdp.gamma
    _check_sum_is_finite(alphas, float(np.abs(mdp.R).max()) / (1 - gamma))

    evaluator = Evaluator(mdp, mdp.R, solver=solver)
    model = TransitionModel(mdp, 0, restart)
    next_states, next_cdf, _, rho_cdf = model.flat
    terminal = sequence(np.concatenate([mdp.terminal(i) for i in range(N)]), np.bool_)
    rewards = sequence(mdp.R)  # Rⁱ(s, a) at i·S·A + s·A + a
    critic = sequence(np.zeros(N * S * A))  # Qⁱ(s, a), the same layout
    visits = sequence(np.zeros(N * S * A, dtype=np.int64), np.int64)
    log_pi = sequence(np.log(pi0))  # log π_k up to a constant per state, at s·A + a
    scratch = sequence(np.zeros(A))
    task_seq, alpha_seq = sequence(tasks, np.int64), sequence(alphas)
    betas = StepTable(critic_step)

    def normalised() -> np.ndarray:
        """log π_k (S, A), each row's logsumexp 0, floored at ``mirror.LOG_FLOOR``."""
        z = np.array(log_pi, dtype=np.float64).reshape(S, A)
        z -= z.max(axis=1, keepdims=True)
        z -= np.log(np.exp(z).sum(axis=1, keepdims=True))
        return np.maximum(z, LOG_FLOOR, out=z)

    objective = np.empty(updates.size)
    policies = np.empty((iterations + 1, S, A)) if keep_policies else None
    if policies is not None:  # keep_policies
        policies[0] = pi0
    start = time.perf_counter()
    objective0, _ = evaluator.solve(pi0, 0)
    state = int(np.searchsorted(model.rho_cdf_array, rng.random(), side="right"))
    # Segments end at every record (at every update with keep_policies), and are at most _SEGMENT
    # long, so that the table of β(n) never covers more than the largest visit count + _SEGMENT.
    ends = np.arange(1, iterations + 1) if keep_policies else \
        np.union1d(updates, np.arange(_SEGMENT, iterations, _SEGMENT))
    j, k, most = 0, 0, 0
    with tqdm(total=iterations, desc="actor-critic", disable=disable, leave=False) as bar:
        for end in ends.tolist():
            if most + end - k >= betas.size:  # β(n) for every count the segment can reach
                most = int(np.max(visits))
            table = betas.cover(most + end - k)
            with uniforms(rng) as stream:
                state = actor_critic_steps(
                    k, end, task_seq, alpha_seq, critic, visits, table, rewards, gamma, epsilon, log_pi, scratch, A,
                    next_states, next_cdf, model.width, terminal, S, rho_cdf, restart == "uniform", state, stream,
                    _REBASE, LOG_FLOOR)
            bar.update(end - k)
            most, k = most + end - k, end
            if j < updates.size and k == updates[j]:
                objective[j], _ = evaluator.solve(np.exp(normalised()), 0)
                j += 1
            if policies is not None:  # keep_policies
                policies[k] = np.exp(normalised())
    final = normalised()
    wall_time = time.perf_counter() - start
    return Run(
        method="actor_critic",
        objective=objective,
        objective0=objective0,
        tasks=tasks,
        steps=alphas,
        q_evaluations=updates.copy(),
        policy=np.exp(final),
        log_policy=final,
        tau=realised_tau(tasks, N),
        wall_time=wall_time,
        policies=policies,
        samples=updates.copy(),
        settings={"order": order if isinstance(order, str) else "explicit", "step": repr(step), "restart": restart,
                  "record_every": record_every, "compiled": COMPILED, "solver": evaluator.solver_name},
        recorded=updates,
    )


def _check_sum_is_finite(alphas: np.ndarray, q_max: float) -> None:
    """Refuse steps so large that the unnormalised log-policy could overflow: between two
    normalisations it moves by at most q_max·Σα over 4,096 updates (|Qⁱ| ≤ q_max =
    max|ℛ|/(1 − γ) for a critic started at 0)."""
    window = np.add.reduceat(alphas, np.arange(0, alphas.size, _REBASE)).max()
    if not q_max * window < 1e300:
        raise ValueError(f"step sizes too large for the actor-critic: max|r|/(1 − γ) times α summed over "
                         f"{_REBASE} updates is {q_max * window:.3g}; the log-policy needs it below 1e300")
