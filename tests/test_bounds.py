"""Bound-regression tests for ipmd.bounds.

The pinned values were computed once with mpmath at 40 digits from the expressions in
``independent_forms`` below, which are written from the thesis' text (Eq. 3.2, the last display
of the proof, and the corrected chain) without using ipmd or sympy.
"""

import math

import numpy as np
import pytest
import sympy as sp
from conftest import random_mdp

import ipmd
from ipmd import bounds
from ipmd import gridworld as gw


def independent_forms(N, t, g, k, G, D):
    """Plain-math transcriptions, for reading (and recomputing) the pinned values."""
    printed = (math.sqrt(8) * G + N * D) / (2 * (1 - g) * math.sqrt(k)) + (
        4 * math.sqrt(2) * N + N * t * (8 * (t + 1) + math.log(k))
    ) / (2 * (1 - g) ** 3 * math.sqrt(k))
    a0 = 2 / math.sqrt(t + 1)
    d = 4 * (1 - g) * t * (math.sqrt(k + t + 2) - math.sqrt(t + 3))
    if d == 0:  # k = 1: the proof's forms are undefined
        return printed, math.inf, math.inf
    last = (g * t * a0 * G + N * t * D + 4 * N * g * math.sqrt(t) / (1 - g)
            + 4 * N * (1 + g) * t**2 * (1 + math.log(k + t)) / (1 - g) ** 2) / d
    fixed = (g * t * a0 * G + N * t * D + t * 4 * N * g * math.sqrt(t) / (1 - g)
             + 4 * N * (1 + g) * t**2 * (1 + math.log(k + t)) / (1 - g) ** 3) / d
    return printed, last, fixed


# (N, τ, γ, k, gap0, D0) → Eq. (3.2) as printed, the proof's last display, the corrected chain
PINNED = [
    (6, 6, 0.99, 600, 53.2, 1.3862943611198906, 46545336.203424363, 24501928.33126875, 2450082081.5544376),
    (6, 6, 0.99, 600, 0.0, 1.3862943611198906, 46545029.053081154, 24501882.373772579, 2450082035.5969414),
    (6, 6, 0.99, 2, 1.0, 1.0, 733586270.85928923, 1359617894.8766347, 135947639681.90973),
    (6, 6, 0.99, 1000000, 53.2, 1.386, 1273657.6922079825, 1064598.5967958822, 106457453.85665529),
    (1, 1, 0.5, 2, 0.0, 0.0, 63.215350282876136, 115.15050771357387, 221.82887947214816),
    (1, 1, 0.5, 1000, 1.0, 0.5, 3.7184231707339451, 3.2864184299467844, 6.4850870111258262),
    (1, 3, 0.9, 17, 2.5, 0.1, 13367.133293276601, 10189.319196553688, 101707.28414599197),
    (2, 2, 0.5, 23839, 3.996, 6.907755278982137, 3.9873227887247012, 3.5662030087005446, 7.0794323816428946),
    (2, 2, 0.3, 1000000, 0.7, 0.2, 0.2386908181262825, 0.22620902470860621, 0.32355306594448871),
    (2, 5, 0.1, 3, 10.0, 3.0, 209.90130986536939, 145.18500149580185, 161.97276285413146),
    (3, 3, 0.9, 100, 5.0, 2.0, 17330.925788930375, 12380.440246443522, 123634.16217662581),
    (3, 7, 0.95, 12345, 0.0, 4.0, 56119.844415632493, 31620.67023220226, 632350.97602797287),
    (4, 4, 0.8, 2, 1.5, 1.5, 29792.506920913993, 55284.690000670682, 276010.87998859847),
    (4, 10, 0.7, 999999, 8.0, 0.0, 75.875672509074182, 37.460673015387371, 124.92814503430837),
    (5, 5, 0.6, 50, 0.25, 0.75, 1465.9185177733895, 665.13829155135427, 1666.5168149163834),
    (6, 12, 0.99, 1000000000, 53.2, 1.386, 142524.36239437324, 98438.821035473368, 9843831.4423424752),
    (8, 8, 0.999, 1000000, 100.0, 2.0, 2768723904.2741752, 1901738874.1003409, 1901736041095.2312),
    (10, 10, 0.5, 10000, 20.0, 1.0, 391.76978861265092, 127.18905105770231, 254.81956788107547),
    (10, 100, 0.9, 100000, 3.0, 3.0, 1295853.7594333833, 77640.462627770085, 776428.83248083375),
    (20, 25, 0.25, 7, 0.0, 10.0, 47124.539788900334, 12391.06218824547, 16558.216470877283),
    (50, 60, 0.75, 10000000, 40.0, 5.0, 15307.041197920545, 1823.5189230644294, 7295.2057806983973),
    (100, 100, 0.99, 1000000000000, 1000.0, 2.302585092994046,
     4178438.1012263879, 569763.21232686517, 56976320.175167949),
]


