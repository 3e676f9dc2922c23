"""Numeric checks of each ingredient of the proof of Theorem 3.6, along real runs.

Every check returns a :class:`Check` with its worst slack (the smallest value, over iterations
and states, of right-hand side minus left-hand side of the inequality, so ≥ 0 means it held) and
where that worst case is. A check passes when slack ≥ −tolerance. The checks need the iterates:
run the solver with ``keep_policies=True``.

Where the thesis prints an inequality that does not hold, or states it the wrong way round, the
check tests what the proof actually uses and the docstring says what is printed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import bounds
from .evaluation import evaluate, optimal_policy, transition_matrix
from .mdp import MultiTaskMDP
from .policy import bregman_kl
from .run import Run

__all__ = [
    "Check", "Trajectory", "trajectory", "lemma_3_2", "lemma_3_3", "lemma_3_4", "lemma_3_5",
    "assumption_1", "step_size_sums", "eq_3_5", "per_task_gaps", "before_summing", "lemma_checks",
    "iterate_errors", "against_bound", "fitted_rate",
]  # fmt: skip


@dataclass(frozen=True)
class Check:
    """The outcome of one theory check."""

    name: str
    slack: float
    tolerance: float
    where: str = ""

    @property
    def passed(self) -> bool:
        return bool(self.slack >= -self.tolerance)

    def as_row(self) -> dict:
        return {"check": self.name, "worst slack": self.slack, "tolerance": self.tolerance,
                "passed": self.passed, "where": self.where}


def _worst(name: str, slack: np.ndarray, tolerance: float, labels: tuple[str, ...]) -> Check:
    index = np.unravel_index(int(np.argmin(slack)), slack.shape)
    where = ", ".join(f"{label}={i}" for label, i in zip(labels, index))
    return Check(name, float(slack[index]), tolerance, where)


@dataclass(frozen=True)
class Trajectory:
    """A run's iterates with their exact values: ``pi`` (K+1, S, A), ``V`` (K+1, N, S),
    ``Q`` (K+1, N, S, A), the drawn ``tasks`` (K,) and ``steps`` (K,)."""

    mdp: MultiTaskMDP
    pi: np.ndarray
    V: np.ndarray
    Q: np.ndarray
    tasks: np.ndarray
    steps: np.ndarray


def trajectory(mdp: MultiTaskMDP, run: Run, evaluator: Callable = evaluate) -> Trajectory:
    """Evaluate every iterate of ``run`` exactly (``evaluator`` defaults to :func:`ipmd.evaluate`)."""
    if run.policies is None:
        raise ValueError("the theory checks need the iterates: run the solver with keep_policies=True")
    values = [evaluator(mdp, pi) for pi in run.policies]
    V = np.stack([v for v, _ in values])
    Q = np.stack([q for _, q in values])
    return Trajectory(mdp, run.policies, V, Q, run.tasks, run.steps)


def _drawn_q(traj: Trajectory) -> np.ndarray:
    """Q^{i_k}_{π_k}, (K, S, A): the Q each update used (Σᵢ Qⁱ for centralised PMD)."""
    K = traj.tasks.shape[0]
    if np.all(traj.tasks < 0):
        return traj.Q[:K].sum(axis=1)
    return traj.Q[np.arange(K), traj.tasks]


def lemma_3_2(traj: Trajectory, mu=None, tolerance: float = 1e-8) -> Check:
    """Lemma 3.2 (three-point), μ = π* by default, for every k and s:

        α_k ⟨Q^{i_k}_k(s,·), μ(·|s) − π_{k+1}(·|s)⟩ ≤ D_{π_k}^μ(s) − D_{π_{k+1}}^μ(s) − D_{π_k}^{π_{k+1}}(s).

    For the exact KL step it holds with equality, so the worst slack is rounding (|slack| ~ 1e-12)
    and any iterate not produced by the mirror step shows up.
    """
    mu = optimal_policy(traj.mdp) if mu is None else np.asarray(mu, dtype=np.float64)
    pi, alpha, q = traj.pi, traj.steps, _drawn_q(traj)
    lhs = alpha[:, None] * np.einsum("ksa,ksa->ks", q, mu[None] - pi[1:])
    rhs = bregman_kl(pi[:-1], mu[None]) - bregman_kl(pi[1:], mu[None]) - bregman_kl(pi[:-1], pi[1:])
    scale = 1.0 + np.abs(lhs).max()
    return _worst("Lemma 3.2 (three-point, μ = π*)", rhs - lhs, tolerance * scale, ("k", "s"))


def lemma_3_3(traj: Trajectory, tolerance: float = 1e-10) -> Check:
    """Lemma 3.3 (performance difference) as an identity, for the pairs (π, π') = (π_k, π_{k+1})
    and (π_k, π*), every task i and state s:

        Vⁱ_{π'}(s) − Vⁱ_π(s) = 1/(1−γ) Σ_{s'} d^s_{π'}(s') ⟨Qⁱ_π(s',·), π'(·|s') − π(·|s')⟩,
        d^s_{π'} = (1−γ)(I − γP_{π'})⁻¹[s, ·].

    Slack is −max |left − right| (relative to 1 + |V|).
    """
    mdp = traj.mdp
    pi_star = optimal_policy(mdp)
    V_star, _ = evaluate(mdp, pi_star)
    eye = np.eye(mdp.n_states)
    worst, where = 0.0, ""
    for k in range(traj.pi.shape[0] - 1):
        for label, new_pi, new_V in (("π_{k+1}", traj.pi[k + 1], traj.V[k + 1]), ("π*", pi_star, V_star)):
            occupancy = np.linalg.inv(eye - mdp.gamma * transition_matrix(mdp, new_pi))  # d/(1−γ)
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
    _require_incremental(traj, "Lemma 3.4")
    idx = np.arange(K)
    q = traj.Q[idx, traj.tasks]
    gain = traj.V[idx + 1, traj.tasks] - traj.V[idx, traj.tasks]  # (K, S)
    inner = np.einsum("ksa,ksa->ks", q, traj.pi[1:] - traj.pi[:-1])
    divergences = (bregman_kl(traj.pi[1:], traj.pi[:-1]) + bregman_kl(traj.pi[:-1], traj.pi[1:])) / traj.steps[:, None]
    slack = np.minimum(gain - inner, inner - divergences)
    scale = 1.0 + np.abs(gain).max()
    return _worst("Lemma 3.4 (drawn task improves)", slack, tolerance * scale, ("k", "s"))


def _reward_scale(mdp: MultiTaskMDP) -> float:
    """B with |ℛⁱ| ≤ B: 1 as the thesis assumes (rewards in [0, 1], or [−1, 1] for its mazes),
    max |R| for larger rewards, so that |Qⁱ|, |Vⁱ| ≤ B/(1−γ)."""
    return max(1.0, float(np.abs(mdp.R).max()))


def _require_incremental(traj: Trajectory, name: str) -> None:
    if np.any(traj.tasks < 0):
        raise ValueError(f"{name} is about an incremental run (IPMD), not centralised PMD")


def lemma_3_5(traj: Trajectory, tolerance: float = 1e-12) -> Check:
    """Lemma 3.5: ‖π_{k+1}(·|s) − π_k(·|s)‖₁ ≤ α_k·B/(1−γ) for every k and s, with B = 1 as
    printed (rewards in [−1, 1], so |Q| ≤ 1/(1−γ)), or B = max |R| for larger rewards."""
    mdp = traj.mdp
    B = _reward_scale(mdp)
    if np.all(traj.tasks < 0):  # PMD steps on Σᵢ Qⁱ, N times larger
        B *= mdp.n_tasks
    moved = np.abs(traj.pi[1:] - traj.pi[:-1]).sum(axis=2)
    slack = traj.steps[:, None] * B / (1 - mdp.gamma) - moved
    return _worst("Lemma 3.5 (step length)", slack, tolerance, ("k", "s"))


def assumption_1(run: Run, tau: int) -> Check:
    """Assumption 1 for the order the run used: every task in every window of τ iterations.
    Slack is τ − (realised τ)."""
    return Check(f"Assumption 1 (τ = {tau})", float(tau - run.tau), 0.0, f"realised τ = {run.tau}")


def _theorem_steps(t: np.ndarray, tau_: int) -> np.ndarray:
    return 2.0 / np.sqrt(t + tau_ + 1.0)


def step_size_sums(k_max: int = 10**6, taus=range(1, 101), step: Callable = _theorem_steps) -> list[Check]:
    """The three step-size inequalities used after Eq. (3.7), for α_k = 2/√(k+τ+1) (α_k = α₀ for
    k ≤ 0), every k = 1..k_max and every τ in ``taus``::

        Σ_{t<k} α_{t+1} ≥ 4√(k+τ+2) − 4√(τ+3)
        Σ_{t<k} (α_{t−τ})² ≤ 4 + 4 ln(k+τ)
        Σ_{t<k} (α_{t−τ} − α_t) ≤ 2√τ

    ``step(t, tau)`` replaces the schedule (to show the checks can fail).
    """
    worst = [(np.inf, ""), (np.inf, ""), (np.inf, "")]
    kk = np.arange(1, k_max + 1, dtype=np.float64)
    for tau_ in taus:
        alpha = step(np.arange(0, k_max + 1, dtype=np.float64), tau_)  # α_0..α_{k_max}
        delayed = alpha[np.maximum(np.arange(k_max) - tau_, 0)]  # α_{t−τ}, t = 0..k_max−1
        sums = (
            np.cumsum(alpha[1:]) - (4 * np.sqrt(kk + tau_ + 2) - 4 * np.sqrt(tau_ + 3)),
            (4 + 4 * np.log(kk + tau_)) - np.cumsum(delayed**2),
            2 * np.sqrt(tau_) - np.cumsum(delayed - alpha[:-1]),
        )
        for j, slack in enumerate(sums):
            i = int(np.argmin(slack))
            if slack[i] < worst[j][0]:
                worst[j] = (float(slack[i]), f"k={i + 1}, τ={tau_}")
    names = ("Σ α_{t+1} ≥ 4√(k+τ+2) − 4√(τ+3)", "Σ α²_{t−τ} ≤ 4 + 4 ln(k+τ)", "Σ (α_{t−τ} − α_t) ≤ 2√τ")
    return [Check(name, slack, 1e-9, where) for name, (slack, where) in zip(names, worst)]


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
    _require_incremental(traj, "Eq. (3.5)")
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
        check = _worst(f"Eq. (3.5) {label}: ≤ τα_(k−τ)/(1−γ)^{power}", slack, 1e-12, ("k−τ", "i", "s"))
        checks.append(check)
    return checks[0], checks[1]


def per_task_gaps(traj: Trajectory, rho) -> Check:
    """E_{s∼ρ}[Vⁱ_{π*}(s) − Vⁱ_{π_k}(s)] ≥ 0 for every task i and iterate k.

    The proof of Theorem 3.6 needs it when it replaces α_{τ_k^i} by the smaller α_{k+1} in front
    of this gap ("combining with the fact that α_{τ_k^i} ≥ α_k ≥ α_{k+1}"). π* maximises the
    *sum* over tasks, not each task, so an individual gap can be negative and the step does not
    follow. Slack is the most negative gap.
    """
    mdp = traj.mdp
    V_star, _ = evaluate(mdp, optimal_policy(mdp))
    gaps = np.einsum("s,kns->kn", np.asarray(rho), V_star[None] - traj.V)
    return _worst("per-task gap under ρ* ≥ 0 (step after 3.6)", gaps, 1e-10, ("k", "i"))


def before_summing(traj: Trajectory, rho, tau_: int, v_power: int = 2) -> Check:
    """The proof's per-iteration inequality just before "Summing up both sides over
    τ_k^i = k−τ+1, …, k", for every k ≥ τ with e_k = f(π*) − f(π_k) under ``rho`` (ρ*)::

        (1−γ)α_{k+1}e_{k+1} ≤ γ(α_k e_k − α_{k+1}e_{k+1}) + N(1+γ)τ(α_{k−τ})²/(1−γ)^p
                              + Σᵢ E_ρ[D_{π_{τ_k^i}}^{π*} − D_{π_{τ_k^i+1}}^{π*}] + (2Nγ/(1−γ))(α_{k−τ} − α_k)

    with p = 2 as printed (3 after the Eq. 3.5 correction). α_k are the run's steps, which must
    be the decreasing schedule the proof assumes (α_k = α₀ for k ≤ 0). For rewards beyond
    [−1, 1] the α² term scales with B² and the last term with B (B = max |R|).
    """
    _require_incremental(traj, "the display before summing")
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
    return _worst(f"display before summing (p = {v_power})", (rhs - lhs)[:, None], 1e-10, ("k−τ", "_"))


def lemma_checks(mdp: MultiTaskMDP, run: Run, tau_: int | None = None) -> pd.DataFrame:
    """All per-run checks of an IPMD run as a tidy table (one row per check)."""
    traj = trajectory(mdp, run)
    tau_ = run.tau if tau_ is None else tau_
    checks = [lemma_3_2(traj), lemma_3_3(traj), lemma_3_4(traj), lemma_3_5(traj), assumption_1(run, tau_)]
    if run.iterations > tau_:
        checks.extend(eq_3_5(traj, tau_))
    return pd.DataFrame([c.as_row() for c in checks])


def iterate_errors(run: Run, optimum: float) -> pd.DataFrame:
    """For k = 1..K: the last iterate's error e_k = f* − f(π_k), the best min_{t≤k} e_t and the
    worst max_{t≤k} e_t (with f as the run evaluated it, i.e. under the MDP's ρ)."""
    last = optimum - run.objective
    return pd.DataFrame({
        "k": np.arange(1, run.iterations + 1),
        "last": last,
        "best": np.minimum.accumulate(last),
        "worst": np.maximum.accumulate(last),
    })


def fitted_rate(k, error) -> float:
    """Least-squares slope of log(error) against log(k): −1/2 for the O(1/√k) of Theorem 3.6.
    Only positive errors enter the fit."""
    k = np.asarray(k, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    keep = error > 0
    if keep.sum() < 2:
        raise ValueError("fitted_rate needs at least two positive errors")
    slope, _ = np.polyfit(np.log(k[keep]), np.log(error[keep]), 1)
    return float(slope)


def against_bound(errors: pd.DataFrame, N, tau_, gamma, gap0, D0, forms=("theorem_3_6", "corrected")) -> pd.DataFrame:
    """``errors`` (from :func:`iterate_errors`) with a column per bound form and, for each, the
    slack of the best, last and worst iterate (bound − error; negative = the bound fails)."""
    missing = {"k", "best", "last", "worst"} - set(errors.columns)
    if missing:
        raise ValueError(f"errors must have the columns of iterate_errors(), missing {sorted(missing)}")
    frame = errors[errors.k >= 2].copy()
    for form in forms:
        frame[form] = bounds.evaluate_form(form, N, tau_, gamma, frame.k.to_numpy(), gap0, D0)
        for which in ("best", "last", "worst"):
            frame[f"{form} − {which}"] = frame[form] - frame[which]
    return frame
