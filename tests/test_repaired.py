"""The repaired bound (docs/theorem_3_6.md): its sympy chain, its validity along runs, each step's
check failing on a corrupted run, the Assumption-1 counterexample, and the violation search."""

import math

import numpy as np
import pytest
import sympy as sp
from conftest import random_mdp

import ipmd
from ipmd import bounds, steps, theory
from ipmd.theory import Trajectory


def by_hand(N, t, g, k, D0, dR=1.0):
    """docs/theorem_3_6.md, R7's last display, transcribed without sympy or ipmd."""
    if k < t:
        return N * dR / (1 - g)
    B = k // t
    numerator = D0 + dR * (t - 1) * 2 / math.sqrt(t + 1) + dR**2 * (t + 2) * (1 + math.log(B)) / (2 * (1 - g) ** 2)
    return N * numerator / (4 * math.sqrt(t) * (1 - g) * (math.sqrt(B + 2) - math.sqrt(2)))


@pytest.mark.parametrize("args", [(6, 6, 0.99, 600, math.log(4), 2.0), (1, 1, 0.5, 7, 0.3, 1.0),
                                  (3, 3, 0.9, 2, 1.0, 1.0), (2, 4, 0.7, 10**9, 5.0, 3.0), (4, 4, 0.1, 4, 0.0, 1.0)])
def test_repaired_matches_the_document(args):
    N, t, g, kk, D0, dR = args
    order = "cyclic" if t == N else "block"
    assert bounds.repaired(N, t, g, kk, 0.0, D0, r_min=-dR / 2, r_max=dR / 2, order=order) == pytest.approx(
        by_hand(N, t, g, kk, D0, dR), rel=1e-12)


def test_chain_repaired_step_by_step():
    chain = bounds.chain_repaired()
    S_min, S_var, S_sq, B = bounds.S_min, bounds.S_var, bounds.S_sq, bounds.B_
    t, n, g = bounds.tau, bounds.N, bounds.gamma
    # R6: the sum form decreases in S_min and increases in S_var and S_sq, so the R7 bounds may be substituted
    form = chain["sum_form"]
    positive = {S_min: 1, S_var: 1, S_sq: 1, bounds.D0: 1, bounds.r_range: 1, t: 2, n: 1, g: sp.Rational(1, 2)}
    assert sp.diff(form, S_min).subs(positive) < 0
    assert sp.diff(form, S_var).subs(positive) > 0 and sp.diff(form, S_sq).subs(positive) > 0
    h = sp.Symbol("h", positive=True)  # 1 − γ > 0
    for symbol, sign in ((S_var, 1), (S_sq, 1), (S_min, -1)):  # the sign holds at every admissible point
        assert (sign * sp.diff(form, symbol)).subs(g, 1 - h).is_positive, symbol
    # R7: the closed-form sums as written in the document
    assert sp.simplify(chain["S_min_lower"] - 4 / sp.sqrt(t) * (sp.sqrt(B + 2) - sp.sqrt(2))) == 0
    assert sp.simplify(chain["S_var_upper"] - (t - 1) * 2 / sp.sqrt(t + 1)) == 0
    assert sp.simplify(chain["S_sq_upper"] - (2 * t + 4) * (1 + sp.log(B))) == 0
    # and the final expression is the substitution, with B = ⌊k/τ⌋
    assert sp.simplify(chain["repaired"] - bounds.REPAIRED) == 0
    assert bounds.REPAIRED.has(sp.floor(bounds.k / t)) and not bounds.REPAIRED.has(bounds.gap0)


def test_repaired_tends_to_zero_and_decreases():
    ks = np.array([10**3, 10**6, 10**9, 10**12, 10**15, 10**18]) * 6
    values = bounds.repaired(6, 6, 0.99, ks, 0.0, math.log(4), r_min=-1)
    assert np.all(np.diff(values) < 0) and values[-1] < 1e-1 * values[0]
    assert bounds.repaired(1, 1, 0.5, 1e30, 0.0, 1.0) < 1e-12