@pytest.mark.parametrize("row", PINNED, ids=lambda r: f"N{r[0]}-tau{r[1]}-g{r[2]}-k{r[3]}")
def test_pinned_values(row):
    args, expected = row[:6], row[6:]
    got = (bounds.theorem_3_6(*args), bounds.proof_final(*args), bounds.corrected(*args))
    for value, pinned in zip(got, expected):
        assert value == pytest.approx(pinned, rel=1e-12)
    for value, independent in zip(got, independent_forms(*args)):
        assert value == pytest.approx(independent, rel=1e-11)


def test_thesis_setting_by_hand():
    """N = τ = 6, γ = 0.99, k = 600, gap0 = 0, D0 = 0: only the constant term of (3.2),
    (4√2·6 + 36(56 + ln 600)) / (2·0.01³·√600), worked by hand."""
    by_hand = (24 * 2**0.5 + 36 * (56 + math.log(600))) / (2e-6 * 600**0.5)
    assert bounds.theorem_3_6(6, 6, 0.99, 600, 0.0, 0.0) == pytest.approx(by_hand, rel=1e-12)


def test_vectorised_over_k_and_sympy_agrees():
    ks = np.array([2, 3, 10, 600, 10**6])
    for form, entry in bounds.FORMS.items():
        n_tasks, order = (4, "block") if form == "repaired" else (6, "cyclic")
        values = bounds.evaluate_form(form, n_tasks, 8, 0.9, ks, 2.0, 0.5, order=order)
        assert values.shape == ks.shape
        for kk, value in zip(ks, values):
            if form == "repaired" and kk < 8:  # no complete block: the trivial bound N·1/(1−γ)
                assert value == pytest.approx(n_tasks / 0.1, rel=1e-13)
                continue
            exact = entry.expression.subs({bounds.N: n_tasks, bounds.tau: 8, bounds.gamma: sp.Rational(9, 10),
                                           bounds.k: int(kk), bounds.gap0: 2, bounds.D0: sp.Rational(1, 2),
                                           bounds.r_range: 1})
            assert value == pytest.approx(float(sp.N(exact, 30)), rel=1e-13)


def test_proof_final_is_the_chain_from_3_7_and_corrected_differs_only_by_the_slips():
    assert sp.simplify(bounds.chain_from_3_7(2, 1) - bounds.PROOF_FINAL) == 0
    difference = sp.simplify(bounds.CORRECTED - bounds.PROOF_FINAL)
    Delta = sp.sqrt(bounds.k + bounds.tau + 2) - sp.sqrt(bounds.tau + 3)
    g, n, t, kk = bounds.gamma, bounds.N, bounds.tau, bounds.k
    slips = (n * (1 + g) * t * (1 + sp.log(kk + t)) * (1 / (1 - g) ** 4 - 1 / (1 - g) ** 3)
             + (t - 1) * n * g * sp.sqrt(t) / ((1 - g) ** 2 * t)) / Delta
    assert sp.simplify(difference - slips) == 0


def test_printed_form_is_not_implied_by_the_proof_at_small_and_large_k():
    """(3.2) should be ≥ the last display it simplifies. At the thesis' N, τ, γ it is smaller for
    small k (the simplification needs √(k+τ+2) − √(τ+3) ≥ √k/2) and again for large k: its ln k
    coefficient Nτ/(2(1−γ)³√k) is 2(1+γ) times smaller than the display's N(1+γ)τ/((1−γ)³√k)."""
    args = (6, 6, 0.99)
    assert bounds.theorem_3_6(*args, 2, 1, 1) < bounds.proof_final(*args, 2, 1, 1)
    assert bounds.theorem_3_6(*args, 600, 1, 1) > bounds.proof_final(*args, 600, 1, 1)
    large = 10**13
    printed = independent_forms(*args, large, 53.219, math.log(4))[0]
    display = independent_forms(*args, large, 53.219, math.log(4))[1]
    assert printed < display
    assert bounds.theorem_3_6(*args, large, 53.219, math.log(4)) == pytest.approx(printed, rel=1e-12)



