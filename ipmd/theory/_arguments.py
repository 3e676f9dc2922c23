"""The arguments of the bounds, checked, and float64 arithmetic that does not overflow on them.

Shared by :mod:`ipmd.theory.numeric` (the forms evaluated) and :mod:`ipmd.theory.sampling_bounds`
(what a Monte Carlo estimate achieves): the checks name the argument they refuse, and the
arithmetic gives +inf, 0.0 or a sum of logarithms where a plain float64 expression would raise
OverflowError or lose its digits (issue 29). Moved out of ``bounds.py`` unchanged (issue 32).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from .._core.types import FloatArray
from .._core.validate import is_integer, is_real


def float_or_inf(value: int) -> float:
    """An integer as a float64, +inf beyond the largest (``float`` raises OverflowError there)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def power_or_zero(base: float, exponent: int) -> float:
    """base**exponent for 0 < base < 1 and an integer exponent ≥ 0 of any size (0.0 where Python's
    power refuses an exponent beyond float64: base ≤ 1 − 2⁻⁵³ makes the power underflow long before)."""
    try:
        return float(base**exponent)
    except OverflowError:
        return 0.0


def one_minus_power(base: float, exponent: int) -> float:
    """1 − base**exponent for 0 < base < 1 and an integer exponent ≥ 1: as that difference where
    it is at least 10⁻⁴ (bit for bit as before issue 29), else as −expm1(exponent·log1p(base − 1)),
    without the cancellation that costs the difference its digits (γ = 1 − 10⁻¹², H = 3: 1 − γ³
    loses 5 of its 16 digits)."""
    difference = 1 - power_or_zero(base, exponent)
    if difference >= 1e-4:
        return difference
    return -math.expm1(float(exponent) * math.log1p(base - 1))


def square_or_inf(x: float) -> float:
    """x**2 as Python computes it, +inf where that overflows (Python raises OverflowError)."""
    try:
        return x**2
    except OverflowError:
        return math.inf


def union_bound_log(count: int, delta: float, iterations: int = 1) -> float:
    """ln(count·iterations/δ), the logarithm of a union bound, for positive integers of any size
    and δ in (0, 1). As ``np.log(count/(δ/iterations))``, the form used before, where that is
    finite and δ/iterations is a normal float64 (so those results stay bit for bit); elsewhere
    (δ = 1e-300 with count = 10¹⁰, subnormal δ, huge integers) as ln(count·iterations) − ln δ,
    which cannot overflow: ``math.log`` takes Python integers of any size and subnormal floats."""
    per_estimate = delta / float_or_inf(iterations)
    if per_estimate >= np.finfo(np.float64).tiny:
        with np.errstate(over="ignore"):
            quotient = np.float64(float_or_inf(count)) / per_estimate
        if np.isfinite(quotient):
            return float(np.log(quotient))
    return math.log(count * iterations) - math.log(delta)


def check_arguments(n_tasks: int, tau_: int, gamma_: float, k_: npt.ArrayLike, gap0_: float, D0_: float,
                    min_k: int) -> FloatArray:
    value: float  # N and τ, then γ, gap0 and D0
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
        as_float(name, value)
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


def as_float(name: str, value: Any) -> float:
    """A real number as a float64; a Python integer beyond the largest float64 is refused with a
    ValueError naming ``name`` (numpy's own error names nothing)."""
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name} is too large for float64, got a {len(str(value))}-digit integer") from None


def reward_range(r_min: float, r_max: float) -> float:
    """ΔR = r_max − r_min (+inf where the difference of two finite float64 overflows: the
    bounds are then +inf, see :func:`evaluate_form`)."""
    for name, value in (("r_min", r_min), ("r_max", r_max)):
        if not is_real(value):
            raise TypeError(f"{name} must be a real number, got {value!r}")
        value = as_float(name, value)
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if not r_max > r_min:
        raise ValueError(f"r_max must be > r_min, got r_max={r_max}, r_min={r_min}")
    return float(r_max) - float(r_min)


def q_errors(q_error: float | npt.ArrayLike, needed: int) -> float | FloatArray:
    """``q_error`` checked: a float ε ≥ 0, or a 1-D array (ε_0, ε_1, …) ≥ 0 of at least ``needed``
    entries (a length-1 array broadcasts)."""
    if is_real(q_error):
        if not (np.isfinite(as_float("q_error", q_error)) and q_error >= 0):
            raise ValueError(f"q_error must be finite and >= 0, got {q_error}")
        return float(q_error)
    try:
        array = np.asarray(q_error)
    except Exception:  # noqa: BLE001 - anything that is not array-like
        raise TypeError(f"q_error must be a number or a 1-D array of numbers, got {type(q_error).__name__}") from None
    if array.dtype.kind not in "iuf" or array.ndim != 1 or array.size == 0:
        raise TypeError(f"q_error must be a number or a 1-D array of numbers, got {q_error!r:.80}")
    array = array.astype(np.float64)
    if not (np.all(np.isfinite(array)) and np.all(array >= 0)):
        raise ValueError("q_error must be finite and >= 0 everywhere")
    if array.size == 1:
        return float(array[0])
    if array.size < needed:
        raise ValueError(f"q_error must hold one ε per iteration, at least {needed}, got {array.size}")
    return array
