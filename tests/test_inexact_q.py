"""Theorem 3.6 with inexact Q (docs/theorem_3_6.md, E0–E8): the closed form against a transcription,
q_error = 0 bit for bit, the sympy chain, runs with adversarial errors, each new check failing on a
corrupted run, the Monte Carlo ε and the sample complexity."""

import math

import numpy as np
import pytest
import sympy as sp

import ipmd
from ipmd import bounds, steps, theory
from ipmd.theory import Trajectory


def by_hand(N, t, g, k, D0, eps, dR=1.0):
    """docs/theorem_3_6.md, E6's last display, transcribed without sympy or ipmd."""
    B = k // t
    c = dR / (2 * (1 - g))
    numerator = (D0 + dR * (t - 1) * 2 / math.sqrt(t + 1) + dR**2 * (t + 2) * (1 + math.log(B)) / (2 * (1 - g) ** 2)
                 + 8 * eps * math.sqrt(t) * (math.sqrt(B + 1) - 1) + c * eps * (2 * t + 6) * (1 + math.log(B))
                 + 2 * eps**2 * math.log(B + 1))
    return N * numerator / (4 * math.sqrt(t) * (1 - g) * (math.sqrt(B + 2) - math.sqrt(2)))


@pytest.mark.parametrize("args", [(6, 6, 0.99, 600, math.log(4), 0.3, 2.0), (1, 1, 0.5, 7, 0.3, 0.01, 1.0),
                                  (3, 3, 0.9, 3, 1.0, 2.0, 1.0), (2, 4, 0.7, 10**9, 5.0, 1e-3, 3.0)])
def test_closed_form_matches_the_document(args):
    N, t, g, kk, D0, eps, dR = args
    order = "cyclic" if t == N else "block"
    value = bounds.repaired(N, t, g, kk, 0.0, D0, r_min=-dR / 2, r_max=dR / 2, order=order, q_error=eps)
    assert value == pytest.approx(by_hand(N, t, g, kk, D0, eps, dR), rel=1e-12)


def test_zero_error_is_todays_bound_bit_for_bit():
    ks = np.arange(1, 5000)
    for N, t, g, order in ((6, 6, 0.99, "cyclic"), (2, 4, 0.7, "block"), (1, 1, 0.5, "shuffled")):
        exact = bounds.evaluate_form("repaired", N, t, g, ks, 0.0, 0.9, r_min=-1.0, order=order)
        for zero in (0, 0.0, np.zeros(ks.size), [0.0]):
            same = bounds.repaired(N, t, g, ks, 0.0, 0.9, r_min=-1.0, order=order, q_error=zero)
            assert np.array_equal(same, exact)  # bit for bit, not approximately
        alpha = steps.theorem(t)(np.arange(300 * t))
        assert np.array_equal(bounds.repaired_from_steps(N, t, g, alpha, 0.9, q_error=np.zeros(alpha.size)),
                              bounds.repaired_from_steps(N, t, g, alpha, 0.9))
    assert bounds.repaired(3, 3, 0.9, 10**6, 0.0, 1.0) == bounds.repaired(3, 3, 0.9, 10**6, 0.0, 1.0, q_error=0)


def test_the_sympy_chain_step_by_step():
    chain = bounds.chain_inexact()
    t, n, g, eps, B = bounds.tau, bounds.N, bounds.gamma, bounds.q_error, bounds.B_
    h = sp.Symbol("h", positive=True)  # 1 − γ
    form = chain["sum_form"]
    for symbol in (bounds.S_step, bounds.S_cross, bounds.S_square):  # E5: increasing, so E6 may be substituted
        assert sp.diff(form, symbol).subs(g, 1 - h).subs(eps, sp.Symbol("e", positive=True)).is_positive, symbol
    assert sp.diff(form, bounds.S_min).subs(g, 1 - h).subs(eps, 1).is_negative
    assert sp.simplify(chain["S_step_upper"] - 4 * sp.sqrt(t) * (sp.sqrt(B + 1) - 1)) == 0
    assert sp.simplify(chain["S_cross_upper"] - (2 * t + 6) * (1 + sp.log(B))) == 0
    assert sp.simplify(sp.expand_log(chain["S_square_upper"] - 4 * sp.log(B + 1), force=True)) == 0
    # the closed form is REPAIRED plus the ε-terms, and reduces to REPAIRED at ε = 0
    assert sp.simplify(chain["bound"].subs(B, sp.floor(bounds.k / t)) - bounds.REPAIRED_INEXACT) == 0
    assert sp.simplify(bounds.REPAIRED_INEXACT.subs(eps, 0) - bounds.REPAIRED) == 0
    # its limit is 2Nε/(1−γ)
    limit = sp.limit(chain["extra"].subs({bounds.r_range: 1, t: 2, n: 2, g: sp.Rational(1, 2)}), B, sp.oo)
    assert sp.simplify(limit - 2 * 2 * eps / (1 - sp.Rational(1, 2))) == 0


