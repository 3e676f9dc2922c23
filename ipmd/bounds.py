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
    It still rests on three unproven steps (see its verdict).
``REPAIRED``
    A bound on the best iterate min_{1≤t≤k}[f(π*) − f(π_t)] proven in full
    (:func:`chain_repaired`, ``docs/theorem_3_6.md``) for *block orders*: the iterations fall
    into consecutive blocks of τ in which every task is drawn exactly τ/N times (cyclic and
    shuffled orders with τ = N), the exact mirror step (3.1), α_t = 2/√(t+τ+1) and rewards in
    [r_min, r_max]. With B = ⌊k/τ⌋ complete blocks, ΔR = r_max − r_min::

        N·[D0 + ΔR(τ−1)α₀ + ΔR²(τ+2)(1+ln B)/(2(1−γ)²)] / (4√τ(1−γ)(√(B+2) − √2)),  k ≥ τ,

    and the trivial bound NΔR/(1−γ) for k < τ. It does not use gap0. It does not cover every
    order of Assumption 1: an order that draws some task more often than others can keep the
    best iterate's error bounded away from 0 (``docs/theorem_3_6.md``, §5), so no bound that
    tends to 0 holds under Assumption 1 alone.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from ._validate import integer, is_integer, is_real, real
from .evaluation import evaluate, optimal_policy, transition_matrix
from .mdp import MultiTaskMDP
from .policy import bregman_kl, check_policy, uniform_policy

if TYPE_CHECKING:
    import sympy as sp

__all__ = [
    "N", "tau", "gamma", "k", "gap0", "D0",
    "r_range", "THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "TRIVIAL", "FORMS", "Form",
    "BLOCK_ORDERS", "chain_from_3_7", "chain_repaired", "theorem_3_6", "proof_final", "corrected",
    "repaired", "repaired_from_steps", "block_step_terms", "evaluate_form",
    "trivial_bound", "informative_from", "first_k_below", "Informative",
    "stationary_distribution", "RhoStar", "rho_star", "problem_terms",
]  # fmt: skip

# sympy is imported on first use, not by ``import ipmd``: the symbols and expressions below are
# built by ``_sympy()`` and ``_expressions()`` and reached as module attributes (``bounds.N``,
# ``bounds.THEOREM_3_6``, ``bounds.FORMS``, …) through the module's ``__getattr__``.


@functools.cache
def _sympy() -> SimpleNamespace:
    """sympy and the symbols of every form, made once, on first use."""
    import sympy as sp

    N, tau, gamma, k, gap0, D0 = sp.symbols("N tau gamma k gap0 D0", positive=True)
    r_range = sp.Symbol("r_range", positive=True)  # ΔR = r_max − r_min
    # Symbols for the three step-size sums of the summed block inequality (R5):
    S_min, S_var, S_sq, B_ = sp.symbols("S_min S_var S_sq B", positive=True)
    return SimpleNamespace(
        sp=sp, N=N, tau=tau, gamma=gamma, k=k, gap0=gap0, D0=D0, r_range=r_range,
        S_min=S_min, S_var=S_var, S_sq=S_sq, B_=B_,
        alpha0=2 / sp.sqrt(tau + 1),  # α₀ of the step size α_k = 2/√(k+τ+1)
        Delta=sp.sqrt(k + tau + 2) - sp.sqrt(tau + 3),
        blocks=sp.floor(k / tau),  # B, the complete blocks of τ iterations among the first k
    )


_SYMBOL_NAMES = ("N", "tau", "gamma", "k", "gap0", "D0", "r_range", "S_min", "S_var", "S_sq", "B_")


@functools.cache
def _expressions() -> dict:
    """THEOREM_3_6, PROOF_FINAL, CORRECTED, REPAIRED and TRIVIAL as sympy expressions."""
    s = _sympy()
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
        "TRIVIAL": N * r_range / (1 - gamma),
    }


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
    s = _sympy()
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
    s = _sympy()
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


