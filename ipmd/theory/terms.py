"""The problem's terms of Theorem 3.6: ρ*, the stationary distribution of π* that weighs f
(Eq. 2.5), whether the objective is informative under it, π*'s discounted visitation d_ρ^π, and
gap0 = f(π*) − f(π₀) and D0 = E[D_{π₀}^{π*}], the constants of every form.

Users import these as ``ipmd.bounds.X`` (:mod:`ipmd.theory.bounds`), where the reference
documents them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..evaluation.exact import evaluate, optimal_policy, transition_matrix
from ..evaluation.policy import bregman_kl, check_policy, uniform_policy
from ..problems.mdp import MultiTaskMDP

__all__ = ["stationary_distribution", "RhoStar", "rho_star", "problem_terms", "visitation_distribution"]


def stationary_distribution(mdp: MultiTaskMDP, pi: npt.ArrayLike) -> np.ndarray:
    """The stationary distribution of the chain P_π, (n_states,).

    Raises ``ValueError`` when it is not unique, i.e. when P_π has more than one closed
    communicating class.
    """
    import scipy.sparse as sps
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import spsolve

    pi = check_policy(pi, mdp)
    P_pi = sps.csr_array(transition_matrix(mdp, pi))
    P_pi.eliminate_zeros()
    n_classes, labels = connected_components(P_pi, directed=True, connection="strong")
    coo = P_pi.tocoo()
    leaving = labels[coo.row] != labels[coo.col]  # an edge out of its class: that class is not closed
    open_classes = np.unique(labels[coo.row[leaving]])
    closed = sorted(set(range(n_classes)) - set(open_classes.tolist()))
    if len(closed) != 1:
        raise ValueError(
            f"the stationary distribution of P_π is not unique: the chain has {len(closed)} closed "
            f"classes (states {[np.flatnonzero(labels == c).tolist()[:5] for c in closed]}…)"
        )
    # Every stationary distribution lives on the closed class: solve there, exactly 0 elsewhere.
    members = np.flatnonzero(labels == closed[0])
    if mdp.is_sparse:
        # (Pᵀ − I)d = 0 on the class with its last equation replaced by Σd = 1: a sparse solve.
        block = sps.csr_array(P_pi[members][:, members])
        system = sps.lil_array(block.T - sps.identity(members.size, format="csr"))
        system[members.size - 1, :] = np.ones(members.size)
        target = np.zeros(members.size)
        target[-1] = 1.0
        on_class = np.clip(np.atleast_1d(spsolve(sps.csc_array(system), target)), 0.0, None)
    else:
        block = P_pi.toarray()[np.ix_(members, members)]
        system = np.vstack([block.T - np.eye(members.size), np.ones((1, members.size))])
        target = np.concatenate([np.zeros(members.size), [1.0]])
        on_class = np.clip(np.linalg.lstsq(system, target, rcond=None)[0], 0.0, None)
    distribution = np.zeros(mdp.n_states)
    distribution[members] = on_class / on_class.sum()
    return distribution


@dataclass(frozen=True)
class RhoStar:
    """ρ*, the stationary distribution of P under π* (Eq. 2.5), and whether Theorem 3.6 can say
    anything with it: ``informative`` is False when ρ* sits on states that are absorbing under
    every action with reward 0 in every task, so that f(π) = Σᵢ E_ρ*[Vⁱ_π] = 0 for every π."""

    distribution: np.ndarray
    pi_star: np.ndarray
    informative: bool
    reason: str


def rho_star(mdp: MultiTaskMDP) -> RhoStar:
    """ρ* for ``mdp`` and whether the theorem's objective is informative under it."""
    pi_star = optimal_policy(mdp)
    distribution = stationary_distribution(mdp, pi_star)
    support = np.flatnonzero(distribution > 0)
    if np.all(mdp.terminal()[support]):
        reason = (
            f"ρ* sits on state(s) {support.tolist()}, absorbing under every action with reward 0 "
            f"in every task: f(π) = Σᵢ E_ρ*[Vⁱ_π] = 0 for every π, so Theorem 3.6 bounds 0 by a "
            f"positive number"
        )
        return RhoStar(distribution, pi_star, False, reason)
    return RhoStar(distribution, pi_star, True, f"ρ* has {support.size} states in its support")