def test_array_errors_use_the_exact_sums_and_are_no_worse():
    ks = np.arange(6, 3000, 6)
    scalar = bounds.repaired(6, 6, 0.99, ks, 0.0, 1.4, r_min=-1, q_error=0.02)
    array = bounds.repaired(6, 6, 0.99, ks, 0.0, 1.4, r_min=-1, q_error=np.full(3000, 0.02))
    exact = bounds.repaired(6, 6, 0.99, ks, 0.0, 1.4, r_min=-1)
    assert np.all(exact < array) and np.all(array <= scalar * (1 + 1e-12))
    # errors only late: the bound equals today's until the first ε_t > 0 enters a complete block
    late = np.zeros(3000)
    late[1200:] = 0.5
    value = bounds.repaired(6, 6, 0.99, ks, 0.0, 1.4, r_min=-1, q_error=late)
    assert np.array_equal(value[ks <= 1200], exact[ks <= 1200]) and np.all(value[ks > 1200] > exact[ks > 1200])
    # by brute force: X_b of E4 from its double sum
    alpha, eps, c = steps.theorem(2)(np.arange(6)), np.array([0.1, 0.3, 0.0, 0.2, 0.5, 0.4]), 1.7
    brute = [sum(2 * alpha[t] * eps[t] + alpha[t] ** 2 * (c * eps[t] + eps[t] ** 2 / 2)
                 + c * sum(alpha[u] * alpha[t] * eps[t] for u in range(2 * b, t + 1)) for t in range(2 * b, 2 * b + 2))
             for b in range(3)]
    np.testing.assert_allclose(bounds.block_error_terms(alpha, 2, eps, c), brute, rtol=1e-13)


@pytest.mark.parametrize("kwargs, error, message", [
    ({"q_error": -0.1}, ValueError, "q_error must be finite and >= 0"),
    ({"q_error": float("nan")}, ValueError, "q_error must be finite"),
    ({"q_error": np.full(50, 0.1)}, ValueError, "at least 100"),
    ({"q_error": "0.1"}, TypeError, "q_error must be a number"),
    ({"q_error": np.zeros((100, 2))}, TypeError, "q_error must be a number"),
    ({"q_error": np.array([0.1, -1.0] * 50)}, ValueError, ">= 0 everywhere"),
])
def test_bad_q_errors_are_refused(kwargs, error, message):
    with pytest.raises(error, match=message):
        bounds.repaired(2, 2, 0.9, 100, 0.0, 1.0, **kwargs)


def test_the_thesis_forms_refuse_a_q_error():
    with pytest.raises(ValueError, match="q_error is defined for form='repaired' only"):
        bounds.evaluate_form("corrected", 2, 2, 0.9, 100, 0.0, 1.0, q_error=0.1)


def test_inexact_step_sums_hold_and_fail_for_a_larger_step():
    assert all(c.passed for c in theory.inexact_step_sums(n_blocks=10**4, taus=range(1, 21)))
    bigger = theory.inexact_step_sums(n_blocks=10**3, taus=[3], step=lambda t, tau_: 3.0 / np.sqrt(t + tau_ + 1.0))
    assert not any(c.passed for c in bigger)


# --- along runs with adversarial errors --------------------------------------------------------

def adversary(eps, record):
    """A q_estimator returning exact Q with −ε on π*'s action and +ε on the others (it pulls toward
    the actions π* does not take), recording each estimate."""
    def estimator(mdp, pi, task, budget, seed=None, **options):
        _, Q = ipmd.evaluate(mdp, pi)
        taken = ipmd.optimal_policy(mdp) > 0
        q = Q[task] + np.where(taken, -eps, eps)
        record.append(q)
        return q, 0

    return estimator


def adversarial_run(mdp, K, eps, pi0=None, order="cyclic", seed=0):
    record = []
    run = ipmd.ipmd(mdp, K, steps.theorem(mdp.n_tasks), order=order, seed=seed, pi0=pi0, keep_policies=True,
                    q_estimator=adversary(eps, record), q_budget=1)
    return run, np.stack(record)


@pytest.mark.parametrize("seed, n_tasks, gamma, eps, order", [(1, 2, 0.7, 0.05, "cyclic"), (2, 3, 0.5, 0.3, "shuffled"),
                                                               (3, 1, 0.9, 0.5, "cyclic")])
