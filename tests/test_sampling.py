import math

import numpy as np
import pytest
from conftest import random_mdp

import ipmd
from ipmd import gridworld as gw
from ipmd import sampling, steps


@pytest.fixture(scope="module")
def small():
    return random_mdp(1, n_tasks=2, n_states=4, n_actions=2, gamma=0.8)


def test_simulator_matches_P_and_R(small):
    sim = ipmd.sampling.Simulator(small, task=1, seed=0)
    n = 4000
    for s in range(small.n_states):
        for a in range(small.n_actions):
            counts = np.zeros(small.n_states)
            for _ in range(n):
                sim.reset(options={"state": s})
                nxt, reward, terminated, truncated, info = sim.step(a)
                counts[nxt] += 1
                assert reward == small.R[1, s, a] and not truncated and info == {}
            p = small.P[s, a]
            standard_error = np.sqrt(p * (1 - p) / n) + 1e-12
            assert np.all(np.abs(counts / n - p) <= 5 * standard_error + 1e-9)


def test_simulator_episode_conventions():
    mdp = gw.thesis_tasks(0.9)
    sim = sampling.Simulator(mdp, task=0, seed=1, max_steps=3)
    state, info = sim.reset()
    assert state == 0 and info == {}
    *_, truncated, _ = sim.step(0)
    assert not truncated
    sim.step(0)
    assert sim.step(0)[3]  # truncated after max_steps
    sim.reset(options={"state": gw.state_of(9, 8)})
    nxt, reward, terminated, _, _ = sim.step(1)  # down into the goal
    assert nxt == gw.state_of(9, 9) and reward == 1.0 and terminated


def test_simulator_errors(small):
    with pytest.raises(ValueError, match=r"task must lie in \[0, 1\]"):
        sampling.Simulator(small, task=2)
    sim = sampling.Simulator(small)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(0)
    sim.reset()
    with pytest.raises(ValueError, match=r"action must lie in \[0, 1\]"):
        sim.step(5)
    with pytest.raises(TypeError, match="action must be an integer"):
        sim.step(0.5)


def test_gymnasium_adapter(small):
    gymnasium = pytest.importorskip("gymnasium")
    env = sampling.as_gymnasium(sampling.Simulator(small, task=0, seed=3))
    assert isinstance(env, gymnasium.Env) and env.action_space.n == 2 and env.observation_space.n == 4
    state, _ = env.reset(seed=3)
    assert env.observation_space.contains(state)
    assert len(env.step(1)) == 5


@pytest.mark.parametrize("horizon", [None, 40])
def test_monte_carlo_is_unbiased(small, horizon):
    """Mean over 40 seeds within 4 standard errors of the exact Q for every (s, a); the
    truncated version within 4 SE plus its bias bound γᴴ/(1−γ)."""
    pi = np.random.default_rng(0).dirichlet(np.ones(2), size=4)
    _, Q = ipmd.evaluate(small, pi)
    estimates = np.array([sampling.monte_carlo_q(small, pi, 0, 20_000, seed=s, horizon=horizon)[0] for s in range(40)])
    standard_error = estimates.std(axis=0, ddof=1) / np.sqrt(40)
    bias = 0.0 if horizon is None else sampling.truncation_bias_bound(small.gamma, horizon)
    assert np.all(np.abs(estimates.mean(axis=0) - Q[0]) <= 4 * standard_error + bias)


def test_monte_carlo_error_shrinks_like_one_over_sqrt_m(small):
    pi = ipmd.uniform_policy(small)
    _, Q = ipmd.evaluate(small, pi)
    horizon = 60
    rounds = np.array([2, 8, 32, 128])
    rmse = []
    for m in rounds:
        budget = m * small.n_states * small.n_actions * horizon
        errors = [sampling.monte_carlo_q(small, pi, 1, int(budget), seed=s, horizon=horizon)[0] - Q[1]
                  for s in range(30)]
        rmse.append(np.sqrt(np.mean(np.square(errors))))
    slope = np.polyfit(np.log(rounds), np.log(rmse), 1)[0]
    assert -0.62 < slope < -0.38


