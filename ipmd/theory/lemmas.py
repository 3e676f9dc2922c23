"""Numeric checks of the thesis' proof of Theorem 3.6 along real runs: Lemmas 3.2–3.5,
Assumption 1, the three step-size sums after Eq. (3.7), Eq. (3.5) as printed and corrected, the
per-task gaps and the display before "summing up" (:func:`~ipmd.theory.checks.lemma_checks` runs them all).

Where the thesis prints an inequality that does not hold, or states it the wrong way round, the
check tests what the proof actually uses and the docstring says what is printed. Users import
these as ``ipmd.theory.X`` or ``ipmd.theory.checks.X``, where the reference documents them;
setting ``ipmd.theory.checks.DENSE_LIMIT`` sets this module's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import numpy.typing as npt
import pandas as pd

from ..evaluation.exact import evaluate, optimal_policy, transition_matrix
from ..evaluation.mirror import LOG_FLOOR, unchecked_log_step
from ..evaluation.policy import bregman_kl
from ..problems.mdp import MultiTaskMDP
from ..solvers.run import Run
from .trajectories import (
    Check,
    Trajectory,
    drawn_q,
    require_incremental,
    rho_errors,
    theorem_steps,
    trajectory,
    worst_over_taus,
    worst_slack,
)

__all__ = [
    "DENSE_LIMIT", "lemma_3_2", "lemma_3_3", "lemma_3_4", "lemma_3_5", "assumption_1", "step_size_sums", "eq_3_5",
    "per_task_gaps", "before_summing", "lemma_checks",
]  # fmt: skip


#: Above this many states, checks that need a dense S×S matrix refuse with an error.
DENSE_LIMIT = 5_000


def lemma_3_2(traj: Trajectory, mu: npt.ArrayLike | None = None, tolerance: float = 1e-8, *,
              q: npt.ArrayLike | None = None) -> Check:
    """Lemma 3.2 (three-point), μ = π* by default, for every k and s:

        α_k ⟨Q^{i_k}_k(s,·), μ(·|s) − π_{k+1}(·|s)⟩ ≤ D_{π_k}^μ(s) − D_{π_{k+1}}^μ(s) − D_{π_k}^{π_{k+1}}(s).

    For the exact KL step it holds with equality, so the worst slack is rounding (|slack| ~ 1e-12)
    and any iterate not produced by the mirror step shows up. ``q`` (K, S, A): the Q each step
    actually used (the estimates Q̂_k of a sampled run, E0 of ``docs/theorem_3_6.md``) in place of
    the exact Q^{i_k}_{π_k}.
    """
    mu = optimal_policy(traj.mdp) if mu is None else np.asarray(mu, dtype=np.float64)
    pi, alpha = traj.pi, traj.steps
    q = drawn_q(traj) if q is None else np.asarray(q, dtype=np.float64)
    if q.shape != pi[1:].shape:
        raise ValueError(f"q must be (K, S, A) = {pi[1:].shape}, one Q per step, got {q.shape}")
    lhs = alpha[:, None] * np.einsum("ksa,ksa->ks", q, mu[None] - pi[1:])
    rhs = bregman_kl(pi[:-1], mu[None]) - bregman_kl(pi[1:], mu[None]) - bregman_kl(pi[:-1], pi[1:])
    scale = 1.0 + np.abs(lhs).max()
    return worst_slack("Lemma 3.2 (three-point, μ = π*)", rhs - lhs, tolerance * scale, ("k", "s"))


def lemma_3_3(traj: Trajectory, tolerance: float = 1e-10) -> Check:
    """Lemma 3.3 (performance difference) as an identity, for the pairs (π, π') = (π_k, π_{k+1})
    and (π_k, π*), every task i and state s:

        Vⁱ_{π'}(s) − Vⁱ_π(s) = 1/(1−γ) Σ_{s'} d^s_{π'}(s') ⟨Qⁱ_π(s',·), π'(·|s') − π(·|s')⟩,
        d^s_{π'} = (1−γ)(I − γP_{π'})⁻¹[s, ·].

    Slack is −max |left − right| (relative to 1 + |V|).
    """
    mdp = traj.mdp
    if mdp.n_states > DENSE_LIMIT:
        raise ValueError(f"lemma_3_3 inverts I − γP_π as a dense {mdp.n_states}×{mdp.n_states} matrix: "
                         f"refused above {DENSE_LIMIT} states")
    pi_star = optimal_policy(mdp)
    V_star, _ = evaluate(mdp, pi_star)
    eye = np.eye(mdp.n_states)
    worst, where = 0.0, ""
    for k in range(traj.pi.shape[0] - 1):
        for label, new_pi, new_V in (("π_{k+1}", traj.pi[k + 1], traj.V[k + 1]), ("π*", pi_star, V_star)):
            P_pi = transition_matrix(mdp, new_pi)
            P_pi = P_pi.toarray() if hasattr(P_pi, "toarray") else P_pi
            occupancy = np.linalg.inv(eye - mdp.gamma * P_pi)  # d/(1−γ)
            advantage = np.einsum("nsa,sa->ns", traj.Q[k], new_pi - traj.pi[k])  # (N, S)
            error = np.abs(new_V - traj.V[k] - advantage @ occupancy.T) / (1.0 + np.abs(new_V).max())
            if error.max() > worst:
                worst, where = float(error.max()), f"k={k}, π'={label}"
    return Check("Lemma 3.3 (performance difference)", -worst, tolerance, where)


def lemma_3_4(traj: Trajectory, tolerance: float = 1e-9) -> Check:
    """Lemma 3.4 for the task i = i_k drawn at k, every state s, in the direction its proof
    establishes and the proof of Theorem 3.6 uses (the printed statement has both inequalities
    reversed, which would say the drawn task gets worse)::

        Vⁱ_{k+1}(s) − Vⁱ_k(s) ≥ ⟨Qⁱ_k(s,·), π_{k+1} − π_k⟩ ≥ (1/α_k)[D_{π_{k+1}}^{π_k}(s) + D_{π_k}^{π_{k+1}}(s)] ≥ 0.

    Slack is the smaller of the two differences.
    """
    K = traj.tasks.shape[0]
    require_incremental(traj, "Lemma 3.4")
    idx = np.arange(K)
    q = traj.Q[idx, traj.tasks]
    gain = traj.V[idx + 1, traj.tasks] - traj.V[idx, traj.tasks]  # (K, S)
    inner = np.einsum("ksa,ksa->ks", q, traj.pi[1:] - traj.pi[:-1])
    divergences = (bregman_kl(traj.pi[1:], traj.pi[:-1]) + bregman_kl(traj.pi[:-1], traj.pi[1:])) / traj.steps[:, None]
    underflowed = ~np.isfinite(divergences)
    if np.any(underflowed):
        # a probability the step drove below the smallest float (CliffWalking's −100 steps do)
        # makes log(π_k/π_{k+1}) = log(x/0) = inf in the divergence; its term π_k·log(π_k/π_{k+1})
        # is in fact below 10⁻²⁷⁰. Where that happens, the divergence is taken from the
        # log-policies, rebuilt by the mirror step from log π₀ and the drawn Q (Eq. 3.1).
        logs = _log_policies(traj, q)
        exact = (_log_kl(logs[1:], logs[:-1]) + _log_kl(logs[:-1], logs[1:])) / traj.steps[:, None]
        divergences = np.where(underflowed, exact, divergences)
    slack = np.minimum(gain - inner, inner - divergences)
    scale = 1.0 + np.abs(gain).max()
    return worst_slack("Lemma 3.4 (drawn task improves)", slack, tolerance * scale, ("k", "s"))


def _log_policies(traj: Trajectory, q: np.ndarray) -> np.ndarray:
    """log π₀, …, log π_K by the closed-form step of Eq. (3.1) in log space from log π₀ and the
    drawn Q of each update (K, S, A): what the exact mirror step computed, without underflow."""
    logs = np.empty(traj.pi.shape)
    with np.errstate(divide="ignore"):
        logs[0] = np.maximum(np.log(traj.pi[0]), LOG_FLOOR)
    for k in range(q.shape[0]):
        logs[k + 1] = unchecked_log_step(logs[k], q[k], float(traj.steps[k]))[0]
    return logs


def _log_kl(log_pi: np.ndarray, log_mu: np.ndarray) -> np.ndarray:
    """D_π^μ(s) = Σₐ μ(a|s)(log μ(a|s) − log π(a|s)) from log-policies (…, S, A) → (…, S)."""
    return np.sum(np.exp(log_mu) * (log_mu - log_pi), axis=-1)


def _reward_scale(mdp: MultiTaskMDP) -> float:
    """B with |ℛⁱ| ≤ B: 1 as the thesis assumes (rewards in [0, 1], or [−1, 1] for its mazes),
    max |R| for larger rewards, so that |Qⁱ|, |Vⁱ| ≤ B/(1−γ)."""
    return max(1.0, float(np.abs(mdp.R).max()))


def lemma_3_5(traj: Trajectory, tolerance: float = 1e-12) -> Check:
    """Lemma 3.5: ‖π_{k+1}(·|s) − π_k(·|s)‖₁ ≤ α_k·B/(1−γ) for every k and s, with B = 1 as
    printed (rewards in [−1, 1], so |Q| ≤ 1/(1−γ)), or B = max |R| for larger rewards."""
    mdp = traj.mdp
    B = _reward_scale(mdp)
    if np.all(traj.tasks < 0):  # PMD steps on Σᵢ Qⁱ, N times larger
        B *= mdp.n_tasks
    moved = np.abs(traj.pi[1:] - traj.pi[:-1]).sum(axis=2)
    slack = traj.steps[:, None] * B / (1 - mdp.gamma) - moved
    return worst_slack("Lemma 3.5 (step length)", slack, tolerance, ("k", "s"))


def assumption_1(run: Run, tau: int) -> Check:
    """Assumption 1 for the order the run used: every task in every window of τ iterations.
    Slack is τ − (realised τ)."""
    return Check(f"Assumption 1 (τ = {tau})", float(tau - run.tau), 0.0, f"realised τ = {run.tau}")


def step_size_sums(k_max: int = 10**6, taus: Iterable[int] = range(1, 101),
                   step: Callable[[np.ndarray, int], np.ndarray] = theorem_steps) -> list[Check]:
    """The three step-size inequalities used after Eq. (3.7), for α_k = 2/√(k+τ+1) (α_k = α₀ for
    k ≤ 0), every k = 1..k_max and every τ in ``taus``::

        Σ_{t<k} α_{t+1} ≥ 4√(k+τ+2) − 4√(τ+3)
        Σ_{t<k} (α_{t−τ})² ≤ 4 + 4 ln(k+τ)
        Σ_{t<k} (α_{t−τ} − α_t) ≤ 2√τ

    ``step(t, tau)`` replaces the schedule (to show the checks can fail).
    """
    kk = np.arange(1, k_max + 1, dtype=np.float64)

    def slacks(tau_: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        alpha = step(np.arange(0, k_max + 1, dtype=np.float64), tau_)  # α_0..α_{k_max}
        delayed = alpha[np.maximum(np.arange(k_max) - tau_, 0)]  # α_{t−τ}, t = 0..k_max−1
        return (
            np.cumsum(alpha[1:]) - (4 * np.sqrt(kk + tau_ + 2) - 4 * np.sqrt(tau_ + 3)),
            (4 + 4 * np.log(kk + tau_)) - np.cumsum(delayed**2),
            2 * np.sqrt(tau_) - np.cumsum(delayed - alpha[:-1]),
        )

    names = ("Σ α_{t+1} ≥ 4√(k+τ+2) − 4√(τ+3)", "Σ α²_{t−τ} ≤ 4 + 4 ln(k+τ)", "Σ (α_{t−τ} − α_t) ≤ 2√τ")
    return worst_over_taus(names, taus, slacks, "k")


def _last_draws(tasks: np.ndarray, n_tasks: int) -> np.ndarray:
    """τ_k^i, (K, N): the last iteration ≤ k at which task i was drawn (−1 if none yet)."""
    K = tasks.shape[0]
    last = np.full((K, n_tasks), -1)
    current = np.full(n_tasks, -1)
    for t in range(K):
        current[tasks[t]] = t
        last[t] = current
    return last


def eq_3_5(traj: Trajectory, tau_: int) -> tuple[Check, Check]:
    """Eq. (3.5) along the run, for every k ≥ τ, task i and state s, in its printed and in its
    corrected form::

        |Vⁱ_{π_{k+1}}(s) − Vⁱ_{π_{τ_k^i+1}}(s)| ≤ τα_{k−τ}/(1−γ)²   (printed last line)
        |Vⁱ_{π_{k+1}}(s) − Vⁱ_{π_{τ_k^i+1}}(s)| ≤ τα_{k−τ}/(1−γ)³   (what the line above it gives)

    τ_k^i is the last time ≤ k that task i was drawn. For rewards beyond [−1, 1] both sides of
    the chain scale with B = max |R|: the allowance is multiplied by B².
    """
    require_incremental(traj, "Eq. (3.5)")
    mdp = traj.mdp
    K = traj.tasks.shape[0]
    last = _last_draws(traj.tasks, mdp.n_tasks)
    ks = np.arange(tau_, K)
    if ks.size == 0:
        raise ValueError(f"eq_3_5 needs a run longer than tau = {tau_} iterations")
    if np.any(last[ks] < 0):
        raise ValueError("some task was never drawn: Assumption 1 fails for this run")
    tasks = np.arange(mdp.n_tasks)
    difference = np.abs(traj.V[ks + 1][:, tasks] - traj.V[last[ks] + 1, tasks[None, :]])  # (k, N, S)
    allowance = tau_ * traj.steps[ks - tau_] * _reward_scale(mdp) ** 2
    checks = []
    for power, label in ((2, "printed"), (3, "corrected")):
        slack = allowance[:, None, None] / (1 - mdp.gamma) ** power - difference
        check = worst_slack(f"Eq. (3.5) {label}: ≤ τα_(k−τ)/(1−γ)^{power}", slack, 1e-12, ("k−τ", "i", "s"))
        checks.append(check)
    return checks[0], checks[1]


def per_task_gaps(traj: Trajectory, rho: npt.ArrayLike) -> Check:
    """E_{s∼ρ}[Vⁱ_{π*}(s) − Vⁱ_{π_k}(s)] ≥ 0 for every task i and iterate k.

    The proof of Theorem 3.6 needs it when it replaces α_{τ_k^i} by the smaller α_{k+1} in front
    of this gap ("combining with the fact that α_{τ_k^i} ≥ α_k ≥ α_{k+1}"). π* maximises the
    *sum* over tasks, not each task, so an individual gap can be negative and the step does not
    follow. Slack is the most negative gap.
    """
    _, gaps, _, _ = rho_errors(traj, rho)
    return worst_slack("per-task gap under ρ* ≥ 0 (step after 3.6)", gaps, 1e-10, ("k", "i"))


def before_summing(traj: Trajectory, rho: npt.ArrayLike, tau_: int, v_power: int = 2) -> Check:
    """The proof's per-iteration inequality just before "Summing up both sides over
    τ_k^i = k−τ+1, …, k", for every k ≥ τ with e_k = f(π*) − f(π_k) under ``rho`` (ρ*)::

        (1−γ)α_{k+1}e_{k+1} ≤ γ(α_k e_k − α_{k+1}e_{k+1}) + N(1+γ)τ(α_{k−τ})²/(1−γ)^p
                              + Σᵢ E_ρ[D_{π_{τ_k^i}}^{π*} − D_{π_{τ_k^i+1}}^{π*}] + (2Nγ/(1−γ))(α_{k−τ} − α_k)

    with p = 2 as printed (3 after the Eq. 3.5 correction). α_k are the run's steps, which must
    be the decreasing schedule the proof assumes (α_k = α₀ for k ≤ 0). For rewards beyond
    [−1, 1] the α² term scales with B² and the last term with B (B = max |R|).
    """
    require_incremental(traj, "the display before summing")
    mdp = traj.mdp
    B = _reward_scale(mdp)
    rho = np.asarray(rho, dtype=np.float64)
    K = traj.tasks.shape[0]
    pi_star = optimal_policy(mdp)
    V_star, _ = evaluate(mdp, pi_star)
    error = rho @ (V_star.sum(axis=0) - traj.V.sum(axis=1)).T  # e_0..e_K
    divergence = bregman_kl(traj.pi, pi_star[None]) @ rho  # E_ρ[D_{π_t}^{π*}], t = 0..K
    last = _last_draws(traj.tasks, mdp.n_tasks)
    alpha = traj.steps
    ks = np.arange(tau_, K - 1)
    if ks.size == 0:
        raise ValueError(f"before_summing needs a run longer than tau + 1 = {tau_ + 1} iterations")
    g, n = mdp.gamma, mdp.n_tasks
    lhs = (1 - g) * alpha[ks + 1] * error[ks + 1]
    rhs = (
        g * (alpha[ks] * error[ks] - alpha[ks + 1] * error[ks + 1])
        + n * (1 + g) * tau_ * alpha[ks - tau_] ** 2 * B**2 / (1 - g) ** v_power
        + (divergence[last[ks]] - divergence[last[ks] + 1]).sum(axis=1)
        + 2 * n * g * B / (1 - g) * (alpha[ks - tau_] - alpha[ks])
    )
    return worst_slack(f"display before summing (p = {v_power})", (rhs - lhs)[:, None], 1e-10, ("k−τ", "_"))


def lemma_checks(mdp: MultiTaskMDP, run: Run, tau_: int | None = None) -> pd.DataFrame:
    """All per-run checks of an IPMD run as a tidy table (one row per check)."""
    traj = trajectory(mdp, run)
    tau_ = run.tau if tau_ is None else tau_
    checks = [lemma_3_2(traj), lemma_3_3(traj), lemma_3_4(traj), lemma_3_5(traj), assumption_1(run, tau_)]
    if run.iterations > tau_:
        checks.extend(eq_3_5(traj, tau_))
    return pd.DataFrame([c.as_row() for c in checks])
