"""The forms of Theorem 3.6 evaluated: float64 from the lambdified sympy expressions of
:mod:`ipmd.theory.forms`, vectorised over k, and mpmath where float64 overflows on the way.

:func:`~ipmd.theory.bounds.evaluate_form` evaluates any form of ``FORMS``;
:func:`~ipmd.theory.bounds.repaired_from_steps` is the repaired bound (R6 of
``docs/theorem_3_6.md``) with the exact sums of a given step sequence, and
:func:`~ipmd.theory.bounds.block_step_terms` and :func:`~ipmd.theory.bounds.block_error_terms` the
per-block terms of R4 and E4; :func:`~ipmd.theory.bounds.trivial_bound`,
:func:`~ipmd.theory.bounds.informative_from` and :func:`~ipmd.theory.bounds.first_k_below` say where
a form first drops below N·ΔR/(1 − γ) or a threshold. The forms by name (``theorem_3_6``,
``proof_final``, ``corrected``, ``repaired``) are functions of :mod:`ipmd.theory.bounds`, where
users import all of these (``ipmd.bounds.X``) and the reference documents them.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from .._core.types import FloatArray
from .._core.validate import integer, is_real, real
from . import forms
from ._arguments import check_arguments, float_or_inf, q_errors, reward_range, square_or_inf

__all__ = [
    "BLOCK_ORDERS", "evaluate_form", "block_error_terms", "block_step_terms",
    "repaired_from_steps", "trivial_bound", "Informative", "informative_from", "first_k_below",
]  # fmt: skip

#: What a bound returns: a float for a scalar k, an array over an array of k.
Bound: TypeAlias = "float | FloatArray"


BLOCK_ORDERS = ("cyclic", "shuffled", "block")


@functools.cache
def _numeric() -> dict[str, Callable[..., Any]]:
    """The forms lambdified into vectorised numpy functions of (N, τ, γ, k, gap0, D0, ΔR)."""
    s = forms.symbols()
    symbols = (s.N, s.tau, s.gamma, s.k, s.gap0, s.D0, s.r_range)
    return {name: s.sp.lambdify(symbols, form.expression, modules="numpy") for name, form in forms.FORMS.items()}


@functools.cache
def _extra_numeric() -> Callable[..., Any]:
    """What ε adds to :data:`REPAIRED` (``forms.chain_inexact()["extra"]``), lambdified in (N, τ, γ, B, ΔR, ε)."""
    s = forms.symbols()
    return s.sp.lambdify((s.N, s.tau, s.gamma, s.B_, s.r_range, s.q_error), forms.chain_inexact()["extra"],
                         modules="numpy")


# --- where float64 overflows: the same expressions in high precision --------------------------
#
# The forms are sums of non-negative terms, evaluated in float64. With extreme arguments that the
# checks accept (q_error = 1e200, D0 = 1e308, r_max − r_min = 1e300), an intermediate such as ε² can
# overflow although the bound itself may be representable: float64 then gives inf, NaN (inf − inf,
# inf/inf) or, for a Python float power, an OverflowError. There, and only there, the same sympy
# expression is evaluated again with mpmath (unbounded exponents, _DIGITS significant digits) and
# rounded to float64: the correct value, +inf when it exceeds the largest float64 (a valid, if
# vacuous, upper bound). Every finite float64 result is kept as it was, bit for bit.

_DIGITS = 40


@functools.cache
def _numeric_mp() -> dict[str, Callable[..., Any]]:
    """:func:`_numeric`'s forms and the inexact extra (key ``"extra"``), lambdified for mpmath."""
    s = forms.symbols()
    symbols = (s.N, s.tau, s.gamma, s.k, s.gap0, s.D0, s.r_range)
    functions = {name: s.sp.lambdify(symbols, form.expression, modules="mpmath") for name, form in forms.FORMS.items()}
    functions["extra"] = s.sp.lambdify((s.N, s.tau, s.gamma, s.B_, s.r_range, s.q_error),
                                       forms.chain_inexact()["extra"],
                                       modules="mpmath")
    return functions


