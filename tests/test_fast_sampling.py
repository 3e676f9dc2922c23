"""Sampling at speed (issues #12 and #19): TD on one trajectory and on many chains sharing one
table (``td_q(..., chains=M)``), the TD transition shared by Algorithms 2.2 and 2.3, and the
actor-critic's ``record_every``."""

from bisect import bisect_right

import legacy_td
import numpy as np
import pandas as pd
import pytest
from conftest import mdps, random_mdp, random_policy
from hypothesis import given, settings
from hypothesis import strategies as st

import ipmd
from ipmd import experiments, sampling
from ipmd import gridworld as gw
from ipmd.mirror import log_mirror_step
from ipmd.orders import task_sequence


@pytest.fixture(scope="module")
def small():
    return random_mdp(1, n_tasks=2, n_states=4, n_actions=2, gamma=0.8)


def slippery_maze():
    """Sparse layout, two next states per move, an absorbing goal, ρ uniform (s₀ and restarts
    can land on the goal)."""
    return gw.random_mazes(3, 2, density=0.3, seed=4, slip=0.2, gamma=0.8, rho="uniform")


# --- chains = 1 is the algorithm as it was --------------------------------------------------

@settings(max_examples=25)
@given(mdp=mdps(max_tasks=2, max_states=5, max_actions=3), seed=st.integers(0, 2**32 - 1),
       epsilon=st.sampled_from([0.0, 0.1, 1.0]), restart=st.sampled_from(["uniform", "rho"]),
       step=st.sampled_from([None, 0.3, "callable"]), q0=st.booleans())
def test_one_chain_reproduces_the_estimator_before_chains_bit_for_bit(mdp, seed, epsilon, restart, step, q0):
    """The reference is a frozen copy of td_q from before chains= (tests/legacy_td.py)."""
    pi = random_policy(mdp, seed)
    options = dict(epsilon=epsilon, restart=restart, step_size=(lambda n: 1 / (n + 1)) if step == "callable" else step,
                   q0=np.full((mdp.n_states, mdp.n_actions), 0.5) if q0 else None)
    expected, used = legacy_td.td_q(mdp, pi, mdp.n_tasks - 1, 700, seed=seed, **options)
    q, transitions = sampling.td_q(mdp, pi, mdp.n_tasks - 1, 700, seed=seed, chains=1, **options)
    np.testing.assert_array_equal(q, expected)
    assert transitions == used == 700


@pytest.mark.parametrize("make", [lambda: gw.thesis_tasks(0.9), slippery_maze])
def test_one_chain_reproduces_the_estimator_before_chains_on_mazes(make):
    mdp = make()
    pi = random_policy(mdp, 0, floor=0.05)
    for restart in ("uniform", "rho"):
        expected, _ = legacy_td.td_q(mdp, pi, 1, 30_000, seed=7, restart=restart)
        np.testing.assert_array_equal(sampling.td_q(mdp, pi, 1, 30_000, seed=7, restart=restart)[0], expected)


# --- the transition, against a reference written from its documentation ---------------------

def inverse_cdf_table(pi):
    """Row-wise CDFs in the form td_transition documents: +inf from the last positive entry on."""
    cdf = np.cumsum(pi, axis=1)
    for row, p in zip(cdf, pi):
        row[np.flatnonzero(p > 0)[-1]:] = np.inf
    return cdf


def reference_transition(mdp, task, cdf, epsilon, restart, state, draws):
    """td_transition as its docstring states it, with the standard library's bisect and the
    dense P (next states by decreasing probability, ties by index: the support's order)."""
    u_explore, u_action, u_policy, u_next, u_target, u_restart = draws
    A, S = mdp.n_actions, mdp.n_states
    action = min(int(u_action * A), A - 1) if u_explore < epsilon else bisect_right(cdf[state].tolist(), u_policy)
    row = (mdp.P.toarray().reshape(S, A, S) if mdp.is_sparse else mdp.P)[state, action]
    support = sorted(np.flatnonzero(row > 0), key=lambda s: (-row[s], s))
    nxt = support[bisect_right(inverse_cdf_table(row[support][None, :])[0].tolist(), u_next)]
    target = bisect_right(cdf[nxt].tolist(), u_target)
    if not mdp.terminal(task)[nxt]:
        return action, nxt, target, False, nxt
    if restart == "uniform":
        return action, nxt, target, True, min(int(u_restart * S), S - 1)
    return action, nxt, target, True, bisect_right(inverse_cdf_table(mdp.rho[None, :])[0].tolist(), u_restart)