@pytest.mark.parametrize(
    "args, error, message",
    [
        ((0, 6, 0.99, 10, 1, 1), ValueError, "N must be >= 1"),
        ((2.0, 6, 0.99, 10, 1, 1), TypeError, "N must be an integer"),
        ((6, 5, 0.99, 10, 1, 1), ValueError, r"tau must be >= N = 6 \(Assumption 1\)"),
        ((6, 6.5, 0.99, 10, 1, 1), TypeError, "tau must be an integer"),
        ((6, 6, 1.0, 10, 1, 1), ValueError, r"gamma must lie in the open interval \(0, 1\)"),
        ((6, 6, 0.0, 10, 1, 1), ValueError, "gamma must lie in the open interval"),
        ((6, 6, "0.9", 10, 1, 1), TypeError, "gamma must be a real number"),
        ((6, 6, 0.99, 0, 1, 1), ValueError, "k must be >= 1"),
        ((6, 6, 0.99, 2.5, 1, 1), ValueError, "k must hold whole iteration counts"),
        ((6, 6, 0.99, [], 1, 1), ValueError, "k must hold whole iteration counts"),
        ((6, 6, 0.99, 10, -1, 1), ValueError, "gap0 = f\\(π\\*\\) − f\\(π0\\) must be finite and >= 0"),
        ((6, 6, 0.99, 10, 1, -0.1), ValueError, "D0 = E_ρ\\*\\[D_π0\\^π\\*\\] must be finite and >= 0"),
        ((6, 6, 0.99, 10, np.nan, 1), ValueError, "gap0"),
    ],
)
def test_bad_arguments(args, error, message):
    with pytest.raises(error, match=message):
        bounds.theorem_3_6(*args)


def test_proof_forms_refuse_k_1():
    with pytest.raises(ValueError, match="k must be >= 2 \\(the proof's form divides"):
        bounds.proof_final(6, 6, 0.99, 1, 1, 1)
    with pytest.raises(ValueError, match="k must be >= 2"):
        bounds.corrected(6, 6, 0.99, [1, 2], 1, 1)
    with pytest.raises(ValueError, match="form must be one of"):
        bounds.evaluate_form("best", 6, 6, 0.99, 2, 1, 1)


def test_informative_from_matches_a_scan():
    trivial = 1 * 1.0 / (1 - 0.5)
    first = next(kk for kk in range(1, 10**6) if independent_forms(1, 1, 0.5, kk, 1.0, 0.5)[0] < trivial)
    found = bounds.informative_from(1, 1, 0.5, 1.0, 0.5)
    assert found.k == first and found.trivial == trivial
    never = bounds.informative_from(6, 6, 0.99, 53.2, 1.386, r_min=-1, horizon=10**9)
    assert never.k is None and "never" in str(never)


def test_informative_from_at_the_thesis_setting():
    """With the start-state version of the terms the printed bound at γ = 0.99 needs more than
    10¹² iterations to say anything at all."""
    found = bounds.informative_from(6, 6, 0.99, 53.2, math.log(4), r_max=1, r_min=-1)
    assert found.k > 10**12
    assert independent_forms(6, 6, 0.99, found.k, 53.2, math.log(4))[0] < 1200
    assert independent_forms(6, 6, 0.99, found.k - 1, 53.2, math.log(4))[0] >= 1200


# --- ρ* and the data-dependent terms -------------------------------------------------------

def test_rho_star_on_the_thesis_tasks_is_degenerate(thesis):
    star = bounds.rho_star(thesis)
    assert not star.informative and "absorbing" in star.reason
    assert star.distribution[gw.state_of(9, 9)] == pytest.approx(1.0)
    gap0, D0 = bounds.problem_terms(thesis)
    assert gap0 == pytest.approx(0.0, abs=1e-9)  # f under ρ* is 0 for every policy
    assert D0 == pytest.approx(math.log(4), rel=1e-12)  # KL(one-hot ‖ uniform) at the goal
    continuing = bounds.rho_star(gw.thesis_tasks(continuing=True))
    assert continuing.informative


def test_stationary_distribution_by_power_iteration():
    mdp = random_mdp(9, n_states=6)
    pi = ipmd.uniform_policy(mdp)
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    d = np.full(6, 1 / 6)
    for _ in range(5000):
        d = d @ P_pi
    np.testing.assert_allclose(bounds.stationary_distribution(mdp, pi), d, atol=1e-10)


def test_stationary_distribution_not_unique():
    P = np.zeros((3, 1, 3))
    P[0, 0, 0] = P[1, 0, 1] = 1.0  # two absorbing states
    P[2, 0, :2] = 0.5
    mdp = ipmd.MultiTaskMDP(P, np.zeros((1, 3, 1)), 0.9, [0, 0, 1])
    with pytest.raises(ValueError, match="not unique: the chain has 2 closed classes"):
        bounds.stationary_distribution(mdp, np.ones((3, 1)))