def _where_overflowing(compute: Callable[[], Any], shape: tuple[int, ...], exact: Callable[[int], float], *,
                       also: np.ndarray | None = None) -> FloatArray:
    """``compute()`` (float64, broadcast to ``shape``) with every entry that is not finite, or all
    of them if it raises OverflowError, and those where ``also`` is True, replaced by
    ``exact(index)`` (a flat index into ``shape``)."""
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            value = np.array(np.broadcast_to(np.asarray(compute(), dtype=np.float64), shape))
    except OverflowError:  # a Python float power beyond float64, e.g. q_error**2 at q_error = 1e200
        value = np.full(shape, np.nan)
    flat = value.reshape(-1)
    redo = ~np.isfinite(flat) if also is None else ~np.isfinite(flat) | np.broadcast_to(also, shape).reshape(-1)
    for index in np.flatnonzero(redo):
        flat[index] = exact(int(index))
    return value


def _high_precision(function: Callable[..., Any], *arguments: float | tuple[float, float]) -> float:
    """``function`` (lambdified for mpmath) at ``arguments`` (Python ints or floats, or a
    ``(r_max, r_min)`` pair for ΔR, subtracted in high precision), rounded to float64 (inf
    beyond the largest float64)."""
    import mpmath  # type: ignore[import-untyped]  # sympy's dependency, without stubs

    with mpmath.workdps(_DIGITS):
        values = [mpmath.mpf(a[0]) - mpmath.mpf(a[1]) if isinstance(a, tuple) else mpmath.mpf(a) for a in arguments]
        return float(function(*values))


def evaluate_form(form: str, N: int, tau: int, gamma: float, k: npt.ArrayLike, gap0: float, D0: float, *,
                  r_min: float = 0.0, r_max: float = 1.0, order: str = "cyclic",
                  q_error: float | npt.ArrayLike = 0.0) -> Bound:
    """A bound form (a key of :data:`FORMS`) at the given arguments; vectorised over ``k`` (a
    float for scalar k, an array otherwise). ``r_min``, ``r_max``, ``order`` and ``q_error`` are
    used by ``"repaired"`` only (see :func:`repaired`).

    Evaluated in float64 from the lambdified sympy expression. Where float64 overflows on the
    way (extreme but accepted arguments: ``q_error=1e200``, ``D0=1e308``, a reward range of
    1e300), the same expression is evaluated again in high precision with mpmath and rounded:
    the correct value, or +inf where the bound itself exceeds the largest float64 (a valid, if
    vacuous, upper bound). Finite float64 results are unchanged, bit for bit. A ``q_error``
    array whose error sum overflows, or a reward range r_max − r_min that does, gives +inf. The
    proof's forms are also evaluated in high precision where their Δ = √(k+τ+2) − √(τ+3)
    cancels in float64 (τ + 3 ≥ 1000(k − 1), so only where τ ≥ 997).
    """
    if form not in forms.FORMS:
        raise ValueError(f"form must be one of {tuple(forms.FORMS)}, got {form!r}")
    k_array = check_arguments(N, tau, gamma, k, gap0, D0, forms.FORMS[form].min_k)
    r = reward_range(r_min, r_max)
    if form == "repaired":
        check_block_order(N, tau, order)
        eps = q_errors(q_error, int(k_array.max()))
        with np.errstate(over="ignore"):  # N·ΔR/(1−γ) above the largest float64 is inf: so is the bound
            value = np.full(k_array.shape, N * r / (1 - gamma))  # k < τ: no complete block yet
        full = k_array >= tau
        if np.any(full):
            value[full] = _form_values(form, N, tau, gamma, k_array[full], gap0, D0, r, r_min, r_max)
            with np.errstate(over="ignore"):  # two finite terms whose sum is beyond float64: inf
                value[full] = value[full] + _inexact_extra(N, tau, float(gamma), k_array[full], r, eps, r_min, r_max)
    elif not (is_real(q_error) and q_error == 0):
        raise ValueError(f"q_error is defined for form='repaired' only (the thesis' forms assume exact Q), "
                         f"got q_error={q_error!r:.80} for form={form!r}")
    else:
        value = _form_values(form, N, tau, gamma, k_array, gap0, D0, r, r_min, r_max)
    value = np.broadcast_to(value, k_array.shape).astype(np.float64)
    return float(value) if value.ndim == 0 else value


