"""The proof's ingredients hold along real runs, and every check can fail."""

import dataclasses

import numpy as np
import pytest
from conftest import random_mdp

import ipmd
from ipmd import bounds, steps, theory


@pytest.fixture(scope="module")
def thesis_run():
    mdp = ipmd.gridworld.thesis_tasks()
    return mdp, ipmd.ipmd(mdp, 600, steps.theorem(6), keep_policies=True)


@pytest.fixture(scope="module")
def random_run():
    mdp = random_mdp(3, n_tasks=3, n_states=6, n_actions=3, gamma=0.5)
    return mdp, ipmd.ipmd(mdp, 2000, steps.theorem(5), order="bounded", tau=5, seed=1, keep_policies=True)


def with_policies(run, policies):
    return dataclasses.replace(run, policies=policies)


@pytest.mark.parametrize("which", ["thesis_run", "random_run"])
def test_every_lemma_check_passes_on_real_runs(which, request):
    mdp, run = request.getfixturevalue(which)
    table = theory.lemma_checks(mdp, run, tau_=run.tau)
    assert len(table) == 7
    assert table.passed.all(), table.to_string()
    # the repaired bound covers the cyclic thesis run, not the bounded order of the random run
    traj = theory.trajectory(mdp, run)
    rho = bounds.rho_star(mdp).distribution
    if which == "thesis_run":
        assert theory.block_order(run.tasks, 6, 6).passed and theory.repaired_holds(traj, rho, 6).passed
    else:
        assert not theory.block_order(run.tasks, mdp.n_tasks, mdp.n_tasks).passed


def test_lemma_3_2_holds_with_equality_for_the_exact_step(random_run):
    mdp, run = random_run
    check = theory.lemma_3_2(theory.trajectory(mdp, run))
    assert abs(check.slack) < 1e-10


def test_lemma_3_2_fails_off_the_mirror_step(random_run):
    mdp, run = random_run
    policies = run.policies.copy()
    policies[11] = 0.5 * policies[11] + 0.5 * policies[10]  # half a step at k = 10
    check = theory.lemma_3_2(theory.trajectory(mdp, with_policies(run, policies)))
    assert not check.passed and "k=10" in check.where


def test_lemma_3_3_fails_with_a_wrong_evaluation(random_run):
    mdp, run = random_run
    short = dataclasses.replace(run, policies=run.policies[:20], tasks=run.tasks[:19], steps=run.steps[:19])

    def biased(mdp_, pi):  # Q off by a constant in one action
        V, Q = ipmd.evaluate(mdp_, pi)
        Q = Q.copy()
        Q[:, :, 0] += 0.01
        return V, Q

    assert theory.lemma_3_3(theory.trajectory(mdp, short)).passed
    assert not theory.lemma_3_3(theory.trajectory(mdp, short, evaluator=biased)).passed


def test_lemma_3_4_fails_for_an_ascent_in_the_wrong_direction(random_run):
    mdp, run = random_run
    policies = run.policies.copy()
    _, Q = ipmd.evaluate(mdp, policies[5])
    policies[6] = ipmd.mirror_step(policies[5], -Q[run.tasks[5]], run.steps[5])
    check = theory.lemma_3_4(theory.trajectory(mdp, with_policies(run, policies)))
    assert not check.passed and check.where.split(",")[0] in ("k=5", "k=6")  # into or out of π₆


def test_lemma_3_5_fails_for_a_long_jump(random_run):
    mdp, run = random_run
    policies = run.policies.copy()
    policies[-1] = np.eye(mdp.n_actions)[np.argmin(policies[-2], axis=1)]  # jump to the worst action
    check = theory.lemma_3_5(theory.trajectory(mdp, with_policies(run, policies)))
    assert not check.passed


def test_assumption_1_fails_for_a_starved_task():
    mdp = random_mdp(1, n_tasks=3)
    order = [0, 1] * 10 + [2] * 5
    run = ipmd.ipmd(mdp, 25, 0.5, order=order)
    assert run.tau == 21
    assert not theory.assumption_1(run, 6).passed and theory.assumption_1(run, 21).passed


def test_step_size_sums_hold_up_to_1e6_and_tau_100():
    checks = theory.step_size_sums(k_max=10**6, taus=range(1, 101))
    assert all(c.passed for c in checks), checks
    # tight where expected: Σα_{t+1} − (4√(k+τ+2) − 4√(τ+3)) is 2/√(τ+2) at k = 1
    assert checks[0].slack == pytest.approx(2 / np.sqrt(102), rel=1e-9)


def test_step_size_sums_fail_for_a_constant_step():
    checks = theory.step_size_sums(k_max=1000, taus=[2], step=lambda t, tau_: np.ones_like(t))
    assert not checks[1].passed  # Σ α² = k ≫ 4 + 4 ln(k+τ)