def test_monte_carlo_respects_the_budget(small):
    pi = ipmd.uniform_policy(small)
    for horizon in (None, 7):
        _, used = sampling.monte_carlo_q(small, pi, 0, 5_000, seed=0, horizon=horizon)
        assert 0 < used <= 5_000


def test_td_converges_on_a_small_mdp(small):
    pi = np.random.default_rng(2).dirichlet(np.ones(2), size=4)
    _, Q = ipmd.evaluate(small, pi)
    q, used = sampling.td_q(small, pi, 1, 300_000, seed=0, epsilon=0.2)
    assert used == 300_000
    assert np.abs(q - Q[1]).max() < 0.03


def test_td_converges_on_a_thesis_task_at_gamma_0_9():
    mdp = gw.thesis_tasks(0.9)
    pi = ipmd.uniform_policy(mdp)
    _, Q = ipmd.evaluate(mdp, pi)
    q, _ = sampling.td_q(mdp, pi, 0, 1_500_000, seed=0, epsilon=0.1)
    error = np.abs(q - Q[0])
    assert error.mean() < 0.03 and error.max() < 0.15


def test_sample_based_ipmd_gets_close_to_the_optimum(small):
    f_star = ipmd.optimal_objective(small)
    exact = ipmd.ipmd(small, 200, steps.theorem(2))
    for estimator, options in (("monte_carlo", None), ("monte_carlo", {"horizon": 60}), ("td", {"epsilon": 0.2})):
        run = ipmd.ipmd(small, 200, steps.theorem(2), q_estimator=estimator, q_budget=20_000,
                        estimator_options=options, seed=0)
        assert run.samples[-1] <= 200 * 20_000 and np.all(np.diff(run.samples) > 0)
        assert f_star - run.objective[-1] < (f_star - exact.objective[-1]) + 0.02, estimator
    assert "samples" in run.to_frame().columns


def test_actor_critic_converges_with_exploration_and_stalls_without():
    """As printed (a_k ∼ π_k, no exploration) the actor-critic locks in: actions it stops
    sampling keep stale critic values. With ε = 0.3 exploration it reaches f*. Over six seeds:
    with exploration the median error after 30,000 transitions is 0 to 1e-6 and none is above
    0.01; as printed the median error after 3,000 stays above 0.3 (it no longer moves by then)."""
    mdp = random_mdp(2, n_tasks=2, n_states=5, n_actions=3, gamma=0.8)
    f_star = ipmd.optimal_objective(mdp)
    explored = [ipmd.actor_critic(mdp, 30_000, steps.constant(0.1), seed=seed, epsilon=0.3, record_every=30_000)
                for seed in range(6)]
    errors = np.array([f_star - run.objective[-1] for run in explored])
    assert np.median(errors) < 1e-6 and errors.max() < 0.01, errors
    np.testing.assert_array_equal(explored[0].samples, [30_000])
    as_printed = [f_star - ipmd.actor_critic(mdp, 3_000, steps.constant(0.1), seed=seed).objective[-1]
                  for seed in range(6)]
    assert np.median(as_printed) > 0.3, as_printed