def _form_values(form: str, N: int, tau_: int, gamma_: float, k_array: FloatArray, gap0_: float, D0_: float,
                 r: float, r_min: float, r_max: float) -> FloatArray:
    """``form`` at every k of ``k_array``: float64, and mpmath where float64 overflows or, for the
    proof's forms, where Δ = √(k+τ+2) − √(τ+3) cancels (τ + 3 ≥ 1000(k − 1): float64 would lose
    more than a few digits of Δ, all of them at τ = 2⁵⁰, k = 2)."""
    def exact(index: int) -> float:
        return _high_precision(_numeric_mp()[form], N, tau_, float(gamma_), float(k_array.flat[index]), float(gap0_),
                               float(D0_), (float(r_max), float(r_min)))

    cancels = (tau_ + 3.0 >= 1000.0 * (k_array - 1)) if form in ("proof_final", "corrected") else None
    return _where_overflowing(lambda: _numeric()[form](N, tau_, float(gamma_), k_array, float(gap0_), float(D0_), r),
                              k_array.shape, exact, also=cancels)


def _inexact_extra(N: int, tau_: int, gamma_: float, k_array: FloatArray, r: float, eps: float | FloatArray,
                   r_min: float, r_max: float) -> FloatArray:
    """What inexact Q adds to the closed form at each k ≥ τ (E5–E6): exactly 0.0 when ε = 0. The
    closed form (a number ε) is evaluated in high precision where float64 overflows; the exact
    error sums (an array of ε_t) are +inf where they overflow float64."""
    blocks = np.floor(k_array / tau_)
    if isinstance(eps, float):  # E6: the closed-form sums
        def exact(index: int) -> float:
            return _high_precision(_numeric_mp()["extra"], N, tau_, gamma_, float(blocks.flat[index]),
                                   (float(r_max), float(r_min)), eps)

        return _where_overflowing(lambda: _extra_numeric()(N, tau_, gamma_, blocks, r, eps), k_array.shape, exact)
    # E5 with the exact error sums of α_t = 2/√(t+τ+1) and the per-iteration ε_t, over R7's S_min bound
    n_blocks = int(blocks.max())
    alpha = 2.0 / np.sqrt(np.arange(n_blocks * tau_, dtype=np.float64) + tau_ + 1.0)
    with np.errstate(over="ignore", invalid="ignore"):  # non-negative terms: overflow is inf (NaN only as inf·0)
        errors = np.cumsum(block_error_terms(alpha, tau_, eps, r / (2 * (1 - gamma_))))
        s_min_lower = 4 / np.sqrt(tau_) * (np.sqrt(blocks + 2) - np.sqrt(2))
        extra = errors[blocks.astype(np.int64) - 1] / ((tau_ / N) * (1 - gamma_) * s_min_lower)
    return np.where(np.isnan(extra), np.inf, extra)


def check_block_order(n_tasks: int, tau_: int, order: object) -> None:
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


def block_error_terms(steps: npt.ArrayLike, tau: int, q_error: float | npt.ArrayLike, half_span: float) -> np.ndarray:
    """X_b of the inexact block inequality (E4 of ``docs/theorem_3_6.md``), per complete block b
    of ``tau`` steps, with ε_t = ``q_error`` (a number or one per step) and c = ``half_span``::

        X_b = 2Σ_{t∈b} α_t ε_t + c Σ_{t≤u∈b} α_t α_u ε_u + Σ_{t∈b} α_t²(c ε_t + ε_t²/2)

    (exactly 0 when every ε_t is 0)."""
    steps = np.asarray(steps, dtype=np.float64)
    n_blocks = steps.size // tau
    alpha = steps[: n_blocks * tau].reshape(n_blocks, tau)
    eps = np.broadcast_to(np.asarray(q_error, dtype=np.float64)[..., None] if np.ndim(q_error) == 0
                          else np.asarray(q_error, dtype=np.float64)[: n_blocks * tau], (n_blocks * tau,))
    eps = eps.reshape(n_blocks, tau)
    before = np.cumsum(alpha, axis=1)  # Σ_{t≤u, t∈b} α_t
    return (2 * alpha * eps + half_span * alpha * eps * before + alpha**2 * (half_span * eps + eps**2 / 2)).sum(axis=1)