def problem_terms(mdp: MultiTaskMDP, pi0: npt.ArrayLike | None = None, *,
                  weighting: str = "stationary") -> tuple[float, float]:
    """gap0 = f(π*) − f(π₀) and D0 = E_{s∼w}[D_{π₀}^{π*}(s)] (Theorem 3.6). π₀ defaults to
    uniform; D uses 0·log 0 = 0.

    ``weighting="stationary"``: f under ρ*, the stationary distribution of π*, and w = ρ*
    (as Theorem 3.6 states it). ``weighting="start"``: f under the MDP's start distribution ρ
    (the thesis' figures) and w = d_ρ^{π*}, π*'s discounted visitation from ρ
    (:func:`visitation_distribution`), which is what the repaired proof needs for that objective
    (``docs/theorem_3_6.md``, §7). With a uniform π₀ and a deterministic π*, D0 = ln|𝒜| under either.
    """
    if weighting not in ("stationary", "start"):
        raise ValueError(f"weighting must be 'stationary' or 'start', got {weighting!r}")
    pi0 = uniform_policy(mdp) if pi0 is None else check_policy(pi0, mdp, name="pi0")
    if weighting == "stationary":
        star = rho_star(mdp)
        pi_star, objective, weights = star.pi_star, star.distribution, star.distribution
    else:
        pi_star = optimal_policy(mdp)
        objective, weights = mdp.rho, visitation_distribution(mdp, pi_star)
    f_star = objective @ evaluate(mdp, pi_star)[0].sum(axis=0)
    f_0 = objective @ evaluate(mdp, pi0)[0].sum(axis=0)
    D = bregman_kl(pi0, pi_star)
    if not np.all(np.isfinite(D[weights > 0])):
        raise ValueError(f"D0 is infinite: pi0 gives probability 0 to an action π* takes on the support of the "
                         f"{weighting} weighting")
    return float(max(f_star - f_0, 0.0)), float(weights @ np.where(weights > 0, D, 0.0))


def visitation_distribution(mdp: MultiTaskMDP, pi: npt.ArrayLike, rho: npt.ArrayLike | None = None) -> np.ndarray:
    """d_ρ^π = (1−γ) ρᵀ(I − γP_π)⁻¹, the discounted state-visitation distribution of π from
    ρ (``mdp.rho`` by default), (n_states,). Lemma 3.3 with it reads
    (1−γ)(Vⁱ_{π'}(ρ) − Vⁱ_π(ρ)) = E_{s∼d_ρ^{π'}}⟨Qⁱ_π(s,·), π'(·|s) − π(·|s)⟩; for a stationary ρ
    of P_π it is ρ itself."""
    import scipy.sparse as sps
    from scipy.sparse.linalg import spsolve

    pi = check_policy(pi, mdp)
    rho = mdp.rho if rho is None else np.asarray(rho, dtype=np.float64)
    if rho.shape != (mdp.n_states,) or not (np.all(rho >= 0) and abs(rho.sum() - 1) < 1e-9):
        raise ValueError(f"rho must be a distribution over the {mdp.n_states} states, got shape {rho.shape}")
    P_pi = transition_matrix(mdp, pi)
    if sps.issparse(P_pi):
        system = sps.csc_array(sps.identity(mdp.n_states, format="csr") - mdp.gamma * sps.csr_array(P_pi).T)
        d = np.atleast_1d(spsolve(system, (1 - mdp.gamma) * rho))
    else:
        d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * np.asarray(P_pi).T, (1 - mdp.gamma) * rho)
    d = np.clip(d, 0.0, None)
    return d / d.sum()
