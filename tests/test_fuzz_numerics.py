"""Property tests over the accepted ranges of the bounds and the estimators' integer arguments
(issue 29): extreme floats (subnormal δ, rewards and terms near the largest float64, γ within
2⁻⁵³ of 1) and integers beyond int64 and float64. Every value is held to an independent
transcription in mpmath at 60 digits (``by_hand_mp`` and ``summed_form_mp`` of test_repaired.py,
``independent_forms_mp`` and ``hoeffding_mp`` of test_bounds.py, ``chernoff_mp`` of
test_sampling.py), or an argument is refused with an error naming it.

Derandomized (conftest's profile) and kept small: a few seconds in all.
"""

import math
import warnings

import mpmath
import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st
from test_bounds import hoeffding_mp, independent_forms_mp
from test_repaired import by_hand_mp, summed_form_mp
from test_sampling import chernoff_mp

import ipmd
from ipmd import bounds, sampling

LARGEST = np.finfo(np.float64).max

gammas = st.one_of(st.sampled_from([5e-324, 1e-300, 1e-17, 0.5, 0.99, 1 - 1e-12, 1 - 2**-53]),
                   st.floats(0.0, 1.0, exclude_min=True, exclude_max=True))
terms = st.one_of(st.sampled_from([0.0, 5e-324, 1.0, 1e154, 1e200, 1e300, LARGEST]), st.floats(0.0, LARGEST))
epsilons = st.one_of(st.sampled_from([0.0, 1e-300, 0.01, 1e154, 1e200, 1e300]), st.floats(0.0, 1e300))
iterations_k = st.one_of(st.integers(1, 10**6), st.integers(1, 10**300), st.sampled_from([1, 2, 3, 10**15, 2**63]))
huge_integers = st.one_of(st.integers(1, 10**6), st.integers(1, 10**400), st.sampled_from([2**53, 2**63 - 1, 2**63]))


@st.composite
def reward_ranges(draw):
    """(r_min, r_max), r_max > r_min, both finite, anywhere in float64 (their difference may overflow)."""
    low = draw(st.one_of(st.sampled_from([0.0, -1.0, -1e300, -LARGEST, 1e307]), st.floats(-LARGEST, LARGEST)))
    high = draw(st.one_of(st.sampled_from([1.0, 1e300, LARGEST]), st.floats(-LARGEST, LARGEST)))
    low, high = min(low, high), max(low, high)
    assume(high > low)
    return low, high


def close(value, expected, rel=1e-9):
    """Equal where either is ±inf or 0, else within ``rel``."""
    if math.isinf(expected) or expected == 0.0:
        return value == expected
    return value == pytest.approx(expected, rel=rel)


@settings(max_examples=60)
@given(tasks=st.sampled_from([1, 2, 3, 2**40]), per_task=st.integers(1, 3), gamma=gammas, k=iterations_k,
       D0=terms, rewards=reward_ranges(), eps=epsilons)
def test_repaired_is_its_value_in_high_precision(tasks, per_task, gamma, k, D0, rewards, eps):
    """Not an OverflowError, NaN or warning anywhere in the accepted range: the bound computed
    independently, rounded to float64 (+inf where it exceeds float64)."""
    tau = tasks * per_task
    order = "cyclic" if per_task == 1 else "block"
    r_min, r_max = rewards
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        value = bounds.repaired(tasks, tau, gamma, k, 0.0, D0, r_min=r_min, r_max=r_max, order=order, q_error=eps)
    expected = float(by_hand_mp(tasks, tau, gamma, k, D0, r_min=r_min, r_max=r_max, eps=eps))
    event("inf" if math.isinf(expected) else "finite")
    assert isinstance(value, float) and close(value, expected), (value, expected)


@settings(max_examples=60)
@given(tasks=st.sampled_from([1, 2, 6]), extra=st.one_of(st.integers(0, 20), st.sampled_from([995, 10**6, 2**52])),
       gamma=gammas, k=st.one_of(st.integers(2, 10**6), st.integers(2, 10**300)), gap0=terms, D0=terms)
def test_the_thesis_forms_are_their_values_in_high_precision(tasks, extra, gamma, k, gap0, D0):
    """The printed form, the proof's last display and the corrected chain, against their
    transcriptions from the thesis in mpmath; τ up to 2⁵², where Δ = √(k+τ+2) − √(τ+3)
    cancels in float64 (it lost every digit at τ = 2⁵⁰, k = 2)."""
    tau = tasks + extra
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = (bounds.theorem_3_6(tasks, tau, gamma, k, gap0, D0), bounds.proof_final(tasks, tau, gamma, k, gap0, D0),
               bounds.corrected(tasks, tau, gamma, k, gap0, D0))
    for value, expected in zip(got, independent_forms_mp(tasks, tau, gamma, k, gap0, D0)):
        assert close(value, expected), (value, expected)