def block_step_terms(steps: npt.ArrayLike, tau: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per complete block b of ``tau`` steps: α_b^min (its last step), Σ_{t∈b}(α_t − α_b^min) and
    ½(Σ_{t∈b}α_t)² + Σ_{t∈b}α_t², the terms of the block inequality R4 (docs/theorem_3_6.md)."""
    steps = np.asarray(steps, dtype=np.float64)
    n_blocks = steps.size // tau
    block = steps[: n_blocks * tau].reshape(n_blocks, tau)
    smallest = block[:, -1]
    return smallest, (block - smallest[:, None]).sum(axis=1), 0.5 * block.sum(axis=1) ** 2 + (block**2).sum(axis=1)


def repaired_from_steps(N: int, tau: int, gamma: float, steps: npt.ArrayLike, D0: float, *, r_min: float = 0.0,
                        r_max: float = 1.0, q_error: float | npt.ArrayLike = 0.0) -> np.ndarray:
    """The summed block inequality (R6 of ``docs/theorem_3_6.md``) with the exact sums of a
    given step sequence, for any positive non-increasing ``steps`` α₀, …, α_{K−1}.

    Returns, for B = 1, …, ⌊K/τ⌋, a bound on min_{b<B} e_{(b+1)τ}, the best error among the
    block ends τ, 2τ, …, Bτ, under the same block-order assumption as :func:`repaired`
    (``tau`` the block length, a multiple of N). With ``steps = steps.theorem(tau)(range(K))``
    it is at most :func:`repaired` at k = Bτ.

    ``q_error``: ε_t ≥ 0 with ‖Q̂_t − Q_t‖∞ ≤ ε_t, a number or one per step (at least ⌊K/τ⌋τ
    entries); adds Σ_b X_b (:func:`block_error_terms`, E5 of the document) to the numerator.
    ``q_error=0`` gives the exact-Q form bit for bit. Where float64 overflows (steps, ε or a
    reward range near 1e154 and above, whose squares are beyond float64) the bound is +inf: valid,
    if vacuous, since every term of the numerator is non-negative and the denominator overflows
    only where the numerator's squares do (NaN = inf/inf is returned as +inf). Steps below 1e-150
    are refused (ValueError naming ``steps``): their squares underflow, and the bound came out 0
    where it is 5·10⁻³⁰¹ (issue 29).
    """
    check_arguments(N, tau, gamma, tau, 0.0, D0, 1)
    if tau % N:
        raise ValueError(f"tau is the block length and must be a multiple of N = {N}, got {tau}")
    r = reward_range(r_min, r_max)
    alpha = np.asarray(steps, dtype=np.float64)
    if alpha.ndim != 1 or alpha.size < tau:
        raise ValueError(f"steps must be a 1-D array of at least tau = {tau} step sizes, got shape {alpha.shape}")
    if not (np.all(np.isfinite(alpha)) and np.all(alpha > 0)):
        raise ValueError("steps must be finite and > 0")
    if alpha.min() < 1e-150:
        raise ValueError(f"steps must be at least 1e-150 (their squares are summed in float64, and smaller ones "
                         f"underflow: the bound would come out too small), got {alpha.min():.3g}")
    if np.any(np.diff(alpha) > 1e-15 * alpha[:-1]):
        raise ValueError("steps must be non-increasing (the block inequality uses α_b^min = the block's last step)")
    with np.errstate(over="ignore"):  # squares beyond float64 are inf: the bound is then +inf (docstring)
        smallest, variation, squares = block_step_terms(alpha, tau)
    eps = q_errors(q_error, (alpha.size // tau) * tau)
    s_min, s_var, s_sq = np.cumsum(smallest), np.cumsum(variation), np.cumsum(squares)
    c = r / (2 * (1 - gamma))
    with np.errstate(over="ignore", invalid="ignore"):  # see the docstring: overflow gives +inf
        s_eps = np.cumsum(block_error_terms(alpha, tau, eps, c))  # 0.0 for exact Q: the sum below is unchanged
        value = (D0 + r * s_var + square_or_inf(c) * s_sq + s_eps) / ((tau / N) * (1 - gamma) * s_min)
    return np.where(np.isnan(value), np.inf, value)


def trivial_bound(N: int, gamma: float, r_max: float = 1.0, r_min: float = 0.0) -> float:
    """N(r_max − r_min)/(1 − γ): no policy's error f(π*) − f(π) can exceed it. Raises a
    ValueError naming the arguments where it exceeds the largest float64 (a threshold of +inf
    would make :func:`informative_from` meaningless)."""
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


def informative_from(N: int, tau: int, gamma: float, gap0: float, D0: float, *, r_min: float = 0.0,
                     r_max: float = 1.0, horizon: int = 10**15, form: str = "theorem_3_6",
                     order: str = "cyclic") -> Informative:
    """The smallest k ≤ ``horizon`` at which ``form`` < the trivial bound N(r_max − r_min)/(1 − γ)
    (see :func:`first_k_below`). Everything after ``D0`` is keyword-only, as in :func:`repaired`
    (before issue 29 ``r_max, r_min`` came positionally, in the reverse order of ``repaired``'s)."""
    trivial = trivial_bound(N, gamma, r_max=r_max, r_min=r_min)
    k = first_k_below(form, trivial, N, tau, gamma, gap0, D0, r_min=r_min, r_max=r_max, horizon=horizon,
                      order=order, strict=True)
    at = horizon if k is None else k
    bound = evaluate_form(form, N, tau, gamma, at, gap0, D0, r_min=r_min, r_max=r_max, order=order)
    assert isinstance(bound, float)  # at a scalar k
    return Informative(form, k, horizon, bound, trivial)


def first_k_below(form: str, threshold: float, N: int, tau: int, gamma: float, gap0: float, D0: float, *,
                  r_min: float = 0.0, r_max: float = 1.0, horizon: int = 10**60, order: str = "cyclic",
                  strict: bool = False) -> int | None:
    """The smallest k ≤ ``horizon`` at which ``form`` ≤ ``threshold`` (< with ``strict``), or
    None: the iterations a bound form promises to reach an error ``threshold``.

    The thesis' forms decrease in k from k = 8 on (their terms are (a + b ln k)/√k with a, b ≥ 0,
    which decreases once ln k ≥ 2, and (a + b ln(k+τ))/Δ, whose denominator grows like √k while
    the numerator grows like ln k; checked against a brute-force scan in the tests), so k < 8 is
    checked directly and a bisection finds the rest. ``repaired`` is constant on each block
    [Bτ, (B+1)τ) and, as (a + b(1 + ln B))/(√(B+2) − √2) with a, b ≥ 0, decreases in B once
    2(B+2) ≤ B(1 + ln B), i.e. from B = 6; B < 8 is checked directly, the rest by bisection on B.
    ``horizon`` may exceed 2**63 (Python integers), up to the largest float64 (about 1.8·10³⁰⁸),
    since the forms are evaluated at k in float64.
    """
    if form not in forms.FORMS:
        raise ValueError(f"form must be one of {tuple(forms.FORMS)}, got {form!r}")
    threshold = real("threshold", threshold)
    horizon = integer("horizon", horizon, minimum=1)
    if not math.isfinite(float_or_inf(horizon)):
        raise ValueError(f"horizon must be at most the largest float64 (about 1.8e308: the forms are evaluated at k "
                         f"in float64), got a {len(str(horizon))}-digit number")
    unit = tau if form == "repaired" else 1  # repaired changes only at multiples of τ
    start = max(forms.FORMS[form].min_k, unit)

    def below(kk: int) -> bool:
        value = evaluate_form(form, N, tau, gamma, kk, gap0, D0, r_min=r_min, r_max=r_max, order=order)
        return bool(value < threshold if strict else value <= threshold)  # value: a float, kk being an int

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