def test_every_step_holds_on_garnets_with_adversarial_errors(seed, n_tasks, gamma, eps, order):
    mdp = ipmd.generators.garnet(5, 3, 2, n_tasks, seed=seed, gamma=gamma)
    rho = bounds.rho_star(mdp).distribution
    run, q_hat = adversarial_run(mdp.with_rho(rho), 300, eps, order=order, seed=seed)
    table = theory.repaired_checks(mdp.with_rho(rho), run, rho, q_error=eps, q_hat=q_hat)
    assert len(table) == 10 and table.passed.all(), table[~table.passed].to_string()
    # the steps used Q̂ (Lemma 3.2 holds with equality for Q̂, not for the exact Q)
    traj = theory.trajectory(mdp.with_rho(rho), run)
    assert abs(theory.lemma_3_2(traj, q=q_hat).slack) < 1e-9 and not theory.lemma_3_2(traj).passed


def test_the_floor_two_n_epsilon_over_one_minus_gamma_is_sharp():
    """One state, two actions, N = 1: with the gap r* − r_b = 1.96ε just below 2ε, the adversary makes
    b look better for ever, so a π₀ on b keeps the best iterate's error at ≈ 0.98·2ε/(1−γ) for every k,
    while repaired(q_error=ε) tends to 2Nε/(1−γ): the constant 2 of E2 cannot be lowered below 1.96."""
    eps, gamma = 0.05, 0.5
    mdp = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[0.5, 0.5 - 1.96 * eps]]], gamma, [1.0])
    pi0 = np.array([[1e-3, 1 - 1e-3]])
    run, q_hat = adversarial_run(mdp, 2000, eps, pi0=pi0)
    best = np.minimum.accumulate(ipmd.optimal_objective(mdp) - run.objective)
    floor = 2 * eps / (1 - gamma)
    assert best[-1] >= 0.97 * floor  # π(b) only grows: the error never falls
    assert np.all(np.diff(run.policies[:, 0, 1]) > 0)
    table = theory.repaired_checks(mdp, run, np.array([1.0]), q_error=eps, q_hat=q_hat)
    assert table.passed.all(), table[~table.passed].to_string()
    D0 = math.log(1 / 1e-3)
    far = bounds.repaired(1, 1, gamma, 10**40, 0.0, D0, q_error=eps)
    assert best[-1] <= far <= floor * 1.001  # nearly tight as k → ∞
    # a smaller ε in the bound is broken by this run at large k (the exact-Q bound tends to 0)
    assert bounds.repaired(1, 1, gamma, 10**40, 0.0, D0, q_error=0.97 * eps) < best[-1]


@pytest.fixture(scope="module")
def noisy():
    mdp = ipmd.generators.garnet(4, 3, 2, 2, seed=7, gamma=0.6)
    rho = bounds.rho_star(mdp).distribution
    mdp = mdp.with_rho(rho)
    eps = 0.1
    run, q_hat = adversarial_run(mdp, 200, eps)
    return mdp, rho, theory.trajectory(mdp, run), q_hat, eps


def _with(traj, **changes):
    fields = {name: getattr(traj, name) for name in ("mdp", "pi", "V", "Q", "tasks", "steps")}
    fields.update(changes)
    return Trajectory(**fields)


