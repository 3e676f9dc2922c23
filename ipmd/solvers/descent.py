"""The loop every exact-evaluation policy mirror descent here shares.

IPMD (Algorithm 3.1), aggregated IPMD, centralised PMD (Algorithm 2.1 on Σᵢ Qⁱ) and adaptive
PMD differ only in which Q drives update k and how the step is chosen; :func:`mirror_descent`
runs steps [2] and [3] of Algorithm 3.1 for all of them. What to run is a :class:`Descent`,
what came out a :class:`Trajectory`, which :meth:`Trajectory.to_run` turns into a
:class:`~ipmd.run.Run`. The solvers in :mod:`ipmd.solvers` and :mod:`ipmd.baselines` are thin
wrappers that build the :class:`Descent`; use those.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt
from tqdm.auto import tqdm

from .._core.types import FloatArray
from .._core.validate import boolean, check_memory, integer, positive, progress_disable
from ..evaluation.appendix_a import appendix_q, slsqp_mirror_step
from ..evaluation.certificate import unchecked_certificate
from ..evaluation.exact import Evaluator
from ..evaluation.mirror import (
    TSALLIS_INDEX,
    check_tsallis_index,
    tsallis_dual,
    unchecked_log_step,
    unchecked_tsallis_step,
)
from ..evaluation.policy import uniform_policy
from ..problems.mdp import MultiTaskMDP, check_policy, multitask_mdp
from .run import Run

__all__ = ["MIRRORS", "Descent", "Trajectory", "mirror_descent", "solver_arguments", "mirror_index",
           "certificate_arguments", "truncated"]

#: The mirror steps: the KL closed form in log space, Appendix A's per-state SLSQP solve, or the
#: Tsallis divergence of index ``tsallis_index`` (:func:`ipmd.evaluation.mirror.tsallis_mirror_step`).
MIRRORS = ("exact", "slsqp", "tsallis")

#: Bytes a run records per iteration (objective, task, step, Q-evaluations, samples, the order
#: and the step schedule as they are generated): the basis of the memory check.
_BYTES_PER_ITERATION = 8 * 8

#: ``estimate(pi, k) -> (q, transitions)``: update k's Q from samples (:class:`Descent`).
Estimate: TypeAlias = Callable[[FloatArray, int], tuple[FloatArray, int]]
#: ``direction(k, q) -> direction``: what update k steps on, from its Q.
Direction: TypeAlias = Callable[[int, FloatArray], FloatArray]
#: ``choose_step(k, pi, log_pi, direction) -> α_k``: a step chosen at run time.
ChooseStep: TypeAlias = Callable[[int, FloatArray, "FloatArray | None", FloatArray], float]


def solver_arguments(mdp: MultiTaskMDP, iterations: int, pi0: npt.ArrayLike | None, mirror: str = "exact",
                     keep_policies: bool = False) -> np.ndarray:
    """Check the arguments every solver takes and return π₀ (a fresh array; uniform if ``pi0`` is
    None). Refuses a run whose record would not fit in memory before anything but π₀ is allocated."""
    multitask_mdp(mdp)
    iterations = integer("iterations", iterations, minimum=1)
    if mirror not in MIRRORS:
        raise ValueError(f"mirror must be one of {MIRRORS}, got {mirror!r}")
    # π₀ (S·A floats) before the record's check: the MDP's checks in one visit to its layer
    start = uniform_policy(mdp) if pi0 is None else check_policy(pi0, mdp, name="pi0", strictly_positive=True).copy()
    per_iteration = _BYTES_PER_ITERATION + (8 * mdp.n_states * mdp.n_actions if keep_policies else 0)
    check_memory(f"iterations = {iterations}" + (" with keep_policies=True" if keep_policies else ""),
                 float(iterations) * per_iteration)
    return start


def certificate_arguments(tol: object, certify: object,
                          iterations: int | None = None) -> tuple[float | None, bool | np.ndarray]:
    """``tol`` (None, or a finite float > 0; TypeError for a bool or a non-number, ValueError for
    NaN, inf or ≤ 0) and ``certify``, checked: the stopping rule of the solvers.

    ``certify`` is a bool, or the update numbers k after which to record C(π_k): a non-empty,
    strictly increasing sequence of ints in [1, ``iterations``] (returned as an int64 array; a
    sweep certifies only the updates it records)."""
    tol = None if tol is None else positive("tol", tol)
    if isinstance(certify, (bool, np.bool_)) or not isinstance(certify, (list, tuple, range, np.ndarray)):
        return tol, boolean("certify", certify)
    updates = np.asarray(certify)
    if updates.dtype.kind not in "iu" or updates.ndim != 1 or updates.size == 0:
        raise TypeError(f"certify must be a bool or a non-empty sequence of update numbers (int), got {certify!r}")
    top = iterations if iterations is not None else np.iinfo(np.int64).max
    if updates[0] < 1 or updates[-1] > top or np.any(np.diff(updates) <= 0):
        raise ValueError(f"certify's update numbers must increase strictly within [1, {top}], got "
                         f"{updates[:3].tolist()}{' …' if updates.size > 3 else ''} to {int(updates[-1])}")
    return tol, updates.astype(np.int64)


def truncated(array: np.ndarray, length: int) -> np.ndarray:
    """``array`` itself when it has ``length`` entries, else its first ``length`` (a run that
    stopped early on ``tol``): the arrays of a run that did not stop are not even copied."""
    return array if array.shape[0] == length else array[:length]


def mirror_index(mirror: str, tsallis_index: object) -> float | None:
    """The Tsallis index of a run: :data:`~ipmd.evaluation.mirror.TSALLIS_INDEX` (1/2) for
    ``mirror="tsallis"`` without ``tsallis_index``, ``tsallis_index`` checked (in (0, 1) ∪ (1, 2])
    with it, and None for the other mirrors, which refuse a ``tsallis_index``."""
    if mirror != "tsallis":
        if tsallis_index is not None:
            raise ValueError(f"tsallis_index is the index of mirror='tsallis' only, got "
                             f"tsallis_index={tsallis_index!r} with mirror={mirror!r}")
        return None
    return TSALLIS_INDEX if tsallis_index is None else check_tsallis_index(tsallis_index)


@dataclass(frozen=True)
class Descent:
    """What :func:`mirror_descent` runs: K updates, update k stepping on the Q of the reward
    ``rewards[reward_index[k]]`` with step ``steps[k]``.

    Attributes
    ----------
    rewards : (M, S, A)
        The rewards whose Q can drive an update: the N tasks' (IPMD), or their sum alone (PMD).
    reward_index : (K,) int
        Which of ``rewards`` drives update k (the task order i_k of step [1]).
    steps : (K,)
        α_k. With ``choose_step`` the loop writes the steps it chose into this array.
    pi0 : (S, A)
        π₀, strictly positive.
    mirror : {"exact", "slsqp", "tsallis"}
        The closed-form KL step in log space, Appendix A's per-state SLSQP solve, or the
        Tsallis step of index ``tsallis_index``.
    estimate : callable ``(pi, k) -> (q, transitions)``, optional
        The Q of step [2] estimated from samples instead (f is still evaluated exactly, for the
        record).
    direction : callable ``(k, q) -> direction``, optional
        Turns the Q of update k into the direction of the mirror step (aggregated IPMD: the sum
        of the remembered Qs).
    choose_step : callable ``(k, pi, log_pi, direction) -> α_k``, optional
        A step chosen at run time (adaptive PMD) instead of ``steps[k]``.
    solver : str
        The linear solver of the exact evaluations (:mod:`ipmd.linsolve`; ``"auto"``).
    tsallis_index : float, optional
        q of ``mirror="tsallis"``, in (0, 1) ∪ (1, 2] (checked by :func:`mirror_index`); None
        means 1/2 there, and is what the other mirrors have.
    """

    rewards: np.ndarray
    reward_index: np.ndarray
    steps: np.ndarray
    pi0: np.ndarray
    mirror: str = "exact"
    estimate: Estimate | None = None
    direction: Direction | None = None
    choose_step: ChooseStep | None = None
    solver: str = "auto"
    tsallis_index: float | None = None


@dataclass(frozen=True)
class Trajectory:
    """What :func:`mirror_descent` produced.

    Attributes
    ----------
    objective0 : float
        f(π₀).
    objective : (K,)
        f(π_{k+1}) after update k.
    policy, log_policy : (S, A)
        π_K and, for the exact step, log π_K (None for SLSQP and Tsallis).
    policies : (K + 1, S, A) or None
        π₀, …, π_K when kept.
    wall_time : float
        Seconds in the loop (f(π₀) before it excluded).
    transitions : (K,) int
        Transitions sampled by each update's Q estimate (0 for exact Q).
    q_errors : (K,) or None
        ‖Q̂_k − Q_{π_k}‖∞ of each update's estimate against the exact Q of its reward (the
        ε_k of the inexact-Q bound, docs/theorem_3_6.md §8); None for exact Q.
    solver : str
        The linear solver the exact evaluations used (``"lapack"``, ``"superlu"``, ``"gmres"``,
        ``"umfpack"`` or ``"pardiso"``).
    certificate : (K,) or None
        C(π_{k+1}) after update k (:func:`ipmd.evaluation.certificate.certificate_from_values`),
        when the loop was asked for certificates (``tol`` or ``certify``); K is then the number of
        updates made, fewer than asked where ``tol`` stopped the loop.
    """

    objective0: float
    objective: np.ndarray
    policy: np.ndarray
    log_policy: np.ndarray | None
    policies: np.ndarray | None
    wall_time: float
    transitions: np.ndarray
    q_errors: np.ndarray | None = None
    solver: str = "lapack"
    layout: str | None = None  # the layout evaluated, when not the one the problem was given in
    layout_reason: str | None = None
    certificate: np.ndarray | None = None

    @property
    def iterations(self) -> int:
        """The number of updates made: those asked, or fewer where ``tol`` stopped the loop."""
        return int(self.objective.shape[0])

    def to_run(self, method: str, **fields: Any) -> Run:
        """A :class:`~ipmd.run.Run` of this trajectory; ``fields`` give the rest (``tasks``,
        ``steps``, ``q_evaluations``, ``tau``, ``settings``, ``samples``). ``settings`` gains
        ``"solver"``, the linear solver used, and ``"layout"``/``"layout_reason"`` where the
        evaluation used another layout than the problem was given in (a dense P of few non-zeros
        evaluated sparse: :func:`ipmd.linsolve.choose_layout`)."""
        layout = {} if self.layout is None else {"layout": self.layout, "layout_reason": self.layout_reason}
        fields["settings"] = {**fields.get("settings", {}), "solver": self.solver, **layout}
        if self.certificate is not None:
            fields["certificate"] = self.certificate
        return Run(method=method, objective=self.objective, objective0=self.objective0, policy=self.policy,
                   log_policy=self.log_policy, wall_time=self.wall_time, policies=self.policies,
                   q_errors=self.q_errors, **fields)


def mirror_descent(mdp: MultiTaskMDP, descent: Descent, *, progress: bool | None = False,
                   keep_policies: bool = False, desc: str = "", tol: float | None = None,
                   certify: bool | npt.ArrayLike = False) -> Trajectory:
    """Run steps [2] and [3] of Algorithm 3.1 for every update of ``descent``.

    ``tol`` (checked by :func:`certificate_arguments`) stops the loop after the first update k
    whose iterate has a reach certificate C(π_{k+1}) ≤ ``tol``
    (:mod:`ipmd.evaluation.certificate`), so f(π*) − f(π_{k+1}) ≤ ``tol``; ``certify`` records
    C(π_{k+1}) after every update without stopping (True), or after the given update numbers
    only (NaN at the others; with ``tol`` every update is certified). Either puts the certificates in
    ``Trajectory.certificate``; each takes V of the summed reward from the factorization that gave
    f(π_{k+1}) (``Evaluator.summed_values``) and costs policy iteration
    on the reward g warm-started from the previous iterate's maximiser (usually one solve), and
    counts in ``wall_time``. Without either the loop
    is the one it always was.

    ``progress``: a tqdm bar over the updates, labelled ``desc``, on stderr: True always, False
    (the default) never, None only when stderr is a terminal (``ipmd._core.validate.progress_disable``).

    Invariant at the top of iteration k: ``pi`` = π_k and ``v`` = V_{π_k} for the reward of
    update k, both from the factorization of I − γP_{π_k} that also gave f(π_k) (one
    factorization per iteration; :class:`~ipmd.evaluation.exact.Evaluator`). The exact step
    also carries ``log_pi`` = log π_k, the Tsallis step ``dual`` = z(π_k), its mirror coordinate
    (:func:`~ipmd.evaluation.mirror.tsallis_dual`): both stay finite where π_k underflows to 0.
    """
    disable = progress_disable(progress)
    rewards, index, alphas, pi0 = descent.rewards, descent.reward_index, descent.steps, descent.pi0
    K = alphas.shape[0]
    tol, certify = certificate_arguments(tol, certify, K)
    certifying = tol is not None or certify is not False
    # after which updates k (0-based) C(π_{k+1}) is computed: every one, or certify's update numbers
    certified = np.ones(K, dtype=bool)
    if tol is None and not isinstance(certify, bool):
        certified[:] = False
        certified[certify - 1] = True
    evaluator = Evaluator(mdp, rewards, solver=descent.solver)
    exact = descent.mirror == "exact"
    tsallis = descent.mirror == "tsallis"
    pi = pi0
    log_pi = np.log(pi0) if exact else None
    tsallis_index = TSALLIS_INDEX if descent.tsallis_index is None else descent.tsallis_index
    dual = tsallis_dual(pi0, tsallis_index) if tsallis else None
    objective = np.empty(K)
    transitions = np.zeros(K, dtype=np.int64)
    q_errors = np.empty(K)  # filled, and returned, only when Q is estimated
    policies = np.empty((K + 1,) + pi0.shape) if keep_policies else None
    if policies is not None:  # keep_policies
        policies[0] = pi0
    objective0, v = evaluator.solve(pi, index[0])
    if certifying:
        certificates = np.full(K, np.nan)
        previous = None  # the maximiser of the last certificate: the next one starts from it
        made = K
    start = time.perf_counter()  # the loop only: f(π₀) is not an iteration's cost
    for k in tqdm(range(K), desc=desc, disable=disable, leave=False):
        # step [2]: Q_{π_k} of the drawn task
        if descent.estimate is not None:
            q, transitions[k] = descent.estimate(pi, k)  # from samples; its error, for the record:
            q_errors[k] = np.abs(q - evaluator.q(index[k], v)).max()  # ε_k of docs/theorem_3_6.md §8
        elif exact or tsallis:
            q = evaluator.q(index[k], v)  # exactly, from the last factorization
        else:
            q = appendix_q(mdp, pi, rewards[index[k]])  # exactly, as Appendix A does
        if descent.direction is not None:
            q = descent.direction(k, q)
        if descent.choose_step is not None:
            alphas[k] = descent.choose_step(k, pi, log_pi, q)
        # step [3]: the mirror step of Eq. (3.1)
        if exact:
            assert log_pi is not None  # log π₀ for the exact step
            log_pi, pi = unchecked_log_step(log_pi, q, alphas[k])  # closed form, log space
        elif tsallis:
            assert dual is not None  # z(π₀) for the Tsallis step
            dual, pi = unchecked_tsallis_step(dual, q, alphas[k], tsallis_index)  # root-find per state
        else:
            pi = slsqp_mirror_step(pi, q, alphas[k])  # Appendix A's SLSQP per state
        objective[k], v = evaluator.solve(pi, index[min(k + 1, K - 1)])
        if policies is not None:  # keep_policies
            policies[k + 1] = pi
        if certifying and certified[k]:  # C(π_{k+1}) ≥ f(π*) − f(π_{k+1}), docs/theory.md "The reach certificate"
            # V of Σᵢ ℛⁱ came with f(π_{k+1}) from the same factorization
            assert evaluator.summed_values is not None  # set by every solve
            found = unchecked_certificate(mdp, evaluator.summed_values, start=previous, solver=descent.solver)
            certificates[k], previous = found.value, found.actions
            if tol is not None and found.value <= tol:
                made = k + 1
                break
    wall_time = time.perf_counter() - start
    certificate = None
    if certifying:
        objective, transitions, certificate = objective[:made], transitions[:made], certificates[:made]
        q_errors = q_errors[:made]
        if policies is not None:
            policies = policies[: made + 1]
    return Trajectory(objective0, objective, pi, log_pi, policies, wall_time, transitions,
                      q_errors if descent.estimate is not None else None, evaluator.solver_name,
                      evaluator.layout if evaluator.layout_converted else None,
                      evaluator.layout_reason if evaluator.layout_converted else None, certificate)