def test_sampling_is_reproducible(small):
    pi = ipmd.uniform_policy(small)
    for estimator in (sampling.monte_carlo_q, sampling.td_q):
        a, b = estimator(small, pi, 0, 3_000, seed=4)[0], estimator(small, pi, 0, 3_000, seed=4)[0]
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, estimator(small, pi, 0, 3_000, seed=5)[0])
    runs = [ipmd.ipmd(small, 20, 0.5, q_estimator="td", q_budget=2_000, seed=9) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].objective, runs[1].objective)
    runs = [ipmd.actor_critic(small, 200, 0.5, seed=9, epsilon=0.1) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].objective, runs[1].objective)


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda m, p: sampling.monte_carlo_q(m, p, 0, 0), ValueError, "budget must be >= 1"),
        (lambda m, p: sampling.monte_carlo_q(m, p, 0, 2.5), TypeError, "budget must be an integer"),
        (lambda m, p: sampling.monte_carlo_q(m, p, 0, 10, horizon=5), ValueError, "smaller than one rollout"),
        (lambda m, p: sampling.monte_carlo_q(m, p, 0, 3), ValueError, "too small for one rollout"),
        (lambda m, p: sampling.monte_carlo_q(m, p, 0, 100, horizon=0), ValueError, "horizon must be a positive"),
        (lambda m, p: sampling.td_q(m, p, 0, 100, epsilon=1.5), ValueError, r"epsilon must lie in \[0, 1\]"),
        (lambda m, p: sampling.td_q(m, p, 0, 100, epsilon=-0.1), ValueError, r"epsilon must lie in \[0, 1\]"),
        (lambda m, p: sampling.td_q(m, p, 0, -5), ValueError, "budget must be >= 1"),
        (lambda m, p: sampling.td_q(m, p, 0, 100, step_size=2.0), ValueError, r"step_size must lie in \(0, 1\]"),
        (lambda m, p: sampling.td_q(m, p, 0, 100, restart="never"), ValueError, "restart must be"),
        (lambda m, p: sampling.td_q(m, p, 7, 100), ValueError, "task must lie in"),
        (lambda m, p: ipmd.ipmd(m, 5, 0.5, q_estimator="oracle", q_budget=100), ValueError,
         "q_estimator must be one of"),
        (lambda m, p: ipmd.ipmd(m, 5, 0.5, q_estimator=42, q_budget=100), TypeError, "q_estimator must be a name"),
        (lambda m, p: ipmd.ipmd(m, 5, 0.5, q_estimator="td"), ValueError, "q_estimator needs q_budget"),
        (lambda m, p: ipmd.ipmd(m, 5, 0.5, q_budget=100), ValueError, "need a q_estimator"),
        (lambda m, p: ipmd.ipmd(m, 5, 0.5, q_estimator="td", q_budget=0), ValueError, "budget must be >= 1"),
        (lambda m, p: ipmd.actor_critic(m, 5, 0.5, epsilon=2), ValueError, r"epsilon must lie in \[0, 1\]"),
        (lambda m, p: ipmd.actor_critic(m, 5, 0.5, critic_step=0.0), ValueError, r"critic_step must lie in \(0, 1\]"),
        (lambda m, p: ipmd.actor_critic(m, 0, 0.5), ValueError, "iterations must be >= 1"),
    ],
)
def test_bad_sampling_input(small, call, error, message):
    with pytest.raises(error, match=message):
        call(small, ipmd.uniform_policy(small))


def test_monte_carlo_is_unbiased_at_the_smallest_budgets():
    """The number of rounds is fixed before any length is drawn; keeping the rounds that fit
    after drawing would favour short rollouts (at budget 8 here: Q ≈ [0.88, 1.89] for [1, 2]).
    Budgets that could be exceeded with probability > 1e-9 are refused; at the smallest
    accepted budget the estimate is unbiased."""
    P = np.array([[[0.5, 0.5]], [[0.5, 0.5]]])
    mdp = ipmd.MultiTaskMDP(P, [[[0.0], [1.0]]], 0.5, [0.5, 0.5])
    pi = np.ones((2, 1))
    _, Q = ipmd.evaluate(mdp, pi)
    for budget in (8, 16):
        with pytest.raises(ValueError, match="too small for one rollout"):
            sampling.monte_carlo_q(mdp, pi, 0, budget, seed=0)
    budget = 17
    while True:
        try:
            sampling.monte_carlo_q(mdp, pi, 0, budget, seed=0)
            break
        except ValueError:
            budget += 1
    estimates = np.array([sampling.monte_carlo_q(mdp, pi, 0, budget, seed=s)[0] for s in range(6000)])
    standard_error = estimates.std(axis=0, ddof=1) / np.sqrt(len(estimates))
    assert np.all(np.abs(estimates.mean(axis=0) - Q[0]) <= 4 * standard_error), budget


