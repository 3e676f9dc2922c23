"""What every check of :mod:`ipmd.theory.checks` shares: the outcome of a check
(:class:`~ipmd.theory.checks.Check`), a run's iterates with their exact values
(:class:`~ipmd.theory.checks.Trajectory`, :func:`~ipmd.theory.checks.trajectory`), and the helpers
the lemma checks (:mod:`ipmd.theory.lemmas`) and the repaired chain's
(:mod:`ipmd.theory.repaired_chain`) both use: the worst slack of an inequality, the Q each update
used, π* with the per-task gaps and Φ_t, and the step size of Theorem 3.6.

Users import these as ``ipmd.theory.X`` or ``ipmd.theory.checks.X``, where the reference documents
them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..evaluation.exact import evaluate, optimal_policy
from ..evaluation.policy import bregman_kl
from ..problems.mdp import MultiTaskMDP
from ..solvers.run import Run

__all__ = ["Check", "Trajectory", "trajectory"]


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


def worst_slack(name: str, slack: np.ndarray, tolerance: float, labels: tuple[str, ...]) -> Check:
    index = np.unravel_index(int(np.argmin(slack)), slack.shape)
    where = ", ".join(f"{label}={i}" for label, i in zip(labels, index))
    return Check(name, float(slack[index]), tolerance, where)


def worst_over_taus(names: Sequence[str], taus: Iterable[int], slacks: Callable[[int], Sequence[np.ndarray]],
                    label: str) -> list[Check]:
    """The worst slack of each inequality in ``names`` over every τ in ``taus``; ``slacks(τ)``
    returns one slack array per inequality, indexed by ``label`` − 1."""
    worst = [(np.inf, "")] * len(names)
    for tau_ in taus:
        for j, slack in enumerate(slacks(tau_)):
            i = int(np.argmin(slack))
            if slack[i] < worst[j][0]:
                worst[j] = (float(slack[i]), f"{label}={i + 1}, τ={tau_}")
    return [Check(name, slack, 1e-9, where) for name, (slack, where) in zip(names, worst)]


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


def drawn_q(traj: Trajectory) -> np.ndarray:
    """Q^{i_k}_{π_k}, (K, S, A): the Q each update used (Σᵢ Qⁱ for centralised PMD)."""
    K = traj.tasks.shape[0]
    if np.all(traj.tasks < 0):
        return traj.Q[:K].sum(axis=1)
    return traj.Q[np.arange(K), traj.tasks]


def require_incremental(traj: Trajectory, name: str) -> None:
    if np.any(traj.tasks < 0):
        raise ValueError(f"{name} is about an incremental run (IPMD), not centralised PMD")


def rho_errors(traj: Trajectory, rho: npt.ArrayLike,
               weights: npt.ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """π*, per-task gaps gⁱ_t = E_ρ[Vⁱ_* − Vⁱ_t] (K+1, N), e_t = Σᵢ gⁱ_t and
    Φ_t = E_w[D_{π_t}^{π*}] (K+1,), w = ``weights`` (ρ by default: ρ* is its own d_{ρ*}^{π*};
    for another ρ pass w = ``bounds.visitation_distribution(mdp, π*, ρ)``, §7 of the document)."""
    mdp = traj.mdp
    pi_star = optimal_policy(mdp)
    V_star, _ = evaluate(mdp, pi_star)
    rho = np.asarray(rho, dtype=np.float64)
    weights = rho if weights is None else np.asarray(weights, dtype=np.float64)
    gaps = np.einsum("s,kns->kn", rho, V_star[None] - traj.V)
    divergence = bregman_kl(traj.pi, pi_star[None]) @ weights
    return pi_star, gaps, gaps.sum(axis=1), divergence


def theorem_steps(t: np.ndarray, tau_: int) -> np.ndarray:
    return 2.0 / np.sqrt(t + tau_ + 1.0)