def test_eq_3_5_fails_when_the_policy_jumps(random_run):
    mdp, run = random_run
    traj = theory.trajectory(mdp, run)
    printed, fixed = theory.eq_3_5(traj, 5)
    assert printed.passed and fixed.passed
    policies = run.policies.copy()
    policies[-1] = np.eye(mdp.n_actions)[np.argmin(policies[-2], axis=1)]
    jumped = theory.trajectory(mdp, with_policies(run, policies))
    printed, fixed = theory.eq_3_5(jumped, 5)
    assert not printed.passed and "k−τ=1994" in printed.where
    # the corrected form (one more 1/(1−γ)) needs a bigger lie: steps recorded 100× too small
    understated = dataclasses.replace(jumped, steps=traj.steps / 100)
    assert not any(check.passed for check in theory.eq_3_5(understated, 5))


def conflicting_tasks(gamma=0.5):
    """Two tasks on one state that each want a different action, and a third action that is
    second best for both: π* (for the sum) takes the compromise, each task alone prefers its own."""
    P = np.ones((1, 3, 1))
    R = np.array([[[1.0, 0.0, 0.6]], [[0.0, 1.0, 0.6]]])
    return ipmd.MultiTaskMDP(P, R, gamma, [1.0])


def test_per_task_gaps_can_be_negative():
    """The proof replaces α_{τ_k^i} by α_{k+1} in front of E_ρ*[Vⁱ_* − Vⁱ_{k+1}], which needs that
    gap to be ≥ 0; with conflicting tasks it is not."""
    mdp = conflicting_tasks()
    run = ipmd.ipmd(mdp, 200, steps.theorem(2), keep_policies=True)
    check = theory.per_task_gaps(theory.trajectory(mdp, run), [1.0])
    assert not check.passed and check.slack < -0.05
    same = mdp.with_rewards(np.array([[[1.0, 0.0, 0.6]]] * 2))
    run = ipmd.ipmd(same, 200, steps.theorem(2), keep_policies=True)
    assert theory.per_task_gaps(theory.trajectory(same, run), [1.0]).passed


def test_checks_need_the_iterates():
    mdp = random_mdp(0)
    with pytest.raises(ValueError, match="keep_policies=True"):
        theory.trajectory(mdp, ipmd.ipmd(mdp, 3, 0.5))


# --- which iterate does Theorem 3.6 bound? ----------------------------------------------------

def printed_form_counterexample():
    """An ergodic two-state MDP (every action moves uniformly, so ρ* is uniform), two identical
    tasks paying 1 for action 0, rewards in [0, 1] as §2.3 assumes; π₀ strictly positive but
    bad (0.001 on action 0). Cyclic order: τ = N = 2, γ = 0.5, the theorem's step size."""
    P = np.full((2, 2, 2), 0.5)
    R = np.zeros((2, 2, 2))
    R[:, :, 0] = 1.0
    mdp = ipmd.MultiTaskMDP(P, R, 0.5, [0.5, 0.5])
    pi0 = np.tile([0.001, 0.999], (2, 1))
    return mdp, pi0


def test_printed_max_form_fails_and_best_iterate_form_holds():
    mdp, pi0 = printed_form_counterexample()
    star = bounds.rho_star(mdp)
    np.testing.assert_allclose(star.distribution, [0.5, 0.5])
    gap0, D0 = bounds.problem_terms(mdp, pi0)
    assert gap0 == pytest.approx(2 / (1 - 0.5) * 0.999) and D0 == pytest.approx(np.log(1000))
    run = ipmd.ipmd(mdp.with_rho(star.distribution), 400, steps.theorem(2), pi0=pi0)
    f_star = 2 / (1 - 0.5)  # both tasks collect 1 per step under π*
    errors = theory.iterate_errors(run, f_star)
    first_error = errors["last"].iloc[0]  # f* − f(π₁) ≈ 3.987
    assert first_error > 3.98
    # The printed bound on max_{t ≤ k} drops below f* − f(π₁) ≤ max_{t ≤ k}[...] at k = 23839:
    k_fail = 23_839
    assert bounds.theorem_3_6(2, 2, 0.5, k_fail, gap0, D0) < first_error
    assert bounds.theorem_3_6(2, 2, 0.5, k_fail - 1, gap0, D0) >= first_error
    # ... so Eq. (3.2) as printed is false there; the best iterate is far below every form.
    table = theory.against_bound(errors, 2, 2, 0.5, gap0, D0, forms=("theorem_3_6", "proof_final", "corrected"))
    for form in ("theorem_3_6", "proof_final", "corrected"):
        assert (table[f"{form} − best"] >= 0).all()
    assert errors["best"].iloc[-1] < 1e-9
    assert (table["corrected − best"] >= 0).all()
    repaired = bounds.repaired(2, 2, 0.5, errors.k.to_numpy(), gap0, D0)
    assert (errors["best"].to_numpy() <= repaired).all()  # the proven form holds, and is the smallest
    assert repaired[-1] < table["proof_final"].iloc[-1]
    # and for every larger k the best iterate stays ≤ its value at k = 400 ≤ the bound
    assert errors["best"].iloc[-1] <= bounds.corrected(2, 2, 0.5, 10**12, gap0, D0)


