"""Exact-Q solvers: IPMD (Algorithm 3.1) and centralised PMD (Algorithm 2.1 on Σᵢ Qⁱ)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from .._core.types import FloatArray, IntArray, Seed
from .._core.validate import boolean, check_memory, integer, is_integer, random_seed
from ..evaluation.exact import evaluate
from ..problems.mdp import MultiTaskMDP
from ..schedules import steps as _steps
from ..schedules.orders import OrderLike, realised_tau, task_sequence
from ..schedules.steps import StepLike
from .descent import (
    MIRRORS,
    Descent,
    Estimate,
    certificate_arguments,
    mirror_descent,
    mirror_index,
    solver_arguments,
    truncated,
)
from .run import Run

__all__ = ["ipmd", "aggregated_ipmd", "pmd", "MIRRORS"]


def ipmd(
    mdp: MultiTaskMDP,
    iterations: int,
    step: StepLike,
    order: OrderLike = "cyclic",
    seed: Seed = None,
    pi0: npt.ArrayLike | None = None,
    mirror: str = "exact",
    progress: bool | None = False,
    *,
    tau: int | None = None,
    keep_policies: bool = False,
    q_estimator: str | Callable[..., tuple[FloatArray, int]] | None = None,
    q_budget: int | None = None,
    estimator_options: dict[str, Any] | None = None,
    solver: str = "auto",
    tsallis_index: float | None = None,
    tol: float | None = None,
    certify: bool | npt.ArrayLike = False,
) -> Run:
    """Incremental Policy Mirror Descent, Algorithm 3.1, with exact or sampled Q.

    For k = 0, …, K − 1:

    1. draw a task i_k by ``order`` (step [1]);
    2. compute Q^{i_k}_{π_k} exactly (step [2]);
    3. π_{k+1}(·|s) = argmax_μ { α_k ⟨Q^{i_k}_{π_k}(s,·), μ⟩ − D_{π_k}^μ(s) } (Eq. 3.1), which
       for the KL divergence is π_{k+1} ∝ π_k·exp(α_k Q^{i_k}_{π_k}).

    Parameters
    ----------
    mdp : MultiTaskMDP
    iterations : int
        K ≥ 1.
    step : StepSize, float or callable
        α_k: a schedule from :mod:`ipmd.steps` (``theorem(tau)``, ``thesis_code(n_tasks)``, …),
        a positive constant, or any callable k -> α_k > 0.
    order : str or sequence of int
        ``"cyclic"``, ``"random"``, ``"shuffled"``, ``"bounded"`` or ``"block"`` (both need ``tau``) or K task
        indices in 0..N−1; see :func:`ipmd.orders.task_sequence`.
    seed : int, numpy.random.Generator or None
        Source of every random choice (the task order): the same seed gives the same run bit
        for bit.
    pi0 : (n_states, n_actions), optional
        π₀, strictly positive; uniform by default (as Appendix A).
    mirror : {"exact", "slsqp", "tsallis"}
        The closed-form KL step in log space, Appendix A's per-state SLSQP solve (slow; for
        reproducing the thesis' numbers), or the step of Eq. (3.1) with the Tsallis divergence
        of index ``tsallis_index`` in place of KL (beyond the thesis;
        :func:`ipmd.evaluation.mirror.tsallis_mirror_step`).
    progress : bool or None
        A tqdm bar on stderr: True always, False (the default) never, None only when stderr is a
        terminal (tqdm's ``disable=None``).
    tau : int, optional
        The window of Assumption 1 for ``order="bounded"``; the block length for ``order="block"``.
    keep_policies : bool
        Keep every iterate π₀, …, π_K in ``Run.policies`` ((K + 1)·|𝒮|·|𝒜| floats).
    q_estimator : str or callable, optional
        Replace the exact Q of step [2] by an estimate from samples: ``"monte_carlo"``,
        ``"td"`` (Algorithm 2.2) or any ``estimator(mdp, pi, task, budget, seed, **options)
        -> (Q, transitions)`` from :mod:`ipmd.sampling`. Each estimate gets its own seed drawn
        from ``seed``.
    q_budget : int
        Transitions each Q estimate may sample (required with ``q_estimator``).
    estimator_options : dict, optional
        Keyword options for the estimator (``horizon``, ``epsilon``, ``step_size``, …).
    solver : str
        The linear solver of the exact evaluations in the sparse layout: ``"auto"`` (chosen per
        problem, :mod:`ipmd.linsolve`), ``"superlu"``, ``"gmres"``, ``"umfpack"`` or
        ``"pardiso"``; recorded, as chosen, in ``Run.settings["solver"]``.
    tsallis_index : float, optional
        The Tsallis index q of ``mirror="tsallis"``, in (0, 1) ∪ (1, 2]: 0.5 when not given
        (:data:`ipmd.evaluation.mirror.TSALLIS_INDEX`); q → 1 is the KL step. Recorded in
        ``Run.settings["tsallis_index"]``; refused with the other mirrors.
    tol : float, optional
        A stopping rule that needs no f(π*): stop after the first update k whose iterate's reach
        certificate (:func:`ipmd.theory.certificates.certificate`) is C(π_{k+1}) ≤ ``tol`` (> 0), which proves
        f(π*) − f(π_{k+1}) ≤ ``tol``; ``iterations`` is then a maximum and ``Run.iterations`` the
        updates made. The certificates up to the stop are in ``Run.certificate``; ``tol`` is
        recorded in ``Run.settings["tol"]``. None (the default): run all ``iterations``.
    certify : bool or array_like of int
        True: record C(π_{k+1}) after every update in ``Run.certificate`` without stopping. Update
        numbers (strictly increasing, in [1, ``iterations``], as ``Run.updates``): record it after
        those only, NaN at the others (a sweep certifies the updates it records; with ``tol``
        every update is certified, as the stopping rule needs). False (the
        default): ``Run.certificate`` is None. A certificate costs the certificate's policy
        iteration on the reward g, warm-started from the last certificate's maximiser (usually
        one solve; V of the summed reward comes with the update's own solve): measured, 3–4 times
        the time of an update on the thesis mazes, counted in ``Run.wall_time``. ``Run.objective``
        is the same bit for bit with and without it.

    Returns
    -------
    Run
        With a ``q_estimator``, ``Run.samples[k]`` counts the transitions sampled up to and
        including update k.

    Examples
    --------
    One state, two actions, two tasks: task 0 pays 1 for action 0, task 1 pays 0.5 for action
    1. The summed objective prefers action 0 forever, f* = 1/(1 − γ) = 2.

    >>> import numpy as np, ipmd
    >>> mdp = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[1.0, 0.0]], [[0.0, 0.5]]], gamma=0.5, rho=[1.0])
    >>> ipmd.optimal_objective(mdp)
    2.0
    >>> run = ipmd.ipmd(mdp, 200, ipmd.steps.theorem(2))
    >>> run.iterations, bool(2.0 - run.objective[-1] < 1e-3)
    (200, True)
    """
    pi0 = solver_arguments(mdp, iterations, pi0, mirror, keep_policies)
    index = mirror_index(mirror, tsallis_index)
    tol, certify = certificate_arguments(tol, certify, iterations)
    rng = np.random.default_rng(random_seed("seed", seed))
    tasks = task_sequence(order, mdp.n_tasks, iterations, rng, tau=tau)
    alphas = _steps.resolve(step, iterations)
    estimate = _sampled_q(mdp, tasks, rng, q_estimator, q_budget, estimator_options, mirror)
    trajectory = mirror_descent(mdp, Descent(mdp.R, tasks, alphas, pi0, mirror, estimate=estimate,
                                                 solver=solver, tsallis_index=index),
                                progress=progress, keep_policies=keep_policies, desc="IPMD", tol=tol, certify=certify)
    made = trajectory.iterations  # all of them unless tol stopped the run
    tasks, alphas = truncated(tasks, made), truncated(alphas, made)
    return trajectory.to_run(
        "ipmd",
        tasks=tasks,
        steps=alphas,
        q_evaluations=np.arange(1, made + 1),
        tau=realised_tau(tasks, mdp.n_tasks),
        samples=np.cumsum(trajectory.transitions) if estimate is not None else None,
        settings={"order": order if isinstance(order, str) else "explicit", "mirror": mirror, "step": repr(step),
                  "q_estimator": getattr(q_estimator, "__name__", q_estimator), "q_budget": q_budget,
                  **_tsallis_fields(index), **_certificate_fields(tol, certify, iterations)},
    )


def aggregated_ipmd(
    mdp: MultiTaskMDP,
    iterations: int,
    step: StepLike,
    order: OrderLike = "cyclic",
    seed: Seed = None,
    pi0: npt.ArrayLike | None = None,
    *,
    tau: int | None = None,
    keep_policies: bool = False,
    q_estimator: str | Callable[..., tuple[FloatArray, int]] | None = None,
    q_budget: int | None = None,
    estimator_options: dict[str, Any] | None = None,
    initial_pass: bool = False,
    progress: bool | None = False,
    solver: str = "auto",
    mirror: str = "exact",
    tsallis_index: float | None = None,
    tol: float | None = None,
    certify: bool | npt.ArrayLike = False,
) -> Run:
    """Incremental *aggregated* policy mirror descent: Algorithm 3.1 with a memory of every task's Q.

    As IPMD, iteration k draws one task i_k and evaluates only its Q (step [2]), but it
    remembers the most recent Q̂ⁱ of every task and steps on their sum (step [3]):

        Q̂^{i_k} ← Q^{i_k}_{π_k},    π_{k+1}(·|s) ∝ π_k(·|s) · exp(α_k Σᵢ Q̂ⁱ(s, ·)).

    This is the incremental aggregated gradient idea (IAG, Blatt, Hero and Gauchman 2007; SAG,
    Le Roux, Schmidt and Bach 2012) applied to policy mirror descent; once every Q̂ⁱ is fresh it
    is centralised PMD (Algorithm 2.1 on Σᵢ Qⁱ) with Qs up to one pass stale. No rate is proven
    for it here; ``notebooks/aggregated.py`` measures one.

    Before every task has been evaluated once the sum runs over the tasks seen so far (with
    N = 1 the method is IPMD step for step). ``initial_pass=True`` instead evaluates every task
    at π₀ first, N extra Q-evaluations (counted in ``Run.q_evaluations``, and in
    ``Run.samples`` for sampled Q), so that every update steps on all N tasks.

    Memory: N·S·A floats for the remembered Qs (48 MB for six tasks on 10⁶ states, four
    actions). Cost per iteration: one task Q-evaluation, as IPMD, plus O(S·A) to update the sum
    (recomputed exactly once per N iterations, so rounding cannot drift).

    Parameters are those of :func:`ipmd`; with a ``q_estimator`` the memory holds estimates
    (a stale sum of estimates). ``mirror`` is ``"exact"`` (KL, the step above) or
    ``"tsallis"`` (the same sum stepped on with the Tsallis step of ``tsallis_index``;
    ``Run.settings`` then records ``"mirror"`` and ``"tsallis_index"``); Appendix A's
    ``"slsqp"`` is refused. ``tol`` and ``certify`` as in :func:`ipmd` (the stopping rule on
    the reach certificate; ``iterations`` is then a maximum). Returns a :class:`Run` with
    ``method="aggregated_ipmd"``.
    """
    if mirror == "slsqp":
        raise ValueError("mirror must be 'exact' or 'tsallis' for aggregated_ipmd, got 'slsqp' (Appendix A's "
                         "per-state solve is for reproducing the thesis' IPMD and PMD)")
    pi0 = solver_arguments(mdp, iterations, pi0, mirror, keep_policies)
    index = mirror_index(mirror, tsallis_index)
    tol, certify = certificate_arguments(tol, certify, iterations)
    initial_pass = boolean("initial_pass", initial_pass)
    N, shape = mdp.n_tasks, (mdp.n_states, mdp.n_actions)
    check_memory(f"aggregated_ipmd's memory of N = {N} Q-functions", 8.0 * N * shape[0] * shape[1])
    rng = np.random.default_rng(random_seed("seed", seed))
    tasks = task_sequence(order, N, iterations, rng, tau=tau)
    alphas = _steps.resolve(step, iterations)
    estimate = _sampled_q(mdp, tasks, rng, q_estimator, q_budget, estimator_options, mirror)
    memory = np.zeros((N,) + shape)  # a task not yet evaluated adds 0: the sum is over the tasks seen
    initial_transitions = 0
    if initial_pass:
        if estimate is None:
            memory[:] = evaluate(mdp, pi0)[1]
        else:
            first = _sampled_q(mdp, np.arange(N), rng, q_estimator, q_budget, estimator_options, "exact")
            assert first is not None  # the same q_estimator as estimate's
            for task in range(N):
                memory[task], used = first(pi0, task)
                initial_transitions += used
    total = memory.sum(axis=0)

    def direction(k: int, q: FloatArray) -> FloatArray:
        nonlocal total
        task = tasks[k]
        total += q - memory[task]
        memory[task] = q
        if (k + 1) % N == 0:  # once a pass: the exact sum, so rounding never accumulates
            total = memory.sum(axis=0)
        return total

    trajectory = mirror_descent(mdp, Descent(mdp.R, tasks, alphas, pi0, mirror, estimate=estimate,
                                             direction=direction, solver=solver, tsallis_index=index),
                                progress=progress, keep_policies=keep_policies, desc="aggregated IPMD", tol=tol,
                                certify=certify)
    extra = N if initial_pass else 0
    samples = None
    if estimate is not None:
        samples = initial_transitions + np.cumsum(trajectory.transitions)
    made = trajectory.iterations  # all of them unless tol stopped the run
    tasks, alphas = truncated(tasks, made), truncated(alphas, made)
    return trajectory.to_run(
        "aggregated_ipmd",
        tasks=tasks,
        steps=alphas,
        q_evaluations=extra + np.arange(1, made + 1),
        tau=realised_tau(tasks, N),
        samples=samples,
        settings={"order": order if isinstance(order, str) else "explicit", "step": repr(step),
                  "initial_pass": bool(initial_pass), "q_estimator": getattr(q_estimator, "__name__", q_estimator),
                  "q_budget": q_budget, **({"mirror": mirror} if index is not None else {}), **_tsallis_fields(index),
                  **_certificate_fields(tol, certify, iterations)},
    )


def _sampled_q(mdp: MultiTaskMDP, tasks: IntArray, rng: np.random.Generator,
               q_estimator: str | Callable[..., tuple[FloatArray, int]] | None, q_budget: int | None,
               options: dict[str, Any] | None, mirror: str) -> Estimate | None:
    """``estimate(pi, k) -> (Q, transitions)`` for update k's task from ``q_estimator``, each call
    with its own seed drawn from ``rng``, its result checked; None without a ``q_estimator``."""
    if q_estimator is None:
        if q_budget is not None or options is not None:
            raise ValueError("q_budget and estimator_options need a q_estimator")
        return None
    from ..sampling.estimators import resolve_estimator

    estimator = resolve_estimator(q_estimator)
    if mirror == "slsqp":
        raise ValueError("a q_estimator is used with mirror='exact' or 'tsallis', not 'slsqp' (Appendix A's solve "
                         "evaluates Q its own way)")
    if q_budget is None:
        raise ValueError("q_estimator needs q_budget, the transitions each Q estimate may sample")
    budget = integer("q_budget", q_budget, minimum=1)
    options = dict(options or {})
    seeds = rng.integers(2**63, size=int(tasks.shape[0]))

    name = getattr(estimator, "__name__", repr(estimator))
    shape = (mdp.n_states, mdp.n_actions)

    def estimate(pi: FloatArray, k: int) -> tuple[FloatArray, int]:
        result = estimator(mdp, pi, int(tasks[k]), budget, seed=int(seeds[k]), **options)
        try:
            q, used = result
            q = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"q_estimator {name} must return (Q, transitions), got {type(result).__name__}") from None
        if q.shape != shape:
            raise ValueError(f"q_estimator {name} returned Q of shape {q.shape} at k = {k}, expected {shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"q_estimator {name} returned a Q with NaN or inf at k = {k}")
        if not is_integer(used) or not 0 <= used <= budget:
            raise ValueError(f"q_estimator {name} must report transitions as an integer in [0, {budget}], "
                             f"got {used!r} at k = {k}")
        return q, int(used)

    return estimate


def pmd(
    mdp: MultiTaskMDP,
    iterations: int,
    step: StepLike,
    pi0: npt.ArrayLike | None = None,
    mirror: str = "exact",
    progress: bool | None = False,
    *,
    keep_policies: bool = False,
    solver: str = "auto",
    tsallis_index: float | None = None,
    tol: float | None = None,
    certify: bool | npt.ArrayLike = False,
) -> Run:
    """Centralised policy mirror descent: Algorithm 2.1 on the summed Q (§3.1, first display),

        π_{k+1}(·|s) = argmax_μ { α_k ⟨Σᵢ Qⁱ_{π_k}(s,·), μ⟩ − D_{π_k}^μ(s) }.

    P is shared, so Σᵢ Qⁱ_π is the Q of the summed reward and costs one linear solve; it still
    counts as N task Q-evaluations per iteration in ``Run.q_evaluations``. Arguments as
    :func:`ipmd` (``mirror="tsallis"`` with ``tsallis_index`` replaces D by the Tsallis
    divergence; ``tol`` and ``certify``, the stopping rule on the reach certificate, as there:
    here a certificate needs no extra solve for V, the loop's V being that of the summed reward);
    ``Run.tasks`` is −1 (all tasks) throughout.

    Examples
    --------
    >>> import numpy as np, ipmd
    >>> mdp = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[1.0, 0.0]], [[0.0, 0.5]]], gamma=0.5, rho=[1.0])
    >>> run = ipmd.pmd(mdp, 50, 1.0)
    >>> int(run.q_evaluations[-1]), bool(2.0 - run.objective[-1] < 1e-9)  # two tasks per iteration
    (100, True)
    """
    pi0 = solver_arguments(mdp, iterations, pi0, mirror, keep_policies)
    index = mirror_index(mirror, tsallis_index)
    tol, certify = certificate_arguments(tol, certify, iterations)
    alphas = _steps.resolve(step, iterations)
    summed = np.zeros(iterations, dtype=np.intp)  # every update steps on the one summed reward
    trajectory = mirror_descent(mdp, Descent(mdp.reward_sum[None], summed, alphas, pi0, mirror, solver=solver,
                                             tsallis_index=index),
                                progress=progress, keep_policies=keep_policies, desc="PMD", tol=tol, certify=certify)
    made = trajectory.iterations  # all of them unless tol stopped the run
    return trajectory.to_run(
        "pmd",
        tasks=np.full(made, -1),
        steps=truncated(alphas, made),
        q_evaluations=mdp.n_tasks * np.arange(1, made + 1),
        tau=1,
        settings={"mirror": mirror, "step": repr(step), **_tsallis_fields(index),
                  **_certificate_fields(tol, certify, iterations)},
    )


def _certificate_fields(tol: float | None, certify: bool | np.ndarray, iterations: int) -> dict[str, Any]:
    """``Run.settings`` of a certified run: ``"tol"`` and ``"max_iterations"`` (the
    ``iterations`` asked for) with ``tol``; ``"certify": True`` with ``certify=True``, and
    ``"certified_updates"`` (how many) with update numbers; nothing for other runs, whose
    settings stay as they were before certificates existed."""
    fields: dict[str, Any] = {}
    if tol is not None:
        fields.update(tol=tol, max_iterations=int(iterations))
    if certify is True:
        fields["certify"] = True
    elif certify is not False and tol is None:  # with tol every update is certified
        fields["certified_updates"] = int(np.size(certify))
    return fields


def _tsallis_fields(index: float | None) -> dict[str, float]:
    """``Run.settings["tsallis_index"]`` of a Tsallis run; nothing for KL and SLSQP runs, whose
    settings stay as they were before the Tsallis step existed."""
    return {} if index is None else {"tsallis_index": index}
