"""The forms of Theorem 3.6 as sympy expressions: the printed bound, the proof's last display, the
audit's corrected chain, and a repaired bound whose derivation is complete.

These expressions are the single source of truth; :mod:`ipmd.theory.numeric` makes the numeric
functions from them with :func:`sympy.lambdify`. Users reach every name here as ``ipmd.bounds.X``
(:mod:`ipmd.theory.bounds`), where the reference documents them. Symbols: ``N`` tasks, ``tau`` (τ of
Assumption 1, or the block length for ``repaired``), ``gamma``, ``k`` iterations,
``gap0`` = f(π*) − f(π₀), ``D0`` = E_{s∼ρ*}[D_{π₀}^{π*}(s)] and, for ``repaired`` only,
``r_range`` = r_max − r_min, with f(π) = Σᵢ E_{s∼ρ*}[Vⁱ_π(s)] (Eq. 2.5).

The formulas of the four forms, their verdicts and the symbols are described once, in the
docstring of :mod:`ipmd.theory.bounds`, the module users import them from; only ``repaired`` is
proven (``docs/theorem_3_6.md``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import sympy as sp

__all__ = [
    "chain_from_3_7", "chain_repaired", "chain_inexact", "Form",
    "N", "tau", "gamma", "k", "gap0", "D0", "r_range", "q_error", "S_step", "S_cross", "S_square",  # noqa: F822
    "THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "REPAIRED_INEXACT", "TRIVIAL", "FORMS",  # noqa: F822
]  # fmt: skip

# sympy is imported on first use, not by ``import ipmd``: the symbols and expressions below are
# built by ``symbols()`` and ``_expressions()`` and reached as module attributes (``forms.N``,
# ``forms.THEOREM_3_6``, ``forms.FORMS``, …, and so ``bounds.N``, …) through the module's ``__getattr__``.


@functools.cache
def symbols() -> SimpleNamespace:
    """sympy (attribute ``sp``) and the symbols of every form, made once, on first use."""
    import sympy as sp

    N, tau, gamma, k, gap0, D0 = sp.symbols("N tau gamma k gap0 D0", positive=True)
    r_range = sp.Symbol("r_range", positive=True)  # ΔR = r_max − r_min
    # Symbols for the three step-size sums of the summed block inequality (R5):
    S_min, S_var, S_sq, B_ = sp.symbols("S_min S_var S_sq B", positive=True)
    # ε (sup-norm error of every Q estimate) and the three extra step sums of the inexact chain (E4–E6)
    q_error = sp.Symbol("q_error", nonnegative=True)
    S_step, S_cross, S_square = sp.symbols("S_step S_cross S_square", positive=True)
    return SimpleNamespace(
        sp=sp, N=N, tau=tau, gamma=gamma, k=k, gap0=gap0, D0=D0, r_range=r_range,
        S_min=S_min, S_var=S_var, S_sq=S_sq, B_=B_, q_error=q_error, S_step=S_step, S_cross=S_cross,
        S_square=S_square,
        alpha0=2 / sp.sqrt(tau + 1),  # α₀ of the step size α_k = 2/√(k+τ+1)
        Delta=sp.sqrt(k + tau + 2) - sp.sqrt(tau + 3),
        blocks=sp.floor(k / tau),  # B, the complete blocks of τ iterations among the first k
    )


_SYMBOL_NAMES = ("N", "tau", "gamma", "k", "gap0", "D0", "r_range", "S_min", "S_var", "S_sq", "B_", "q_error",
                 "S_step", "S_cross", "S_square")

#: The names this module builds on first access (:func:`__getattr__`): ``ipmd.theory.bounds`` passes
#: them on.
LAZY_NAMES = (*_SYMBOL_NAMES, "THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "REPAIRED_INEXACT", "TRIVIAL",
              "FORMS")


@functools.cache
def _expressions() -> dict[str, sp.Expr]:
    """THEOREM_3_6, PROOF_FINAL, CORRECTED, REPAIRED and TRIVIAL as sympy expressions."""
    s = symbols()
    sp, N, tau, gamma, k, gap0, D0, r_range = s.sp, s.N, s.tau, s.gamma, s.k, s.gap0, s.D0, s.r_range
    _alpha0, _Delta = s.alpha0, s.Delta

    THEOREM_3_6 = (sp.sqrt(8) * gap0 + N * D0) / (2 * (1 - gamma) * sp.sqrt(k)) + (
        4 * sp.sqrt(2) * N + N * tau * (8 * (tau + 1) + sp.log(k))
    ) / (2 * (1 - gamma) ** 3 * sp.sqrt(k))

    PROOF_FINAL = (
        gamma * tau * _alpha0 / (4 * (1 - gamma) * tau * _Delta) * gap0
        + N * tau / (4 * (1 - gamma) * tau * _Delta) * D0
        + N * gamma * sp.sqrt(tau) / ((1 - gamma) ** 2 * tau * _Delta)
        + N * (1 + gamma) * tau**2 * (1 + sp.log(k + tau)) / ((1 - gamma) ** 3 * tau * _Delta)
    )
    return {
        "THEOREM_3_6": THEOREM_3_6,
        "PROOF_FINAL": PROOF_FINAL,
        "CORRECTED": chain_from_3_7(v_power=3, difference_factor=tau),
        "REPAIRED": chain_repaired()["repaired"],
        "REPAIRED_INEXACT": chain_inexact()["repaired"],
        "TRIVIAL": N * r_range / (1 - gamma),
    }


def chain_from_3_7(v_power: int = 2, difference_factor: float = 1) -> sp.Expr:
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
    s = symbols()
    sp, N, tau, gamma, k, gap0, D0, _alpha0, _Delta = s.sp, s.N, s.tau, s.gamma, s.k, s.gap0, s.D0, s.alpha0, s.Delta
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


# --- the repaired bound (docs/theorem_3_6.md) ------------------------------------------------


def chain_repaired() -> dict[str, sp.Expr]:
    """The repaired chain, step by step, as sympy expressions (``docs/theorem_3_6.md``).

    With c = ΔR/(2(1−γ)), e_t = f(π*) − f(π_t), m = τ/N draws of each task per block and, for
    block b (iterations bτ, …, (b+1)τ − 1), α_b^min = α_{(b+1)τ−1}, the summed block inequality
    (R5) reads::

        m(1−γ)·S_min·min_b e_{(b+1)τ} ≤ D0 + ΔR·S_var + c²·S_sq

    with S_min = Σ_b α_b^min, S_var = Σ_b Σ_{t∈b}(α_t − α_b^min) and
    S_sq = Σ_b [½(Σ_{t∈b} α_t)² + Σ_{t∈b} α_t²]. Returns

    ``sum_form``
        the bound on min_b e_{(b+1)τ} in terms of ``S_min``, ``S_var``, ``S_sq`` (R6);
    ``S_min_lower``, ``S_var_upper``, ``S_sq_upper``
        the closed-form bounds on the three sums for α_t = 2/√(t+τ+1), in B = ⌊k/τ⌋ (R7);
    ``bound``
        ``sum_form`` with the three bounds substituted (valid because ``sum_form`` decreases
        in S_min and increases in S_var and S_sq), in terms of ``B``;
    ``repaired``
        ``bound`` with B = ⌊k/τ⌋: :data:`REPAIRED`, for k ≥ τ.
    """
    s = symbols()
    sp, N, tau, gamma, D0, r_range, _alpha0, _blocks = s.sp, s.N, s.tau, s.gamma, s.D0, s.r_range, s.alpha0, s.blocks
    S_min, S_var, S_sq, B_ = s.S_min, s.S_var, s.S_sq, s.B_
    c = r_range / (2 * (1 - gamma))
    m = tau / N
    sum_form = (D0 + r_range * S_var + c**2 * S_sq) / (m * (1 - gamma) * S_min)
    x = sp.Symbol("x", positive=True)
    # Σ_{b<B} α_{(b+1)τ−1} = (2/√τ) Σ_{j=2}^{B+1} j^(−1/2) ≥ (2/√τ) ∫_2^{B+2} x^(−1/2) dx
    S_min_lower = 2 / sp.sqrt(tau) * sp.integrate(1 / sp.sqrt(x), (x, 2, B_ + 2))
    # Σ_{t∈b}(α_t − α_b^min) ≤ (τ−1)(α_{bτ} − α_{(b+1)τ}), which telescopes to ≤ (τ−1)α₀
    S_var_upper = (tau - 1) * _alpha0
    # ½(Σ_{t∈b}α_t)² + Σ_{t∈b}α_t² ≤ (τ²/2 + τ)α_{bτ}², α_{bτ}² ≤ 4/((b+1)τ), Σ_{j≤B} 1/j ≤ 1 + ∫_1^B dx/x
    S_sq_upper = (tau**2 / 2 + tau) * 4 / tau * (1 + sp.integrate(1 / x, (x, 1, B_)))
    bound = sum_form.subs({S_min: S_min_lower, S_var: S_var_upper, S_sq: S_sq_upper})
    return {"sum_form": sum_form, "S_min_lower": S_min_lower, "S_var_upper": S_var_upper,
            "S_sq_upper": S_sq_upper, "bound": bound, "repaired": bound.subs(B_, _blocks)}


def chain_inexact() -> dict[str, sp.Expr]:
    """The repaired chain with inexact Q (``docs/theorem_3_6.md``, E0–E6), as sympy expressions.

    Every step is taken with an estimate Q̂ⁱ_t, ‖Q̂ⁱ_t − Qⁱ_t‖∞ ≤ ε (E0; or within ε of a
    per-state constant). With ĉ = c + ε the block inequality (E4) gains, per block b,

        X_b = 2Σ_{t∈b} α_t ε + c Σ_{t≤u∈b} α_t α_u ε + Σ_{t∈b} α_t²(cε + ε²/2)
            = ε[2Σ_{t∈b}α_t + c(½(Σ_{t∈b}α_t)² + (3/2)Σ_{t∈b}α_t²)] + (ε²/2)Σ_{t∈b}α_t²,

    so the summed form (E5) is, with S_step = Σ_{t<Bτ} α_t, S_cross = Σ_b[½(Σ_{t∈b}α_t)² +
    (3/2)Σ_{t∈b}α_t²] and S_square = Σ_{t<Bτ} α_t²::

        min_b e_{(b+1)τ} ≤ [D0 + ΔR·S_var + c²·S_sq + ε(2S_step + c·S_cross) + (ε²/2)S_square] / (m(1−γ)S_min).

    Returns ``sum_form`` (that), ``S_step_upper``, ``S_cross_upper``, ``S_square_upper`` (E6, for
    α_t = 2/√(t+τ+1), in B), ``extra`` (the ε-terms over R7's denominator: what ε adds to
    :data:`REPAIRED`, zero at ε = 0), ``bound`` (in B) and ``repaired`` (B = ⌊k/τ⌋), which is
    :data:`REPAIRED_INEXACT` = :data:`REPAIRED` + ``extra``.
    """
    s = symbols()
    sp, N, tau, gamma, D0, r_range, eps = s.sp, s.N, s.tau, s.gamma, s.D0, s.r_range, s.q_error
    S_min, S_var, S_sq, B_, S_step, S_cross, S_square = s.S_min, s.S_var, s.S_sq, s.B_, s.S_step, s.S_cross, s.S_square
    exact = chain_repaired()
    c = r_range / (2 * (1 - gamma))
    m = tau / N
    errors = eps * (2 * S_step + c * S_cross) + eps**2 / 2 * S_square
    sum_form = (D0 + r_range * S_var + c**2 * S_sq + errors) / (m * (1 - gamma) * S_min)
    x = sp.Symbol("x", positive=True)
    # Σ_{t<Bτ} 2/√(t+τ+1) ≤ ∫_τ^{(B+1)τ} 2/√x dx (each term is at most the integral over [t+τ, t+τ+1])
    S_step_upper = sp.integrate(2 / sp.sqrt(x), (x, tau, (B_ + 1) * tau))
    # ½(Σ_{t∈b}α_t)² + (3/2)Σ_{t∈b}α_t² ≤ (τ²/2 + 3τ/2)α_{bτ}², α_{bτ}² ≤ 4/((b+1)τ), Σ_{j≤B} 1/j ≤ 1 + ∫_1^B dx/x
    S_cross_upper = (tau**2 / 2 + 3 * tau / 2) * 4 / tau * (1 + sp.integrate(1 / x, (x, 1, B_)))
    # Σ_{t<Bτ} 4/(t+τ+1) ≤ ∫_τ^{(B+1)τ} 4/x dx
    S_square_upper = sp.integrate(4 / x, (x, tau, (B_ + 1) * tau))
    substitutions = {S_min: exact["S_min_lower"], S_var: exact["S_var_upper"], S_sq: exact["S_sq_upper"],
                     S_step: S_step_upper, S_cross: S_cross_upper, S_square: S_square_upper}
    bound = sum_form.subs(substitutions)
    extra = (errors / (m * (1 - gamma) * S_min)).subs(substitutions)
    return {"sum_form": sum_form, "S_step_upper": S_step_upper, "S_cross_upper": S_cross_upper,
            "S_square_upper": S_square_upper, "extra": extra, "extra_k": extra.subs(B_, s.blocks), "bound": bound,
            "repaired": exact["repaired"] + extra.subs(B_, s.blocks)}


@dataclass(frozen=True)
class Form:
    """A bound form: its sympy ``expression``, ``status`` (``"proven"``, ``"unproven"`` or
    ``"false"``) for the setting the form claims (the thesis' forms: Assumption 1; ``repaired``:
    block orders), ``block_orders``, its status restricted to block orders (cyclic, shuffled,
    ``order="block"``), and a one-line ``verdict`` saying why."""

    name: str
    expression: sp.Expr
    status: str
    verdict: str
    min_k: int
    block_orders: str = "unproven"


@functools.cache
def _forms() -> dict[str, Form]:
    """:data:`FORMS`, built (with sympy) on first use."""
    e = _expressions()
    return {
        "theorem_3_6": Form(
            "theorem_3_6", e["THEOREM_3_6"], "false",
            "false as printed for the worst iterate it names (it tends to 0, f* − f(π₁) does not); for the best "
            "iterate not implied by the proof's own last display for k ≤ 3 and for large k (its ln k coefficient "
            "Nτ/2 is 2(1+γ) times too small), and false under Assumption 1 for orders that draw tasks unequally often",
            1, "false",
        ),
        "proof_final": Form(
            "proof_final", e["PROOF_FINAL"], "false",
            "false under Assumption 1: the skewed order 0, 0, 1, … of docs/theorem_3_6.md §5 (τ = 3) keeps the best "
            "iterate's error at 0.2266 while this form drops below it from k = 34,159,781 (≈ 3.4·10⁷); unproven for "
            "block orders, where it rests on Eq. (3.5)'s lost 1/(1−γ), the un-multiplied term when summing over τ_k^i, "
            "α_{τ_k^i} → α_{k+1} in front of per-task gaps that can be negative, the start-up k < τ and a telescoping "
            "that needs each task once per window",
            2, "unproven",
        ),
        "corrected": Form(
            "corrected", e["CORRECTED"], "false",
            "false under Assumption 1: the skewed order of docs/theorem_3_6.md §5 keeps the best iterate's error at "
            "0.2266 while this form drops below it from k = 160,725,340 (≈ 1.6·10⁸); unproven for block orders: it "
            "mends (3.5) and the summation, but still replaces α_{τ_k^i} by α_{k+1} in front of per-task "
            "gaps that can be negative, treats the start-up k < τ by π_t = π₀, and telescopes the D-terms as only "
            "once-per-window orders allow",
            2, "unproven",
        ),
        "repaired": Form(
            "repaired", e["REPAIRED"], "proven",
            "proven (docs/theorem_3_6.md) for the best iterate min_{1≤t≤k}, block orders (every task τ/N times in "
            "each block of τ: cyclic, shuffled with τ = N), the exact step (3.1), α_t = 2/√(t+τ+1), rewards in "
            "[r_min, r_max]; with inexact Q (q_error) proven as well (docs/theorem_3_6.md, E0–E6)",
            1, "proven",
        ),
    }


def __getattr__(name: str) -> Any:
    """The sympy symbols and expressions (``N``, …, ``THEOREM_3_6``, …) and :data:`FORMS`, built
    on first access, so that importing this module does not import sympy."""
    if name in _SYMBOL_NAMES:
        value = getattr(symbols(), name)
    elif name == "FORMS":
        value = _forms()
    elif name in ("THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "REPAIRED_INEXACT", "TRIVIAL"):
        value = _expressions()[name]
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # later look-ups find it directly
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
