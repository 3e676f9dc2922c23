"""Sampling bounds: what a Monte Carlo estimate of Q achieves and what the repaired bound with
inexact Q then costs in samples (``docs/theorem_3_6.md``, E7–E8; ``docs/sampling.md``).

:func:`~ipmd.theory.bounds.monte_carlo_error` is the Hoeffding ε of one ``sampling.monte_carlo_q`` estimate (truncated
or geometric rollouts), :func:`~ipmd.theory.bounds.empirical_bernstein_error` the variance-adaptive radii per pair, and
:func:`~ipmd.theory.bounds.sample_complexity` the transitions sufficient for ``repaired(k, q_error=ε)`` to reach a
target. Users import these as ``ipmd.bounds.X`` (:mod:`ipmd.theory.bounds`), where the reference
documents them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
import numpy.typing as npt

from .._core.types import FloatArray
from .._core.validate import check_memory, integer, real
from ._arguments import check_arguments, float_or_inf, one_minus_power, reward_range, union_bound_log
from .numeric import Bound, check_block_order, evaluate_form

if TYPE_CHECKING:
    from .selection import SelectedComplexity

__all__ = ["MONTE_CARLO_DROP_PROBABILITY", "monte_carlo_error", "empirical_bernstein_error", "SampleComplexity",
           "sample_complexity"]


#: P(total length > budget) below which monte_carlo_q picks its rounds for geometric lengths (its
#: docstring); in that event it drops whole rounds, so E1's failure probability includes it.
MONTE_CARLO_DROP_PROBABILITY = 1e-9


def monte_carlo_error(budget: int, delta: float, gamma: float, n_states: int, n_actions: int, r_min: float,
                      r_max: float, horizon: int | None = None, *, iterations: int = 1, rounds: int | None = None,
                      modulo_constants: bool = False, first_reward: bool = False) -> float:
    """ε such that one ``sampling.monte_carlo_q`` estimate with this ``budget`` has
    ‖Q̂ − Q‖∞ ≤ ε with probability ≥ 1 − δ/``iterations`` (so that, by a union bound, all of
    ``iterations`` estimates do with probability ≥ 1 − δ), for rewards in [r_min, r_max]
    (``docs/theorem_3_6.md``, E7). With ``modulo_constants`` it is the ε of E0's weaker form,
    |Q̂(s,a) − Q(s,a) − κ| ≤ ε for one constant κ, which is all the proof uses.

    Truncated rollouts (``horizon=H``; m = ⌊budget/(|𝒮||𝒜|H)⌋ rounds, as ``monte_carlo_q``
    documents): a return G = Σ_{t<H} γᵗ r_t lies in an interval of length
    W = ΔR(1−γᴴ)/(1−γ), and Q − E G = Σ_{t≥H} γᵗ E r_t lies in [γᴴ r_min, γᴴ r_max]/(1−γ).
    Hoeffding for the mean of m returns and a union bound over the |𝒮||𝒜| pairs::

        ε = b + W·√(ln(2|𝒮||𝒜|·iterations/δ)/(2m)),   b = γᴴ max(|r_min|, |r_max|)/(1−γ)

    (b = γᴴΔR/(2(1−γ)) modulo constants).

    Geometric lengths (``horizon=None``): the return X = Σ_{t<L} r_t, L ∼ Geometric(1−γ), is
    unbiased but unbounded. Cut it at a level ℓ: X̃ = Σ_{t<min(L,ℓ)} r_t lies in
    [min(r_min, ℓr_min), max(r_max, ℓr_max)] (width W_ℓ) and Q − E X̃ = Σ_{t≥ℓ} γᵗ E r_t lies in
    [γ^ℓ r_min, γ^ℓ r_max]/(1−γ). X = X̃ for all n = m|𝒮||𝒜| rollouts except with probability
    ≤ nγ^ℓ; ``monte_carlo_q`` drops rounds with probability ≤ 10⁻⁹ (its Chernoff bound). So with
    δ' = δ/iterations − 10⁻⁹ − nγ^ℓ > 0::

        ε = min_ℓ  b_ℓ + W_ℓ·√(ln(2|𝒮||𝒜|/δ')/(2m)),   b_ℓ = γ^ℓ max(|r_min|, |r_max|)/(1−γ)

    over ℓ ≥ 1 (a scan). m is the number of rounds ``monte_carlo_q`` uses
    (:func:`ipmd.sampling.monte_carlo_rounds`: the largest m whose total length exceeds the
    budget with probability below 10⁻⁹ by its Chernoff bound), unless ``rounds`` gives another;
    the bound decreases in m, so any lower bound on it is safe. Where that scan would exceed 10⁶
    levels (γ within about 10⁻⁵ of 1) it runs over 10⁶ integers spread evenly on the same range.

    Extreme arguments: for truncated rollouts ``budget`` and ``iterations`` may be integers of
    any size, and δ as small as the smallest subnormal float64: ln(2|𝒮||𝒜|·iterations/δ) is
    computed as ln(2|𝒮||𝒜|·iterations) − ln δ where the quotient would overflow (δ = 1e-320 gave
    +inf before issue 29). For geometric lengths ``budget`` is at most 2⁶³ − 1, the most
    ``monte_carlo_q`` takes. ε is homogeneous of degree 1 in the rewards, so rewards near the
    largest float64 are scaled by a power of two and ε scaled back: +inf only where ε itself
    exceeds the largest float64.

    ``first_reward=True`` (issue 31) uses that the rewards ℛ(s, a) are deterministic, so the
    first reward of every rollout from (s, a) is ℛ(s, a) itself and only the rest of the return
    is random: Hoeffding then needs the range of the rest only. Truncated: the rest
    Σ_{1≤t<H} γᵗ r_t lies in an interval of length W = ΔR(γ − γᴴ)/(1−γ) (γ times the default's,
    to within γᴴ; 0 for H = 1, where ε is the bias alone). Geometric: the rest of the cut return,
    Σ_{1≤t<min(L,ℓ)} r_t, lies in [min(0, (ℓ−1)r_min), max(0, (ℓ−1)r_max)]. Bias, union bound and
    scan are unchanged (``docs/sampling.md``, "A sharper Monte Carlo error"). The default
    (False) gives the results of before, bit for bit. Variance-adaptive radii:
    :func:`empirical_bernstein_error`.
    """
    if not isinstance(first_reward, (bool, np.bool_)):
        raise TypeError(f"first_reward must be a bool, got {first_reward!r}")
    budget = integer("budget", budget, minimum=1)
    delta = real("delta", delta, 0.0, 1.0, open_minimum=True, open_maximum=True)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    n_states = integer("n_states", n_states, minimum=1)
    n_actions = integer("n_actions", n_actions, minimum=1)
    reward_range(r_min, r_max)
    low, high = float(r_min), float(r_max)
    iterations = integer("iterations", iterations, minimum=1)
    pairs = n_states * n_actions
    per_estimate = delta / float_or_inf(iterations)
    if horizon is not None:
        horizon = integer("horizon", horizon, minimum=1)
        m = budget // (pairs * horizon)
        if m < 1:
            raise ValueError(f"budget {budget} is smaller than one rollout of horizon {horizon} per (s, a) "
                             f"({pairs * horizon} transitions)")
        if rounds is not None:
            raise ValueError("rounds is fixed by the budget for truncated rollouts: pass it for horizon=None only")
        from ..sampling.estimators import truncation_bias_bound

        log_term = union_bound_log(2 * pairs, delta, iterations)  # ln(2|𝒮||𝒜|·iterations/δ)
        if m < 2**1000:
            spread = np.sqrt(log_term / (2 * float_or_inf(m)))
        else:  # m beyond float64: √(L/(2m)) from logarithms (math.log takes any integer)
            spread = np.float64(math.exp(0.5 * (math.log(log_term) - math.log(2 * m))))

        def truncated(r_low: float, r_high: float) -> float:
            delta_r = r_high - r_low
            scale = delta_r / 2 if modulo_constants else max(abs(r_low), abs(r_high))
            if first_reward:  # the rest Σ_{1≤t<H} γᵗ r_t: an interval of length ΔR·γ(1 − γ^(H−1))/(1 − γ)
                width = delta_r * gamma * one_minus_power(gamma, horizon - 1) / (1 - gamma) if horizon > 1 else 0.0
            else:
                width = delta_r * one_minus_power(gamma, horizon) / (1 - gamma)
            bias = truncation_bias_bound(gamma, horizon, scale) if math.isfinite(scale) else math.inf  # γᴴ·scale/(1−γ)
            return float(bias + width * spread)

        return _scaled_where_overflowing(truncated, low, high)
    from ..sampling.estimators import check_budget, monte_carlo_rounds

    budget = check_budget(budget)  # monte_carlo_q's own limit, 2**63 - 1
    if rounds is None:
        rounds = monte_carlo_rounds(budget, gamma, pairs)
    m = integer("rounds", rounds, minimum=1)
    # monte_carlo_rounds' own bracket, ⌊budget(1 − γ)/|𝒮||𝒜|⌋ in float64: its rounds always pass
    if m > (0 if pairs > budget else int(budget * (1 - gamma) // pairs)):
        raise ValueError(f"rounds = {m} cannot be monte_carlo_q's for budget {budget}: its expected length "
                         f"{float_or_inf(m * pairs) / (1 - gamma):.4g} exceeds the budget")
    room = per_estimate - MONTE_CARLO_DROP_PROBABILITY
    if room <= 0:
        raise ValueError(f"delta/iterations = {per_estimate:.3g} must exceed monte_carlo_q's probability "
                         f"{MONTE_CARLO_DROP_PROBABILITY:g} of dropping rounds")
    n = m * pairs
    # the smallest level with nγ^ℓ < room, then a scan over ℓ up to a few times that (on a grid of
    # _MAX_LEVELS integers where that is more: a minimum over fewer levels is still a valid ε)
    lowest = max(1, int(np.floor(np.log(n / room) / -np.log(gamma))) + 1)
    if 7 * lowest + 63 <= _MAX_LEVELS:
        levels = np.arange(lowest, 8 * lowest + 64, dtype=np.float64)
    else:
        levels = np.unique(np.round(np.linspace(lowest, 8 * lowest + 63, _MAX_LEVELS)))
    with np.errstate(under="ignore"):
        left = room - n * gamma**levels
    levels, left = levels[left > 0], left[left > 0]

    def geometric(r_low: float, r_high: float) -> float:
        scale = (r_high - r_low) / 2 if modulo_constants else max(abs(r_low), abs(r_high))
        if first_reward:  # the rest Σ_{1≤t<min(L,ℓ)} r_t: between min(0, (ℓ−1)r_min) and max(0, (ℓ−1)r_max)
            width = np.maximum(0.0, (levels - 1) * r_high) - np.minimum(0.0, (levels - 1) * r_low)
        else:
            width = np.maximum(r_high, levels * r_high) - np.minimum(r_low, levels * r_low)
        bias = gamma**levels * scale / (1 - gamma)
        return float(np.min(bias + width * np.sqrt(np.log(2 * pairs / left) / (2 * m))))

    return _scaled_where_overflowing(geometric, low, high)


#: The most truncation levels ℓ :func:`monte_carlo_error` scans for geometric lengths.
_MAX_LEVELS = 10**6


def empirical_bernstein_error(variance: npt.ArrayLike, rounds: int, delta: float, gamma: float, r_min: float,
                              r_max: float, horizon: int, *, iterations: int = 1,
                              modulo_constants: bool = False) -> FloatArray:
    """Radii ε(s, a), one per pair, such that a ``sampling.monte_carlo_q`` estimate with truncated
    rollouts has |Q̂(s, a) − Q(s, a)| ≤ ε(s, a) at every pair with probability ≥ 1 − δ/``iterations``
    (modulo one constant κ with ``modulo_constants``), from the sample variance of its returns.

    The m = ``rounds`` returns from (s, a) are Gⱼ = ℛ(s, a) + Yⱼ, i.i.d., with the rest
    Yⱼ = Σ_{1≤t<H} γᵗ r_t in an interval of length W = ΔR(γ − γᴴ)/(1 − γ) (the first reward is
    deterministic). Maurer & Pontil (2009, Theorem 4), for i.i.d. Z ∈ [0, 1] and m ≥ 2, gives
    E Z − Z̄ ≤ √(2Vₘ ln(2/δ′)/m) + 7 ln(2/δ′)/(3(m − 1)) with probability ≥ 1 − δ′, Vₘ the sample
    variance (divisor m − 1). Applied to Z = (Y − inf Y)/W and to 1 − Z at δ′/2 each, with
    δ′ = δ/(iterations·|𝒮||𝒜|) (a union bound over pairs), and adding the truncation bias b of
    :func:`monte_carlo_error`::

        ε(s, a) = b + √(2V(s, a)·L/m) + 7W·L/(3(m − 1)),   L = ln(4|𝒮||𝒜|·iterations/δ),

    b = γᴴ max(|r_min|, |r_max|)/(1 − γ), or γᴴΔR/(2(1 − γ)) modulo constants. Proven for the
    truncated estimator only: with geometric lengths the return is unbounded, and a cut at a
    level ℓ chosen after seeing the variances would need a union over ℓ (not attempted). V is
    the variance of the returns G (equal to that of the rests Y). It is not capped by the
    Hoeffding ε (taking the smaller would need both events, each at δ/2).

    Parameters
    ----------
    variance : array_like, e.g. (n_states, n_actions)
        Sample variances (divisor m − 1) of the m returns from each pair; |𝒮||𝒜| = its size.
    rounds : int
        m ≥ 2, the returns per pair.
    delta, gamma, r_min, r_max, horizon, iterations, modulo_constants
        As in :func:`monte_carlo_error` (``horizon`` required).

    Returns
    -------
    ndarray, the shape of ``variance``
        ε(s, a) ≥ the bias b.
    """
    variance = np.array(variance, dtype=np.float64)
    if variance.size == 0 or not np.all(np.isfinite(variance)) or np.any(variance < 0):
        raise ValueError(f"variance must be a non-empty array of finite values >= 0, got shape {variance.shape}")
    m = integer("rounds", rounds, minimum=2)
    delta = real("delta", delta, 0.0, 1.0, open_minimum=True, open_maximum=True)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    delta_r = reward_range(r_min, r_max)
    horizon = integer("horizon", horizon, minimum=1)
    iterations = integer("iterations", iterations, minimum=1)
    from ..sampling.estimators import truncation_bias_bound

    log_term = union_bound_log(4 * variance.size, delta, iterations)  # ln(4|𝒮||𝒜|·iterations/δ)
    width = delta_r * gamma * one_minus_power(gamma, horizon - 1) / (1 - gamma) if horizon > 1 else 0.0
    scale = delta_r / 2 if modulo_constants else max(abs(float(r_min)), abs(float(r_max)))
    bias = truncation_bias_bound(gamma, horizon, scale)
    return bias + np.sqrt(2 * variance * log_term / m) + 7 * width * log_term / (3 * (m - 1))


def _scaled_where_overflowing(epsilon: Callable[[float, float], float], r_min: float, r_max: float) -> float:
    """``epsilon(r_min, r_max)``, an ε of :func:`monte_carlo_error`, which is homogeneous of degree
    1 in the rewards (ε(λr_min, λr_max) = λ·ε(r_min, r_max) for λ > 0). Where the rewards are
    beyond 2⁵⁰⁰ (ℓ·r_max of the geometric scan can overflow and drop the best level ℓ) or below
    2⁻⁵⁰⁰ (subnormal ones lose their digits), or float64 overflows on the way, it is computed
    for the rewards scaled by a power of two (exact) and scaled back: the correct ε, +inf only
    where ε itself exceeds the largest float64. Rewards in between are taken as they are."""
    with np.errstate(over="ignore", invalid="ignore"):
        exponent = math.frexp(max(abs(r_min), abs(r_max)))[1]
        if -500 <= exponent <= 500:  # rewards of ordinary size: directly, bit for bit as before issue 29
            value = epsilon(r_min, r_max)
            if math.isfinite(value):
                return value
        scaled = epsilon(math.ldexp(r_min, -exponent), math.ldexp(r_max, -exponent))
        return float(np.ldexp(scaled, exponent))


@dataclass(frozen=True)
class SampleComplexity:
    """Transitions sufficient for ``bounds.repaired`` with inexact Q to reach ``target`` with
    probability ≥ 1 − δ (:func:`sample_complexity`): ``iterations`` k, each with one Monte Carlo
    estimate of ``budget`` = m·|𝒮||𝒜|·H transitions (``rounds`` m, ``horizon`` H), so
    ``transitions`` = k·budget; ``q_error`` the ε of each estimate (modulo constants), and the
    bound's value ``bound`` ≤ target, of which ``optimisation`` is the exact-Q part."""

    transitions: int
    budget: int
    iterations: int
    q_error: float
    horizon: int
    rounds: int
    bound: float
    optimisation: float


@overload
def sample_complexity(target: float, delta: float, N: int, tau: int, gamma: float, D0: float, n_states: int,
                      n_actions: int, *, r_min: float, r_max: float, horizon: int | None = None, order: str = "cyclic",
                      max_blocks: int = 10**12, select: Literal[False] = False) -> SampleComplexity: ...
@overload
def sample_complexity(target: float, delta: float, N: int, tau: int, gamma: float, D0: float, n_states: int,
                      n_actions: int, *, r_min: float, r_max: float, horizon: int | None = None, order: str = "cyclic",
                      max_blocks: int = 10**12, select: Literal[True]) -> SelectedComplexity: ...
def sample_complexity(target: float, delta: float, N: int, tau: int, gamma: float, D0: float, n_states: int,
                      n_actions: int, *, r_min: float, r_max: float, horizon: int | None = None, order: str = "cyclic",
                      max_blocks: int = 10**12, select: bool = False) -> SampleComplexity | SelectedComplexity:
    """Total transitions sufficient for min_{1≤t≤k}[f(π*) − f(π_t)] ≤ ``target`` with
    probability ≥ 1 − ``delta``, for IPMD with α_t = 2/√(t+τ+1), a block order and every Q
    estimated by ``sampling.monte_carlo_q`` with truncated rollouts (``docs/theorem_3_6.md``, E8).

    The rule: for k = Bτ iterations each estimate gets δ/k (a union bound over iterations,
    :func:`monte_carlo_error` with ``modulo_constants=True``), and the bound
    ``repaired(k, q_error=ε)`` = A_k + b_k ε + c_k ε² must be ≤ target; that fixes the largest
    admissible ε_k = 2(target − A_k)/(b_k + √(b_k² + 4c_k(target − A_k))) (so the target is split
    between optimisation error A_k and estimation error optimally for each k), and for each
    horizon H the fewest rounds m with ε(m, H) ≤ ε_k. The total k·m·|𝒮||𝒜|·H is minimised over
    H (``horizon=None``: every H up to where the bias γᴴΔR/(2(1−γ)) leaves no room; or the given
    H) and over B on a logarithmic grid (2000 points up to ``max_blocks``) refined to the integer
    neighbours of the best grid point. The result is re-checked against :func:`repaired`
    and :func:`monte_carlo_error`. It is sufficient, not necessary: minimal only among the
    points searched, and only as tight as the bound. Geometric lengths are not offered because
    ``monte_carlo_q``'s rounds are not public (see :func:`monte_carlo_error`).

    ln(2|𝒮||𝒜|k/δ) is computed as a sum of logarithms where the quotient overflows float64, so
    a δ as small as the smallest subnormal is handled (before issue 29 δ = 1e-300 made every
    point look unreachable). n_states·n_actions is at most 2⁵³ (exact in float64), and
    ``horizon=None`` is refused (ValueError naming ``horizon``) where its table of every H would
    not fit in memory (γ very close to 1): pass a horizon there.

    ``select=True`` (issue 31) counts an algorithm that outputs one policy,
    :func:`ipmd.theory.selection.selected_ipmd`: this count at target/2 and δ/2 (the learning),
    plus Monte Carlo estimates of f for the k/τ block-end iterates, each to target/4, all with
    probability ≥ 1 − δ/2 (the selection); the chosen iterate's error is ≤ target with
    probability ≥ 1 − δ. Returns a :class:`~ipmd.theory.selection.SelectedComplexity`
    (``docs/sampling.md``, "One policy out", S1–S7). The default (False) is unchanged, bit for bit.
    """
    target = real("target", target, 0.0, open_minimum=True)
    delta = real("delta", delta, 0.0, 1.0, open_minimum=True, open_maximum=True)
    if not isinstance(select, (bool, np.bool_)):
        raise TypeError(f"select must be a bool, got {select!r}")
    if select:  # learn to target/2 at δ/2, then choose one of the k/τ block-end iterates (ipmd.theory.selection)
        from .selection import selected_complexity

        learning = sample_complexity(target / 2, delta / 2, N, tau, gamma, D0, n_states, n_actions, r_min=r_min,
                                     r_max=r_max, horizon=horizon, order=order, max_blocks=max_blocks)
        return selected_complexity(learning, target, delta, N, tau, gamma, D0, n_states, n_actions, r_min=r_min,
                                   r_max=r_max, order=order)
    delta_r = reward_range(r_min, r_max)
    check_arguments(N, tau, gamma, tau, 0.0, D0, 1)
    check_block_order(N, tau, order)
    n_states = integer("n_states", n_states, minimum=1)
    n_actions = integer("n_actions", n_actions, minimum=1)
    max_blocks = integer("max_blocks", max_blocks, minimum=1, maximum=2**52)
    pairs = n_states * n_actions
    if pairs > 2**53:
        raise ValueError(f"n_states·n_actions must be at most 2**53 (exact in float64), got n_states = "
                         f"{float_or_inf(n_states):.3e} and n_actions = {float_or_inf(n_actions):.3e}")
    c = delta_r / (2 * (1 - gamma))

    def admissible(blocks: np.ndarray) -> tuple[np.ndarray, Bound]:
        """ε_k for k = Bτ: the largest ε with repaired(k, q_error=ε) ≤ target (NaN if none)."""
        k_ = blocks * tau
        exact = evaluate_form("repaired", N, tau, gamma, k_, 0.0, D0, r_min=r_min, r_max=r_max, order=order)
        with np.errstate(over="ignore", invalid="ignore"):  # a huge reward range: inf, and no room (NaN) below
            denominator = 4 * np.sqrt(tau) * (1 - gamma) * (np.sqrt(blocks + 2) - np.sqrt(2))
            linear = N * (8 * np.sqrt(tau) * (np.sqrt(blocks + 1) - 1) + c * (2 * tau + 6) * (1 + np.log(blocks)))
            quadratic = N * 2 * np.log(blocks + 1)
            room = target - exact
            eps = 2 * room / (linear / denominator + np.sqrt((linear / denominator) ** 2
                                                             + 4 * quadratic / denominator * np.maximum(room, 0)))
        return np.where(room > 0, eps, np.nan), exact

    def rounds_needed(eps: np.ndarray, blocks: np.ndarray, H: int | np.integer[Any]) -> np.ndarray:
        """The fewest m with b_H + W_H √(ln(2|𝒮||𝒜|k/δ)/(2m)) ≤ ε (inf if the bias leaves no room)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a reward range near float64's top
            bias = gamma**H * delta_r / (2 * (1 - gamma))
            width = np.float64(delta_r * one_minus_power(gamma, int(H)) / (1 - gamma))  # numpy: inf, no OverflowError
            room = eps - bias
            m = np.ceil(log_union(blocks) * width**2 / (2 * room**2) * (1 + 1e-12))
        # at least one round: 0 only where width² underflows (a reward range of 1e-300)
        return np.where(room > 0, np.maximum(m, 1.0), np.inf)

    def log_union(blocks: np.ndarray) -> np.ndarray:
        """ln(2|𝒮||𝒜|k/δ) at k = Bτ: the logarithm of the quotient where that is finite (bit for bit
        as before issue 29), else the sum ln 2 + ln|𝒮||𝒜| + ln B + ln τ − ln δ, which cannot overflow."""
        with np.errstate(over="ignore"):
            quotient = 2 * pairs * blocks * tau / delta
        return np.where(np.isfinite(quotient), np.log(np.where(np.isfinite(quotient), quotient, 1.0)),
                        math.log(2 * pairs) + np.log(blocks) + math.log(tau) - math.log(delta))

    if horizon is None:
        top = int(np.ceil(np.log(1e-16) / np.log(gamma))) + 1  # beyond this H the bias is below rounding
        # best_over_horizons holds a (horizons, 4001) table of costs, and numpy a few temporaries of it
        check_memory(f"sample_complexity with horizon=None (every H up to {top} at gamma = {gamma}; pass a horizon)",
                     3.0 * 8 * max(top, 2) * 4001)
        horizons = np.arange(1, max(top, 2))
    else:
        horizons = np.array([integer("horizon", horizon, minimum=1, maximum=2**53)])

    def best_over_horizons(blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eps, _ = admissible(blocks)
        costs = np.full((horizons.size, blocks.size), np.inf)
        for j, H in enumerate(horizons):
            with np.errstate(over="ignore"):  # a cost beyond float64 is inf: never the best
                costs[j] = blocks * tau * rounds_needed(eps, blocks, H) * pairs * H
        costs[~np.isfinite(costs)] = np.inf
        which = np.argmin(costs, axis=0)
        return costs[which, np.arange(blocks.size)], horizons[which]

    grid = np.unique(np.round(np.geomspace(1, max_blocks, 2000)))
    cost, _ = best_over_horizons(grid)
    if not np.any(np.isfinite(cost)):
        raise ValueError(f"target {target} is not reached by the bound for any k ≤ {max_blocks * tau} "
                         f"(max_blocks) and horizon in {horizons[0]}..{horizons[-1]}")
    i = int(np.argmin(cost))
    low, high = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    fine = np.unique(np.round(np.geomspace(low, high, 4001)))
    cost, chosen_h = best_over_horizons(fine)
    j = int(np.argmin(cost))
    blocks, H = int(fine[j]), int(chosen_h[j])
    eps_k, _ = admissible(np.array([float(blocks)]))
    m = int(rounds_needed(eps_k, np.array([float(blocks)]), H)[0])
    k_ = blocks * tau
    budget = m * pairs * H
    eps = monte_carlo_error(budget, delta, gamma, n_states, n_actions, r_min, r_max, H, iterations=k_,
                            modulo_constants=True)
    value = evaluate_form("repaired", N, tau, gamma, k_, 0.0, D0, r_min=r_min, r_max=r_max, order=order, q_error=eps)
    if not value <= target:  # the re-check: rounding in the search must not give an invalid answer
        raise AssertionError(f"sample_complexity: the chosen point gives {value} > target {target}")
    return SampleComplexity(k_ * budget, budget, k_, eps, H, m, float(value),
                            float(evaluate_form("repaired", N, tau, gamma, k_, 0.0, D0, r_min=r_min, r_max=r_max,
                                                order=order)))