def test_problem_terms_independently():
    mdp = random_mdp(4, n_tasks=2, n_states=4, n_actions=3, gamma=0.8)
    pi0 = np.random.default_rng(0).dirichlet(np.ones(3), size=4)
    pi_star = ipmd.optimal_policy(mdp)
    P_star = np.einsum("sa,sat->st", pi_star, mdp.P)
    d = np.full(4, 0.25)
    for _ in range(10000):
        d = d @ P_star
    V_star = ipmd.evaluate(mdp, pi_star)[0].sum(axis=0)
    V_0 = ipmd.evaluate(mdp, pi0)[0].sum(axis=0)
    kl = [sum(pi_star[s, a] * math.log(pi_star[s, a] / pi0[s, a]) for a in range(3) if pi_star[s, a] > 0)
          for s in range(4)]
    gap0, D0 = bounds.problem_terms(mdp, pi0)
    assert gap0 == pytest.approx(d @ (V_star - V_0), rel=1e-9)
    assert D0 == pytest.approx(d @ np.array(kl), rel=1e-9)


def test_trivial_bound_errors():
    assert bounds.trivial_bound(6, 0.99, 1, -1) == pytest.approx(1200)
    with pytest.raises(ValueError, match="r_max must be >= r_min"):
        bounds.trivial_bound(6, 0.99, 0, 1)


def test_stationary_distribution_is_exactly_zero_on_transient_states():
    P = np.zeros((3, 2, 3))
    P[0, :, 1] = P[1, :, 0] = 1.0  # states 0 and 1 form the closed class
    P[2, 0, 0] = P[2, 1, 2] = 1.0  # state 2 is transient under π* (action 0 leaves it)
    R = np.zeros((1, 3, 2))
    R[0, 0, :] = 1.0
    mdp = ipmd.MultiTaskMDP(P, R, 0.9, [0, 0, 1.0])
    star = bounds.rho_star(mdp)
    assert star.distribution[2] == 0.0 and star.distribution[:2] == pytest.approx([0.5, 0.5])
    pi0 = np.array([[0.5, 0.5], [0.5, 0.5], [0.0, 1.0]])  # excludes π*'s action where ρ* is 0
    gap0, D0 = bounds.problem_terms(mdp, pi0)
    assert D0 == pytest.approx(math.log(2)) and np.isfinite(gap0)


@pytest.mark.parametrize("k", ["5", True, [2, "x"]])
def test_k_must_be_numeric(k):
    with pytest.raises(TypeError, match="k must be an integer"):
        bounds.theorem_3_6(6, 6, 0.99, k, 1, 1)


# --- extreme but accepted arguments (issue 29) ---------------------------------------------------

def independent_forms_mp(N, t, g, k, G, D):
    """``independent_forms`` in mpmath at 60 digits (unbounded exponents): the printed form, the
    proof's last display and the corrected chain (inf at k = 1, where the proof's are undefined)."""
    import mpmath

    with mpmath.workdps(60):
        N, t, g, k, G, D = (mpmath.mpf(x) for x in (N, t, g, k, G, D))
        printed = (mpmath.sqrt(8) * G + N * D) / (2 * (1 - g) * mpmath.sqrt(k)) + (
            4 * mpmath.sqrt(2) * N + N * t * (8 * (t + 1) + mpmath.log(k))) / (2 * (1 - g) ** 3 * mpmath.sqrt(k))
        a0 = 2 / mpmath.sqrt(t + 1)
        d = 4 * (1 - g) * t * (mpmath.sqrt(k + t + 2) - mpmath.sqrt(t + 3))
        if d == 0:
            return float(printed), math.inf, math.inf
        last = (g * t * a0 * G + N * t * D + 4 * N * g * mpmath.sqrt(t) / (1 - g)
                + 4 * N * (1 + g) * t**2 * (1 + mpmath.log(k + t)) / (1 - g) ** 2) / d
        fixed = (g * t * a0 * G + N * t * D + t * 4 * N * g * mpmath.sqrt(t) / (1 - g)
                 + 4 * N * (1 + g) * t**2 * (1 + mpmath.log(k + t)) / (1 - g) ** 3) / d
        return float(printed), float(last), float(fixed)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("G, D", [(1e308, 1e308), (1e308, 0.0), (0.0, 1.7e308), (1e300, 1e305)])
