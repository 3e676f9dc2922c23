"""Theorem 3.6 as code: the printed bound, the proof's last display, the audit's corrected
chain, and a repaired bound whose derivation is complete.

sympy expressions are the single source of truth; the numeric functions are made from them with
:func:`sympy.lambdify` and are vectorised over k. Symbols: ``N`` tasks, ``tau`` (τ of
Assumption 1, or the block length for ``repaired``), ``gamma``, ``k`` iterations,
``gap0`` = f(π*) − f(π₀), ``D0`` = E_{s∼ρ*}[D_{π₀}^{π*}(s)] and, for ``repaired`` only,
``r_range`` = r_max − r_min, with f(π) = Σᵢ E_{s∼ρ*}[Vⁱ_π(s)] (Eq. 2.5).

Every form is listed in :data:`FORMS` with a one-line verdict (:class:`Form`). Only
``repaired`` is proven; the derivation, step by step against Eqs. (3.3)–(3.7), is in
``docs/theorem_3_6.md``.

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
    The same chain redone from Eq. (3.7) by :func:`chain_from_3_7` with two slips mended:
    the last line of Eq. (3.5) (and so 3.6) drops a factor 1/(1−γ), and "summing over
    τ_k^i = k−τ+1, …, k" multiplies every term by τ except (2Nγ/(1−γ))(α_{k−τ} − α_k).
    ``chain_from_3_7(v_power=2, difference_factor=1)`` reproduces ``PROOF_FINAL`` exactly.
    It still rests on three unproven steps (see its verdict). Under Assumption 1 both it and
    ``PROOF_FINAL`` are false (the skewed order of ``docs/theorem_3_6.md`` §5); for block orders
    they are unproven (``Form.block_orders``).
``REPAIRED``
    A bound on the best iterate min_{1≤t≤k}[f(π*) − f(π_t)] proven in full
    (:func:`chain_repaired`, ``docs/theorem_3_6.md``) for *block orders*: the iterations fall
    into consecutive blocks of τ in which every task is drawn exactly τ/N times (cyclic and
    shuffled orders with τ = N), the exact mirror step (3.1), α_t = 2/√(t+τ+1) and rewards in
    [r_min, r_max]. With B = ⌊k/τ⌋ complete blocks, ΔR = r_max − r_min::

        N·[D0 + ΔR(τ−1)α₀ + ΔR²(τ+2)(1+ln B)/(2(1−γ)²)] / (4√τ(1−γ)(√(B+2) − √2)),  k ≥ τ,

    and the trivial bound NΔR/(1−γ) for k < τ. It does not use gap0. With steps taken on estimates
    ‖Q̂ − Q‖∞ ≤ ε (``q_error``) it gains the terms of :func:`chain_inexact` (E0–E6), tending to
    2Nε/(1−γ); for the start-state objective D0 is weighted by d_ρ^{π*} (§7). It does not cover every
    order of Assumption 1: an order that draws some task more often than others can keep the
    best iterate's error bounded away from 0 (``docs/theorem_3_6.md``, §5), so no bound that
    tends to 0 holds under Assumption 1 alone.

Where the code lives
--------------------
This module is the face users import (``ipmd.bounds`` is this module): it defines the forms by
name, :func:`theorem_3_6`, :func:`proof_final`, :func:`corrected` and :func:`repaired` (each one
call of :func:`evaluate_form`), and re-exports every other name from the module that holds it:

- :mod:`ipmd.theory.forms`: the sympy forms and symbols, :data:`FORMS`, :class:`Form`,
  :func:`chain_from_3_7`, :func:`chain_repaired`, :func:`chain_inexact` (sympy is imported on
  first use of one of them: the module's ``__getattr__`` passes them on from there);
- :mod:`ipmd.theory.numeric`: their numeric evaluation, :func:`evaluate_form`,
  :func:`repaired_from_steps`, :func:`block_step_terms`, :func:`block_error_terms`,
  :func:`trivial_bound`, :func:`informative_from`, :func:`first_k_below`, ``BLOCK_ORDERS``;
- :mod:`ipmd.theory.terms`: the problem's terms, :func:`rho_star`, :func:`problem_terms`,
  :func:`stationary_distribution`, :func:`visitation_distribution`;
- :mod:`ipmd.theory.sampling_bounds`: :func:`monte_carlo_error`,
  :func:`empirical_bernstein_error`, :func:`sample_complexity`;
- :mod:`ipmd.theory.local_rate`: :func:`local_rate`.
"""

from __future__ import annotations

from typing import Any

import numpy.typing as npt

from . import forms
from .forms import Form, chain_from_3_7, chain_inexact, chain_repaired
from .local_rate import LocalRate, local_rate
from .numeric import (
    BLOCK_ORDERS,
    Bound,
    Informative,
    block_error_terms,
    block_step_terms,
    evaluate_form,
    first_k_below,
    informative_from,
    repaired_from_steps,
    trivial_bound,
)
from .numeric import check_block_order as check_block_order  # the CLI's check of an order, outside __all__
from .sampling_bounds import (
    MONTE_CARLO_DROP_PROBABILITY,
    SampleComplexity,
    empirical_bernstein_error,
    monte_carlo_error,
    sample_complexity,
)
from .terms import RhoStar, problem_terms, rho_star, stationary_distribution, visitation_distribution

