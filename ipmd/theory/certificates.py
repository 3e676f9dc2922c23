"""Certificates: computable upper bounds on f(π*) − f(π) that need no f(π*).

:func:`certificate` is the reach certificate C(π) of ``docs/theory.md`` ("The reach
certificate"), from the performance-difference lemma (Lemma 3.3) and the objective of
Eq. (2.5); its computation lives in :mod:`ipmd.evaluation.certificate`, the layer the solvers
can import (their ``tol=`` stops on it). :func:`advantage_gap`, max g/(1 − γ), is the
cheaper and looser certificate it refines: 0 ≤ f(π*) − f(π) ≤ C(π) ≤ advantage_gap(π) (also
``ipmd.theory.checks.advantage_gap`` and ``ipmd.theory.advantage_gap``).
:func:`sampled_certificate` is Ĉ(π), the same solve on a reward built from Monte Carlo Q
estimates, ≥ C(π) with probability ≥ 1 − δ (``docs/theory.md``, "The sampled certificate").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from .._core.types import FloatArray, Seed
from .._core.validate import check_memory, integer, random_seed, real
from ..evaluation.certificate import Certificate, certificate_from_values, reach_certificate
from ..evaluation.exact import expected_next, solve_values
from ..evaluation.policy import check_policy
from ..problems.mdp import MultiTaskMDP, multitask_mdp
from ..sampling.estimators import check_budget, monte_carlo_q, monte_carlo_rounds
from .sampling_bounds import empirical_bernstein_error, monte_carlo_error

__all__ = ["certificate", "Certificate", "certificate_from_values", "advantage_gap", "sampled_certificate",
           "SampledCertificate", "monte_carlo_returns"]

#: The error bounds :func:`sampled_certificate` takes for its Q estimates.
SAMPLED_BOUNDS = ("hoeffding", "first_reward", "bernstein")


def certificate(mdp: MultiTaskMDP, pi: npt.ArrayLike, *, solver: str = "auto") -> float:
    """The reach certificate C(π) = max_μ ρᵀ(I − γP_μ)⁻¹ g ≥ f(π*) − f(π), g(s) = maxₐ A_π(s, a).

    A_π is the advantage of the summed reward Σᵢ ℛⁱ (all tasks share P, so Σᵢ Aⁱ_π = A_π) and
    ρ = ``mdp.rho``. By Lemma 3.3, f(π*) − f(π) = ρᵀ(I − γP_{π*})⁻¹ Σₐ π*(a|·)A_π(·, a) ≤ C(π)
    for f of Eq. (2.5); C(π) ≤ :func:`~ipmd.theory.checks.advantage_gap` = max g/(1 − γ), is 0
    when π is optimal from every state and equals the error on one-state problems. One solve for
    V_π and one optimal-control solve (policy iteration on the reward g, the problem's own P,
    layout and linear solver). Derivation: ``docs/theory.md``, "The reach certificate".

    Parameters
    ----------
    mdp : MultiTaskMDP
    pi : array_like, (n_states, n_actions)
        A policy; rows on the simplex.
    solver : str
        The sparse layout's linear solver, as in :func:`ipmd.evaluation.exact.evaluate`.

    Returns
    -------
    float
        C(π) ≥ 0 (:func:`ipmd.evaluation.certificate.reach_certificate`).
    """
    return reach_certificate(mdp, pi, solver=solver)


def advantage_gap(mdp: MultiTaskMDP, pi: npt.ArrayLike) -> float:
    """A computable certificate f(π*) − f(π) ≤ max_s max_a A_π(s, a) / (1 − γ), without f*.

    A_π = Q_π − V_π is the advantage of the summed reward Σᵢ ℛⁱ (one solve, whatever N is). By
    the performance-difference lemma, f(π*) − f(π) = E_{s∼d_ρ^{π*}} E_{a∼π*}[A_π(s, a)]/(1 − γ),
    and a mean under any distribution is at most the maximum. The certificate is ≥ 0 (max_a Q ≥
    V) and 0 exactly when π is greedy for its own Q everywhere, i.e. optimal from every state.
    This is the advantage gap of Ju and Lan, "Strongly-polynomial time and validation analysis
    of policy gradient methods" (2024), here in its max-over-states form for the summed
    objective; it bounds the error under every ρ at once, so it can be loose under a
    concentrated ρ. Works in both layouts.
    """
    pi = check_policy(pi, mdp)
    V = solve_values(mdp, pi, mdp.reward_sum[None])
    Q = mdp.reward_sum + mdp.gamma * expected_next(mdp, V)[0]
    advantage = Q - V[0][:, None]
    return float(max(advantage.max(), 0.0) / (1.0 - mdp.gamma))


@dataclass(frozen=True)
class SampledCertificate:
    """The sampled reach certificate of one policy (:func:`sampled_certificate`).

    Attributes
    ----------
    value : float
        Ĉ(π) = max_μ ρᵀ(I − γP_μ)⁻¹ĝ: ≥ C(π) ≥ f(π*) − f(π) with probability ≥ 1 − ``delta``.
    q_error : float
        ε = Σᵢ εᵢ, the largest radius of the summed estimate (max over pairs for ``"bernstein"``).
    advantage_gap : float
        max ĝ/(1 − γ) ≥ ``value``: the sampled advantage gap, valid on the same event.
    reward : (n_states,)
        ĝ(s) = max(maxₐ[Â(s, a) + u(s, a)], 0), the reward of the reach solve (an upper bound on
        g(s) = maxₐ A_π(s, a) on that event).
    transitions : int
        Transitions sampled, over all tasks.
    delta : float
        The failure probability δ.
    """

    value: float
    q_error: float
    advantage_gap: float
    reward: FloatArray
    transitions: int
    delta: float


def sampled_certificate(mdp: MultiTaskMDP, pi: npt.ArrayLike, budget: int, *, delta: float, seed: Seed,
                        horizon: int | None = None, bound: str = "first_reward",
                        solver: str = "auto") -> SampledCertificate:
    """Ĉ(π), a reach certificate from sampled Q: Ĉ(π) ≥ f(π*) − f(π) with probability ≥ 1 − δ.

    Every Qⁱ_π is estimated by :func:`ipmd.sampling.monte_carlo_q` with ``budget`` transitions
    (and ``horizon``); with probability ≥ 1 − δ/N each has |Q̂ⁱ − Qⁱ_π − κᵢ| ≤ εᵢ(s, a) for a
    constant κᵢ (``bound``, below). On the intersection (probability ≥ 1 − δ), with
    Q̂ = Σᵢ Q̂ⁱ, ε = Σᵢ εᵢ and Â(s, a) = Q̂(s, a) − Σ_b π(b|s)Q̂(s, b) (``docs/theory.md``, S1–S7)::

        |Â(s, a) − A_π(s, a)| ≤ u(s, a) = (1 − π(a|s))ε(s, a) + Σ_{b≠a} π(b|s)ε(s, b)   (≤ 2ε(1 − π(a|s)))
        g(s) = maxₐ A_π(s, a) ≤ ĝ(s) = max(maxₐ[Â(s, a) + u(s, a)], 0)
        f(π*) − f(π) ≤ C(π) ≤ Ĉ(π) = max_μ ρᵀ(I − γP_μ)⁻¹ĝ ≤ C(π) + 4 max ε/(1 − γ),

    the third by C5 and the monotonicity of the optimal value in the reward. Only Q is sampled:
    the maximum over μ is the exact optimal-control solve of
    :func:`~ipmd.evaluation.certificate.certificate_from_values` on the model's own P (C8), so
    this is a certificate for a learner that knows P but not Q_π (a planner evaluating its
    policy by simulation), not a model-free one. Where π is deterministic and optimal with
    action gaps above 4ε, ĝ = 0 and Ĉ = 0 exactly.

    Parameters
    ----------
    mdp : MultiTaskMDP
    pi : array_like, (n_states, n_actions)
        A policy; rows on the simplex.
    budget : int
        Transitions per task (:func:`~ipmd.sampling.monte_carlo_q`'s budget).
    delta : float
        Failure probability, 0 < δ < 1: δ/N per task.
    seed : int, Generator, SeedSequence or None
        The estimates' randomness; task i uses the i-th of N seeds drawn from it.
    horizon : int, optional
        Truncated rollouts of H steps (required for ``"bernstein"``); None: geometric lengths.
    bound : str
        ``"hoeffding"``: εᵢ = :func:`~ipmd.theory.bounds.monte_carlo_error` (``modulo_constants``);
        ``"first_reward"`` (default): the same with ``first_reward=True``; ``"bernstein"``:
        per-pair radii :func:`~ipmd.theory.bounds.empirical_bernstein_error` from the sample
        variance of the returns (truncated rollouts, at least 2 rounds).
    solver : str
        The sparse layout's linear solver, as in :func:`ipmd.evaluation.exact.evaluate`.

    Returns
    -------
    SampledCertificate
    """
    multitask_mdp(mdp)
    pi = check_policy(pi, mdp)
    budget = check_budget(budget)
    delta = real("delta", delta, 0.0, 1.0, open_minimum=True, open_maximum=True)
    seed = random_seed("seed", seed)
    if bound not in SAMPLED_BOUNDS:
        raise ValueError(f"bound must be one of {SAMPLED_BOUNDS}, got {bound!r}")
    if horizon is not None:
        horizon = integer("horizon", horizon, minimum=1)
    elif bound == "bernstein":
        raise ValueError("horizon is required for bound='bernstein' (the empirical Bernstein bound needs bounded "
                         "returns: truncated rollouts)")
    S, A, N, gamma = mdp.n_states, mdp.n_actions, mdp.n_tasks, mdp.gamma
    r_min, r_max = float(mdp.R.min()), float(mdp.R.max())
    if r_max == r_min:  # constant rewards: the bounds need a positive range (any enclosing one is valid)
        r_max = r_min + 1.0
    seeds = np.random.default_rng(seed).integers(2**63, size=N)
    q_sum = np.zeros((S, A))
    radii = np.zeros((S, A))
    transitions = 0
    for task in range(N):
        if bound == "bernstein":
            assert horizon is not None  # refused above
            rounds = monte_carlo_rounds(budget, gamma, S * A, horizon)
            if rounds < 2:
                raise ValueError(f"budget {budget} gives {rounds} round of horizon {horizon}: bound='bernstein' "
                                 f"needs at least 2 (a sample variance)")
            returns, used = monte_carlo_returns(mdp, pi, task, rounds, seed=int(seeds[task]), horizon=horizon)
            q_sum += returns.mean(axis=0)
            radii += empirical_bernstein_error(returns.var(axis=0, ddof=1), rounds, delta, gamma, r_min, r_max,
                                               horizon, iterations=N, modulo_constants=True)
        else:
            q, used = monte_carlo_q(mdp, pi, task, budget, int(seeds[task]), horizon)
            q_sum += q
            radii += monte_carlo_error(budget, delta, gamma, S, A, r_min, r_max, horizon, iterations=N,
                                       modulo_constants=True, first_reward=bound == "first_reward")
        transitions += used
    mean_q = (pi * q_sum).sum(axis=1, keepdims=True)  # Σ_b π(b|s) Q̂(s, b)
    mean_radius = (pi * radii).sum(axis=1, keepdims=True)  # Σ_b π(b|s) ε(s, b)
    upper = q_sum - mean_q + radii + mean_radius - 2 * pi * radii  # Â + u (S3)
    # certificate_from_values(mdp′, 0) takes g = max(maxₐ R′(s, a), 0) for the reward R′ = Â + u
    # of one task on the same P and ρ (A = R′ + γP·0 − 0): the reach solve of C8 on ĝ (S5)
    result = certificate_from_values(mdp.with_rewards(upper[None]), np.zeros(S), solver=solver)
    reward = np.maximum(upper.max(axis=1), 0.0)
    return SampledCertificate(result.value, float(radii.max()), result.advantage_gap, reward, transitions, delta)


def monte_carlo_returns(mdp: MultiTaskMDP, pi: npt.ArrayLike, task: int, rounds: int, *, seed: Seed,
                        horizon: int) -> tuple[FloatArray, int]:
    """The m = ``rounds`` individual returns of each (s, a) that
    :func:`ipmd.sampling.monte_carlo_q` averages, for truncated rollouts of ``horizon`` H steps.

    ``monte_carlo_q`` returns only their mean; here it is run once, with one round, on m disjoint
    copies of the problem (a block-diagonal sparse P), so that copy j's estimate is the j-th
    return of every pair: m i.i.d. rollouts per pair, each from (s, a) and then following π,
    as ``monte_carlo_q`` with m rounds draws them (a different random stream, the same law).
    Memory: m copies of P's non-zeros.

    Returns
    -------
    (returns, transitions)
        returns (rounds, n_states, n_actions), Gⱼ(s, a) = Σ_{t<H} γᵗ r_t; transitions m·|𝒮||𝒜|·H.
    """
    multitask_mdp(mdp)
    pi = check_policy(pi, mdp)
    m = integer("rounds", rounds, minimum=1)
    horizon = integer("horizon", horizon, minimum=1)
    S, A = mdp.n_states, mdp.n_actions
    flat = sps.csr_array(mdp.P_flat)
    check_memory(f"monte_carlo_returns with rounds = {m}", 20.0 * m * (flat.nnz + S * A))
    copies = sps.block_diag([flat] * m, format="csr")  # (m·S·A, m·S)
    # block_diag stacks copy j's rows (j·S·A + s·A + a) against columns j·S + s': row (j·S + s)·A + a
    replicated = MultiTaskMDP(copies, np.tile(mdp.R[task], (m, 1))[None], mdp.gamma, np.full(m * S, 1.0 / (m * S)))
    q, used = monte_carlo_q(replicated, np.tile(pi, (m, 1)), 0, m * S * A * horizon, seed, horizon)
    return q.reshape(m, S, A), used