@settings(max_examples=80)
@given(budget=huge_integers, delta=st.one_of(st.sampled_from([5e-324, 1e-320, 1e-300, 0.05]),
                                             st.floats(0.0, 1.0, exclude_min=True, exclude_max=True)),
       gamma=gammas, n_states=st.one_of(st.integers(1, 50), st.sampled_from([10**200])), n_actions=st.integers(1, 5),
       rewards=reward_ranges(), horizon=st.one_of(st.integers(1, 50), st.sampled_from([10**6, 10**400])),
       iterations=st.one_of(st.integers(1, 10**4), st.sampled_from([10**400])), modulo=st.booleans())
def test_monte_carlo_error_for_truncated_rollouts_is_its_value_in_high_precision(
        budget, delta, gamma, n_states, n_actions, rewards, horizon, iterations, modulo):
    r_min, r_max = rewards
    pairs = n_states * n_actions
    call = lambda: bounds.monte_carlo_error(budget, delta, gamma, n_states, n_actions, r_min, r_max, horizon,  # noqa: E731
                                            iterations=iterations, modulo_constants=modulo)
    if budget < pairs * horizon:  # not one rollout of H steps from every pair
        with pytest.raises(ValueError, match="is smaller than one rollout of horizon"):
            call()
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        value = call()
    expected = float(hoeffding_mp(budget, delta, gamma, pairs, r_min, r_max, horizon, iterations, modulo))
    event("inf" if math.isinf(expected) else "finite")
    assert close(value, expected), (value, expected)


@settings(max_examples=40)
@given(budget=huge_integers, gamma=gammas, n_pairs=st.one_of(st.integers(1, 100), st.sampled_from([10**30, 10**400])),
       horizon=st.one_of(st.none(), st.integers(1, 100), st.sampled_from([10**40])))
def test_monte_carlo_rounds_over_the_accepted_range(budget, gamma, n_pairs, horizon):
    """Truncated: ⌊budget/(n_pairs·H)⌋. Geometric: a number of rounds whose expected length fits
    the budget and whose lengths exceed it with probability ≤ 10⁻⁹ (an independent Chernoff
    bound), refused only where one round does not meet both. A budget beyond int64 is refused by
    name."""
    call = lambda: sampling.monte_carlo_rounds(budget, gamma, n_pairs, horizon)  # noqa: E731
    if budget > 2**63 - 1:
        with pytest.raises(ValueError, match=r"budget must be at most 2\*\*63 - 1"):
            call()
        return
    if horizon is not None:
        if budget // (n_pairs * horizon) < 1:
            with pytest.raises(ValueError, match="smaller than one rollout of horizon"):
                call()
        else:
            assert call() == budget // (n_pairs * horizon)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            rounds = call()
        except ValueError as error:
            event("geometric: refused")
            assert "is too small for one rollout per (s, a)" in str(error)
            too_long = n_pairs > budget * (1 - gamma) * (1 - 1e-12)  # one round's expected length (to rounding)
            assert too_long or chernoff_mp(n_pairs, 1 - gamma, budget) > 1e-9 * (1 - 1e-6)  # or its tail
            return
    event("geometric: rounds")
    assert rounds >= 1 and rounds * n_pairs <= budget * (1 - gamma) * (1 + 1e-12)
    assert chernoff_mp(rounds * n_pairs, 1 - gamma, budget) <= 1e-9 * (1 + 1e-6)


@settings(max_examples=40)
@given(gamma=gammas, horizon=st.one_of(st.integers(0, 10**4), st.integers(0, 10**400)), r_max=terms)
def test_truncation_bias_bound_is_its_value_in_high_precision(gamma, horizon, r_max):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        value = sampling.truncation_bias_bound(gamma, horizon, r_max)
    with mpmath.workdps(60):
        g = mpmath.mpf(gamma)
        expected = float(g ** horizon * mpmath.mpf(r_max) / (1 - g))
    assert value == pytest.approx(expected, rel=1e-12, abs=1e-320) or value == expected


@settings(max_examples=30)
@given(budget=st.one_of(st.integers(2**63, 10**40), st.sampled_from([2**63, 10**30, 10**400])),
       chains=st.integers(1, 4), horizon=st.one_of(st.none(), st.integers(1, 10**25)))
def test_budgets_beyond_int64_are_refused_before_any_work(budget, chains, horizon):
    mdp = ipmd.MultiTaskMDP(np.ones((1, 1, 1)), [[[1.0]]], gamma=0.5, rho=[1.0])
    with pytest.raises(ValueError, match=r"budget must be at most 2\*\*63 - 1"):
        sampling.td_q(mdp, [[1.0]], 0, budget, chains=chains)
    with pytest.raises(ValueError, match=r"budget must be at most 2\*\*63 - 1"):
        sampling.monte_carlo_q(mdp, [[1.0]], 0, budget, horizon=horizon)