__all__ = [
    "N", "tau", "gamma", "k", "gap0", "D0",
    "r_range", "THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "TRIVIAL", "FORMS", "Form",
    "BLOCK_ORDERS", "chain_from_3_7", "chain_repaired", "theorem_3_6", "proof_final", "corrected",
    "repaired", "repaired_from_steps", "block_step_terms", "evaluate_form",
    "trivial_bound", "informative_from", "first_k_below", "Informative",
    "stationary_distribution", "RhoStar", "rho_star", "problem_terms", "q_error", "S_step", "S_cross", "S_square",
    "REPAIRED_INEXACT", "chain_inexact", "block_error_terms", "visitation_distribution", "monte_carlo_error",
    "MONTE_CARLO_DROP_PROBABILITY", "SampleComplexity", "sample_complexity", "empirical_bernstein_error",
    "local_rate", "LocalRate",
]  # fmt: skip

def __getattr__(name: str) -> Any:
    """The sympy symbols and expressions (``N``, …, ``THEOREM_3_6``, …) and :data:`FORMS` of
    :mod:`ipmd.theory.forms`, built there on first access, so that importing this module does not
    import sympy."""
    if name not in forms.LAZY_NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(forms, name)
    globals()[name] = value  # later look-ups find it directly
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def theorem_3_6(N: int, tau: int, gamma: float, k: npt.ArrayLike, gap0: float, D0: float) -> Bound:
    """Right-hand side of Eq. (3.2) exactly as printed (k ≥ 1). Not a valid bound: see
    ``FORMS["theorem_3_6"].verdict``.

    Examples
    --------
    At the thesis' setting (six tasks, τ = 6, γ = 0.99, k = 600, rewards in [−1, 1]) it is far
    above the trivial bound N(r_max − r_min)/(1 − γ), so it says nothing there:

    >>> from ipmd import bounds
    >>> value = bounds.theorem_3_6(6, 6, 0.99, 600, gap0=53.2, D0=1.386)
    >>> bool(value > bounds.trivial_bound(6, 0.99, r_min=-1))
    True
    """
    return evaluate_form("theorem_3_6", N, tau, gamma, k, gap0, D0)


def proof_final(N: int, tau: int, gamma: float, k: npt.ArrayLike, gap0: float, D0: float) -> Bound:
    """The last display of the proof of Theorem 3.6 (k ≥ 2). Unproven: see
    ``FORMS["proof_final"].verdict``."""
    return evaluate_form("proof_final", N, tau, gamma, k, gap0, D0)


def corrected(N: int, tau: int, gamma: float, k: npt.ArrayLike, gap0: float, D0: float) -> Bound:
    """The proof's chain from Eq. (3.7) with the audit's two corrections (k ≥ 2). Unproven:
    see ``FORMS["corrected"].verdict``."""
    return evaluate_form("corrected", N, tau, gamma, k, gap0, D0)


def repaired(N: int, tau: int, gamma: float, k: npt.ArrayLike, gap0: float, D0: float, *, r_min: float = 0.0,
             r_max: float = 1.0, order: str = "cyclic", q_error: float | npt.ArrayLike = 0.0) -> Bound:
    """A proven bound on the best iterate min_{1≤t≤k}[f(π*) − f(π_t)] (``docs/theorem_3_6.md``).

    Holds for Algorithm 3.1 with the exact mirror step (3.1), the step α_t = 2/√(t+τ+1)
    (``steps.theorem(tau)``), rewards in [``r_min``, ``r_max``] (the thesis' [0, 1] by default;
    its mazes need ``r_min=-1``) and a block order: ``order`` is ``"cyclic"`` or ``"shuffled"``
    (``tau`` must then be N) or ``"block"`` (``tau`` a multiple of N, every task drawn exactly
    tau/N times in each block of ``tau`` iterations). Other orders are refused with a
    ``ValueError``. ``gap0`` is accepted for the common signature and not used. Vectorised over
    k ≥ 1; for k < τ it is the trivial bound NΔR/(1−γ). Tends to 0 like ln k/√k.

    ``q_error`` = ε: the steps were taken with estimates Q̂ⁱ_t, ‖Q̂ⁱ_t − Qⁱ_t‖∞ ≤ ε_t (or within
    ε_t of a per-state constant; E0–E6 of the document). A number ε adds the closed form
    ``chain_inexact()["extra"]``,

        N·[8ε√τ(√(B+1) − 1) + cε(2τ+6)(1 + ln B) + 2ε² ln(B+1)] / (4√τ(1−γ)(√(B+2) − √2)),

    c = ΔR/(2(1−γ)), which tends to 2Nε/(1−γ) as k → ∞; a 1-D array (ε_0, ε_1, …), one per
    iteration (at least max k entries), adds the E5 error sum Σ_b X_b computed exactly over the
    same denominator. ``q_error=0`` gives the exact-Q bound bit for bit.

    Overflow: where float64 overflows on the way (``q_error=1e200`` squares to 1e400), the closed
    form is evaluated again in high precision (mpmath) and rounded, so the result is the bound's
    correct value, or +inf where that exceeds the largest float64 (a valid, if vacuous, bound).
    An array ``q_error`` whose error sum overflows, or r_max − r_min beyond float64, gives +inf.
    """
    return evaluate_form("repaired", N, tau, gamma, k, gap0, D0, r_min=r_min, r_max=r_max, order=order,
                         q_error=q_error)
