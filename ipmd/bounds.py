"""Theorem 3.6 as code: the printed bound, the proof's last display, and a corrected bound.

sympy expressions are the single source of truth; the numeric functions are made from them with
:func:`sympy.lambdify` and are vectorised over k. Symbols: ``N`` tasks, ``tau`` (τ of
Assumption 1), ``gamma``, ``k`` iterations, ``gap0`` = f(π*) − f(π₀) and
``D0`` = E_{s∼ρ*}[D_{π₀}^{π*}(s)], with f(π) = Σᵢ E_{s∼ρ*}[Vⁱ_π(s)] (Eq. 2.5).

Forms
-----
``THEOREM_3_6``
    The right-hand side of Eq. (3.2) exactly as printed::

        (√8·gap0 + N·D0) / (2(1−γ)√k)  +  (4√2·N + Nτ(8(τ+1) + ln k)) / (2(1−γ)³√k)

``PROOF_FINAL``
    The last display of the proof, before it is "simplified" into (3.2), with
    Δ = √(k+τ+2) − √(τ+3) and α₀ = 2/√(τ+1)::

        γτα₀·gap0/(4(1−γ)τΔ) + Nτ·D0/(4(1−γ)τΔ) + Nγ√τ/((1−γ)²τΔ) + N(1+γ)τ²(1+ln(k+τ))/((1−γ)³τΔ)

    It divides by zero at k = 1 (Δ = 0), so it needs k ≥ 2.
``CORRECTED``
    The same chain redone from Eq. (3.7) by :func:`chain_from_3_7` with the two slips found in
    the audit mended (see the README, "What the theory checks found"):

    1. the last line of Eq. (3.5) (and so 3.6) drops a factor 1/(1−γ): Lemma 3.5 gives
       Σ α_t/(1−γ), multiplied by 1/(1−γ)², so |V_{π_{k+1}} − V_{τ_k^i+1}| ≤ τα_{k−τ}/(1−γ)³,
       not /(1−γ)²; the (α_{k−τ})² term of (3.7) becomes N(1+γ)τ²(α_{t−τ})²/(1−γ)³;
    2. "summing over τ_k^i = k−τ+1, …, k" multiplies every term by τ except
       (2Nγ/(1−γ))(α_{k−τ} − α_k), which must be multiplied too.

    ``chain_from_3_7(v_power=2, difference_factor=1)`` reproduces ``PROOF_FINAL`` exactly
    (a test checks it symbolically), so the thesis' algebra after (3.7) is right and the
    difference between the forms is only the two slips.

All three bound the **best** iterate min_{t=1..k} [f(π*) − f(π_t)]: the proof lower-bounds
Σ_t α_{t+1}[f* − f(π_{t+1})] by (Σ_t α_{t+1})·min_t, not max_t as (3.2) prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import sympy as sp

from .evaluation import evaluate, optimal_policy, transition_matrix
from .mdp import MultiTaskMDP
from .policy import bregman_kl, check_policy, uniform_policy

__all__ = [
    "N", "tau", "gamma", "k", "gap0", "D0",
    "THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "FORMS",
    "chain_from_3_7", "theorem_3_6", "proof_final", "corrected", "evaluate_form",
    "trivial_bound", "informative_from", "Informative",
    "stationary_distribution", "RhoStar", "rho_star", "problem_terms",
]  # fmt: skip

N, tau, gamma, k, gap0, D0 = sp.symbols("N tau gamma k gap0 D0", positive=True)

_alpha0 = 2 / sp.sqrt(tau + 1)  # α₀ of the step size α_k = 2/√(k+τ+1)
_Delta = sp.sqrt(k + tau + 2) - sp.sqrt(tau + 3)

THEOREM_3_6 = (sp.sqrt(8) * gap0 + N * D0) / (2 * (1 - gamma) * sp.sqrt(k)) + (
    4 * sp.sqrt(2) * N + N * tau * (8 * (tau + 1) + sp.log(k))
) / (2 * (1 - gamma) ** 3 * sp.sqrt(k))

PROOF_FINAL = (
    gamma * tau * _alpha0 / (4 * (1 - gamma) * tau * _Delta) * gap0
    + N * tau / (4 * (1 - gamma) * tau * _Delta) * D0
    + N * gamma * sp.sqrt(tau) / ((1 - gamma) ** 2 * tau * _Delta)
    + N * (1 + gamma) * tau**2 * (1 + sp.log(k + tau)) / ((1 - gamma) ** 3 * tau * _Delta)
)


def chain_from_3_7(v_power=2, difference_factor=1) -> sp.Expr:
    """The bound on the best iterate obtained from Eq. (3.7) and the three step-size sums.

    Eq. (3.7), with e_t = f(π*) − f(π_t)::

        (1−γ)τ Σ_{t<k} α_{t+1} e_{t+1} ≤ γτα₀·gap0 + Nτ·D0
                                        + c·(2Nγ/(1−γ)) Σ_{t<k} (α_{t−τ} − α_t)
                                        + (N(1+γ)τ²/(1−γ)^p) Σ_{t<k} (α_{t−τ})²

    with the sums bounded as after (3.7): Σ α_{t+1} ≥ 4Δ, Σ(α_{t−τ} − α_t) ≤ 2√τ,
    Σ (α_{t−τ})² ≤ 4 + 4 ln(k+τ); then min_t e_t ≤ RHS / ((1−γ)τ·4Δ).
    ``v_power`` is p (2 as printed, 3 corrected) and ``difference_factor`` is c (1 as printed,
    τ corrected).
    """
    sum_steps = 4 * _Delta
    sum_differences = 2 * sp.sqrt(tau)
    sum_squares = 4 + 4 * sp.log(k + tau)
    rhs = (
        gamma * tau * _alpha0 * gap0
        + N * tau * D0
        + difference_factor * 2 * N * gamma / (1 - gamma) * sum_differences
        + N * (1 + gamma) * tau**2 / (1 - gamma) ** v_power * sum_squares
    )
    return rhs / ((1 - gamma) * tau * sum_steps)


CORRECTED = chain_from_3_7(v_power=3, difference_factor=tau)

FORMS = {"theorem_3_6": THEOREM_3_6, "proof_final": PROOF_FINAL, "corrected": CORRECTED}
_MIN_K = {"theorem_3_6": 1, "proof_final": 2, "corrected": 2}
_SYMBOLS = (N, tau, gamma, k, gap0, D0)
_NUMERIC = {name: sp.lambdify(_SYMBOLS, expression, modules="numpy") for name, expression in FORMS.items()}


def _check_arguments(n_tasks, tau_, gamma_, k_, gap0_, D0_, min_k: int):
    for name, value in (("N", n_tasks), ("tau", tau_)):
        if isinstance(value, bool) or not isinstance(value, Integral):
            raise TypeError(f"{name} must be an integer, got {value!r}")
    if n_tasks < 1:
        raise ValueError(f"N must be >= 1, got {n_tasks}")
    if tau_ < n_tasks:
        raise ValueError(f"tau must be >= N = {n_tasks} (Assumption 1), got {tau_}")
    for name, value in (("gamma", gamma_), ("gap0", gap0_), ("D0", D0_)):
        if isinstance(value, bool) or not isinstance(value, Real):
            raise TypeError(f"{name} must be a real number, got {value!r}")
    if not 0 < gamma_ < 1:
        raise ValueError(f"gamma must lie in the open interval (0, 1), got {gamma_}")
    if not (np.isfinite(gap0_) and gap0_ >= 0):
        raise ValueError(f"gap0 = f(π*) − f(π0) must be finite and >= 0, got {gap0_}")
    if not (np.isfinite(D0_) and D0_ >= 0):
        raise ValueError(f"D0 = E_ρ*[D_π0^π*] must be finite and >= 0, got {D0_}")
    k_array = np.asarray(k_)
    if k_array.dtype.kind not in "iuf":  # not bool, str or object
        raise TypeError(f"k must be an integer or an array of integers, got {k_!r}")
    k_array = k_array.astype(np.float64)
    if k_array.size == 0 or not np.all(np.isfinite(k_array)) or np.any(k_array != np.floor(k_array)):
        raise ValueError(f"k must hold whole iteration counts, got {k_!r}")
    if np.any(k_array < min_k):
        reason = " (the proof's form divides by √(k+τ+2) − √(τ+3) = 0 at k = 1)" if min_k == 2 else ""
        raise ValueError(f"k must be >= {min_k}{reason}, got min k = {k_array.min():g}")
    return k_array


def evaluate_form(form: str, N, tau, gamma, k, gap0, D0):
    """A bound form (``"theorem_3_6"``, ``"proof_final"`` or ``"corrected"``) at the given
    arguments; vectorised over ``k`` (a float for scalar k, an array otherwise)."""
    if form not in FORMS:
        raise ValueError(f"form must be one of {tuple(FORMS)}, got {form!r}")
    k_array = _check_arguments(N, tau, gamma, k, gap0, D0, _MIN_K[form])
    value = _NUMERIC[form](N, tau, float(gamma), k_array, float(gap0), float(D0))
    value = np.broadcast_to(value, k_array.shape).astype(np.float64)
    return float(value) if value.ndim == 0 else value


def theorem_3_6(N, tau, gamma, k, gap0, D0):
    """Right-hand side of Eq. (3.2) exactly as printed (k ≥ 1)."""
    return evaluate_form("theorem_3_6", N, tau, gamma, k, gap0, D0)


def proof_final(N, tau, gamma, k, gap0, D0):
    """The last display of the proof of Theorem 3.6 (k ≥ 2)."""
    return evaluate_form("proof_final", N, tau, gamma, k, gap0, D0)


def corrected(N, tau, gamma, k, gap0, D0):
    """The proof's chain from Eq. (3.7) with the audit's two corrections (k ≥ 2)."""
    return evaluate_form("corrected", N, tau, gamma, k, gap0, D0)


def trivial_bound(N: int, gamma: float, r_max: float = 1.0, r_min: float = 0.0) -> float:
    """N(r_max − r_min)/(1 − γ): no policy's error f(π*) − f(π) can exceed it."""
    if not 0 < gamma < 1:
        raise ValueError(f"gamma must lie in the open interval (0, 1), got {gamma}")
    if not r_max >= r_min:
        raise ValueError(f"r_max must be >= r_min, got r_max={r_max}, r_min={r_min}")
    return N * (r_max - r_min) / (1 - gamma)