def test_repaired_from_steps_is_tighter_than_the_closed_form():
    for N, t, g in ((1, 1, 0.5), (3, 3, 0.9), (2, 6, 0.99)):
        alpha = steps.theorem(t)(np.arange(2000 * t))
        exact = bounds.repaired_from_steps(N, t, g, alpha, 0.7)
        B = np.arange(1, 2001)
        closed = bounds.repaired(N, t, g, B * t, 0.0, 0.7, order="block" if t != N else "cyclic")
        assert np.all(exact <= closed * (1 + 1e-12))


@pytest.mark.parametrize("kwargs, message", [
    ({"order": "random"}, "proven for block orders only"),
    ({"order": "bounded"}, "proven for block orders only"),
    ({"order": [0, 1]}, "proven for block orders only"),
    ({"order": "shuffled", "tau": 4}, "has blocks of N = 2, so tau must be 2"),
    ({"order": "block", "tau": 3}, "must be a multiple of N = 2"),
    ({"r_min": 1.0, "r_max": 1.0}, "r_max must be > r_min"),
    ({"r_max": float("inf")}, "r_max must be finite"),
])
def test_repaired_refuses_what_it_does_not_cover(kwargs, message):
    tau_ = kwargs.pop("tau", 2)
    with pytest.raises(ValueError, match=message):
        bounds.repaired(2, tau_, 0.9, 100, 0.0, 1.0, **kwargs)


def test_every_form_has_an_honest_status():
    assert {name: form.status for name, form in bounds.FORMS.items()} == {
        "theorem_3_6": "false", "proof_final": "false", "corrected": "false", "repaired": "proven"}
    assert {name: form.block_orders for name, form in bounds.FORMS.items()} == {
        "theorem_3_6": "false", "proof_final": "unproven", "corrected": "unproven", "repaired": "proven"}
    assert all(form.verdict for form in bounds.FORMS.values())
    assert "valid" not in bounds.__doc__.lower().replace("invalid", "")


# --- along runs ---------------------------------------------------------------------------

def _ergodic(seed, n_tasks, n_states=4, n_actions=3, gamma=0.7):
    mdp = random_mdp(seed, n_tasks=n_tasks, n_states=n_states, n_actions=n_actions, gamma=gamma)
    star = bounds.rho_star(mdp)
    return mdp.with_rho(star.distribution), star.distribution


def _biased(mdp, seed):
    pi0 = np.random.default_rng(seed).dirichlet(np.full(mdp.n_actions, 0.2), size=mdp.n_states) + 1e-4
    return pi0 / pi0.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("seed, order, n_tasks, gamma", [(1, "cyclic", 3, 0.7), (2, "shuffled", 2, 0.5),
                                                          (3, "cyclic", 1, 0.9), (4, "shuffled", 3, 0.95)])
def test_every_step_of_the_chain_holds_along_runs(seed, order, n_tasks, gamma):
    mdp, rho = _ergodic(seed, n_tasks, gamma=gamma)
    run = ipmd.ipmd(mdp, 300, steps.theorem(n_tasks), order=order, seed=seed, pi0=_biased(mdp, seed),
                    keep_policies=True)
    table = theory.repaired_checks(mdp, run, rho)
    assert table.passed.all(), table[~table.passed].to_string()


def test_repaired_holds_on_the_continuing_mazes():
    mdp = ipmd.gridworld.thesis_tasks(continuing=True)
    star = bounds.rho_star(mdp)
    mdp = mdp.with_rho(star.distribution)
    run = ipmd.ipmd(mdp, 120, steps.theorem(6), keep_policies=True)
    table = theory.repaired_checks(mdp, run, star.distribution)
    assert table.passed.all(), table[~table.passed].to_string()