@pytest.mark.parametrize("k", [2, 10, 10**6, 1e300])
def test_the_thesis_forms_with_extreme_terms_are_their_high_precision_values(G, D, k):
    """gap0 and D0 near the largest float64: float64 overflows on the way (√8·gap0 alone is
    beyond it); each form is its value computed independently in mpmath, rounded, which is +inf
    only where the form itself exceeds float64."""
    expected = independent_forms_mp(2, 2, 0.5, k, G, D)
    got = (bounds.theorem_3_6(2, 2, 0.5, k, G, D), bounds.proof_final(2, 2, 0.5, k, G, D),
           bounds.corrected(2, 2, 0.5, k, G, D))
    for value, want in zip(got, expected):
        assert value == want or value == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("tau", [997, 10**6, 2**50, 2**53])
def test_the_proofs_forms_where_their_denominator_cancels(tau):
    """Δ = √(k+τ+2) − √(τ+3) at k = 2 is about 1/(2√τ): float64 lost every digit of it at
    τ = 2⁵⁰ (the proof's forms came out 0.5 to 2 times their value, or inf)."""
    expected = independent_forms_mp(2, tau, 0.5, 2, 1.0, 1.0)
    assert bounds.proof_final(2, tau, 0.5, 2, 1.0, 1.0) == pytest.approx(expected[1], rel=1e-12)
    assert bounds.corrected(2, tau, 0.5, [2, 3], 1.0, 1.0)[0] == pytest.approx(expected[2], rel=1e-12)


def test_the_extreme_cases_above_reach_beyond_float64_and_stay_below_it():
    assert math.inf in independent_forms_mp(2, 2, 0.5, 2, 1e308, 1e308)
    assert all(map(math.isfinite, independent_forms_mp(2, 2, 0.5, 1e300, 1e308, 1e308)))


def test_informative_from_takes_the_reward_range_by_keyword_only():
    """Before issue 29 ``informative_from(N, τ, γ, gap0, D0, r_max, r_min)`` took the range
    positionally in the reverse order of ``repaired(…, *, r_min, r_max)``."""
    with pytest.raises(TypeError, match="positional argument"):
        bounds.informative_from(1, 1, 0.5, 1.0, 0.5, 1, -1)
    with pytest.raises(TypeError, match="positional argument"):
        bounds.informative_from(1, 1, 0.5, 1.0, 0.5, 1, -1, 10**6, "theorem_3_6")
    found = bounds.informative_from(1, 1, 0.5, 1.0, 0.5, r_min=-1, r_max=1)
    trivial = 1 * (1 - (-1)) / (1 - 0.5)
    first = next(kk for kk in range(1, 10**6) if independent_forms(1, 1, 0.5, kk, 1.0, 0.5)[0] < trivial)
    assert found.trivial == trivial and found.k == first
    assert bounds.informative_from(1, 1, 0.5, 1.0, 0.5, r_max=1, r_min=-1) == found  # keywords in any order


def test_first_k_below_refuses_a_horizon_beyond_float64():
    with pytest.raises(ValueError, match="horizon must be at most the largest float64.*a 401-digit number"):
        bounds.first_k_below("theorem_3_6", 1e-3, 2, 2, 0.5, 1.0, 1.0, horizon=10**400)
    with pytest.raises(ValueError, match="horizon must be at most the largest float64"):
        bounds.informative_from(2, 2, 0.5, 1.0, 1.0, horizon=10**400)
    # the largest horizon it takes is searched (Python integers beyond 2**63)
    assert bounds.first_k_below("theorem_3_6", 1e-140, 1, 1, 0.5, 0.0, 0.0, horizon=10**300) is not None


def test_the_trivial_bound_refuses_to_overflow():
    with pytest.raises(ValueError, match=r"the trivial bound .* overflows for N=2, r_max=1e\+308, r_min=-1e\+308"):
        bounds.trivial_bound(2, 0.5, r_max=1e308, r_min=-1e308)


@pytest.mark.parametrize("call, message", [
    (lambda: bounds.theorem_3_6(2, 2, 0.5, 10, 10**400, 1.0), "gap0 is too large for float64, got a 401-digit"),
    (lambda: bounds.repaired(2, 2, 0.5, 10, 0.0, 10**400), "D0 is too large for float64"),
    (lambda: bounds.repaired(2, 2, 0.5, 10, 0.0, 1.0, r_max=10**400), "r_max is too large for float64"),
    (lambda: bounds.repaired(2, 2, 0.5, 10, 0.0, 1.0, q_error=10**400), "q_error is too large for float64"),
    (lambda: bounds.theorem_3_6(2, 2, 10**400, 10, 1.0, 1.0), "gamma is too large for float64"),
])
def test_integers_beyond_float64_are_refused_by_name(call, message):
    """A Python integer beyond float64 gave numpy's "ufunc 'isfinite' not supported", naming nothing."""
    with pytest.raises(ValueError, match=message):
        call()


