"""Baselines from the literature the thesis does not compare with.

- :func:`adaptive_pmd`: centralised PMD with the adaptive step of Johnson, Pike-Burke and
  Rebeschini, "Optimal Convergence Rate for Exact Policy Mirror Descent in Discounted Markov
  Decision Processes" (NeurIPS 2023), which attains the linear rate γ of policy iteration.
- :func:`federated_npg`: federated natural policy gradient with Q-tracking after Yang, Cen, Wei,
  Chen and Chi, "Federated Natural Policy Gradient and Actor Critic Methods for Multi-task
  Reinforcement Learning" (NeurIPS 2024): IPMD's setting (shared P, private rewards, the summed
  objective) solved by N agents, one per task, over a communication graph.

Both evaluate Q exactly, as the papers' exact-evaluation results assume.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
from scipy.special import logsumexp
from tqdm.auto import tqdm

from .._core.types import FloatArray
from .._core.validate import check_memory, integer, positive, progress_disable
from ..evaluation.exact import expected_next, solve_values, solver_name
from ..evaluation.mirror import LOG_FLOOR
from ..problems.mdp import MultiTaskMDP
from .descent import Descent, mirror_descent, solver_arguments
from .run import Run

__all__ = ["adaptive_pmd", "federated_npg", "GRAPHS", "mixing_matrix"]

GRAPHS = ("ring", "complete")


def _greedy_divergence(log_pi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Per state, min over greedy policies π̃ (supported on argmax_a q(s, ·)) of KL(π̃ ‖ π), that
    is −log π(argmax set | s): the π̃ that minimises it is π restricted to the argmax set. Ties
    are actions within 10⁻¹² (relative) of the maximum."""
    top = q.max(axis=1, keepdims=True)
    greedy = q >= top - 1e-12 * np.maximum(1.0, np.abs(top))
    return -logsumexp(np.where(greedy, log_pi, -np.inf), axis=1)


def adaptive_pmd(mdp: MultiTaskMDP, iterations: int, c0: float = 1.0, pi0: npt.ArrayLike | None = None,
                 progress: bool | None = False, *,
                 keep_policies: bool = False, solver: str = "auto") -> Run:
    """Centralised PMD (Algorithm 2.1 on Σᵢ Qⁱ) with the adaptive step of Johnson et al. (2023).

    The step of iteration k is α_k = max_s D_k(s) / c_k with c_k = c0·γ^{2(k+1)}, where
    D_k(s) = min over greedy π̃ of KL(π̃(s) ‖ π_k(s)) = −log π_k(argmax_a Σᵢ Qⁱ_k(s, a) | s).
    Johnson et al. (their Theorem 4.1, for any step with α_k ≥ ‖D_k‖_∞/c_k) bound
    ‖V* − V_{π_k}‖_∞ ≤ γᵏ(‖V* − V_{π₀}‖_∞ + Σ_{t=1}^{k} γ^{−t} c_{t−1}), which with this c_k is
    γᵏ(‖V* − V_{π₀}‖_∞ + c0·γ/(1 − γ)): the rate γ of policy iteration. The tests check that
    bound along runs (``tests/test_aggregated.py``).

    Departures from the paper: the argmax set takes ties within 10⁻¹² (relative); D_k is floored
    at 10⁻³⁰⁰ so that α_k stays positive once π_k is greedy (any step is then allowed). The steps
    taken are in ``Run.steps``; they grow like γ^{−2k}, so late iterations are greedy steps.
    ``solver``: the linear solver of the exact evaluations (:mod:`ipmd.linsolve`). ``progress``: a
    tqdm bar over the iterations on stderr, True always, False (the default) never, None only
    when stderr is a terminal (``ipmd._core.validate.progress_disable``).
    """
    progress_disable(progress)  # refused before any work
    pi0 = solver_arguments(mdp, iterations, pi0, "exact", keep_policies)
    c0 = positive("c0", c0)
    alphas = np.empty(iterations)
    log_gamma = np.log(mdp.gamma)

    def choose_step(k: int, pi: FloatArray, log_pi: FloatArray | None, q: FloatArray) -> float:
        assert log_pi is not None  # the exact step, which keeps log π
        divergence = max(float(_greedy_divergence(log_pi, q).max()), 1e-300)
        return float(min(np.exp(np.log(divergence) - np.log(c0) - 2 * (k + 1) * log_gamma), 1e300))

    summed = np.zeros(iterations, dtype=np.intp)  # every update steps on the one summed reward
    trajectory = mirror_descent(mdp, Descent(mdp.reward_sum[None], summed, alphas, pi0, choose_step=choose_step,
                                                 solver=solver),
                                progress=progress, keep_policies=keep_policies, desc="adaptive PMD")
    return trajectory.to_run("adaptive_pmd", tasks=np.full(iterations, -1), steps=alphas,
                             q_evaluations=mdp.n_tasks * np.arange(1, iterations + 1), tau=1, settings={"c0": c0})


def mixing_matrix(n_agents: int, graph: str = "ring") -> np.ndarray:
    """The doubly stochastic mixing matrix W of a communication graph on ``n_agents`` agents.

    ``"complete"``: W = 11ᵀ/N. ``"ring"``: each agent averages itself and its two neighbours
    with weight 1/3 (N ≥ 3; N = 2 is the complete graph, N = 1 is W = [1]). W is dense, 8·N²
    bytes: a matrix that would not fit in this machine's memory is refused up front
    (``ValueError`` with the estimate)."""
    n_agents = integer("n_agents", n_agents, minimum=1)
    if not isinstance(graph, str):
        raise TypeError(f"graph must be one of {GRAPHS} (a str), got {type(graph).__name__}")
    if graph not in GRAPHS:
        raise ValueError(f"graph must be one of {GRAPHS}, got {graph!r}")
    check_memory(f"mixing_matrix({n_agents}), a dense {n_agents}×{n_agents} matrix", 8.0 * n_agents * n_agents)
    if graph == "complete" or n_agents <= 2:
        return np.full((n_agents, n_agents), 1.0 / n_agents)
    W = np.zeros((n_agents, n_agents))
    for agent in range(n_agents):
        W[agent, [agent - 1, agent, (agent + 1) % n_agents]] = 1.0 / 3.0
    return W