def test_td_does_not_bootstrap_from_an_absorbing_goal():
    """Q_π is 0 at a state absorbing with reward 0; TD must not bootstrap from its table entry
    (which a non-zero q0 would leave wrong forever, since it is never updated there)."""
    mdp = gw.multitask(2, [[]], goals=[(1, 1)], gamma=0.8)
    pi = ipmd.uniform_policy(mdp)
    _, Q = ipmd.evaluate(mdp, pi)
    q, _ = sampling.td_q(mdp, pi, 0, 200_000, seed=0, q0=np.ones((4, 4)), restart="rho")
    goal = gw.state_of(1, 1, 2)
    np.testing.assert_allclose(np.delete(q, goal, axis=0), np.delete(Q[0], goal, axis=0), atol=0.02)


# --- integers beyond int64 and extreme discounts (issue 29) ------------------------------------------

BEYOND_INT64 = r"budget must be at most 2\*\*63 - 1 = 9223372036854775807 \(transitions are counted in int64\)"


@pytest.mark.parametrize("call", [
    lambda m, p: sampling.td_q(m, p, 0, 10**30),  # a numba TypingError before issue 29
    lambda m, p: sampling.td_q(m, p, 0, 2**63),
    lambda m, p: sampling.td_q(m, p, 0, 10**30, chains=4),
    lambda m, p: sampling.td_q(m, p, 0, np.uint64(2**63)),
    lambda m, p: sampling.monte_carlo_q(m, p, 0, 10**30, horizon=10**25),  # rollouts would fit in memory
    lambda m, p: sampling.monte_carlo_q(m, p, 0, 2**63),
    lambda m, p: sampling.monte_carlo_rounds(10**400, 0.5, 1),  # "int too large to convert to float" before
    lambda m, p: ipmd.ipmd(m, 2, 0.5, q_estimator="td", q_budget=10**30),
])
def test_budgets_beyond_int64_are_refused_by_name(small, call):
    with pytest.raises(ValueError, match=BEYOND_INT64):
        call(small, ipmd.uniform_policy(small))


def test_the_largest_budget_is_accepted_by_the_check():
    assert sampling.estimators.check_budget(2**63 - 1) == 2**63 - 1 == np.iinfo(np.int64).max
    assert sampling.estimators.check_budget(np.int64(2**63 - 1)) == 2**63 - 1
    with pytest.raises(TypeError, match="budget must be an integer"):
        sampling.estimators.check_budget(1e30)


def test_monte_carlo_rounds_with_more_pairs_than_any_float():
    """n_pairs = 10⁴⁰⁰ raised "int too large to convert to float"; not one round fits."""
    with pytest.raises(ValueError, match="budget 1000000 is too small for one rollout per"):
        sampling.monte_carlo_rounds(10**6, 0.5, 10**400)
    with pytest.raises(ValueError, match="smaller than one rollout of horizon 3"):
        sampling.monte_carlo_rounds(10**6, 0.5, 10**400, horizon=3)


@pytest.mark.filterwarnings("error")
def test_a_discount_below_rounding_gives_rollouts_of_one_step():
    """γ = 1e-300: 1 − γ rounds to 1, every geometric length is 1 and Q = R exactly. The Chernoff
    bound took log(0) (a warning, then "too small for one rollout") before issue 29."""
    assert sampling.monte_carlo_rounds(1000, 1e-300, 7) == 1000 // 7  # every rollout is one transition
    rng = np.random.default_rng(3)
    P = rng.dirichlet(np.ones(3), size=(3, 2))
    R = rng.random((1, 3, 2))
    mdp = ipmd.MultiTaskMDP(P, R, 1e-300, np.full(3, 1 / 3))
    q, used = sampling.monte_carlo_q(mdp, ipmd.uniform_policy(mdp), 0, 600, seed=0)
    np.testing.assert_allclose(q, R[0], rtol=1e-13)  # the mean of 100 equal returns: R up to rounding
    assert used == 600