def hoeffding_mp(budget, delta, gamma, pairs, r_min, r_max, horizon, iterations=1, modulo_constants=False):
    """E7 for truncated rollouts, transcribed from the docstring of ``bounds.monte_carlo_error``
    in mpmath at 60 digits: ε = b + W·√(ln(2|𝒮||𝒜|·iterations/δ)/(2m)), m = ⌊budget/(|𝒮||𝒜|H)⌋."""
    import mpmath

    with mpmath.workdps(60):
        g, lo, hi = mpmath.mpf(gamma), mpmath.mpf(r_min), mpmath.mpf(r_max)
        m = budget // (pairs * horizon)
        scale = (hi - lo) / 2 if modulo_constants else max(abs(lo), abs(hi))
        width = (hi - lo) * (1 - g**horizon) / (1 - g)
        bias = g**horizon * scale / (1 - g)
        return bias + width * mpmath.sqrt(mpmath.log(mpmath.mpf(2 * pairs * iterations) / mpmath.mpf(delta)) / (2 * m))


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("delta", [1e-300, 1e-310, 1e-320, 5e-324])
def test_monte_carlo_error_at_a_subnormal_delta(delta):
    """δ = 1e-320: 2|𝒮||𝒜|/δ overflows float64 before the logarithm (inf before issue 29)."""
    value = bounds.monte_carlo_error(10**6, delta, 0.5, 2, 2, 0.0, 1.0, horizon=20)
    assert math.isfinite(value)
    assert value == pytest.approx(float(hoeffding_mp(10**6, delta, 0.5, 4, 0.0, 1.0, 20)), rel=1e-12)
    spread = bounds.monte_carlo_error(10**6, delta, 0.5, 2, 2, 0.0, 1.0, horizon=20, iterations=10**9)
    assert spread == pytest.approx(float(hoeffding_mp(10**6, delta, 0.5, 4, 0.0, 1.0, 20, 10**9)), rel=1e-12)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("kwargs", [
    dict(budget=10**400),  # m beyond float64: the √ term is 0
    dict(iterations=10**400),  # δ/iterations below every float64
    dict(horizon=10**5, budget=10**12),
    dict(r_min=-1e308, r_max=1e308),  # ΔR beyond float64, ε is not
    dict(r_min=1e307, r_max=1.5e308, modulo_constants=True),
    dict(budget=10**700, r_min=-1e300, r_max=1e300),  # m beyond float64, and W·√(L/2m) = 10²⁰⁰·… is not 0
    dict(gamma=1 - 1e-12, budget=10**12),  # 1 − γ³ = 3·10⁻¹² lost 5 digits to cancellation
    dict(r_min=-3e-320, r_max=1e-310),  # subnormal rewards: scaled, so that ε keeps its digits
])
def test_monte_carlo_error_with_extreme_arguments_is_its_high_precision_value(kwargs):
    arguments = dict(budget=10**6, delta=0.05, gamma=0.9, r_min=0.0, r_max=1.0, horizon=3, iterations=1,
                     modulo_constants=False) | kwargs
    value = bounds.monte_carlo_error(arguments["budget"], arguments["delta"], arguments["gamma"], 2, 3,
                                     arguments["r_min"], arguments["r_max"], arguments["horizon"],
                                     iterations=arguments["iterations"], modulo_constants=arguments["modulo_constants"])
    expected = float(hoeffding_mp(pairs=6, **arguments))
    assert value == pytest.approx(expected, rel=1e-12)