def test_each_inexact_check_passes_on_the_noisy_run(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    for check in (theory.q_error_holds(traj, q_hat, eps), theory.step_length(traj, q_error=eps),
                  theory.descent_step(traj, rho, q_error=eps), theory.value_drift(traj, 2, q_error=eps),
                  theory.block_inequality(traj, rho, 2, q_error=eps), theory.summed_blocks(traj, rho, 2, q_error=eps),
                  theory.repaired_holds(traj, rho, 2, q_error=eps), theory.lemma_3_2(traj, q=q_hat)):
        assert check.passed, check


def test_e0_fails_when_the_errors_exceed_epsilon(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    assert not theory.q_error_holds(traj, q_hat, 0.9 * eps).passed
    # modulo a per-state constant the adversary's error is still ε (−ε on one action, +ε on the others)
    assert theory.q_error_holds(traj, q_hat, eps, modulo_constants=True).passed
    assert not theory.q_error_holds(traj, q_hat, 0.9 * eps, modulo_constants=True).passed
    shifted = q_hat + 7.0  # a constant shift: far in sup norm, nothing modulo constants
    assert not theory.q_error_holds(traj, shifted, eps).passed
    assert theory.q_error_holds(traj, shifted, eps, modulo_constants=True).passed


def test_e1_and_e3_fail_when_the_recorded_steps_are_too_small(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    shrunk = _with(traj, steps=traj.steps / 50)
    assert not theory.step_length(shrunk, q_error=eps).passed
    assert not theory.value_drift(shrunk, 2, q_error=eps).passed


def test_e2_and_e4_fail_when_the_policy_jumps(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    pi = traj.pi.copy()
    worst = np.zeros_like(pi[0])
    worst[np.arange(mdp.n_states), np.argmin(ipmd.optimal_policy(mdp), axis=1)] = 1.0
    t = 40
    pi[t] = 0.98 * worst + 0.02 / mdp.n_actions
    V, Q = ipmd.evaluate(mdp, pi[t])
    values, qs = traj.V.copy(), traj.Q.copy()
    values[t], qs[t] = V, Q
    jumped = _with(traj, pi=pi, V=values, Q=qs)
    assert not theory.descent_step(jumped, rho, q_error=eps).passed
    assert not theory.block_inequality(jumped, rho, 2, q_error=eps).passed


def test_e5_and_the_bound_fail_for_an_inflated_error(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    lowered = _with(traj, V=traj.V - 1.5 / (1 - mdp.gamma) * (np.arange(traj.V.shape[0]) > 0)[:, None, None])
    assert not theory.summed_blocks(lowered, rho, 2, q_error=eps).passed
    assert not theory.repaired_holds(lowered, rho, 2, q_error=eps).passed


def test_per_iteration_errors_along_a_run(noisy):
    mdp, rho, traj, q_hat, eps = noisy
    per_step = np.abs(q_hat - traj.Q[np.arange(200), traj.tasks]).max(axis=(1, 2))
    assert np.allclose(per_step, eps)
    assert theory.repaired_holds(traj, rho, 2, q_error=per_step).passed
    assert theory.summed_blocks(traj, rho, 2, q_error=per_step).passed
    with pytest.raises(ValueError, match="one per step"):
        theory.step_length(traj, q_error=per_step[:10])


# --- the Monte Carlo ε ----------------------------------------------------------------------------

def test_truncated_error_by_hand_and_the_rounds_of_monte_carlo_q():
    mdp = ipmd.generators.garnet(3, 2, 2, 1, seed=0, gamma=0.8)
    budget, H = 10_000, 15
    m = budget // (6 * H)
    _, transitions = ipmd.sampling.monte_carlo_q(mdp, ipmd.uniform_policy(mdp), 0, budget, seed=0, horizon=H)
    assert transitions == m * 6 * H  # the rule E7 states, against the estimator
    hoeffding = (1 - 0.8**H) / 0.2 * math.sqrt(math.log(2 * 6 * 10 / 0.05) / (2 * m))
    assert bounds.monte_carlo_error(budget, 0.05, 0.8, 3, 2, 0.0, 1.0, H, iterations=10) == pytest.approx(
        0.8**H / 0.2 + hoeffding, rel=1e-12)
    assert bounds.monte_carlo_error(budget, 0.05, 0.8, 3, 2, 0.0, 1.0, H, iterations=10,
                                    modulo_constants=True) == pytest.approx(0.8**H / 0.4 + hoeffding, rel=1e-12)


def test_truncation_bias_needs_the_size_of_the_rewards_not_their_range():
    """Rewards all 5 (in [5, 6]): the truncated estimate is exact but for its bias 5γᴴ/(1−γ), which
    exceeds γᴴΔR/(1−γ): the sup-norm ε must use max |r|."""
    gamma, H = 0.5, 3
    mdp = ipmd.MultiTaskMDP(np.ones((1, 1, 1)), [[[5.0]]], gamma, [1.0])
    q, _ = ipmd.sampling.monte_carlo_q(mdp, [[1.0]], 0, 30, seed=0, horizon=H)
    error = abs(q[0, 0] - 5 / (1 - gamma))
    assert error == pytest.approx(5 * gamma**H / (1 - gamma)) and error > gamma**H * 1.0 / (1 - gamma)
    assert error <= bounds.monte_carlo_error(30, 0.1, gamma, 1, 1, 5.0, 6.0, H)


def rounds_of(mdp_shape, budget, gamma):
    """m of monte_carlo_q with geometric lengths, read off its output: with reward 1 everywhere each
    return is its length, so Σ_{s,a} Q̂(s,a) = (transitions)/m."""
    S, A = mdp_shape
    mdp = ipmd.MultiTaskMDP(np.full((S, A, S), 1.0 / S), np.ones((1, S, A)), gamma, np.full(S, 1.0 / S))
    q, transitions = ipmd.sampling.monte_carlo_q(mdp, np.full((S, A), 1.0 / A), 0, budget, seed=1)
    return round(transitions / q.sum())


def test_geometric_error_covers_monte_carlo_q():
    mdp = ipmd.generators.garnet(3, 2, 2, 1, seed=4, gamma=0.7)
    pi = ipmd.uniform_policy(mdp)
    _, Q = ipmd.evaluate(mdp, pi)
    budget, delta = 20_000, 0.2
    m = rounds_of((3, 2), budget, 0.7)
    assert 1 <= m <= budget * 0.3 / 6
    assert ipmd.sampling.monte_carlo_rounds(budget, 0.7, 6) == m  # the public rule is the estimator's
    eps = bounds.monte_carlo_error(budget, delta, 0.7, 3, 2, 0.0, 1.0, rounds=m)
    assert bounds.monte_carlo_error(budget, delta, 0.7, 3, 2, 0.0, 1.0) == eps  # rounds by default
    errors = [np.abs(ipmd.sampling.monte_carlo_q(mdp, pi, 0, budget, seed=s)[0] - Q[0]).max() for s in range(40)]
    assert np.mean(np.array(errors) > eps) <= delta and max(errors) < eps
    # the truncated bound at the same budget, and fewer rounds give a larger ε
    assert bounds.monte_carlo_error(budget, delta, 0.7, 3, 2, 0.0, 1.0, rounds=m // 2) > eps


@pytest.mark.parametrize("kwargs, message", [
    ({"budget": 50}, "too small for one rollout"),
    ({"horizon": 10, "rounds": 5}, "rounds is fixed by the budget"),
    ({"horizon": 10**6}, "smaller than one rollout"),
    ({"rounds": 10**6}, "cannot be monte_carlo_q's"),
    ({"rounds": 10, "delta": 1e-10}, "must exceed monte_carlo_q's probability"),
    ({"horizon": 5, "delta": 1.5}, "delta"),
    ({"horizon": 5, "r_max": -1.0}, "r_max must be > r_min"),
])
def test_monte_carlo_error_refuses_bad_input(kwargs, message):
    arguments = {"budget": 10_000, "delta": 0.1, "gamma": 0.9, "n_states": 3, "n_actions": 2, "r_min": 0.0,
                 "r_max": 1.0}
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        bounds.monte_carlo_error(**arguments)


# --- sample complexity ------------------------------------------------------------------------------

@pytest.mark.parametrize("setting", [(1.0, 0.05, 1, 1, 0.5, math.log(2), 2, 2, None),
                                     (5.0, 0.1, 2, 2, 0.7, math.log(3), 4, 3, 20)])
def test_sample_complexity_is_sufficient_and_locally_minimal(setting):
    target, delta, N, t, g, D0, S, A, horizon = setting
    order = "cyclic"
    result = bounds.sample_complexity(target, delta, N, t, g, D0, S, A, r_min=0.0, r_max=1.0, horizon=horizon)
    assert result.transitions == result.iterations * result.budget == result.iterations * result.rounds * S * A * \
        result.horizon
    # recomputed by hand: Hoeffding with δ/k per estimate, modulo constants, then the closed form
    H, m, k = result.horizon, result.rounds, result.iterations

    def eps_of(rounds, iterations):
        return g**H / (2 * (1 - g)) + (1 - g**H) / (1 - g) * math.sqrt(math.log(2 * S * A * iterations / delta)
                                                                      / (2 * rounds))

    assert result.q_error == pytest.approx(eps_of(m, k), rel=1e-12)
    assert by_hand(N, t, g, k, D0, eps_of(m, k)) <= target
    assert by_hand(N, t, g, k, D0, eps_of(m - 1, k)) > target  # one round fewer is not enough
    # the neighbouring iteration counts cost more (each with its own fewest rounds)
    for other in (k - t, k + t):
        if other >= t:
            fewest = next(r for r in range(1, 10**7) if by_hand(N, t, g, other, D0, eps_of(r, other)) <= target) \
                if by_hand(N, t, g, other, D0, eps_of(10**7, other)) <= target else math.inf
            assert other * fewest >= k * m
    assert result.bound == pytest.approx(bounds.repaired(N, t, g, k, 0.0, D0, order=order, q_error=result.q_error))


def test_sample_complexity_refuses_an_unreachable_target():
    with pytest.raises(ValueError, match="not reached"):
        bounds.sample_complexity(1e-3, 0.05, 1, 1, 0.5, 1.0, 2, 2, r_min=0.0, r_max=1.0, max_blocks=10**3)
    with pytest.raises(ValueError, match="target"):
        bounds.sample_complexity(-1.0, 0.05, 1, 1, 0.5, 1.0, 2, 2, r_min=0.0, r_max=1.0)