@dataclass(frozen=True)
class Form:
    """A bound form: its sympy ``expression``, ``status`` (``"proven"``, ``"unproven"`` or
    ``"false"``) and a one-line ``verdict`` saying why."""

    name: str
    expression: sp.Expr
    status: str
    verdict: str
    min_k: int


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
            1,
        ),
        "proof_final": Form(
            "proof_final", e["PROOF_FINAL"], "unproven",
            "unproven: rests on Eq. (3.5)'s lost 1/(1−γ), the un-multiplied term when summing over τ_k^i, "
            "α_{τ_k^i} → α_{k+1} in front of per-task gaps that can be negative, the start-up k < τ and a telescoping "
            "that needs each task once per window",
            2,
        ),
        "corrected": Form(
            "corrected", e["CORRECTED"], "unproven",
            "unproven: mends (3.5) and the summation, but still replaces α_{τ_k^i} by α_{k+1} in front of per-task "
            "gaps that can be negative, treats the start-up k < τ by π_t = π₀, and telescopes the D-terms as only "
            "once-per-window orders allow",
            2,
        ),
        "repaired": Form(
            "repaired", e["REPAIRED"], "proven",
            "proven (docs/theorem_3_6.md) for the best iterate min_{1≤t≤k}, block orders (every task τ/N times in "
            "each block of τ: cyclic, shuffled with τ = N), the exact step (3.1), α_t = 2/√(t+τ+1), rewards in "
            "[r_min, r_max]",
            1,
        ),
    }


@functools.cache
def _numeric() -> dict:
    """The forms lambdified into vectorised numpy functions of (N, τ, γ, k, gap0, D0, ΔR)."""
    s = _sympy()
    symbols = (s.N, s.tau, s.gamma, s.k, s.gap0, s.D0, s.r_range)
    return {name: s.sp.lambdify(symbols, form.expression, modules="numpy") for name, form in _forms().items()}


def __getattr__(name: str):
    """The sympy symbols and expressions (``N``, …, ``THEOREM_3_6``, …) and :data:`FORMS`, built
    on first access, so that importing this module does not import sympy."""
    if name in _SYMBOL_NAMES:
        value = getattr(_sympy(), name)
    elif name == "FORMS":
        value = _forms()
    elif name in ("THEOREM_3_6", "PROOF_FINAL", "CORRECTED", "REPAIRED", "TRIVIAL"):
        value = _expressions()[name]
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # later look-ups find it directly
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


BLOCK_ORDERS = ("cyclic", "shuffled", "block")


def _check_arguments(n_tasks, tau_, gamma_, k_, gap0_, D0_, min_k: int):
    for name, value in (("N", n_tasks), ("tau", tau_)):
        if not is_integer(value):
            raise TypeError(f"{name} must be an integer, got {value!r}")
        if value > 2**53:
            raise ValueError(f"{name} must be at most 2**53 (exact in float64), got a {len(str(value))}-digit number")
    if n_tasks < 1:
        raise ValueError(f"N must be >= 1, got {n_tasks}")
    if tau_ < n_tasks:
        raise ValueError(f"tau must be >= N = {n_tasks} (Assumption 1), got {tau_}")
    for name, value in (("gamma", gamma_), ("gap0", gap0_), ("D0", D0_)):
        if not is_real(value):
            raise TypeError(f"{name} must be a real number, got {value!r}")
    if not 0 < gamma_ < 1:
        raise ValueError(f"gamma must lie in the open interval (0, 1), got {gamma_}")
    if not (np.isfinite(gap0_) and gap0_ >= 0):
        raise ValueError(f"gap0 = f(π*) − f(π0) must be finite and >= 0, got {gap0_}")
    if not (np.isfinite(D0_) and D0_ >= 0):
        raise ValueError(f"D0 = E_ρ*[D_π0^π*] must be finite and >= 0, got {D0_}")
    k_array = np.asarray(k_)
    if k_array.dtype.kind == "O":  # Python ints beyond int64, say 10**30
        try:
            if all(is_integer(v) for v in np.ravel(k_array)):
                k_array = k_array.astype(np.float64)
        except OverflowError:
            raise ValueError(f"k is too large for float64, got {k_!r}") from None
    if k_array.dtype.kind not in "iuf":  # not bool, str or object
        raise TypeError(f"k must be an integer or an array of integers, got {k_!r}")
    k_array = k_array.astype(np.float64)
    if k_array.size == 0 or not np.all(np.isfinite(k_array)) or np.any(k_array != np.floor(k_array)):
        raise ValueError(f"k must hold whole iteration counts, got {k_!r}")
    if np.any(k_array < min_k):
        reason = " (the proof's form divides by √(k+τ+2) − √(τ+3) = 0 at k = 1)" if min_k == 2 else ""
        raise ValueError(f"k must be >= {min_k}{reason}, got min k = {k_array.min():g}")
    return k_array