@pytest.mark.filterwarnings("error")
def test_monte_carlo_error_for_geometric_lengths_with_extreme_arguments():
    """Geometric lengths: rewards near float64's largest are scaled and ε scaled back (ε is
    homogeneous in the rewards); γ = 1 − 10⁻¹² scans a grid of levels instead of 10¹³ of them; a
    budget beyond monte_carlo_q's int64 is refused by name."""
    ordinary = bounds.monte_carlo_error(10**6, 0.05, 0.9, 2, 3, -1.0, 1.0)
    huge = bounds.monte_carlo_error(10**6, 0.05, 0.9, 2, 3, -2.0**1020, 2.0**1020)
    assert huge == 2.0**1020 * ordinary  # a power of two: exact
    tiny = bounds.monte_carlo_error(10**6, 0.05, 0.9, 2, 3, -1e-310, 1e-310)  # subnormal: 2⁻¹⁰⁴⁰ or so
    assert tiny == pytest.approx(1e-310 * ordinary, rel=1e-12)
    near_one = bounds.monte_carlo_error(10**18, 0.1, 1 - 1e-12, 1, 1, 0.0, 1.0)
    rounds = ipmd.sampling.monte_carlo_rounds(10**18, 1 - 1e-12, 1)
    # at most the ε of the grid's first level ℓ₀ = the smallest with nγ^ℓ < δ − 10⁻⁹ (E7, by hand)
    g, room = 1 - 1e-12, 0.1 - bounds.MONTE_CARLO_DROP_PROBABILITY
    level = math.floor(math.log(rounds / room) / -math.log(g)) + 1
    at_level = g**level * 1.0 / (1 - g) + level * math.sqrt(math.log(2 / (room - rounds * g**level)) / (2 * rounds))
    assert math.isfinite(near_one) and near_one <= at_level * (1 + 1e-12)
    with pytest.raises(ValueError, match=r"budget must be at most 2\*\*63 - 1"):
        bounds.monte_carlo_error(2**63, 0.1, 0.5, 1, 1, 0.0, 1.0)


def test_sample_complexity_at_a_tiny_delta():
    """δ = 1e-300: 2·pairs·k/δ overflowed before the logarithm, and a reachable target was said
    "not reached" (issue 29). The point returned is checked by hand: its ε is E7's at 60 digits,
    the bound by R7 + E6 transcribed independently (tests/test_repaired.py) is ≤ the target, and
    one round fewer would not reach it."""
    from test_repaired import by_hand_mp

    target, delta, N, gamma, D0, S, A = 2.0, 1e-300, 2, 0.9, math.log(4), 100, 4
    result = bounds.sample_complexity(target, delta, N, N, gamma, D0, S, A, r_min=0.0, r_max=1.0)
    k, H, m = result.iterations, result.horizon, result.rounds
    assert result.budget == m * S * A * H and result.transitions == k * result.budget
    eps = hoeffding_mp(result.budget, delta, gamma, S * A, 0.0, 1.0, H, iterations=k, modulo_constants=True)
    assert result.q_error == pytest.approx(float(eps), rel=1e-12)
    assert by_hand_mp(N, N, gamma, k, D0, eps=eps) <= target
    fewer = hoeffding_mp((m - 1) * S * A * H, delta, gamma, S * A, 0.0, 1.0, H, iterations=k, modulo_constants=True)
    assert by_hand_mp(N, N, gamma, k, D0, eps=fewer) > target
    # a subnormal δ is handled the same way
    assert bounds.sample_complexity(1.0, 1e-320, 1, 1, 0.5, 1.0, 2, 2, r_min=0.0, r_max=1.0).bound <= 1.0


@pytest.mark.parametrize("call, message", [
    (lambda: bounds.sample_complexity(1.0, 0.1, 1, 1, 0.5, 1.0, 2**40, 2**20, r_min=0.0, r_max=1.0),
     r"n_states·n_actions must be at most 2\*\*53"),
    (lambda: bounds.sample_complexity(1.0, 0.1, 1, 1, 0.5, 1.0, 10**200, 10**200, r_min=0.0, r_max=1.0),
     r"n_states·n_actions must be at most 2\*\*53"),
    (lambda: bounds.sample_complexity(1e3, 0.1, 1, 1, 1 - 1e-9, 1.0, 1, 1, r_min=0.0, r_max=1.0),
     r"sample_complexity with horizon=None \(every H up to \d+ .*pass a horizon\) would need"),
    (lambda: bounds.sample_complexity(1.0, 0.1, 1, 1, 0.5, 1.0, 2, 2, r_min=0.0, r_max=1.0, horizon=2**60),
     "horizon must be <= 9007199254740992"),
])
def test_sample_complexity_refuses_what_float64_or_memory_cannot_hold(call, message):
    """n_states = 10²⁰⁰ gave "int too large to convert to float"; γ = 1 − 10⁻⁹ with horizon=None
    tried to allocate 274 GiB."""
    with pytest.raises(ValueError, match=message):
        call()