@settings(max_examples=12)
@given(horizon=st.one_of(st.integers(1, 10**6), st.integers(1, 10**320)), threshold=st.floats(1e-6, 1e3))
def test_first_k_below_over_any_horizon(horizon, threshold):
    """The smallest k ≤ horizon at which the printed form is below ``threshold``, checked with
    its mpmath transcription at k and k − 1, or a horizon beyond float64 refused by name."""
    call = lambda: bounds.first_k_below("theorem_3_6", threshold, 1, 1, 0.5, 1.0, 0.5, horizon=horizon)  # noqa: E731
    if horizon > float(LARGEST):
        with pytest.raises(ValueError, match="horizon must be at most the largest float64"):
            call()
        event("refused")
        return
    k = call()
    event("none" if k is None else "found")
    if k is None:
        assert independent_forms_mp(1, 1, 0.5, horizon, 1.0, 0.5)[0] > threshold
        return
    assert k <= horizon and independent_forms_mp(1, 1, 0.5, k, 1.0, 0.5)[0] <= threshold * (1 + 1e-12)
    if k > 8:  # the form decreases from k = 8 on
        assert independent_forms_mp(1, 1, 0.5, k - 1, 1.0, 0.5)[0] > threshold * (1 - 1e-12)


@settings(max_examples=8)
@given(target=st.floats(0.5, 20.0), delta=st.sampled_from([5e-324, 1e-320, 1e-300, 1e-30, 0.1]),
       tasks=st.integers(1, 2), gamma=st.floats(0.1, 0.9), horizon=st.integers(1, 12))
def test_sample_complexity_points_are_valid_at_any_delta(target, delta, tasks, gamma, horizon):
    """Every point returned reaches the target by the bound transcribed independently, with the
    ε of E7 recomputed in mpmath; or the target is said to be out of reach."""
    D0, S, A = math.log(4), 3, 2
    try:
        result = bounds.sample_complexity(target, delta, tasks, tasks, gamma, D0, S, A, r_min=0.0, r_max=1.0,
                                          horizon=horizon, max_blocks=10**8)
    except ValueError as error:
        assert "is not reached by the bound" in str(error)
        event("not reached")
        return
    event("reached")
    eps = hoeffding_mp(result.budget, delta, gamma, S * A, 0.0, 1.0, horizon, result.iterations, True)
    assert result.q_error == pytest.approx(float(eps), rel=1e-9)
    assert by_hand_mp(tasks, tasks, gamma, result.iterations, D0, eps=eps) <= target * (1 + 1e-12)


@settings(max_examples=40)
@given(tasks=st.sampled_from([1, 2, 3]), per_task=st.integers(1, 3), gamma=gammas,
       scale=st.one_of(st.sampled_from([1.0, 1e-150, 1e150, 1e300]), st.floats(1e-150, 1e300)),
       blocks=st.integers(1, 5), D0=terms, rewards=reward_ranges(), eps=epsilons)
def test_repaired_from_steps_is_its_value_in_high_precision_or_inf(tasks, per_task, gamma, scale, blocks, D0, rewards,
                                                                   eps):
    """R6 from the steps α_t = scale·2/√(t+τ+1): its value in mpmath, or +inf where float64
    overflows on the way (documented: valid, if vacuous), never less, never NaN."""
    tau = tasks * per_task
    steps = scale * 2 / np.sqrt(np.arange(tau * blocks) + tau + 1)
    assume(np.all(np.isfinite(steps)) and steps.min() >= 1e-150 and np.all(np.diff(steps) <= 0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        values = bounds.repaired_from_steps(tasks, tau, gamma, steps, D0, r_min=rewards[0], r_max=rewards[1],
                                            q_error=eps)
    for value, expected in zip(values, summed_form_mp(tasks, tau, gamma, steps, D0, *rewards, eps=eps)):
        assert value == math.inf or close(value, expected), (value, expected)


@settings(max_examples=40)
@given(budget=st.one_of(st.integers(1, 10**7), st.integers(1, 2**63 - 1)), delta=st.floats(2e-9, 1.0, exclude_max=True),
       gamma=gammas, n_states=st.integers(1, 20), rewards=reward_ranges(), iterations=st.integers(1, 100),
       modulo=st.booleans())
def test_monte_carlo_error_for_geometric_lengths_over_the_accepted_range(budget, delta, gamma, n_states, rewards,
                                                                        iterations, modulo):
    """monte_carlo_rounds' rounds are always accepted as monte_carlo_q's (γ = 5e-324 refused them
    by a rounding of m·|𝒮||𝒜|/(1 − γ)), ε is not NaN, and it is homogeneous in the rewards (ε of
    rewards scaled by 2⁻⁶⁰⁰ is ε scaled by 2⁻⁶⁰⁰, as float64 rounds it: subnormal rewards kept
    their digits); or a clear refusal."""
    call = lambda low, high: bounds.monte_carlo_error(budget, delta, gamma, n_states, 1, low, high,  # noqa: E731
                                                      iterations=iterations, modulo_constants=modulo)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            value = call(*rewards)
        except ValueError as error:
            assert "too small for one rollout" in str(error) or "must exceed monte_carlo_q's" in str(error), error
            return
        assert value >= 0 and not math.isnan(value)
        low, high = (math.ldexp(r, -600) for r in rewards)
        assume(low < high)
        scaled = call(low, high)
        if math.isinf(value):  # ε beyond float64: so is 2⁶⁰⁰ times the ε of the scaled rewards
            assert scaled * 2.0**300 * 2.0**300 == math.inf
        else:
            assert scaled == pytest.approx(math.ldexp(value, -600), rel=1e-12, abs=5e-324)