def _check_transition(mdp, task, pi, epsilon, restart, states, draws):
    model = sampling.TransitionModel(mdp, task, restart)
    cdf = inverse_cdf_table(pi)
    for c in range(states.size):
        got = sampling.td_transition(model, cdf, epsilon, int(states[c]), draws[:, c])
        assert got == tuple(int(x) if not isinstance(x, bool) else x
                            for x in reference_transition(mdp, task, cdf, epsilon, restart, int(states[c]),
                                                          draws[:, c].tolist())), c


@settings(max_examples=40)
@given(mdp=mdps(max_tasks=2, max_states=6, max_actions=4), seed=st.integers(0, 2**32 - 1),
       epsilon=st.sampled_from([0.0, 0.3, 1.0]), restart=st.sampled_from(["uniform", "rho"]))
def test_transition_follows_its_documentation(mdp, seed, epsilon, restart):
    """For given uniforms, td_transition (the kernels' transition) is the documented inverse-CDF
    draw: also at ties (uniforms equal to a CDF entry, where bisect_right counts the entry) and for
    policies with zero-probability actions."""
    rng = np.random.default_rng(seed)
    pi = random_policy(mdp, seed)
    pi[rng.random(pi.shape) < 0.3] = 0.0
    pi[np.arange(mdp.n_states), rng.integers(mdp.n_actions, size=mdp.n_states)] += 0.5
    pi /= pi.sum(axis=1, keepdims=True)
    M = 40
    states = rng.integers(mdp.n_states, size=M)
    draws = rng.random((6, M))
    cdf = np.cumsum(pi, axis=1)[states]  # ties: some u_policy exactly on a CDF entry of their state
    tie = rng.random(M) < 0.3
    draws[2, tie] = np.minimum(cdf[tie, rng.integers(mdp.n_actions, size=M)[tie]], np.nextafter(1.0, 0.0))
    _check_transition(mdp, mdp.n_tasks - 1, pi, epsilon, restart, states, draws)


@pytest.mark.parametrize("restart", ["uniform", "rho"])
def test_transition_follows_its_documentation_on_a_maze_with_a_goal(restart):
    mdp = slippery_maze()
    rng = np.random.default_rng(1)
    pi = random_policy(mdp, 1)
    goal = mdp.n_states - 1
    states = np.concatenate((rng.integers(mdp.n_states, size=300), np.full(50, goal)))
    _check_transition(mdp, 0, pi, 0.2, restart, states, rng.random((6, states.size)))


# --- chains > 1: one table, batched updates ----------------------------------------------------