def test_monte_carlo_error_accepts_the_rounds_of_monte_carlo_rounds_at_a_subnormal_gamma():
    """γ = 5e-324: every rollout is one transition and monte_carlo_rounds gives ⌊budget/|𝒮||𝒜|⌋
    rounds, which monte_carlo_error refused ("expected length exceeds the budget") by a rounding
    of m·|𝒮||𝒜|/(1 − γ) to float64 (2⁵⁴ − 1 rounds up)."""
    budget = 2**54 - 1
    assert ipmd.sampling.monte_carlo_rounds(budget, 5e-324, 1) == budget
    value = bounds.monte_carlo_error(budget, 0.5, 5e-324, 1, 1, 0.0, 1.0)
    # E7 at the level ℓ = 1 (returns in [0, 1], bias γ/(1 − γ) = 5e-324, δ' = δ − 10⁻⁹ − nγ)
    assert value == pytest.approx(math.sqrt(math.log(2 / (0.5 - 1e-9)) / (2 * budget)), rel=1e-12)


@pytest.mark.filterwarnings("error")
def test_sample_complexity_with_a_huge_reward_range():
    """ΔR = 1e300: (ΔR(1 − γᴴ)/(1 − γ))² overflowed as a Python float (OverflowError). The target
    1.0 is out of reach of the bound (its ΔR² term is about 10⁶⁰⁰/√B, and even the exact-Q bound
    at the largest k searched is far above it, by R7 transcribed independently): said so."""
    from test_repaired import by_hand_mp

    assert by_hand_mp(1, 1, 0.5, 10**6, 0.0, r_max=1e300) > 10**500
    with pytest.raises(ValueError, match="target 1.0 is not reached by the bound"):
        bounds.sample_complexity(1.0, 5e-324, 1, 1, 0.5, 0.0, 2, 2, r_min=0.0, r_max=1e300, max_blocks=10**6)


def geometric_mp(delta, gamma, pairs, rounds, r_min, r_max, iterations=1, modulo_constants=False, levels=range(1, 400)):
    """E7 for geometric lengths, from the docstring of ``bounds.monte_carlo_error``, in mpmath at
    60 digits: min over the levels ℓ with δ' = δ/iterations − 10⁻⁹ − nγ^ℓ > 0 of
    b_ℓ + W_ℓ·√(ln(2|𝒮||𝒜|/δ')/(2m)), n = m|𝒮||𝒜|."""
    import mpmath

    with mpmath.workdps(60):
        g, lo, hi, m = mpmath.mpf(gamma), mpmath.mpf(r_min), mpmath.mpf(r_max), rounds
        scale = (hi - lo) / 2 if modulo_constants else max(abs(lo), abs(hi))
        best = mpmath.inf
        for level in levels:
            left = mpmath.mpf(delta) / iterations - mpmath.mpf(1e-9) - m * pairs * g**level
            if left <= 0:
                continue
            width = max(hi, level * hi) - min(lo, level * lo)
            value = g**level * scale / (1 - g) + width * mpmath.sqrt(mpmath.log(2 * pairs / left) / (2 * m))
            best = min(best, value)
        return best


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("r_min, r_max", [(0.0, 1.0), (-1.0, 1.0), (1.0, 1e307), (-1e300, 1e300), (0.0, 1e-310)])
def test_monte_carlo_error_for_geometric_lengths_is_its_high_precision_value(r_min, r_max):
    """At r_max = 1e307, ℓ·r_max overflowed for the larger levels of the scan, which dropped out
    of the minimum: ε came out 5·10⁻⁴ too large (found by the randomized search). Rewards
    beyond 2⁵⁰⁰ are now scaled by a power of two first, like those below 2⁻⁵⁰⁰."""
    budget, delta, gamma, iterations = 347, 0.5, 0.59375, 29
    rounds = ipmd.sampling.monte_carlo_rounds(budget, gamma, 1)
    value = bounds.monte_carlo_error(budget, delta, gamma, 1, 1, r_min, r_max, iterations=iterations)
    assert value == pytest.approx(float(geometric_mp(delta, gamma, 1, rounds, r_min, r_max, iterations)), rel=1e-12)


def test_sample_complexity_with_a_tiny_reward_range_takes_one_round_at_least():
    """ΔR = 1e-300: the width² of E7 underflowed, the search took m = 0 rounds and the re-check
    refused with "budget must be >= 1". Every estimate takes one round at least, and the point
    returned reaches the target by R7 + E6 transcribed independently."""
    from test_repaired import by_hand_mp

    result = bounds.sample_complexity(1.0, 5e-324, 1, 1, 0.5, 0.0, 2, 2, r_min=0.0, r_max=1e-300)
    assert result.rounds >= 1 and result.budget == result.rounds * 4 * result.horizon
    assert by_hand_mp(1, 1, 0.5, result.iterations, 0.0, r_max=1e-300, eps=result.q_error) <= 1.0