def _reward_range(r_min, r_max) -> float:
    for name, value in (("r_min", r_min), ("r_max", r_max)):
        if not is_real(value):
            raise TypeError(f"{name} must be a real number, got {value!r}")
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if not r_max > r_min:
        raise ValueError(f"r_max must be > r_min, got r_max={r_max}, r_min={r_min}")
    return float(r_max) - float(r_min)


def evaluate_form(form: str, N, tau, gamma, k, gap0, D0, *, r_min=0.0, r_max=1.0, order="cyclic"):
    """A bound form (a key of :data:`FORMS`) at the given arguments; vectorised over ``k`` (a
    float for scalar k, an array otherwise). ``r_min``, ``r_max`` and ``order`` are used by
    ``"repaired"`` only (see :func:`repaired`)."""
    if form not in _forms():
        raise ValueError(f"form must be one of {tuple(_forms())}, got {form!r}")
    k_array = _check_arguments(N, tau, gamma, k, gap0, D0, _forms()[form].min_k)
    r = _reward_range(r_min, r_max)
    if form == "repaired":
        check_block_order(N, tau, order)
        value = np.full(k_array.shape, N * r / (1 - gamma))  # k < τ: no complete block yet
        full = k_array >= tau
        if np.any(full):
            value[full] = _numeric()[form](N, tau, float(gamma), k_array[full], float(gap0), float(D0), r)
    else:
        value = _numeric()[form](N, tau, float(gamma), k_array, float(gap0), float(D0), r)
    value = np.broadcast_to(value, k_array.shape).astype(np.float64)
    return float(value) if value.ndim == 0 else value


def check_block_order(n_tasks, tau_, order) -> None:
    """Refuse an order ``repaired`` is not proven for, and a τ that is not a multiple of N."""
    if not isinstance(order, str) or order not in BLOCK_ORDERS:
        raise ValueError(
            f"repaired is proven for block orders only, {BLOCK_ORDERS} (every task τ/N times in each block of τ "
            f"iterations), got order={order!r}: an order of Assumption 1 that draws tasks unequally often can keep "
            f"the error away from 0 (docs/theorem_3_6.md, §5)"
        )
    if tau_ % n_tasks:
        raise ValueError(f"repaired: tau is the block length and must be a multiple of N = {n_tasks} "
                         f"(tau = N for cyclic and shuffled orders), got tau = {tau_}")
    if order in ("cyclic", "shuffled") and tau_ != n_tasks:
        raise ValueError(f"repaired: order={order!r} has blocks of N = {n_tasks}, so tau must be {n_tasks} "
                         f"(use order='block' for longer blocks), got tau = {tau_}")


def theorem_3_6(N, tau, gamma, k, gap0, D0):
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


def proof_final(N, tau, gamma, k, gap0, D0):
    """The last display of the proof of Theorem 3.6 (k ≥ 2). Unproven: see
    ``FORMS["proof_final"].verdict``."""
    return evaluate_form("proof_final", N, tau, gamma, k, gap0, D0)


