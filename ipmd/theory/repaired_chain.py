"""Numeric checks of the repaired chain of ``docs/theorem_3_6.md`` along real runs, step by step:
R1–R7 with exact Q and E0–E6 with estimates within ``q_error`` (:func:`~ipmd.theory.checks.repaired_checks` runs them
all as a table), ending in :func:`~ipmd.theory.checks.repaired_holds`, the bound ``ipmd.bounds.repaired`` against the
best iterate.

Users import these as ``ipmd.theory.X`` or ``ipmd.theory.checks.X``, where the reference documents
them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import numpy.typing as npt
import pandas as pd

from ..problems.mdp import MultiTaskMDP
from ..solvers.run import Run
from . import bounds
from .lemmas import lemma_3_2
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
    "reward_interval", "block_order", "q_error_holds", "step_length", "stationary_average", "visitation_average",
    "descent_step", "value_drift", "block_inequality", "summed_blocks", "repaired_step_sums", "inexact_step_sums",
    "repaired_holds", "repaired_checks",
]  # fmt: skip


def reward_interval(mdp: MultiTaskMDP) -> tuple[float, float]:
    """[r_min, r_max] for the repaired chain: the thesis' [0, 1], widened to hold every reward
    of ``mdp`` (the mazes' [−1, 1])."""
    return min(0.0, float(mdp.R.min())), max(1.0, float(mdp.R.max()))


def _half_span(mdp: MultiTaskMDP) -> float:
    """c = ΔR/(2(1−γ)): every Qⁱ_π(s,·) lies in an interval of length 2c."""
    r_min, r_max = reward_interval(mdp)
    return (r_max - r_min) / (2 * (1 - mdp.gamma))


def block_order(tasks: npt.ArrayLike, n_tasks: int, block: int) -> Check:
    """The order assumption of ``bounds.repaired``: in every complete block of ``block``
    iterations (bτ, …, (b+1)τ − 1) every task is drawn exactly block/N times.

    Slack is −(the largest deviation of a task's count from block/N); cyclic and shuffled orders
    pass with block = N, an order that draws one task more often fails.
    """
    tasks = np.asarray(tasks)
    if block % n_tasks:
        raise ValueError(f"block must be a multiple of n_tasks = {n_tasks}, got {block}")
    n_blocks = tasks.shape[0] // block
    if n_blocks == 0:
        raise ValueError(f"the run has no complete block of {block} iterations")
    counts = np.stack([(tasks[: n_blocks * block].reshape(n_blocks, block) == i).sum(axis=1)
                       for i in range(n_tasks)], axis=1)
    deviation = np.abs(counts - block // n_tasks)
    return worst_slack(f"block order (every task {block // n_tasks}× per block of {block})", -deviation, 0.0,
                       ("block", "task"))


def _per_step(traj: Trajectory, q_error: float | npt.ArrayLike) -> np.ndarray:
    """ε_t for t < K, (K,): ``q_error`` as a number or one per step."""
    K = traj.steps.shape[0]
    eps = np.asarray(q_error, dtype=np.float64)
    if eps.ndim == 0:
        eps = np.full(K, float(eps))
    if eps.shape[0] < K or eps.ndim != 1 or not np.all(eps >= 0):
        raise ValueError(f"q_error must be a number >= 0 or one per step (>= {K} entries), got shape {eps.shape}")
    return eps[:K]


def q_error_holds(traj: Trajectory, q_hat: npt.ArrayLike, q_error: float | npt.ArrayLike, *,
                  modulo_constants: bool = False,
                  tolerance: float = 1e-12) -> Check:
    """(E0) The assumption of the inexact chain: ‖Q̂_t − Q^{i_t}_{π_t}‖∞ ≤ ε_t for every step t,
    with ``q_hat`` (K, S, A) the estimates the steps used. With ``modulo_constants`` the weaker
    form: min_κ max_a |Q̂_t(s,a) − Q_t(s,a) − κ| = ½(max_a − min_a of the difference) ≤ ε_t for
    every s (the KL step is the same for Q̂ and Q̂ − κ(s))."""
    require_incremental(traj, "q_error_holds")
    q_hat = np.asarray(q_hat, dtype=np.float64)
    difference = q_hat - drawn_q(traj)
    if modulo_constants:
        size = (difference.max(axis=2) - difference.min(axis=2)) / 2
    else:
        size = np.abs(difference).max(axis=2)
    slack = _per_step(traj, q_error)[:, None] - size
    return worst_slack("(E0) ‖Q̂_t − Q_t‖ ≤ ε_t" + (" modulo constants" if modulo_constants else ""), slack, tolerance,
                       ("t", "s"))


def step_length(traj: Trajectory, tolerance: float = 1e-12, *, q_error: float | npt.ArrayLike = 0.0) -> Check:
    """(R1) Lemma 3.5 with the half-span of Q: ‖π_{t+1}(·|s) − π_t(·|s)‖₁ ≤ α_t·c,
    c = ΔR/(2(1−γ)); (E1) with estimates ‖Q̂_t − Q_t‖∞ ≤ ε_t (``q_error``), ≤ α_t(c + ε_t).

    Lemma 3.2 with μ = π_t and Pinsker give ‖π_{t+1} − π_t‖₁² ≤ α_t⟨Q̂, π_{t+1} − π_t⟩, and
    ⟨Q̂, x⟩ ≤ (c + ε)‖x‖₁ for Σx = 0 because Q̂(s,·) lies in an interval of length 2c + 2ε.
    """
    require_incremental(traj, "step_length")
    moved = np.abs(traj.pi[1:] - traj.pi[:-1]).sum(axis=2)
    slack = traj.steps[:, None] * (_half_span(traj.mdp) + _per_step(traj, q_error)[:, None]) - moved
    name = "(R1) step length ≤ α_t ΔR/(2(1−γ))" if np.all(_per_step(traj, q_error) == 0) else \
        "(E1) step length ≤ α_t(c + ε_t)"
    return worst_slack(name, slack, tolerance, ("t", "s"))


def stationary_average(traj: Trajectory, rho: npt.ArrayLike, tolerance: float = 1e-9) -> Check:
    """(R2a) Lemma 3.3 averaged over ρ* (used by the thesis after Eq. 3.3 and by R2), for the
    drawn task i = i_t and every t:

        E_{s∼ρ*}⟨Qⁱ_t(s,·), π*(·|s) − π_t(·|s)⟩ = (1−γ)·E_{s∼ρ*}[Vⁱ_*(s) − Vⁱ_t(s)],

    an identity because ρ* is stationary for P_{π*}. Slack is −|left − right| (relative).
    """
    require_incremental(traj, "stationary_average")
    return _weighted_average(traj, rho, rho, "(R2a) E_ρ*⟨Qⁱ_t, π* − π_t⟩ = (1−γ)gⁱ_t", tolerance)


def visitation_average(traj: Trajectory, rho: npt.ArrayLike, weights: npt.ArrayLike | None = None,
                       tolerance: float = 1e-9) -> Check:
    """(R2a for any ρ, §7 of ``docs/theorem_3_6.md``) Lemma 3.3 with π′ = π* from ρ, for the
    drawn task i = i_t and every t:

        E_{s∼d_ρ^{π*}}⟨Qⁱ_t(s,·), π*(·|s) − π_t(·|s)⟩ = (1−γ)·E_{s∼ρ}[Vⁱ_*(s) − Vⁱ_t(s)],

    d_ρ^{π*} = ``bounds.visitation_distribution(mdp, π*, ρ)`` (``weights``, computed if None).
    For the start state ρ of the thesis' figures this is the weighting of Φ and D0 that makes
    R2 hold; with ``weights = ρ`` it fails unless ρ is stationary for π*.
    """
    require_incremental(traj, "visitation_average")
    return _weighted_average(traj, rho, weights, "(R2a, §7) E_{d_ρ^π*}⟨Qⁱ_t, π* − π_t⟩ = (1−γ)gⁱ_t(ρ)", tolerance)


def _weighted_average(traj: Trajectory, rho: npt.ArrayLike, weights: npt.ArrayLike | None, name: str,
                      tolerance: float) -> Check:
    """Lemma 3.3 with π′ = π* for the drawn task, its left side weighted by ``weights``
    (d_ρ^{π*} when None) and its right side the per-task gaps from ``rho``: the check of
    :func:`stationary_average` (weights ρ = ρ*) and :func:`visitation_average`."""
    pi_star, gaps, _, _ = rho_errors(traj, rho)
    if weights is None:
        weights = bounds.visitation_distribution(traj.mdp, pi_star, np.asarray(rho, dtype=np.float64))
    K = traj.tasks.shape[0]
    q = drawn_q(traj)
    left = np.einsum("s,ts->t", np.asarray(weights), np.einsum("tsa,tsa->ts", q, pi_star[None] - traj.pi[:K]))
    right = (1 - traj.mdp.gamma) * gaps[np.arange(K), traj.tasks]
    error = np.abs(left - right) / (1.0 + np.abs(right).max())
    return worst_slack(name, -error[:, None], tolerance, ("t", "_"))


def descent_step(traj: Trajectory, rho: npt.ArrayLike, tolerance: float = 1e-9, *,
                 q_error: float | npt.ArrayLike = 0.0, weights: npt.ArrayLike | None = None) -> Check:
    """(R2) The per-iteration inequality of the repaired chain, for every t with i = i_t::

        (1−γ)α_t gⁱ_t ≤ Φ_t − Φ_{t+1} + α_t² c²/2,

    gⁱ_t = E_ρ*[Vⁱ_* − Vⁱ_t] (may be negative), Φ_t = E_ρ*[D_{π_t}^{π*}], c = ΔR/(2(1−γ)).
    From Lemma 3.2 with μ = π* (3.3), R2a, and α⟨Q, π_{t+1} − π_t⟩ − D_{π_t}^{π_{t+1}} ≤ α²c²/2
    (Pinsker and ⟨Q, x⟩ ≤ c‖x‖₁) in place of Lemma 3.4. (E2) with estimates (``q_error`` ε_t)
    the right side gains: α_t²(c + ε_t)²/2 + 2α_t ε_t. ``weights``: the weighting of Φ (§7).
    """
    require_incremental(traj, "descent_step")
    _, gaps, _, phi = rho_errors(traj, rho, weights)
    K = traj.tasks.shape[0]
    alpha, g = traj.steps, traj.mdp.gamma
    eps = _per_step(traj, q_error)
    lhs = (1 - g) * alpha * gaps[np.arange(K), traj.tasks]
    rhs = phi[:-1] - phi[1:] + alpha**2 * (_half_span(traj.mdp) + eps) ** 2 / 2 + 2 * alpha * eps
    scale = 1.0 + np.abs(phi).max()
    return worst_slack("(R2) (1−γ)α_t gⁱ_t ≤ Φ_t − Φ_{t+1} + α_t²c²/2", (rhs - lhs)[:, None], tolerance * scale,
                       ("t", "_"))


def value_drift(traj: Trajectory, block: int, tolerance: float = 1e-10, *,
                q_error: float | npt.ArrayLike = 0.0) -> Check:
    """(R3) How far a task's value moves within a block, for every t in block b, task i and
    state s, E = (b+1)τ the block's end::

        |Vⁱ_E(s) − Vⁱ_t(s)| ≤ (c²/(1−γ)) Σ_{u=t}^{E−1} α_u.

    Lemma 3.3 bounds |Vⁱ_{π'} − Vⁱ_π| by (c/(1−γ)) max_{s'}‖π' − π‖₁ (Q's half-span again), and
    R1 sums the steps. This is Eq. (3.5) with the 1/(1−γ) the printed last line drops. (E3) with
    estimates (``q_error`` ε_u) E1 makes it (c/(1−γ)) Σ_{u=t}^{E−1} α_u(c + ε_u).
    """
    require_incremental(traj, "value_drift")
    K = traj.tasks.shape[0]
    n_blocks = K // block
    if n_blocks == 0:
        raise ValueError(f"value_drift needs at least one complete block of {block} iterations")
    c = _half_span(traj.mdp)
    t = np.arange(n_blocks * block)
    end = (t // block + 1) * block
    remaining = np.concatenate(([0.0], np.cumsum(traj.steps * (c + _per_step(traj, q_error)))))  # Σ_{u<t} α_u ĉ_u
    allowance = c / (1 - traj.mdp.gamma) * (remaining[end] - remaining[t])
    moved = np.abs(traj.V[end] - traj.V[t])  # (T, N, S)
    return worst_slack("(R3) |Vⁱ_E − Vⁱ_t| ≤ c²/(1−γ) Σ α", allowance[:, None, None] - moved, tolerance,
                       ("t", "i", "s"))


def _block_terms(traj: Trajectory, block: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    n_blocks = traj.tasks.shape[0] // block
    if n_blocks == 0:
        raise ValueError(f"the run has no complete block of {block} iterations")
    return (n_blocks, *bounds.block_step_terms(traj.steps, block))


def block_inequality(traj: Trajectory, rho: npt.ArrayLike, block: int, tolerance: float = 1e-9, *,
                     q_error: float | npt.ArrayLike = 0.0,
                     weights: npt.ArrayLike | None = None) -> Check:
    """(R4) The inequality of one block b (iterations bτ, …, E − 1, E = (b+1)τ), for a block
    order with m = τ/N draws of each task per block::

        m(1−γ)α_b^min e_E ≤ Φ_{bτ} − Φ_E + ΔR Σ_{t∈b}(α_t − α_b^min) + c²[½(Σ_{t∈b}α_t)² + Σ_{t∈b}α_t²],

    α_b^min = α_{E−1}. Sum R2 over the block, move each gap to the block's end with R3, and
    split α_t = α_b^min + (α_t − α_b^min): the first part weighs every task equally (m times,
    so the gaps add up to e_E), the second is bounded with gⁱ ≥ −ΔR/(1−γ) (negative gaps).
    (E4) with estimates (``q_error``) the right side gains X_b (``bounds.block_error_terms``).
    """
    require_incremental(traj, "block_inequality")
    mdp = traj.mdp
    _, _, error, phi = rho_errors(traj, rho, weights)
    n_blocks, smallest, variation, squares = _block_terms(traj, block)
    r_min, r_max = reward_interval(mdp)
    ends = (np.arange(n_blocks) + 1) * block
    g = mdp.gamma
    lhs = block / mdp.n_tasks * (1 - g) * smallest * error[ends]
    rhs = phi[ends - block] - phi[ends] + (r_max - r_min) * variation + _half_span(mdp) ** 2 * squares
    rhs = rhs + bounds.block_error_terms(traj.steps, block, _per_step(traj, q_error), _half_span(mdp))
    scale = 1.0 + np.abs(phi).max()
    return worst_slack("(R4) block inequality", (rhs - lhs)[:, None], tolerance * scale, ("block", "_"))


def summed_blocks(traj: Trajectory, rho: npt.ArrayLike, block: int, tolerance: float = 1e-9, *,
                  q_error: float | npt.ArrayLike = 0.0,
                  weights: npt.ArrayLike | None = None) -> Check:
    """(R5–R6) R4 summed over the blocks b < B, divided by m(1−γ)Σ_b α_b^min: for every B,

        min_{b<B} e_{(b+1)τ} ≤ [D0 + ΔR·S_var + c²·S_sq] / (m(1−γ)·S_min)

    with the run's exact step sums (``bounds.repaired_from_steps``). Slack is bound − error.
    (E5) with estimates (``q_error``) the numerator gains Σ_b X_b.
    """
    require_incremental(traj, "summed_blocks")
    mdp = traj.mdp
    _, _, error, phi = rho_errors(traj, rho, weights)
    n_blocks = traj.tasks.shape[0] // block
    r_min, r_max = reward_interval(mdp)
    bound = bounds.repaired_from_steps(mdp.n_tasks, block, mdp.gamma, traj.steps, phi[0], r_min=r_min, r_max=r_max,
                                       q_error=_per_step(traj, q_error))
    best = np.minimum.accumulate(error[(np.arange(n_blocks) + 1) * block])
    return worst_slack("(R6) best block end ≤ summed bound", (bound - best)[:, None], tolerance, ("B−1", "_"))


def repaired_step_sums(n_blocks: int = 10**6, taus: Iterable[int] = range(1, 101),
                       step: Callable[[np.ndarray, int], np.ndarray] = theorem_steps) -> list[Check]:
    """(R7) The three step-size bounds of the repaired chain, for α_t = 2/√(t+τ+1), every
    B = 1..``n_blocks`` and every block length τ in ``taus``::

        S_min = Σ_{b<B} α_{(b+1)τ−1}                        ≥ (4/√τ)(√(B+2) − √2)
        S_var = Σ_{b<B} Σ_{t∈b}(α_t − α_{(b+1)τ−1})          ≤ (τ−1)·2/√(τ+1)
        S_sq  = Σ_{b<B} [½(Σ_{t∈b}α_t)² + Σ_{t∈b}α_t²]       ≤ (2τ + 4)(1 + ln B)

    ``step(t, tau)`` replaces the schedule (to show the checks can fail).
    """
    B = np.arange(1, n_blocks + 1, dtype=np.float64)

    def slacks(tau_: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        smallest, variation, squares = bounds.block_step_terms(step(np.arange(n_blocks * tau_, dtype=np.float64), tau_),
                                                               tau_)
        return (
            np.cumsum(smallest) - 4 / np.sqrt(tau_) * (np.sqrt(B + 2) - np.sqrt(2)),
            (tau_ - 1) * 2 / np.sqrt(tau_ + 1) - np.cumsum(variation),
            (2 * tau_ + 4) * (1 + np.log(B)) - np.cumsum(squares),
        )

    names = ("(R7) S_min ≥ (4/√τ)(√(B+2) − √2)", "(R7) S_var ≤ (τ−1)α₀", "(R7) S_sq ≤ (2τ+4)(1 + ln B)")
    return worst_over_taus(names, taus, slacks, "B")


def inexact_step_sums(n_blocks: int = 10**6, taus: Iterable[int] = range(1, 101),
                      step: Callable[[np.ndarray, int], np.ndarray] = theorem_steps) -> list[Check]:
    """(E6) The three extra step-size bounds of the inexact chain, for α_t = 2/√(t+τ+1), every
    B = 1..``n_blocks`` and every block length τ in ``taus``::

        S_step   = Σ_{t<Bτ} α_t                                  ≤ 4√τ(√(B+1) − 1)
        S_cross  = Σ_{b<B} [½(Σ_{t∈b}α_t)² + (3/2)Σ_{t∈b}α_t²]   ≤ (2τ + 6)(1 + ln B)
        S_square = Σ_{t<Bτ} α_t²                                 ≤ 4 ln(B+1)

    ``step(t, tau)`` replaces the schedule (to show the checks can fail).
    """
    B = np.arange(1, n_blocks + 1, dtype=np.float64)

    def slacks(tau_: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        alpha = step(np.arange(n_blocks * tau_, dtype=np.float64), tau_).reshape(n_blocks, tau_)
        return (
            4 * np.sqrt(tau_) * (np.sqrt(B + 1) - 1) - np.cumsum(alpha.sum(axis=1)),
            (2 * tau_ + 6) * (1 + np.log(B)) - np.cumsum(0.5 * alpha.sum(axis=1) ** 2 + 1.5 * (alpha**2).sum(axis=1)),
            4 * np.log(B + 1) - np.cumsum((alpha**2).sum(axis=1)),
        )

    names = ("(E6) S_step ≤ 4√τ(√(B+1) − 1)", "(E6) S_cross ≤ (2τ+6)(1 + ln B)", "(E6) S_square ≤ 4 ln(B+1)")
    return worst_over_taus(names, taus, slacks, "B")


def repaired_holds(traj: Trajectory, rho: npt.ArrayLike, block: int, order: str = "block", tolerance: float = 1e-9, *,
                   q_error: float | npt.ArrayLike = 0.0, weights: npt.ArrayLike | None = None) -> Check:
    """The end of the chain: min_{1≤t≤k}[f(π*) − f(π_t)] ≤ ``bounds.repaired`` at every k of
    the run (rewards in :func:`reward_interval`). The run must use ``steps.theorem(block)``.
    ``q_error``: a number ε or one per step (E0–E6); ``weights``: the weighting of D0 (§7)."""
    require_incremental(traj, "repaired_holds")
    mdp = traj.mdp
    _, _, error, phi = rho_errors(traj, rho, weights)
    K = traj.tasks.shape[0]
    r_min, r_max = reward_interval(mdp)
    ks = np.arange(1, K + 1)
    eps = q_error if np.ndim(q_error) == 0 else _per_step(traj, q_error)
    bound = bounds.repaired(mdp.n_tasks, block, mdp.gamma, ks, 0.0, max(float(phi[0]), 0.0),
                            r_min=r_min, r_max=r_max, order=order, q_error=eps)
    best = np.minimum.accumulate(error[1:])
    return worst_slack("repaired bound ≥ best iterate", (bound - best)[:, None], tolerance, ("k−1", "_"))


def repaired_checks(mdp: MultiTaskMDP, run: Run, rho: npt.ArrayLike, block: int | None = None, *,
                    q_error: float | npt.ArrayLike = 0.0, q_hat: npt.ArrayLike | None = None,
                    weights: npt.ArrayLike | None = None) -> pd.DataFrame:
    """Every step of the repaired chain (R1–R7 and the final bound) along one run, as a tidy
    table. ``rho`` is ρ*; ``block`` defaults to N (cyclic or shuffled order). For a run with
    estimated Q pass ``q_error`` (ε, a number or one per step) and ``q_hat`` (K, S, A), the
    estimates the steps used: the table then checks E0–E5 (Lemma 3.2 with Q̂, and E0 itself).
    For a ρ that is not stationary for π* (the start state) pass ``weights`` = d_ρ^{π*} (§7):
    R2a is then checked as :func:`visitation_average`."""
    block = mdp.n_tasks if block is None else block
    traj = trajectory(mdp, run)
    average = stationary_average(traj, rho) if weights is None else visitation_average(traj, rho, weights)
    if q_hat is not None:
        average = q_error_holds(traj, q_hat, q_error)
    checks = [block_order(run.tasks, mdp.n_tasks, block), step_length(traj, q_error=q_error), average,
              descent_step(traj, rho, q_error=q_error, weights=weights), value_drift(traj, block, q_error=q_error),
              block_inequality(traj, rho, block, q_error=q_error, weights=weights),
              summed_blocks(traj, rho, block, q_error=q_error, weights=weights),
              repaired_holds(traj, rho, block, q_error=q_error, weights=weights)]
    if q_hat is not None:
        checks.insert(2, lemma_3_2(traj, q=q_hat))
        checks.insert(3, stationary_average(traj, rho) if weights is None else visitation_average(traj, rho, weights))
    return pd.DataFrame([c.as_row() for c in checks])