def federated_npg(mdp: MultiTaskMDP, iterations: int, step: float, graph: str = "ring",
                  pi0: npt.ArrayLike | None = None, progress: bool | None = False, *,
                  solver: str = "auto") -> Run:
    """Federated NPG with Q-tracking (vanilla, unregularised FedNPG of Yang et al., 2024).

    Agent n knows only task n's reward and keeps its own policy πₙ and a tracked estimate Tₙ of
    the average Q, (1/N) Σₘ Qᵐ. With the mixing matrix W of ``graph`` (:func:`mixing_matrix`):

        log ξₙ ← Σₘ Wₙₘ (log πₘ + α N Tₘ),          πₙ ∝ ξₙ (per state),
        Tₙ ← Σₘ Wₙₘ (Tₘ + Qᵐ_{πₘ,new} − Qᵐ_{πₘ,old}),   Tₙ⁽⁰⁾ = Qⁿ_{π₀}.

    ``step`` is α on the summed Q, the convention of :func:`ipmd.pmd`: the paper's η/(1 − γ) on
    the average Q is α = η/((1 − γ)N). On the complete graph every agent holds the same policy
    and the method is centralised PMD with a constant step (tested).

    Cost: every agent evaluates its own task's Q each round, N task Q-evaluations per round
    (``Run.q_evaluations``); each agent sends log πₙ and Tₙ (2·S·A floats) to each neighbour
    (``Run.settings["floats_sent_per_round"]``). ``Run.objective`` is the mean over agents of
    f(πₙ), ``Run.policy`` agent 0's policy. Departures from the paper: no entropy regularisation
    (τ = 0), exact Q, a fixed step, and the graph's weights as above. ``solver``: the linear
    solver of the exact evaluations (:mod:`ipmd.linsolve`), ``Run.settings["solver"]``.
    ``progress``: a tqdm bar over the rounds on stderr, True always, False (the default) never,
    None only when stderr is a terminal (``ipmd._core.validate.progress_disable``).
    """
    disable = progress_disable(progress)
    pi0 = solver_arguments(mdp, iterations, pi0, "exact")
    alpha = positive("step", step)
    N, (S, A) = mdp.n_tasks, pi0.shape
    W = mixing_matrix(N, graph)
    _check_step_is_finite(alpha, N, float(np.abs(mdp.R).max()) / (1 - mdp.gamma), int(iterations))

    def own_q_and_f(pi: FloatArray, task: int) -> tuple[FloatArray, float]:
        V = solve_values(mdp, pi, np.stack((mdp.R[task], mdp.reward_sum)), solver)
        return mdp.R[task] + mdp.gamma * expected_next(mdp, V[:1])[0], float(mdp.rho @ V[1])

    log_pi = np.repeat(np.log(pi0)[None], N, axis=0)
    q, f = map(np.array, zip(*(own_q_and_f(pi0, n) for n in range(N))))
    objective0 = float(f.mean())
    start = time.perf_counter()  # the loop only, as the other solvers
    tracked = q.copy()
    objective = np.empty(iterations)
    for k in tqdm(range(iterations), desc="federated NPG", disable=disable, leave=False):
        z = np.einsum("nm,msa->nsa", W, log_pi + alpha * N * tracked)
        log_pi = np.maximum(z - logsumexp(z, axis=2, keepdims=True), LOG_FLOOR)
        pis = np.exp(log_pi)
        pis /= pis.sum(axis=2, keepdims=True)
        new_q, f = map(np.array, zip(*(own_q_and_f(pis[n], n) for n in range(N))))
        tracked = np.einsum("nm,msa->nsa", W, tracked + new_q - q)
        q = new_q
        objective[k] = f.mean()
    wall_time = time.perf_counter() - start
    neighbours = int(np.count_nonzero(W[0])) - 1
    return Run(method="federated_npg", objective=objective, objective0=objective0, tasks=np.full(iterations, -1),
               steps=np.full(iterations, alpha), q_evaluations=N * np.arange(1, iterations + 1), policy=pis[0],
               log_policy=log_pi[0], tau=1, wall_time=wall_time,
               settings={"graph": graph, "step": alpha, "floats_sent_per_round": 2 * S * A * neighbours * N,
                         "solver": solver_name(mdp, solver)})


def _check_step_is_finite(alpha: float, n_tasks: int, q_max: float, iterations: int) -> None:
    """Refuse a step so large that α·N·Tₙ could overflow (and the policies turn NaN): every
    |Qᵐ| ≤ q_max = max|ℛ|/(1 − γ), and Tₙ, W⁽ᵏ⁾T⁽⁰⁾ plus k mixed differences of Qs (W doubly
    stochastic), stays within (2k + 1)·q_max after k rounds. The bound takes q_max ≥ 1, so
    that α·N itself is finite for rewards that are all 0."""
    with np.errstate(over="ignore"):
        reach = alpha * n_tasks * max(q_max, 1.0) * (2.0 * iterations + 1.0)
    if not reach < 1e300:
        raise ValueError(f"step {alpha:g} is too large for federated_npg: α·N·max(1, max|r|/(1 − γ))·(2K + 1) = "
                         f"{reach:.3g}, which must stay below 1e300 for the log-policies to remain finite")