def test_against_bound_checks_columns():
    with pytest.raises(ValueError, match="missing"):
        theory.against_bound(__import__("pandas").DataFrame({"k": [2]}), 2, 2, 0.5, 1, 1)


def test_display_before_summing_holds_on_real_runs_and_fails_when_corrupted():
    mdp = ipmd.gridworld.thesis_tasks(continuing=True)
    star = bounds.rho_star(mdp)
    assert star.informative
    run = ipmd.ipmd(mdp, 600, steps.theorem(6), keep_policies=True)
    assert theory.before_summing(theory.trajectory(mdp, run), star.distribution, 6).passed
    assert theory.repaired_holds(theory.trajectory(mdp, run), star.distribution, 6).passed
    # At γ = 0.99 its slack is thousands; a small γ makes it tight enough to fail.
    small = random_mdp(5, n_tasks=3, n_states=4, n_actions=3, gamma=0.3)
    star = bounds.rho_star(small)
    run = ipmd.ipmd(small, 400, steps.theorem(3), keep_policies=True)
    assert theory.before_summing(theory.trajectory(small, run), star.distribution, 3).passed
    assert theory.repaired_holds(theory.trajectory(small, run), star.distribution, 3).passed
    policies = run.policies.copy()
    policies[301] = 0.97 * np.eye(3)[np.argmin(policies[300], axis=1)] + 0.01  # a bad iterate
    check = theory.before_summing(theory.trajectory(small, with_policies(run, policies)), star.distribution, 3)
    assert not check.passed


def test_checks_scale_with_rewards_beyond_one():
    """Rewards × 20: the chain's allowances scale with B = max |R|, so real runs still pass."""
    mdp = random_mdp(3, n_tasks=3, n_states=6, n_actions=3, gamma=0.5)
    scaled = mdp.with_rewards(20 * mdp.R)
    run = ipmd.ipmd(scaled, 300, steps.theorem(3), keep_policies=True)
    traj = theory.trajectory(scaled, run)
    assert theory.lemma_3_5(traj).passed and all(c.passed for c in theory.eq_3_5(traj, 3))
    star = bounds.rho_star(scaled)
    assert theory.before_summing(traj, star.distribution, 3).passed
    assert theory.repaired_checks(scaled, run, star.distribution).passed.all()  # rewards in [0, 20]
    pmd_run = ipmd.pmd(scaled, 10, 0.1, keep_policies=True)
    with pytest.raises(ValueError, match="incremental run"):
        theory.eq_3_5(theory.trajectory(scaled, pmd_run), 3)


# --- the start-state objective: Φ and D0 under d_ρ^{π*} (docs/theorem_3_6.md, §7) ----------------

def test_visitation_distribution_by_power_series():
    mdp = random_mdp(5, n_tasks=2, n_states=5, n_actions=3, gamma=0.8)
    pi = ipmd.optimal_policy(mdp)
    rho = np.eye(5)[2]
    P = np.einsum("sap,sa->sp", mdp.P, pi)  # dense P (S, A, S')
    series = (1 - 0.8) * sum(0.8**t * rho @ np.linalg.matrix_power(P, t) for t in range(400))
    np.testing.assert_allclose(bounds.visitation_distribution(mdp, pi, rho), series, atol=1e-12)
    stationary = bounds.stationary_distribution(mdp, pi)  # a stationary ρ is its own visitation distribution
    np.testing.assert_allclose(bounds.visitation_distribution(mdp, pi, stationary), stationary, atol=1e-12)
    with pytest.raises(ValueError, match="rho must be a distribution"):
        bounds.visitation_distribution(mdp, pi, np.ones(5))


def test_the_chain_holds_for_the_start_state_with_d_rho_weights():
    mdp = ipmd.gridworld.thesis_tasks()  # ρ = the start state, as the thesis' figures use
    pi_star = ipmd.optimal_policy(mdp)
    weights = bounds.visitation_distribution(mdp, pi_star)
    gap0, D0 = bounds.problem_terms(mdp, weighting="start")
    assert D0 == pytest.approx(np.log(mdp.n_actions), rel=1e-12)  # uniform π₀, deterministic π*
    f_star = mdp.rho @ ipmd.evaluate(mdp, pi_star)[0].sum(axis=0)
    assert gap0 == pytest.approx(f_star - mdp.rho @ ipmd.evaluate(mdp, ipmd.uniform_policy(mdp))[0].sum(axis=0))
    run = ipmd.ipmd(mdp, 120, steps.theorem(6), keep_policies=True)
    table = theory.repaired_checks(mdp, run, mdp.rho, weights=weights)
    assert table.passed.all(), table[~table.passed].to_string()
    traj = theory.trajectory(mdp, run)
    assert theory.visitation_average(traj, mdp.rho).passed
    assert not theory.visitation_average(traj, mdp.rho, weights=mdp.rho).passed  # ρ is not stationary for π*
    with pytest.raises(ValueError, match="weighting must be"):
        bounds.problem_terms(mdp, weighting="uniform")