def corrected(N, tau, gamma, k, gap0, D0):
    """The proof's chain from Eq. (3.7) with the audit's two corrections (k ≥ 2). Unproven:
    see ``FORMS["corrected"].verdict``."""
    return evaluate_form("corrected", N, tau, gamma, k, gap0, D0)


def repaired(N, tau, gamma, k, gap0, D0, *, r_min=0.0, r_max=1.0, order="cyclic"):
    """A proven bound on the best iterate min_{1≤t≤k}[f(π*) − f(π_t)] (``docs/theorem_3_6.md``).

    Holds for Algorithm 3.1 with the exact mirror step (3.1), the step α_t = 2/√(t+τ+1)
    (``steps.theorem(tau)``), rewards in [``r_min``, ``r_max``] (the thesis' [0, 1] by default;
    its mazes need ``r_min=-1``) and a block order: ``order`` is ``"cyclic"`` or ``"shuffled"``
    (``tau`` must then be N) or ``"block"`` (``tau`` a multiple of N, every task drawn exactly
    tau/N times in each block of ``tau`` iterations). Other orders are refused with a
    ``ValueError``. ``gap0`` is accepted for the common signature and not used. Vectorised over
    k ≥ 1; for k < τ it is the trivial bound NΔR/(1−γ). Tends to 0 like ln k/√k.
    """
    return evaluate_form("repaired", N, tau, gamma, k, gap0, D0, r_min=r_min, r_max=r_max, order=order)


