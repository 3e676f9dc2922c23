"""Bad input gets a clear error naming the argument; no NaN, no traceback, no half-written file.

One table of API cases (exception type and a fragment of the message), one of command-line
cases (exit status 2 and a single stderr line), then the atomic writes, the stamps and Ctrl-C.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import random_mdp

import ipmd
from ipmd import bounds, orders, sampling, steps, theory
from ipmd.cli import main

ROOT = Path(__file__).parents[1]
P2 = np.full((2, 2, 2), 0.5)
R1 = np.zeros((1, 2, 2))
RHO = [0.5, 0.5]


def small():
    return random_mdp(0, n_tasks=2, n_states=3, n_actions=2)


def pi_small():
    return ipmd.uniform_policy(small())


def nan_estimator(mdp, pi, task, budget, seed=None):
    return np.full((mdp.n_states, mdp.n_actions), np.nan), budget


def wrong_shape_estimator(mdp, pi, task, budget, seed=None):
    return np.zeros((mdp.n_states + 1, mdp.n_actions)), budget


def scalar_estimator(mdp, pi, task, budget, seed=None):
    return 0.0


def overspending_estimator(mdp, pi, task, budget, seed=None):
    return np.zeros((mdp.n_states, mdp.n_actions)), budget + 1


def ended_simulator(max_steps=None):
    simulator = sampling.Simulator(small(), 0, seed=0, max_steps=max_steps)
    simulator.reset()
    return simulator


def truncated_then_step():
    simulator = ended_simulator(max_steps=1)
    simulator.step(0)
    simulator.step(0)


def terminated_then_step():
    mdp = ipmd.gridworld.multitask(2, [[]], goals=[(1, 0)], start=(0, 0))
    simulator = sampling.Simulator(mdp, 0, seed=0)
    simulator.reset()
    _, _, terminated, _, _ = simulator.step(2)  # right, into the goal
    assert terminated
    simulator.step(0)


API_CASES = [
    # the MDP
    (lambda: ipmd.MultiTaskMDP(P2, R1 + 1j, 0.9, RHO), TypeError, "R must be an array of real numbers, got complex"),
    (lambda: ipmd.MultiTaskMDP(P2.astype(str), R1, 0.9, RHO), TypeError,
     "P must be an array of real numbers, got strings"),
    (lambda: ipmd.MultiTaskMDP(P2 > 0, R1, 0.9, RHO), TypeError, "P must be an array of real numbers, got booleans"),
    (lambda: ipmd.MultiTaskMDP(P2, [[["a", "b"], ["c", "d"]]], 0.9, RHO), TypeError,
     "R must be an array of real numbers"),
    (lambda: ipmd.MultiTaskMDP(P2, R1 + 1e307, 0.99, RHO), ValueError, "R is too large for gamma = 0.99"),
    (lambda: ipmd.MultiTaskMDP(P2, R1 + 1e299, 0.9, RHO), ValueError, "overflows float64"),
    (lambda: ipmd.MultiTaskMDP(P2, R1, 1.0, RHO), ValueError, "gamma must lie in the open interval"),
    (lambda: ipmd.MultiTaskMDP(P2, R1, "0.9", RHO), TypeError, "gamma must be a real number"),
    (lambda: ipmd.MultiTaskMDP(P2, R1, True, RHO), TypeError, "gamma must be a real number"),
    (lambda: ipmd.MultiTaskMDP(P2 * 2, R1, 0.9, RHO), ValueError, "every P[s, a] must sum to 1"),
    (lambda: ipmd.MultiTaskMDP(-P2, R1, 0.9, RHO), ValueError, "P must be non-negative"),
    (lambda: ipmd.MultiTaskMDP(P2, R1 * np.nan, 0.9, RHO), ValueError, "R must contain only finite values"),
    (lambda: ipmd.MultiTaskMDP(P2, R1, 0.9, [0.7, 0.7]), ValueError, "rho must be a probability distribution"),
    (lambda: ipmd.MultiTaskMDP(P2, np.zeros((1, 3, 2)), 0.9, RHO), ValueError, "R must have shape"),
    (lambda: ipmd.MultiTaskMDP(P2[:, :, :1], R1, 0.9, RHO), ValueError, "its first and last axes differ"),
    (lambda: ipmd.MultiTaskMDP(np.zeros((0, 2, 0)), R1, 0.9, RHO), ValueError, "must not be empty"),
    # solvers
    (lambda: ipmd.ipmd(small(), 5, 1.7e308 * np.inf), ValueError, "must be finite and > 0"),
    (lambda: ipmd.ipmd(small(), 10**13, 0.5), ValueError, "iterations = 10000000000000 would need 582 TiB"),
    (lambda: ipmd.ipmd(small(), 10**9, 0.5, keep_policies=True), ValueError, "with keep_policies=True would need"),
    (lambda: ipmd.pmd(small(), 10**13, 0.5), ValueError, "would need"),
    (lambda: ipmd.ipmd(small(), 0, 0.5), ValueError, "iterations must be >= 1"),
    (lambda: ipmd.ipmd(small(), 2.0, 0.5), TypeError, "iterations must be an integer"),
    (lambda: ipmd.ipmd(small(), 5, -1.0), ValueError, "step must be finite and > 0"),
    (lambda: ipmd.ipmd(small(), 5, lambda k: "0.5"), TypeError, "step(k) must return a real number"),
    (lambda: ipmd.ipmd(small(), 5, lambda k: float("nan")), ValueError, "step sizes must be finite and > 0"),
    (lambda: ipmd.ipmd(small(), 5, "fast"), TypeError, "step must be a StepSize"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, order="zigzag"), ValueError, "order must be one of"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, order=[0, 1]), ValueError, "an explicit order must be a 1-D sequence of 5"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, order=[0, 1, 7]), ValueError, "task indices in order must lie in [0, 1]"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, order=[0.0, 1.0, 0.0]), TypeError, "must hold integer task indices"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, order="bounded"), ValueError, "order='bounded' needs tau"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, order="bounded", tau=1), ValueError, "tau must be >= n_tasks"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, order="cyclic", tau=3), ValueError, "tau is only used with order in"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, pi0=np.zeros((3, 2))), ValueError, "every row of pi0 must sum to 1"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, pi0=np.tile([1.0, 0.0], (3, 1))), ValueError, "pi0 must be strictly positive"),
    (lambda: ipmd.ipmd(small(), 5, 0.5, mirror="newton"), ValueError, "mirror must be one of"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator=nan_estimator, q_budget=10), ValueError,
     "q_estimator nan_estimator returned a Q with NaN or inf at k = 0"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator=wrong_shape_estimator, q_budget=10), ValueError,
     "returned Q of shape (4, 2) at k = 0, expected (3, 2)"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator=scalar_estimator, q_budget=10), TypeError,
     "must return (Q, transitions)"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator=overspending_estimator, q_budget=10), ValueError,
     "must report transitions as an integer in [0, 10]"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator="monte_carlo"), ValueError, "q_estimator needs q_budget"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_budget=10), ValueError, "q_budget and estimator_options need a q_estimator"),
    (lambda: ipmd.ipmd(small(), 3, 0.5, q_estimator="bogus", q_budget=10), ValueError, "q_estimator must be one of"),
    (lambda: ipmd.actor_critic(small(), 5, 0.5, critic_step=lambda n: float("nan")), ValueError,
     "critic_step(1) must be a number in (0, 1]"),
    (lambda: ipmd.actor_critic(small(), 5, 0.5, critic_step=2.0), ValueError, "critic_step must lie in (0, 1]"),
    (lambda: ipmd.actor_critic(small(), 5, 0.5, epsilon=1.5), ValueError, "epsilon must lie in [0, 1]"),
    (lambda: ipmd.actor_critic(small(), 5, 0.5, restart="nowhere"), ValueError, "restart must be 'uniform' or 'rho'"),
    # the mirror step
    (lambda: ipmd.log_mirror_step(np.zeros((3, 2)), np.full((3, 2), np.nan), 0.5), ValueError,
     "q must contain only finite"),
    (lambda: ipmd.log_mirror_step(np.zeros((3, 2)), np.zeros((3, 2)), float("nan")), ValueError,
     "step must be finite and > 0"),
    (lambda: ipmd.log_mirror_step(np.zeros((3, 2)), np.zeros((3, 2)), float("inf")), ValueError,
     "step must be finite and > 0"),
    (lambda: ipmd.log_mirror_step(np.full((3, 2), np.nan), np.zeros((3, 2)), 0.5), ValueError,
     "log_pi must not contain NaN"),
    (lambda: ipmd.log_mirror_step(np.zeros((3, 2)), np.zeros((2, 2)), 0.5), ValueError, "arrays of one shape"),
    (lambda: ipmd.log_mirror_step(np.zeros((3, 2)), np.zeros((3, 2)), "0.5"), TypeError, "step must be a real number"),
    (lambda: ipmd.mirror_step(pi_small(), np.zeros((3, 2)), -1), ValueError, "step must be finite and > 0"),
    (lambda: ipmd.mirror_step(-pi_small(), np.zeros((3, 2)), 1.0), ValueError,
     "pi must be a (n_states, n_actions) array"),
    # steps
    (lambda: steps.theorem(6)(-10), ValueError, "k must hold iteration counts"),
    (lambda: steps.theorem(6)(2.5), ValueError, "k must hold iteration counts"),
    (lambda: steps.thesis_code(6)("a"), TypeError, "k must be an iteration count"),
    (lambda: steps.theorem(0), ValueError, "tau must be >= 1"),
    (lambda: steps.theorem(2.0), TypeError, "tau must be an integer"),
    (lambda: steps.constant(float("inf")), ValueError, "alpha must be finite and > 0"),
    (lambda: steps.geometric(1.0, -2.0), ValueError, "ratio must be finite and > 0"),
    # orders
    (lambda: orders.task_sequence("bounded", 2, 5, np.random.default_rng(0), tau=2.5), TypeError,
     "tau must be an integer"),
    # evaluation and the run record
    (lambda: ipmd.optimal_policy(small(), max_iterations=0), ValueError, "max_iterations must be >= 1"),
    (lambda: ipmd.optimal_policy("mdp"), TypeError, "mdp must be a MultiTaskMDP"),
    (lambda: ipmd.evaluate(small(), np.ones((3, 3))), ValueError, "pi must have shape"),
    (lambda: ipmd.ipmd(small(), 3, 0.5).to_frame(optimum=float("nan")), ValueError, "optimum must be finite"),
    (lambda: ipmd.ipmd(small(), 3, 0.5).to_frame(optimum="4"), TypeError, "optimum must be a real number"),
    # bounds
    (lambda: bounds.trivial_bound(-1, 0.9), ValueError, "N must be >= 1"),
    (lambda: bounds.trivial_bound(2, 0.9, r_max=float("inf")), ValueError, "r_max must be finite"),
    (lambda: bounds.trivial_bound(2, 1.5), ValueError, "gamma must be < 1"),
    (lambda: bounds.trivial_bound(2.5, 0.9), TypeError, "N must be an integer"),
    (lambda: bounds.theorem_3_6(10**400, 10**400, 0.9, 5, 0, 0), ValueError, "N must be at most 2**53"),
    (lambda: bounds.theorem_3_6(6, 6, 0.99, 10**400, 0, 0), ValueError, "k is too large for float64"),
    (lambda: bounds.repaired(2, 2, 0.9, 10, 0, 0, order="bounded"), ValueError, "proven for block orders only"),
    (lambda: bounds.repaired(2, 2, 0.9, 10, 0, 0, r_min=float("nan")), ValueError, "r_min must be finite"),
    (lambda: bounds.repaired_from_steps(2, 2, 0.9, [1.0, 2.0, 3.0], 0.0), ValueError, "steps must be non-increasing"),
    (lambda: bounds.repaired_from_steps(2, 2, 0.9, [1.0], 0.0), ValueError, "at least tau = 2 step sizes"),
    (lambda: bounds.informative_from(2, 2, 0.9, 0, 0, form="best"), ValueError, "form must be one of"),
    # sampling
    (lambda: sampling.truncation_bias_bound(1.5, 10), ValueError, "gamma must be < 1"),
    (lambda: sampling.truncation_bias_bound(0.5, -1), ValueError, "horizon must be >= 0"),
    (lambda: sampling.truncation_bias_bound(0.5, 10, r_max=float("nan")), ValueError, "r_max must be finite"),
    (lambda: sampling.Simulator(small(), 0, max_steps=0), ValueError, "max_steps must be >= 1"),
    (lambda: sampling.Simulator(small(), 0, max_steps=-1), ValueError, "max_steps must be >= 1"),
    (lambda: sampling.Simulator(small(), 0, max_steps=2.5), TypeError, "max_steps must be an integer"),
    (lambda: sampling.Simulator(small(), 5), ValueError, "task must lie in [0, 1]"),
    (lambda: ended_simulator().reset(options={"state": 2.7}), TypeError, "options['state'] must be an integer"),
    (lambda: ended_simulator().reset(options={"state": 9}), ValueError, "options['state'] must be <= 2"),
    (lambda: ended_simulator().reset(options={"start": 1}), ValueError, "options may only hold 'state'"),
    (lambda: ended_simulator().reset(options=[1]), TypeError, "options must be a dict or None"),
    (lambda: ended_simulator().step(7), ValueError, "action must lie in [0, 1]"),
    (lambda: ended_simulator().step(0.5), TypeError, "action must be an integer"),
    (truncated_then_step, RuntimeError, "the episode has ended"),
    (terminated_then_step, RuntimeError, "the episode has ended"),
    (lambda: sampling.Simulator(small(), 0).step(0), RuntimeError, "call reset() before step()"),
    (lambda: sampling.monte_carlo_q(small(), pi_small(), 0, 10**11), ValueError,
     "monte_carlo_q with budget = 100000000000"),
    (lambda: sampling.monte_carlo_q(small(), pi_small(), 0, 0), ValueError, "budget must be >= 1"),
    (lambda: sampling.monte_carlo_q(small(), pi_small(), 0, 10.5), TypeError, "budget must be an integer"),
    (lambda: sampling.monte_carlo_q(small(), pi_small(), 0, 100, horizon=0), ValueError, "horizon must be a positive"),
    (lambda: sampling.monte_carlo_q(small(), pi_small(), 0, 5, horizon=10), ValueError, "smaller than one rollout"),
    (lambda: sampling.td_q(small(), pi_small(), 0, 100, step_size=float("nan")), ValueError,
     "step_size must lie in (0, 1]"),
    (lambda: sampling.td_q(small(), pi_small(), 0, 100, step_size=1e300), ValueError, "step_size must lie in (0, 1]"),
    (lambda: sampling.td_q(small(), pi_small(), 0, 100, step_size=lambda n: 1e300), ValueError,
     "step_size(1) must be a number in (0, 1]"),
    (lambda: sampling.td_q(small(), pi_small(), 0, 100, q0=np.zeros(2)), ValueError, "q0 must have shape"),
    (lambda: sampling.td_q(small(), pi_small(), 0, 100, epsilon=-0.1), ValueError, "epsilon must lie in [0, 1]"),
    # theory
    (lambda: theory.trajectory(small(), ipmd.ipmd(small(), 3, 0.5)), ValueError, "keep_policies=True"),
    (lambda: theory.block_order([0, 1, 0], 2, 3), ValueError, "block must be a multiple of n_tasks"),
    (lambda: theory.search_violations(gamma_range=(0.5, 1.0)), ValueError, "gamma_range must lie in (0, 1)"),
]


@pytest.mark.parametrize("index", range(len(API_CASES)))
def test_api_refuses_bad_input(index):
    call, error, fragment = API_CASES[index]
    with pytest.raises(error) as caught:
        call()
    assert fragment in str(caught.value), f"{caught.value!s} lacks {fragment!r}"


def test_enough_cases():
    assert len(API_CASES) + len(CLI_CASES) >= 80


# --- finite answers ---------------------------------------------------------------------------

@pytest.mark.parametrize("step", [1.0, 1e3, 1e100, 1e300, 1.7e308])
def test_any_finite_step_keeps_the_log_policy_finite(step):
    mdp = small()
    run = ipmd.ipmd(mdp, 20, step)
    assert np.all(np.isfinite(run.log_policy)) and np.all(np.isfinite(run.objective))
    assert np.all(run.log_policy >= ipmd.mirror.LOG_FLOOR)
    np.testing.assert_allclose(run.policy.sum(axis=1), 1.0)


def test_a_huge_step_is_the_greedy_step():
    mdp = small()
    _, Q = ipmd.evaluate(mdp, ipmd.uniform_policy(mdp))
    log_pi, pi = ipmd.log_mirror_step(np.log(ipmd.uniform_policy(mdp)), Q[0], 1.7e308)
    greedy = np.eye(mdp.n_actions)[Q[0].argmax(axis=1)]
    np.testing.assert_array_equal(pi, greedy)
    assert np.all(np.isfinite(log_pi))


def test_the_overflow_path_agrees_with_the_plain_step_where_both_are_finite():
    rng = np.random.default_rng(1)
    log_pi = np.log(rng.dirichlet(np.ones(3), size=4))
    q = rng.normal(size=(4, 3))
    plain = ipmd.log_mirror_step(log_pi, q, 7.0)
    shifted = ipmd.mirror.unchecked_log_step(log_pi, q - q.max(axis=1, keepdims=True), 7.0)
    np.testing.assert_allclose(plain[0], shifted[0], atol=1e-12)


def test_large_rewards_just_below_the_limit_give_finite_values():
    mdp = ipmd.MultiTaskMDP(P2, R1 + 1e296, 0.99, RHO)
    assert np.isfinite(ipmd.objective(mdp, ipmd.uniform_policy(mdp)))
    assert np.isfinite(ipmd.optimal_objective(mdp))


def test_bounds_accept_huge_python_integers():
    assert bounds.theorem_3_6(6, 6, 0.99, 10**30, 1.0, 1.0) > 0
    assert bounds.repaired(6, 6, 0.99, 10**30, 0.0, 1.0) > 0


def test_bounded_order_with_an_enormous_tau_is_unconstrained():
    tasks = orders.task_sequence("bounded", 3, 50, np.random.default_rng(0), tau=2**63)
    assert tasks.shape == (50,) and set(tasks) <= {0, 1, 2}


def test_chernoff_rounds_are_found_at_once_for_a_huge_budget(monkeypatch):
    # A bisection, not a countdown: the tail bound is evaluated O(log budget) times (counted, not
    # timed: issue 29 keeps timings out of the tests).
    from ipmd.sampling import estimators

    calls = []
    tail = estimators._geometric_sum_tail
    monkeypatch.setattr(estimators, "_geometric_sum_tail", lambda *args: calls.append(args) or tail(*args))
    with pytest.raises(ValueError, match="would need"):
        sampling.monte_carlo_q(small(), pi_small(), 0, 10**13)
    assert 0 < len(calls) <= 64  # ⌈log₂ 10¹³⌉ = 44 halvings of the range


def test_td_randomness_across_step_table_growth_is_the_same_stream():
    """The compiled TD loop stops whenever a visit count reaches the end of its step table, which
    then doubles: one state and one action, 20,000 visits, so it stops and goes on several times.
    The result is bit for bit the frozen estimator's (tests/legacy_td.py), which drew all its
    uniforms in one stream and evaluated the step at every visit."""
    import legacy_td

    mdp = ipmd.MultiTaskMDP(np.ones((1, 1, 1)), [[[1.0]]], gamma=0.9, rho=[1.0])
    for step in (None, lambda n: 1 / n):
        expected, _ = legacy_td.td_q(mdp, np.ones((1, 1)), 0, 20_000, seed=3, step_size=step)
        np.testing.assert_array_equal(sampling.td_q(mdp, np.ones((1, 1)), 0, 20_000, seed=3, step_size=step)[0],
                                      expected)


# --- the command line -------------------------------------------------------------------------

CLI_CASES = [
    (["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600", "--r-max", "inf"],
     "--r-max must be finite"),
    (["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600", "--D0", "nan"],
     "--D0 must be finite and >= 0"),
    (["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600", "--gap0", "-1"],
     "--gap0 must be finite and >= 0"),
    (["run", "--tau", "0"], "--tau must be a positive integer"),
    (["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600", "--r-max", "-2"],
     "--r-max must be > --r-min"),
    (["bound", "--N", "1" * 400, "--tau", "6", "--gamma", "0.99", "--k", "600"],
     "--N must be an integer in [1, 2**53]"),
    (["bound", "--N", "6", "--tau", "6", "--gamma", "1.5", "--k", "600"],
     "--gamma must be in the open interval (0, 1)"),
    (["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "0"], "--k must be >= 1"),
    (["run", "--iterations", "10000000000000"], "would need"),
    (["run", "--iterations", "0"], "--iterations must be >= 1"),
    (["run", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["run", "--order", "bounded"], "--order bounded needs --tau"),
    (["run", "--order", "0,x"], "--order must be a name or comma-separated task indices"),
    (["run", "--tasks", "labyrinth"], "--tasks must be one of"),
    (["run", "--gamma", "1.0"], "--gamma must be in the open interval (0, 1)"),
    (["run", "--step", "geometric:1"], "--step must be theorem, thesis"),
    (["run", "--out", "/nonexistent-dir/run.csv"],
     "--out '/nonexistent-dir/run.csv': directory '/nonexistent-dir' does not exist"),
    (["run", "--out", "/"], "is a directory, not a file"),
    (["figures", "--output", "README.md"], "--output 'README.md' is a file, not a directory"),
    (["figures", "--notebooks", "no-such-dir", "--output", "/tmp/ipmd-nowhere"],
     "notebooks directory 'no-such-dir' does not exist"),
    (["nonsense"], "invalid choice"),
    (["run", "--tasks", "maze:side=30"], "--tasks maze needs side= and tasks="),
    (["run", "--tasks", "maze:side=30,tasks=2,colour=3"], "expected KEY=VALUE with KEY in side, tasks"),
    (["run", "--tasks", "maze:side=x,tasks=2"], "side must be int"),
    (["run", "--tasks", "maze:side=1,tasks=2"], "side must be >= 2"),
    (["run", "--tasks", "garnet:states=10,actions=2"], "--tasks garnet needs states=, actions=, branching= and tasks="),
    (["run", "--tasks", "garnet:states=10,actions=2,branching=20,tasks=1"], "branching must be <= 10"),
]


@pytest.mark.parametrize("argv, fragment", CLI_CASES, ids=[" ".join(a)[:40] for a, _ in CLI_CASES])
def test_cli_mistakes_exit_2_with_one_line(argv, fragment, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], captured.err
    assert "Traceback" not in captured.err and captured.out == ""


def test_figures_from_a_wrong_directory_leaves_nothing_behind(tmp_path, monkeypatch, capsys):
    # The defaults come from the repository root (a bare `ipmd figures` from here would build
    # into the repository's paper_figures/); a relative --notebooks that is not here is refused.
    monkeypatch.chdir(tmp_path)
    assert main(["figures", "--notebooks", "notebooks"]) == 2
    assert main(["figures", "--fast", "--notebooks", "notebooks", "--output", "paper_figures"]) == 2
    assert not any(tmp_path.iterdir())


def test_an_unwritable_out_is_refused_before_the_run(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        assert main(["run", "--iterations", "5", "--out", str(locked / "run.csv")]) == 2
        assert "is not writable" in capsys.readouterr().err
    finally:
        locked.chmod(0o700)


# --- atomic writes and stamps -----------------------------------------------------------------

def test_a_failing_write_leaves_the_old_csv_intact(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run.csv"
    assert main(["run", "--iterations", "30", "--out", str(out)]) == 0
    good = out.read_bytes()

    def half_then_fail(self, path, *args, **kwargs):
        Path(path).write_text("k,task\n0,")  # part of a row, then the disk is full
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", half_then_fail)
    assert main(["run", "--iterations", "60", "--out", str(out)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv"]  # no temporary left behind


def test_save_table_and_figure_are_atomic(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ipmd import outputs

    monkeypatch.setenv("IPMD_FIGURES_DIR", str(tmp_path))
    outputs.save_table(pd.DataFrame({"a": [1, 2]}), "numbers")
    good = (tmp_path / "numbers.csv").read_bytes()

    def fail(self, path, *args, **kwargs):
        Path(path).write_text("a\n1")
        raise KeyboardInterrupt

    monkeypatch.setattr(pd.DataFrame, "to_csv", fail)
    with pytest.raises(KeyboardInterrupt):
        outputs.save_table(pd.DataFrame({"a": [3]}), "numbers")
    assert (tmp_path / "numbers.csv").read_bytes() == good
    fig, ax = plt.subplots()
    ax.plot([0, 1], label="a line")  # a figure that stands alone (outputs.check_figure)
    ax.legend()
    ax.set_title("γ = 0.9")
    outputs.save_figure(fig, "picture")
    png = (tmp_path / "picture.png").read_bytes()
    monkeypatch.setattr(fig, "savefig", lambda path, **kw: (Path(path).write_bytes(b"\x89PNG half"), 1 / 0))
    with pytest.raises(ZeroDivisionError):
        outputs.save_figure(fig, "picture")
    assert (tmp_path / "picture.png").read_bytes() == png
    assert sorted(p.name for p in tmp_path.iterdir()) == ["numbers.csv", "numbers.settings.json", "picture.pdf",
                                                          "picture.png"]


def test_stamps_vouch_for_their_outputs(tmp_path):
    from ipmd import notebooks as runner

    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "one.py").write_text(
        "# %%\nfrom ipmd.outputs import save_table\nimport pandas as pd\n"
        "save_table(pd.DataFrame({'a': [1]}), 'one')\n")
    out = tmp_path / "out"
    runner.build(notebooks, out, log=lambda _: None)
    stamp = __import__("json").loads((out / ".stamps" / "one.json").read_text())
    assert set(stamp["outputs"]) == {"one.csv", "one.settings.json"}  # the table and its settings
    (out / ".stamps" / "one.json").write_text("{half")  # a corrupt stamp means stale
    assert [p.name for p in runner.build(notebooks, out, log=lambda _: None)] == ["one.py"]


# --- Ctrl-C -----------------------------------------------------------------------------------

def _ipmd(*args, **kwargs):
    from test_signals import as_a_terminal_job

    return subprocess.Popen([sys.executable, "-m", "ipmd", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, preexec_fn=as_a_terminal_job, **kwargs)


def test_ctrl_c_during_run_exits_130_with_one_line(tmp_path):
    # The signal must arrive during the run, not during start-up: wait for twice what importing
    # the command line takes now (seconds on a loaded machine), plus the MDP's construction.
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import ipmd.cli, ipmd.solvers"], check=True, cwd=ROOT)
    start_up = time.perf_counter() - started
    process = _ipmd("run", "--iterations", "5000000", "--out", str(tmp_path / "run.csv"))
    time.sleep(2 * start_up + 2)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert err.strip().splitlines() == ["ipmd: interrupted"]
    assert not (tmp_path / "run.csv").exists()


def test_ctrl_c_during_figures_shuts_the_kernel_down(tmp_path):
    psutil = pytest.importorskip("psutil")
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "slow.py").write_text("# %%\nimport time\nfor _ in range(600):\n    time.sleep(0.1)\n")
    process = _ipmd("figures", "--notebooks", str(notebooks), "--output", str(tmp_path / "out"), "--fast", "--quiet")
    parent = psutil.Process(process.pid)
    def is_kernel(child) -> bool:  # a child may exit (or be a zombie) between listing and reading it
        try:
            return "ipykernel" in " ".join(child.cmdline())
        except psutil.Error:
            return False

    deadline = time.time() + 90
    kernels = []
    while time.time() < deadline and not kernels:
        time.sleep(0.5)
        kernels = [child for child in parent.children(recursive=True) if is_kernel(child)]
    assert kernels, "the kernel never started"
    time.sleep(2)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=90)
    assert process.returncode == 130, err
    assert err.strip().splitlines() == ["ipmd: interrupted"], err  # and no "Kernel is running over TCP" warning
    time.sleep(1)
    assert not any(k.is_running() and k.status() != psutil.STATUS_ZOMBIE for k in kernels)