def test_repaired_step_sums_hold_and_fail_for_a_larger_step():
    assert all(c.passed for c in theory.repaired_step_sums(n_blocks=10**4, taus=range(1, 21)))
    bigger = theory.repaired_step_sums(n_blocks=10**3, taus=[3], step=lambda t, tau_: 3.0 / np.sqrt(t + tau_ + 1.0))
    assert not bigger[2].passed  # S_sq grows by 9/4
    flat = theory.repaired_step_sums(n_blocks=10**3, taus=[3], step=lambda t, tau_: np.full(t.shape, 0.5))
    assert not flat[2].passed


@pytest.fixture(scope="module")
def clean():
    mdp, rho = _ergodic(7, 2, gamma=0.6)
    run = ipmd.ipmd(mdp, 200, steps.theorem(2), pi0=_biased(mdp, 7), keep_policies=True)
    return mdp, rho, theory.trajectory(mdp, run), run


def _with(traj, **changes):
    fields = {name: getattr(traj, name) for name in ("mdp", "pi", "V", "Q", "tasks", "steps")}
    fields.update(changes)
    return Trajectory(**fields)


def test_the_checks_pass_on_the_clean_run(clean):
    mdp, rho, traj, run = clean
    for check in (theory.step_length(traj), theory.stationary_average(traj, rho), theory.descent_step(traj, rho),
                  theory.value_drift(traj, 2), theory.block_inequality(traj, rho, 2),
                  theory.summed_blocks(traj, rho, 2), theory.repaired_holds(traj, rho, 2),
                  theory.block_order(run.tasks, 2, 2)):
        assert check.passed, check


def test_step_length_and_drift_fail_when_the_recorded_steps_are_too_small(clean):
    mdp, rho, traj, _ = clean
    shrunk = _with(traj, steps=traj.steps / 50)
    assert not theory.step_length(shrunk).passed
    assert not theory.value_drift(shrunk, 2).passed


def test_descent_and_block_inequality_fail_when_the_policy_jumps(clean):
    mdp, rho, traj, _ = clean
    pi = traj.pi.copy()
    worst = np.zeros_like(pi[0])
    worst[np.arange(mdp.n_states), np.argmin(ipmd.optimal_policy(mdp), axis=1)] = 1.0
    t = 40  # a block end (block length 2): π_40 replaced by a bad, almost deterministic policy
    pi[t] = 0.98 * worst + 0.02 / mdp.n_actions
    V, Q = ipmd.evaluate(mdp, pi[t])
    values, qs = traj.V.copy(), traj.Q.copy()
    values[t], qs[t] = V, Q
    jumped = _with(traj, pi=pi, V=values, Q=qs)
    assert not theory.descent_step(jumped, rho).passed
    assert not theory.block_inequality(jumped, rho, 2).passed


def test_stationary_average_fails_under_a_wrong_rho(clean):
    mdp, rho, traj, _ = clean
    wrong = np.roll(rho, 1)
    assert not theory.stationary_average(traj, wrong).passed


def test_summed_and_final_bound_fail_for_an_inflated_error(clean):
    mdp, rho, traj, _ = clean
    lowered = _with(traj, V=traj.V - 1.5 / (1 - mdp.gamma) * (np.arange(traj.V.shape[0]) > 0)[:, None, None])
    assert not theory.summed_blocks(lowered, rho, 2).passed
    assert not theory.repaired_holds(lowered, rho, 2).passed


# --- Assumption 1 is not enough ------------------------------------------------------------

def skewed_counterexample():
    """One state, two actions, two tasks; task 0 is drawn twice per window of τ = 3."""
    P = np.ones((1, 2, 1))
    R = np.array([[[0.4, 0.0]], [[0.0, 0.6]]])
    return ipmd.MultiTaskMDP(P, R, 0.5, [1.0])