def reference_chains(mdp, pi, task, budget, seed, chains, epsilon=0.1, step=lambda n: n ** -0.7,
                     restart="uniform"):
    """td_q(..., chains=M) as its docstring states it, one plain loop: s₀ of every chain from the
    first M uniforms; per round, chain after chain, six uniforms, a transition and Algorithm 2.2's
    update of the one table."""
    rng = np.random.default_rng(seed)
    S, A = mdp.n_states, mdp.n_actions
    cdf = inverse_cdf_table(pi)
    q, visits = np.zeros((S, A)), np.zeros((S, A), dtype=int)
    rho_cdf = inverse_cdf_table(mdp.rho[None, :])[0].tolist()
    states = [bisect_right(rho_cdf, u) for u in rng.random(chains)]
    for _ in range(budget // chains):
        for c in range(chains):
            s = states[c]
            a, nxt, target, absorbed, after = reference_transition(mdp, task, cdf, epsilon, restart, s,
                                                                   rng.random(6).tolist())
            future = 0.0 if absorbed else q[nxt, target]
            visits[s, a] += 1
            q[s, a] = q[s, a] + step(visits[s, a]) * (mdp.R[task, s, a] + mdp.gamma * future - q[s, a])
            states[c] = after
    return q


@settings(max_examples=15, deadline=None)
@given(mdp=mdps(max_tasks=2, max_states=4, max_actions=3), seed=st.integers(0, 2**32 - 1),
       chains=st.sampled_from([1, 2, 5, 16]), restart=st.sampled_from(["uniform", "rho"]))
def test_chains_follow_their_documentation_bit_for_bit(mdp, seed, chains, restart):
    pi = random_policy(mdp, seed)
    expected = reference_chains(mdp, pi, 0, 400, seed, chains, restart=restart)
    q, used = sampling.td_q(mdp, pi, 0, 400, seed=seed, chains=chains, restart=restart)
    np.testing.assert_array_equal(q, expected)
    assert used == chains * (400 // chains)


def test_chains_are_as_accurate_as_one_trajectory_of_the_same_budget(small):
    """At a fixed budget the shared table sees every transition, so M chains are as accurate as
    one trajectory: the mean over 40 seeds of max |Q̂ − Q| with 16 and 64 chains within 20% of
    one chain's, while the mean of 16 independent chains of 500 transitions (what chains=16 was
    before issue 19) is far worse: its bias does not shrink with the budget."""
    pi = np.random.default_rng(2).dirichlet(np.ones(2), size=4)
    _, Q = ipmd.evaluate(small, pi)

    def error(chains):
        return np.mean([np.abs(sampling.td_q(small, pi, 1, 8_000, seed=s, epsilon=0.2, chains=chains)[0] - Q[1]).max()
                        for s in range(40)])

    one = error(1)
    assert error(16) <= 1.2 * one and error(64) <= 1.2 * one, one
    independent = np.mean([np.abs(np.mean([sampling.td_q(small, pi, 1, 500, seed=100 * s + c, epsilon=0.2)[0]
                                           for c in range(16)], axis=0) - Q[1]).max() for s in range(40)])
    assert independent > 2 * one, (independent, one)


def test_td_meets_the_accuracy_target_on_the_thesis_tasks():
    """Issue 19: thesis tasks at γ = 0.8, a random (Dirichlet) policy, 4 × 10⁶ transitions give
    max |Q̂ − Q| ≤ 0.2, on one trajectory and on 1,000 chains (the mean of 1,000 independent
    chains, the earlier chains=1000, was 1.27 off)."""
    mdp = gw.thesis_tasks(0.8)
    pi = np.random.default_rng(0).dirichlet(np.ones(4), size=mdp.n_states)
    _, Q = ipmd.evaluate(mdp, pi)
    for chains in (1, 1000):
        q, _ = sampling.td_q(mdp, pi, 0, 4_000_000, seed=1, chains=chains)
        assert np.abs(q - Q[0]).max() <= 0.2, chains


def test_chains_converge_to_exact_q(small):
    """16 chains of 20,000 transitions: within 0.02 of Q_π everywhere (one chain of 300,000 is
    held to 0.03 in test_sampling.py; at 20,000 per chain the bias is already below 0.01)."""
    pi = np.random.default_rng(2).dirichlet(np.ones(2), size=4)
    _, Q = ipmd.evaluate(small, pi)
    q, used = sampling.td_q(small, pi, 1, 16 * 20_000, seed=0, epsilon=0.2, chains=16)
    assert used == 16 * 20_000
    assert np.abs(q - Q[1]).max() < 0.02


def test_chains_never_bootstrap_from_an_absorbing_goal():
    """As test_sampling's single-chain test: a non-zero q0 at the goal must not leak into Q."""
    mdp = gw.multitask(2, [[]], goals=[(1, 1)], gamma=0.8)
    pi = ipmd.uniform_policy(mdp)
    _, Q = ipmd.evaluate(mdp, pi)
    q, _ = sampling.td_q(mdp, pi, 0, 400_000, seed=0, q0=np.ones((4, 4)), restart="rho", chains=16)
    goal = gw.state_of(1, 1, 2)
    np.testing.assert_allclose(np.delete(q, goal, axis=0), np.delete(Q[0], goal, axis=0), atol=0.02)


# --- chains: the budget and the argument ----------------------------------------------------------

def one_state_mdp():
    """One state, one action, reward 1, γ = 0.5: with step 1, L TD updates give
    Q = 1 + 0.5 + … + 0.5^(L−1) = 2(1 − 2^−L), so Q tells how many updates the table had."""
    return ipmd.MultiTaskMDP(np.ones((1, 1, 1)), np.ones((1, 1, 1)), 0.5, [1.0])


@settings(max_examples=30)
@given(chains=st.integers(1, 64), per_chain=st.integers(1, 24), extra=st.integers(0, 63),
       step=st.sampled_from([1.0, "callable"]))
def test_the_budget_counts_the_transitions_of_all_chains(chains, per_chain, extra, step):
    extra = extra % chains
    budget = chains * per_chain + extra
    step_size = (lambda n: 1.0) if step == "callable" else step
    q, transitions = sampling.td_q(one_state_mdp(), np.ones((1, 1)), 0, budget, seed=0, chains=chains,
                                   step_size=step_size)
    # One state, one action: the draws change nothing, so M chains of L rounds on one table are one
    # trajectory of M·L updates, whose Q is 2(1 − 2^−M·L) with step 1 (exactly 2 from M·L = 54 on).
    used = chains * (budget // chains)
    one, _ = sampling.td_q(one_state_mdp(), np.ones((1, 1)), 0, used, seed=1, step_size=step_size)
    assert q[0, 0] == one[0, 0]
    if used < 20:
        assert -np.log2(1 - q[0, 0] / 2) == pytest.approx(used, abs=1e-6)
    assert transitions == used <= budget


def test_sample_based_ipmd_counts_the_transitions_of_all_chains(small):
    run = ipmd.ipmd(small, 6, 0.5, q_estimator="td", q_budget=10_001, estimator_options={"chains": 4}, seed=0)
    np.testing.assert_array_equal(run.samples, 10_000 * np.arange(1, 7))


@pytest.mark.parametrize("chains, error, message", [
    (0, ValueError, "chains must be a positive integer, got 0"),
    (-3, ValueError, "chains must be a positive integer, got -3"),
    (2.0, TypeError, "chains must be a positive integer, got 2.0"),
    ("4", TypeError, "chains must be a positive integer, got '4'"),
    (True, TypeError, "chains must be a positive integer, got True"),
    (None, TypeError, "chains must be a positive integer, got None"),
    (101, ValueError, "chains = 101 exceeds budget = 100"),
])
def test_bad_chains_are_refused(small, chains, error, message):
    with pytest.raises(error, match=message):
        sampling.td_q(small, ipmd.uniform_policy(small), 0, 100, chains=chains)


def test_numpy_integer_chains_are_accepted(small):
    pi = ipmd.uniform_policy(small)
    a = sampling.td_q(small, pi, 0, 400, seed=1, chains=np.int64(4))
    b = sampling.td_q(small, pi, 0, 400, seed=1, chains=4)
    np.testing.assert_array_equal(a[0], b[0])


def test_chains_need_memory_the_machine_has(small):
    with pytest.raises(ValueError, match="td_q with chains = 10000000000 would need"):
        sampling.td_q(small, ipmd.uniform_policy(small), 0, 10**12, chains=10**10)


# --- the actor-critic: Algorithm 2.3 as printed, and what it records ---------------------------

def eager_actor_critic(mdp, iterations, step, seed, epsilon=0.0, restart="uniform"):
    """Algorithm 2.3 as printed, written independently: the mirror step of Eq. (2.4) over every
    state at every iteration with ipmd.mirror.log_mirror_step, f by ipmd.objective, the same
    stream of uniforms (the order, s₀, then six per transition) and the default critic step
    n^(−0.7). Returns f(π_1), …, f(π_K) and π_0, …, π_K."""
    rng = np.random.default_rng(seed)
    tasks = task_sequence("cyclic", mdp.n_tasks, iterations, rng)
    S, A, N = mdp.n_states, mdp.n_actions, mdp.n_tasks
    dense = mdp.dense() if mdp.is_sparse else mdp
    flat = dense.P.reshape(S * A, S)
    order = np.argsort(-flat, axis=1, kind="stable")  # next states likeliest first, as the package orders them

    def draw(probabilities, u):
        cdf = np.cumsum(probabilities)
        cdf[len(cdf) - 1 - int(np.argmax(probabilities[::-1] > 0)):] = np.inf
        return bisect_right(cdf.tolist(), u)

    terminal = [mdp.absorbing & np.all(mdp.R[i] == 0, axis=1) for i in range(N)]
    critics, visits = np.zeros((N, S, A)), np.zeros((N, S, A), dtype=int)
    log_pi = np.log(ipmd.uniform_policy(mdp))
    pi, policies, f = np.exp(log_pi), [np.exp(log_pi)], []
    state = draw(mdp.rho, rng.random())
    for k, u in enumerate(rng.random((iterations, 6))):
        i = tasks[k]
        a = min(int(u[1] * A), A - 1) if u[0] < epsilon else draw(pi[state], u[2])
        row = order[state * A + a]
        nxt = int(row[draw(flat[state * A + a][row], u[3])])
        target = draw(pi[nxt], u[4])
        q_k = critics[i].copy()
        visits[i, state, a] += 1
        future = 0.0 if terminal[i][nxt] else critics[i, nxt, target]
        td_error = mdp.R[i, state, a] + mdp.gamma * future - critics[i, state, a]
        critics[i, state, a] += visits[i, state, a] ** -0.7 * td_error
        log_pi, pi = log_mirror_step(log_pi, q_k, step)
        f.append(ipmd.objective(mdp, pi))
        policies.append(pi)
        if terminal[i][nxt]:
            nxt = min(int(u[5] * S), S - 1) if restart == "uniform" else draw(mdp.rho, u[5])
        state = nxt
    return np.array(f), np.array(policies)


@pytest.mark.parametrize("make, epsilon, restart", [
    (lambda: random_mdp(2, n_tasks=2, n_states=5, n_actions=3, gamma=0.8), 0.3, "uniform"),
    (lambda: random_mdp(3, n_tasks=3, n_states=4, n_actions=2, gamma=0.9), 0.0, "uniform"),
    (slippery_maze, 0.2, "rho"),
    (lambda: gw.multitask(3, [[(1, 1)], []], goals=[(2, 2)], gamma=0.8), 0.1, "uniform"),
])
def test_actor_critic_is_algorithm_2_3_as_printed(make, epsilon, restart):
    mdp = make()
    f, policies = eager_actor_critic(mdp, 1500, 0.4, seed=5, epsilon=epsilon, restart=restart)
    run = ipmd.actor_critic(mdp, 1500, 0.4, seed=5, epsilon=epsilon, restart=restart, record_every=1,
                            keep_policies=True)
    np.testing.assert_allclose(run.objective, f, rtol=0, atol=1e-10)
    np.testing.assert_allclose(run.policies, policies, rtol=0, atol=1e-10)
    np.testing.assert_allclose(run.policy, policies[-1], rtol=0, atol=1e-10)


@settings(max_examples=20)
@given(iterations=st.integers(1, 300), record_every=st.integers(1, 400))
def test_record_every_records_every_rth_transition_and_the_last(iterations, record_every):
    mdp = random_mdp(0, n_tasks=2, n_states=3, n_actions=2, gamma=0.7)
    every = ipmd.actor_critic(mdp, iterations, 0.3, seed=1, epsilon=0.2, record_every=1)
    run = ipmd.actor_critic(mdp, iterations, 0.3, seed=1, epsilon=0.2, record_every=record_every)
    expected = list(range(record_every, iterations + 1, record_every))
    if not expected or expected[-1] != iterations:
        expected.append(iterations)
    assert run.recorded.tolist() == run.updates.tolist() == expected
    assert run.samples.tolist() == run.q_evaluations.tolist() == expected  # one transition per iteration
    assert run.iterations == iterations and run.tasks.shape == run.steps.shape == (iterations,)
    # recording does not change the run: the same trajectory and policies
    np.testing.assert_array_equal(run.objective, every.objective[np.array(expected) - 1])
    np.testing.assert_array_equal(run.policy, every.policy)
    np.testing.assert_array_equal(every.recorded, np.arange(1, iterations + 1))
    frame = run.to_frame(optimum=ipmd.optimal_objective(mdp))
    assert frame.k.tolist() == [k - 1 for k in expected]
    np.testing.assert_array_equal(frame.task, run.tasks[frame.k])
    np.testing.assert_array_equal(frame.error, ipmd.optimal_objective(mdp) - run.objective)


def test_recorded_objectives_are_f_of_the_recorded_policies(small):
    run = ipmd.actor_critic(small, 500, 0.5, seed=3, epsilon=0.1, record_every=37, keep_policies=True)
    exact = [ipmd.objective(small, run.policies[k]) for k in run.recorded]
    np.testing.assert_allclose(run.objective, exact, rtol=0, atol=1e-12)
    assert run.objective_with_start.shape == (1 + len(run.recorded),)


def test_the_sweeps_grid_records_at_most_ten_thousand_evaluations(small):
    from ipmd.solvers.actor_critic import grid_record_every

    short = ipmd.actor_critic(small, 10_000, 0.2, seed=0, epsilon=0.2, record_every=grid_record_every(10_000))
    np.testing.assert_array_equal(short.recorded, np.arange(1, 10_001))  # every iteration up to K = 10⁴
    run = ipmd.actor_critic(small, 25_001, 0.2, seed=0, epsilon=0.2, record_every=grid_record_every(25_001))
    assert run.recorded.size <= 10_000 and run.recorded[-1] == 25_001
    assert set(np.diff(run.recorded[:-1])) == {3}  # ⌈25,001 / 10⁴⌉
    default = ipmd.actor_critic(small, 25_001, 0.2, seed=0, epsilon=0.2)  # J = 6 records, spaced in log k
    assert default.recorded.tolist() == [1, 7, 57, 435, 3_298, 25_001]  # ⌊25,001^(j/5)⌋, j = 0…5, by hand


def test_a_sweep_records_the_actor_critic_grid(tmp_path):
    """K = 10,010: f is recorded every ⌈K/10⁴⌉ = 2 transitions; the sweep's k, transitions and
    k_to_target lie on that grid, and record = "log" thins the grid."""
    spec = {"name": "grid", "seeds": 1, "record": "all", "targets": [0.5],
            "problem": {"tasks": "maze:side=3,tasks=2,seed=0", "gamma": 0.8},
            "solver": {"method": "actor_critic", "step": "constant:0.2", "iterations": 10_010, "epsilon": 0.3}}
    results = experiments.sweep(spec, tmp_path / "all", progress=False)
    assert results.k.tolist() == list(range(2, 10_011, 2))
    assert (results.transitions == results.k).all()
    run = pd.read_parquet(tmp_path / "all" / "runs.parquet").iloc[0]
    above = np.flatnonzero(results.error.to_numpy() > 0.5 * (run.optimum - run.objective0))
    # the first k of the grid from which the error stays below half the initial error
    assert run["k_to_0.5"] == results.k.iloc[above[-1] + 1 if above.size else 0]
    logged = experiments.sweep({**spec, "record": "log"}, tmp_path / "log", progress=False)
    assert set(logged.k) <= set(results.k) and logged.k.iloc[-1] == 10_010 and len(logged) < 300


@pytest.mark.parametrize("record_every, error, message", [
    (0, ValueError, "record_every must be >= 1, got 0"),
    (-2, ValueError, "record_every must be >= 1, got -2"),
    (2.5, TypeError, "record_every must be an integer, got 2.5"),
    (True, TypeError, "record_every must be an integer, got True"),
    ("10", TypeError, "record_every must be an integer, got '10'"),
])
def test_bad_record_every_is_refused(small, record_every, error, message):
    with pytest.raises(error, match=message):
        ipmd.actor_critic(small, 10, 0.5, record_every=record_every)


def test_steps_that_would_overflow_the_log_policy_are_refused(small):
    with pytest.raises(ValueError, match="step sizes too large for the actor-critic"):
        ipmd.actor_critic(small, 10, 1e299)
    run = ipmd.actor_critic(small, 10, 1e290, seed=0)  # large, still finite: a greedy step
    assert np.all(np.isfinite(run.log_policy)) and np.all(np.isfinite(run.objective))


def test_run_errors_follow_the_recorded_updates(small):
    run = ipmd.actor_critic(small, 50, 0.5, seed=0, record_every=20)
    frame = ipmd.analysis.run_errors(run, ipmd.optimal_objective(small), "ac", 0)
    assert frame.x.tolist() == [20, 40, 50]


def test_the_largest_budget_fits_the_kernels_integer_type(small):
    """td_q refuses budgets above 2**63 − 1 (issue 29: 10**30 failed inside numba with a
    TypingError); the largest it accepts types in the kernel: with a step table of 1024 + 1
    entries the kernel stops after the rounds that fit, and hands back control."""
    from ipmd._core import compiled

    model = sampling.TransitionModel(small, 0)
    next_states, next_cdf, terminal, rho_cdf = model.flat
    pi_cdf = np.cumsum(ipmd.uniform_policy(small), axis=1)
    pi_cdf[:, -1] = np.inf
    q = compiled.sequence(np.zeros(small.n_states * small.n_actions))
    visits = compiled.sequence(np.zeros(small.n_states * small.n_actions, dtype=np.int64), np.int64)
    steps = compiled.sequence(np.full(1025, 0.5))
    states = compiled.sequence(np.zeros(1, dtype=np.int64), np.int64)
    rng = np.random.default_rng(0)
    with compiled.uniforms(rng) as stream:
        done, most = compiled.td_chains(q, visits, steps, compiled.sequence(small.R[0]), small.gamma, 0.1,
                                        compiled.sequence(pi_cdf), small.n_actions, next_states, next_cdf, model.width,
                                        terminal, rho_cdf, small.n_states, True, states,
                                        sampling.estimators.MAX_BUDGET, stream, 0)
    assert most == 1024 and 1024 <= done <= 1024 * small.n_states * small.n_actions
    assert int(np.sum(compiled.array(visits, np.int64))) == done