def block_step_terms(steps, tau: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per complete block b of ``tau`` steps: α_b^min (its last step), Σ_{t∈b}(α_t − α_b^min) and
    ½(Σ_{t∈b}α_t)² + Σ_{t∈b}α_t², the terms of the block inequality R4 (docs/theorem_3_6.md)."""
    steps = np.asarray(steps, dtype=np.float64)
    n_blocks = steps.size // tau
    block = steps[: n_blocks * tau].reshape(n_blocks, tau)
    smallest = block[:, -1]
    return smallest, (block - smallest[:, None]).sum(axis=1), 0.5 * block.sum(axis=1) ** 2 + (block**2).sum(axis=1)


def repaired_from_steps(N, tau, gamma, steps, D0, *, r_min=0.0, r_max=1.0) -> np.ndarray:
    """The summed block inequality (R6 of ``docs/theorem_3_6.md``) with the exact sums of a
    given step sequence, for any positive non-increasing ``steps`` α₀, …, α_{K−1}.

    Returns, for B = 1, …, ⌊K/τ⌋, a bound on min_{b<B} e_{(b+1)τ}, the best error among the
    block ends τ, 2τ, …, Bτ, under the same block-order assumption as :func:`repaired`
    (``tau`` the block length, a multiple of N). With ``steps = steps.theorem(tau)(range(K))``
    it is at most :func:`repaired` at k = Bτ.
    """
    _check_arguments(N, tau, gamma, tau, 0.0, D0, 1)
    if tau % N:
        raise ValueError(f"tau is the block length and must be a multiple of N = {N}, got {tau}")
    r = _reward_range(r_min, r_max)
    alpha = np.asarray(steps, dtype=np.float64)
    if alpha.ndim != 1 or alpha.size < tau:
        raise ValueError(f"steps must be a 1-D array of at least tau = {tau} step sizes, got shape {alpha.shape}")
    if not (np.all(np.isfinite(alpha)) and np.all(alpha > 0)):
        raise ValueError("steps must be finite and > 0")
    if np.any(np.diff(alpha) > 1e-15 * alpha[:-1]):
        raise ValueError("steps must be non-increasing (the block inequality uses α_b^min = the block's last step)")
    smallest, variation, squares = block_step_terms(alpha, tau)
    s_min, s_var, s_sq = np.cumsum(smallest), np.cumsum(variation), np.cumsum(squares)
    c = r / (2 * (1 - gamma))
    return (D0 + r * s_var + c**2 * s_sq) / ((tau / N) * (1 - gamma) * s_min)


def trivial_bound(N: int, gamma: float, r_max: float = 1.0, r_min: float = 0.0) -> float:
    """N(r_max − r_min)/(1 − γ): no policy's error f(π*) − f(π) can exceed it."""
    N = integer("N", N, minimum=1, maximum=2**53)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    r_max, r_min = real("r_max", r_max), real("r_min", r_min)
    if not r_max >= r_min:
        raise ValueError(f"r_max must be >= r_min, got r_max={r_max}, r_min={r_min}")
    value = N * (r_max - r_min) / (1 - gamma)
    if not np.isfinite(value):
        raise ValueError(f"the trivial bound N(r_max − r_min)/(1 − γ) overflows for N={N}, r_max={r_max}, "
                         f"r_min={r_min}, gamma={gamma}")
    return value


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


def informative_from(N, tau, gamma, gap0, D0, r_max=1.0, r_min=0.0, horizon=10**15, form="theorem_3_6",
                     *, order="cyclic") -> Informative:
    """The smallest k ≤ ``horizon`` at which ``form`` < the trivial bound N(r_max − r_min)/(1 − γ)
    (see :func:`first_k_below`)."""
    trivial = trivial_bound(N, gamma, r_max, r_min)
    k = first_k_below(form, trivial, N, tau, gamma, gap0, D0, r_min=r_min, r_max=r_max, horizon=horizon,
                      order=order, strict=True)
    at = horizon if k is None else k
    return Informative(form, k, horizon, evaluate_form(form, N, tau, gamma, at, gap0, D0, r_min=r_min,
                                                       r_max=r_max, order=order), trivial)


def first_k_below(form, threshold, N, tau, gamma, gap0, D0, *, r_min=0.0, r_max=1.0, horizon=10**60,
                  order="cyclic", strict=False):
    """The smallest k ≤ ``horizon`` at which ``form`` ≤ ``threshold`` (< with ``strict``), or
    None: the iterations a bound form promises to reach an error ``threshold``.

    The thesis' forms decrease in k from k = 8 on (their terms are (a + b ln k)/√k with a, b ≥ 0,
    which decreases once ln k ≥ 2, and (a + b ln(k+τ))/Δ, whose denominator grows like √k while
    the numerator grows like ln k; checked against a brute-force scan in the tests), so k < 8 is
    checked directly and a bisection finds the rest. ``repaired`` is constant on each block
    [Bτ, (B+1)τ) and, as (a + b(1 + ln B))/(√(B+2) − √2) with a, b ≥ 0, decreases in B once
    2(B+2) ≤ B(1 + ln B), i.e. from B = 6; B < 8 is checked directly, the rest by bisection on B.
    ``horizon`` may exceed 2**63 (Python integers).
    """
    if form not in _forms():
        raise ValueError(f"form must be one of {tuple(_forms())}, got {form!r}")
    threshold = real("threshold", threshold)
    horizon = integer("horizon", horizon, minimum=1)
    unit = tau if form == "repaired" else 1  # repaired changes only at multiples of τ
    start = max(_forms()[form].min_k, unit)

    def below(kk) -> bool:
        value = evaluate_form(form, N, tau, gamma, kk, gap0, D0, r_min=r_min, r_max=r_max, order=order)
        return value < threshold if strict else value <= threshold

    for kk in range(start, min(8 * unit, horizon + 1), unit):
        if below(kk):
            return kk
    if horizon < start or not below(horizon):
        return None
    lo, hi = max(start, 7 * unit) // unit, int(horizon) // unit  # not below at lo·unit, below at hi·unit
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if below(mid * unit) else (mid, hi)
    return hi * unit


def stationary_distribution(mdp: MultiTaskMDP, pi) -> np.ndarray:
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