def test_an_assumption_1_order_keeps_the_best_iterate_away_from_zero():
    mdp = skewed_counterexample()
    K = 30_000
    order = np.resize([0, 0, 1], K)
    run = ipmd.ipmd(mdp, K, steps.theorem(3), order=order, keep_policies=True)
    assert run.tau == 3  # Assumption 1 holds with τ = 3
    error = ipmd.optimal_objective(mdp) - run.objective
    plateau = error.min()
    assert plateau > 0.2 and error[-1] > error[K // 2] > plateau  # drifting to the wrong action
    # the log-odds of the wrong action increase from window to window (the document's argument)
    log_odds = np.log(run.policies[::3, 0, 0]) - np.log(run.policies[::3, 0, 1])
    assert np.all(np.diff(log_odds) > 0)
    assert not theory.block_order(run.tasks, 2, 2).passed
    # every thesis form tends to 0, so each eventually claims less than the plateau
    for form in ("theorem_3_6", "proof_final", "corrected"):
        assert bounds.evaluate_form(form, 2, 3, 0.5, 10**14, 0.0, math.log(2)) < plateau
    with pytest.raises(ValueError, match="block orders only"):
        bounds.repaired(2, 3, 0.5, 10**14, 0.0, math.log(2), order=list(order))


def by_hand_proof_final(N, t, g, k, gap0, D0):
    """The proof's last display as bounds' docstring prints it, transcribed without sympy."""
    delta, alpha0 = math.sqrt(k + t + 2) - math.sqrt(t + 3), 2 / math.sqrt(t + 1)
    return (g * t * alpha0 * gap0 / (4 * (1 - g) * t * delta) + N * t * D0 / (4 * (1 - g) * t * delta)
            + N * g * math.sqrt(t) / ((1 - g) ** 2 * t * delta)
            + N * (1 + g) * t**2 * (1 + math.log(k + t)) / ((1 - g) ** 3 * t * delta))


def by_hand_corrected(N, t, g, k, gap0, D0):
    """chain_from_3_7 with p = 3 and the difference term multiplied by τ, transcribed by hand."""
    delta, alpha0 = math.sqrt(k + t + 2) - math.sqrt(t + 3), 2 / math.sqrt(t + 1)
    rhs = (g * t * alpha0 * gap0 + N * t * D0 + t * 2 * N * g / (1 - g) * 2 * math.sqrt(t)
           + N * (1 + g) * t**2 / (1 - g) ** 3 * (4 + 4 * math.log(k + t)))
    return rhs / ((1 - g) * t * 4 * delta)


def test_proof_final_and_corrected_are_false_under_assumption_1():
    """§5's skewed order: the best iterate's error is 0.4·σ(ℓ₃) for every k ≥ 3, with ℓ the log-odds of
    the wrong action (computed by hand below), while both forms drop below it at the k the verdicts state."""
    mdp = skewed_counterexample()
    alpha = [2 / math.sqrt(t + 4) for t in range(3)]  # steps.theorem(3)
    ell1, ell3 = 0.4 * alpha[0], 0.4 * (alpha[0] + alpha[1]) - 0.6 * alpha[2]
    # in window j, ℓ_t ≥ ℓ_{3j} (+0.4α, +0.4α, then −0.6α), and ℓ_{3j} increases (§5): min_{1≤t≤k} ℓ_t = min(ℓ₁, ℓ₃);
    # f* − f(π) = 0.4·π(wrong action) (f* = 1.2, f(π) = (0.4p + 0.6(1 − p))/(1 − γ)).
    plateau = 0.4 / (1 + math.exp(-min(ell1, ell3)))
    run = ipmd.ipmd(mdp, 3000, steps.theorem(3), order=np.resize([0, 0, 1], 3000))
    error = ipmd.optimal_objective(mdp) - run.objective
    assert error[2:].min() == pytest.approx(plateau, rel=1e-12) and round(plateau, 4) == 0.2266
    gap0, D0 = 0.2, math.log(2)  # f* − f(uniform) = 1.2 − 1.0; π* deterministic, π₀ uniform
    assert bounds.problem_terms(mdp) == pytest.approx((gap0, D0), rel=1e-12)
    for form, by_hand, stated in (("proof_final", by_hand_proof_final, 34_159_781),
                                  ("corrected", by_hand_corrected, 160_725_340)):
        first = bounds.first_k_below(form, plateau, 2, 3, 0.5, gap0, D0)
        assert first == stated and f"{stated:,}" in bounds.FORMS[form].verdict
        assert by_hand(2, 3, 0.5, first, gap0, D0) <= plateau < by_hand(2, 3, 0.5, first - 1, gap0, D0)
        assert bounds.FORMS[form].status == "false" and "false under Assumption 1" in bounds.FORMS[form].verdict


# --- the violation search ------------------------------------------------------------------

def test_batched_runner_equals_ipmd():
    from ipmd.theory.search import _batched_errors, _problem, _Setting

    setting = _Setting(3, 2, 2, "cyclic", 2, ("repaired",), True, (0.1, 0.99))
    box = np.array(setting.box())
    x = box[:, 0] + (box[:, 1] - box[:, 0]) * np.random.default_rng(0).random((3, setting.size))
    P, R, gamma, log_pi0, rho, f_star, _, _ = _problem(setting, x)
    K = 200
    errors = _batched_errors(P, R, gamma, rho, log_pi0, np.tile(np.arange(K) % 2, (3, 1)),
                             np.tile(steps.theorem(2)(np.arange(K)), (3, 1)), f_star)
    for m in range(3):
        run = ipmd.ipmd(ipmd.MultiTaskMDP(P[m], R[m], gamma[m], rho[m]), K, steps.theorem(2), pi0=np.exp(log_pi0[m]))
        np.testing.assert_allclose(errors[m, 1:], f_star[m] - run.objective, atol=1e-12)
        assert errors[m, 0] == pytest.approx(f_star[m] - run.objective0, abs=1e-12)


def test_small_search_finds_the_printed_form_false_and_repaired_holds():
    table = theory.search_violations(states=(2,), actions=(2,), tasks=(1, 2), orders=("cyclic", "shuffled"),
                                     horizon=3000, screen_horizon=200, population=8, generations=2, seed=0)
    ratio = table.set_index(["form", "iterate"]).ratio
    assert ratio["theorem_3_6", "worst"] > 1  # Eq. (3.2) names the worst iterate; it fails
    assert ratio["repaired", "best"] <= 1
    assert set(table.form) == set(bounds.FORMS)


def test_search_rejects_bad_options():
    with pytest.raises(ValueError, match="orders must be among"):
        theory.search_violations(orders=("zigzag",))
    with pytest.raises(ValueError, match="screen_horizon"):
        theory.search_violations(horizon=10, screen_horizon=100)


def test_the_stated_asymptote_is_the_closed_forms():
    """§4: repaired ~ N(τ+2)ln(k/τ)ΔR²/(8(1−γ)³√k); the ratio tends to 1 (slowly: 1 + O(1/ln k))."""
    for N, t, g, dR in ((1, 1, 0.5, 1.0), (6, 6, 0.99, 2.0), (2, 4, 0.9, 1.0)):
        order = "cyclic" if t == N else "block"
        ratios = []
        for kk in (10.0**20, 10.0**60, 10.0**200):
            stated = N * (t + 2) * math.log(kk / t) * dR**2 / (8 * (1 - g) ** 3 * math.sqrt(kk))
            ratios.append(bounds.repaired(N, t, g, kk, 0.0, 1.0, r_min=0.0, r_max=dR, order=order) / stated)
        assert ratios[-1] == pytest.approx(1, abs=0.01) and abs(ratios[-1] - 1) < abs(ratios[0] - 1)
        if t == 1:  # with τ in place of τ + 2 the constant is 3 times too small
            assert ratios[-1] * (t + 2) / t == pytest.approx(3, rel=0.01)


# --- extreme but accepted arguments (issue 29): the correct value, or +inf where it exceeds float64 ---

def by_hand_mp(N, t, g, k, D0, r_min=0.0, r_max=1.0, eps=0.0):
    """R7's last display plus E6's closed form for a constant ε, as the docstring of
    ``bounds.repaired`` writes them, transcribed in mpmath at 60 digits (unbounded exponents)."""
    import mpmath

    with mpmath.workdps(60):
        N, t, g, D0, eps = (mpmath.mpf(x) for x in (N, t, g, D0, eps))
        dR = mpmath.mpf(r_max) - mpmath.mpf(r_min)
        if k < t:
            return N * dR / (1 - g)
        B = mpmath.floor(mpmath.mpf(k) / t)
        denominator = 4 * mpmath.sqrt(t) * (1 - g) * (mpmath.sqrt(B + 2) - mpmath.sqrt(2))
        main = N * (D0 + dR * (t - 1) * 2 / mpmath.sqrt(t + 1) + dR**2 * (t + 2) * (1 + mpmath.log(B))
                    / (2 * (1 - g) ** 2)) / denominator
        c = dR / (2 * (1 - g))
        extra = N * (8 * eps * mpmath.sqrt(t) * (mpmath.sqrt(B + 1) - 1) + c * eps * (2 * t + 6) * (1 + mpmath.log(B))
                     + 2 * eps**2 * mpmath.log(B + 1)) / denominator
        return main + extra


def test_by_hand_mp_is_the_float_formula_at_ordinary_arguments():
    """The transcription above is the one the float64 path computes (so it can judge the rest)."""
    for args in [(2, 2, 0.9, 100, 1.0), (6, 6, 0.99, 600, math.log(4)), (3, 3, 0.5, 10**9, 0.2)]:
        for eps in (0.0, 0.03, 2.0):
            assert bounds.repaired(*args[:4], 0.0, args[4], r_min=-1.0, q_error=eps) == pytest.approx(
                float(by_hand_mp(*args, r_min=-1.0, eps=eps)), rel=1e-12)


@pytest.mark.filterwarnings("error")
def test_a_huge_q_error_gives_the_correct_bound_not_an_overflow_error():
    """q_error = 1e200: ε² = 1e400 overflows float64 (an OverflowError before issue 29). At
    k = 100 the bound itself is about 10⁴⁰⁰, beyond float64: +inf. At k = 10³⁰⁰ it is finite,
    about 7·10²⁵³, and comes out correctly."""
    small, large = by_hand_mp(2, 2, 0.9, 100, 1.0, eps=1e200), by_hand_mp(2, 2, 0.9, 10**300, 1.0, eps=1e200)
    assert small > 1e308 and 1e250 < large < 1e260  # the independent values: one beyond float64, one not
    assert bounds.repaired(2, 2, 0.9, 100, 0.0, 1.0, q_error=1e200) == math.inf
    assert bounds.repaired(2, 2, 0.9, 10**300, 0.0, 1.0, q_error=1e200) == pytest.approx(float(large), rel=1e-12)
    both = bounds.repaired(2, 2, 0.9, np.array([100.0, 1e300]), 0.0, 1.0, q_error=1e200)
    assert both[0] == math.inf and both[1] == pytest.approx(float(large), rel=1e-12)
    # below the overflow the float64 path is used as before, and agrees
    assert bounds.repaired(2, 2, 0.9, 100, 0.0, 1.0, q_error=1e150) == pytest.approx(
        float(by_hand_mp(2, 2, 0.9, 100, 1.0, eps=1e150)), rel=1e-12)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("kwargs", [dict(D0=1e308), dict(r_min=-1e200, r_max=1e200), dict(r_min=-1e308, r_max=1e308),
                                    dict(D0=1e300, eps=1e160)])
def test_repaired_with_extreme_terms_is_its_high_precision_value(kwargs):
    """D0 near the largest float64, a reward range whose square (or the range itself) overflows:
    the bound is its value computed independently in mpmath, rounded (+inf beyond float64)."""
    D0, eps = kwargs.get("D0", 1.0), kwargs.get("eps", 0.0)
    r = dict(r_min=kwargs.get("r_min", 0.0), r_max=kwargs.get("r_max", 1.0))
    for k in (1, 2, 100, 10**12, 10**300):
        expected = float(by_hand_mp(2, 2, 0.5, k, D0, eps=eps, **r))
        value = bounds.repaired(2, 2, 0.5, k, 0.0, D0, q_error=eps, **r)
        assert value == expected or value == pytest.approx(expected, rel=1e-12), (k, value, expected)


@pytest.mark.filterwarnings("error")
def test_an_overflowing_q_error_array_gives_inf():
    """An array of ε_t whose error sum overflows float64: +inf, a valid (vacuous) bound, no warning."""
    value = bounds.repaired(2, 2, 0.9, np.array([10, 20]), 0.0, 1.0, q_error=np.full(20, 1e200))
    assert np.all(value == math.inf)
    steps = bounds.repaired_from_steps(2, 2, 0.5, [1e300] * 4, 1.0, q_error=1e200)
    assert np.all(steps == math.inf)


def summed_form_mp(N, tau, g, steps, D0, r_min=0.0, r_max=1.0, eps=0.0):
    """R6 with E5's error sum for a constant ε (docs/theorem_3_6.md), block by block from the
    steps, in mpmath at 60 digits: for B = 1, …, ⌊K/τ⌋,
    [D0 + ΔR·S_var + c²·S_sq + Σ_b X_b] / ((τ/N)(1−γ)·S_min), c = ΔR/(2(1−γ))."""
    import mpmath

    with mpmath.workdps(60):
        alpha = [mpmath.mpf(float(a)) for a in steps]
        g, D0, eps = mpmath.mpf(g), mpmath.mpf(D0), mpmath.mpf(eps)
        dR = mpmath.mpf(r_max) - mpmath.mpf(r_min)
        c = dR / (2 * (1 - g))
        values, s_min, s_var, s_sq, s_eps = [], 0, 0, 0, 0
        for b in range(len(alpha) // tau):
            block = alpha[b * tau:(b + 1) * tau]
            s_min += block[-1]
            s_var += sum(a - block[-1] for a in block)
            s_sq += sum(block) ** 2 / 2 + sum(a * a for a in block)
            before = 0
            for a in block:
                before += a
                s_eps += 2 * a * eps + c * a * eps * before + a * a * (c * eps + eps**2 / 2)
            values.append((D0 + dR * s_var + c**2 * s_sq + s_eps) / (mpmath.mpf(tau) / N * (1 - g) * s_min))
        return [float(v) for v in values]


def test_summed_form_mp_is_repaired_from_steps_at_ordinary_arguments():
    steps = 2 / np.sqrt(np.arange(60) + 3 + 1)
    for eps in (0.0, 0.05):
        np.testing.assert_allclose(bounds.repaired_from_steps(3, 3, 0.9, steps, 0.8, r_min=-1.0, q_error=eps),
                                   summed_form_mp(3, 3, 0.9, steps, 0.8, r_min=-1.0, eps=eps), rtol=1e-12)


def test_repaired_from_steps_refuses_steps_whose_squares_underflow():
    """Steps of 1e-300: their squares underflowed to 0 and the bound came out 0 where it is
    5.3·10⁻³⁰¹ (found by tests/test_fuzz_numerics.py's search)."""
    assert summed_form_mp(1, 1, 0.5, [1e-300 * 2 / math.sqrt(2)], 0.0)[0] > 0
    with pytest.raises(ValueError, match=r"steps must be at least 1e-150 .*got 1.41e-300"):
        bounds.repaired_from_steps(1, 1, 0.5, [1e-300 * 2 / math.sqrt(2)], 0.0)
    smallest = 1e-150 * 2 / np.sqrt(np.arange(8) + 3)
    assert bounds.repaired_from_steps(1, 1, 0.5, smallest / smallest[-1] * 1e-150, 0.0) == pytest.approx(
        summed_form_mp(1, 1, 0.5, smallest / smallest[-1] * 1e-150, 0.0), rel=1e-12)