@dataclass(frozen=True)
class Informative:
    """Where a bound first drops below the trivial bound: ``k`` (None if never within
    ``horizon``), with the values at that k (or at the horizon)."""

    form: str
    k: int | None
    horizon: int
    bound: float
    trivial: float

    def __str__(self) -> str:
        if self.k is None:
            return (f"{self.form} never drops below the trivial bound {self.trivial:.4g} for k ≤ "
                    f"{self.horizon:.3g} (at k = {self.horizon:.3g} it is {self.bound:.4g})")
        return f"{self.form} is informative from k = {self.k} (bound {self.bound:.6g} < trivial {self.trivial:.6g})"


def informative_from(N, tau, gamma, gap0, D0, r_max=1.0, r_min=0.0, horizon=10**15, form="theorem_3_6") -> Informative:
    """The smallest k ≤ ``horizon`` at which ``form`` < the trivial bound N(r_max − r_min)/(1 − γ).

    Every form is decreasing in k from k = 8 on (its terms are (a + b ln k)/√k with a, b ≥ 0, which
    decreases once ln k ≥ 2, and (a + b ln(k+τ))/Δ, whose denominator grows like √k while the
    numerator grows like ln k; checked against a brute-force scan in the tests), so k < 8 is
    checked directly and a bisection finds the rest.
    """
    trivial = trivial_bound(N, gamma, r_max, r_min)
    start = _MIN_K.get(form, 1)

    def value(kk):
        return evaluate_form(form, N, tau, gamma, kk, gap0, D0)

    for kk in range(start, min(8, horizon + 1)):
        if value(kk) < trivial:
            return Informative(form, kk, horizon, value(kk), trivial)
    if value(horizon) >= trivial:
        return Informative(form, None, horizon, value(horizon), trivial)
    lo, hi = max(start, 7), int(horizon)  # value(lo) ≥ trivial > value(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if value(mid) < trivial else (mid, hi)
    return Informative(form, hi, horizon, value(hi), trivial)