def chernoff_mp(n, p, budget):
    """min over θ ∈ (0, −ln(1−p)) of exp(−θ(budget+1))·(p e^θ/(1 − (1−p)e^θ))ⁿ, the Chernoff bound
    on P(L₁ + … + L_n > budget) for L ∼ Geometric(p), by golden-section search on its logarithm
    (convex in θ), in mpmath at 40 digits."""
    import mpmath

    with mpmath.workdps(40):
        p = mpmath.mpf(p)
        if p == 1:
            return mpmath.mpf(0 if n <= budget else 1)

        def log_bound(theta):
            return -theta * (budget + 1) + n * (mpmath.log(p) + theta - mpmath.log(1 - (1 - p) * mpmath.exp(theta)))

        low, high = mpmath.mpf(0), -mpmath.log(1 - p)
        ratio = (mpmath.sqrt(5) - 1) / 2
        for _ in range(200):
            a, b = high - ratio * (high - low), low + ratio * (high - low)
            low, high = (low, b) if log_bound(a) < log_bound(b) else (a, high)
        return mpmath.exp(min(log_bound((low + high) / 2), mpmath.mpf(0)))


@pytest.mark.parametrize("budget, gamma, n_pairs", [(1_125_635_829_858_195, 1 - 1e-12, 1), (10**9, 0.9999, 7),
                                                    (5000, 0.9, 12)])
def test_monte_carlo_rounds_keep_the_budget_with_the_stated_probability(budget, gamma, n_pairs):
    """At γ = 1 − 10⁻¹² the Chernoff bound lost digits to cancellation: 917 rounds were taken for
    safe where their bound is 1.08·10⁻⁹ (issue 29). The rounds chosen meet both conditions of
    the docstring, by an independent Chernoff bound, and one more round misses one of them."""
    rounds = sampling.monte_carlo_rounds(budget, gamma, n_pairs)
    assert rounds * n_pairs <= budget * (1 - gamma)
    assert chernoff_mp(rounds * n_pairs, 1 - gamma, budget) <= 1e-9
    more = (rounds + 1) * n_pairs
    assert more > budget * (1 - gamma) or chernoff_mp(more, 1 - gamma, budget) > 1e-9 * (1 - 1e-3)


@pytest.mark.filterwarnings("error")
def test_truncation_bias_bound_at_extreme_arguments():
    """γᴴ with H = 10⁴⁰⁰ raised OverflowError; it underflows to 0. A bound beyond float64 is +inf."""
    assert sampling.truncation_bias_bound(0.5, 10**400) == 0.0
    assert sampling.truncation_bias_bound(1 - 2**-53, 10**400, 1e300) == 0.0
    assert sampling.truncation_bias_bound(0.5, 0, 1e308) == math.inf  # 2·10³⁰⁸ > the largest float64
    assert sampling.truncation_bias_bound(0.5, 1, 1e308) == 1e308  # exactly: 0.5·1e308/0.5
    # γᴴ below the smallest normal float64 (0.5¹¹⁰⁰ underflows to 0) with a large r_max, and a
    # subnormal r_max: the value in mpmath, not 0 or a value that lost its digits
    import mpmath

    with mpmath.workdps(60):
        for gamma, horizon, r_max in [(0.5, 1100, 1e300), (0.999999999999, 2025, 5e-324)]:
            g = mpmath.mpf(gamma)
            expected = float(g**horizon * mpmath.mpf(r_max) / (1 - g))
            assert expected > 0
            assert sampling.truncation_bias_bound(gamma, horizon, r_max) == pytest.approx(expected, rel=1e-12)