# --- the data-dependent terms -----------------------------------------------------------------

def stationary_distribution(mdp: MultiTaskMDP, pi) -> np.ndarray:
    """The stationary distribution of the chain P_π, (n_states,).

    Raises ``ValueError`` when it is not unique, i.e. when P_π has more than one closed
    communicating class.
    """
    from scipy.sparse.csgraph import connected_components

    pi = check_policy(pi, mdp)
    P_pi = transition_matrix(mdp, pi)
    n_classes, labels = connected_components(P_pi > 0, directed=True, connection="strong")
    closed = [c for c in range(n_classes) if not np.any(P_pi[labels == c][:, labels != c] > 0)]
    if len(closed) != 1:
        raise ValueError(
            f"the stationary distribution of P_π is not unique: the chain has {len(closed)} closed "
            f"classes (states {[np.flatnonzero(labels == c).tolist()[:5] for c in closed]}…)"
        )
    # Every stationary distribution lives on the closed class: solve there, exactly 0 elsewhere.
    members = np.flatnonzero(labels == closed[0])
    block = P_pi[np.ix_(members, members)]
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
    absorbing = np.all(mdp.P[support, :, support] == 1.0, axis=1)
    rewardless = np.all(mdp.R[:, support, :] == 0.0, axis=(0, 2))
    if np.all(absorbing & rewardless):
        reason = (
            f"ρ* sits on state(s) {support.tolist()}, absorbing under every action with reward 0 "
            f"in every task: f(π) = Σᵢ E_ρ*[Vⁱ_π] = 0 for every π, so Theorem 3.6 bounds 0 by a "
            f"positive number"
        )
        return RhoStar(distribution, pi_star, False, reason)
    return RhoStar(distribution, pi_star, True, f"ρ* has {support.size} states in its support")


def problem_terms(mdp: MultiTaskMDP, pi0=None) -> tuple[float, float]:
    """gap0 = f(π*) − f(π₀) and D0 = E_{s∼ρ*}[D_{π₀}^{π*}(s)] under ρ*, the stationary
    distribution of π* (Theorem 3.6). π₀ defaults to uniform; D uses 0·log 0 = 0."""
    pi0 = uniform_policy(mdp) if pi0 is None else check_policy(pi0, mdp, name="pi0")
    star = rho_star(mdp)
    f_star = star.distribution @ evaluate(mdp, star.pi_star)[0].sum(axis=0)
    f_0 = star.distribution @ evaluate(mdp, pi0)[0].sum(axis=0)
    D = bregman_kl(pi0, star.pi_star)
    if not np.all(np.isfinite(D[star.distribution > 0])):
        raise ValueError("D0 is infinite: pi0 gives probability 0 to an action π* takes on ρ*'s support")
    return float(max(f_star - f_0, 0.0)), float(star.distribution @ np.where(star.distribution > 0, D, 0.0))
