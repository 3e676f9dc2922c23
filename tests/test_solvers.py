import errno
import importlib
import pickle
from pathlib import Path
from unittest import mock

import numpy as np
import pandas as pd
import pytest
from conftest import random_mdp
from hypothesis import given
from hypothesis import strategies as st

import ipmd
from ipmd import steps
from ipmd.orders import realised_tau, task_sequence
from ipmd.solvers.run import RunFileNotFoundError

APPENDIX_RUN = Path(__file__).parents[1] / "reference" / "appendix_a" / "appendix_run.csv"


def naive_step(pi, q, alpha):
    w = pi * np.exp(alpha * (q - q.max(axis=1, keepdims=True)))
    return w / w.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("order", ["cyclic", "random", "shuffled"])
def test_ipmd_follows_algorithm_3_1(order):
    """Every iterate is the mirror step (Eq. 3.1) on the drawn task's exact Q, recomputed here
    with evaluate(), and objective[k] is f(π_{k+1})."""
    mdp = random_mdp(3, n_tasks=3, n_states=5, n_actions=3, gamma=0.8)
    run = ipmd.ipmd(mdp, 40, steps.theorem(3), order=order, seed=5, keep_policies=True)
    assert run.policies.shape == (41, 5, 3)
    assert run.objective0 == pytest.approx(ipmd.objective(mdp, run.policies[0]), abs=1e-12)
    for k in range(40):
        _, Q = ipmd.evaluate(mdp, run.policies[k])
        alpha = 2 / np.sqrt(k + 3 + 1)
        assert run.steps[k] == pytest.approx(alpha, rel=1e-15)
        expected = naive_step(run.policies[k], Q[run.tasks[k]], alpha)
        np.testing.assert_allclose(run.policies[k + 1], expected, rtol=1e-10, atol=1e-14)
        assert run.objective[k] == pytest.approx(ipmd.objective(mdp, run.policies[k + 1]), abs=1e-11)
    np.testing.assert_array_equal(run.policy, run.policies[-1])
    np.testing.assert_array_equal(run.q_evaluations, np.arange(1, 41))


def test_pmd_uses_the_summed_q():
    mdp = random_mdp(4, n_tasks=4, n_states=4, n_actions=2, gamma=0.7)
    run = ipmd.pmd(mdp, 20, 0.3, keep_policies=True)
    for k in range(20):
        _, Q = ipmd.evaluate(mdp, run.policies[k])
        np.testing.assert_allclose(run.policies[k + 1], naive_step(run.policies[k], Q.sum(axis=0), 0.3), rtol=1e-10)
    np.testing.assert_array_equal(run.tasks, -1)
    np.testing.assert_array_equal(run.q_evaluations, 4 * np.arange(1, 21))
    assert run.tau == 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pmd_with_geometric_steps_converges_linearly(seed):
    """Xiao (2022): α_k = α₀/γᵏ gives f* − f(π_k) = O(γᵏ). Fit the rate on the log error."""
    gamma = 0.8
    mdp = random_mdp(seed, n_tasks=3, n_states=8, n_actions=3, gamma=gamma)
    run = ipmd.pmd(mdp, 60, steps.geometric(0.1, 1 / gamma))
    error = ipmd.optimal_objective(mdp) - run.objective
    k = np.flatnonzero(error > 1e-11)
    assert k.size >= 15
    slope, _ = np.polyfit(k, np.log(error[k]), 1)
    assert np.exp(slope) <= gamma + 0.02  # at least as fast as γᵏ
    assert error.min() < 1e-9


def test_ipmd_converges_on_the_thesis_tasks(thesis):
    run = ipmd.ipmd(thesis, 3000, steps.thesis_code(6))
    f_star = ipmd.optimal_objective(thesis)
    error = f_star - run.objective
    # at least as fast as the O(1/√k) of Theorem 3.6 between k = 600 and k = 3000
    assert error[-1] < 0.05 and error[-1] < error[599] / np.sqrt(5)
    assert np.all(error > -1e-10)  # nothing beats the optimum


def test_slsqp_mode_follows_the_appendix_code(thesis):
    """The committed trajectory of Appendix A's own code (run under Xvfb, see README) is the
    reference. In the BLAS set-up it was recorded with (OpenBLAS, 2 threads) the SLSQP mode
    reproduces all 600 updates to 6e-15; SLSQP turns the last-bit differences another thread
    count makes in Q into ~1e-4 moves of its iterates, so across set-ups the agreement over 24
    updates is ~1e-3, still several times closer than the exact step comes."""
    reference = pd.read_csv(APPENDIX_RUN).objective.to_numpy()
    slsqp = ipmd.ipmd(thesis, 24, steps.thesis_code(6), mirror="slsqp")
    exact = ipmd.ipmd(thesis, 24, steps.thesis_code(6))
    assert slsqp.objective0 == pytest.approx(reference[0], rel=1e-12)
    slsqp_gap = np.abs(slsqp.objective - reference[1:25]).max()
    exact_gap = np.abs(exact.objective - reference[1:25]).max()
    assert slsqp_gap < 2e-3 and slsqp_gap < exact_gap / 3
    assert slsqp.log_policy is None


def test_runs_are_reproducible_from_the_seed():
    mdp = random_mdp(5, n_tasks=4)
    for order in ("random", "shuffled", "bounded"):
        a = ipmd.ipmd(mdp, 200, steps.theorem(6), order=order, seed=11, tau=6 if order == "bounded" else None)
        b = ipmd.ipmd(mdp, 200, steps.theorem(6), order=order, seed=11, tau=6 if order == "bounded" else None)
        c = ipmd.ipmd(mdp, 200, steps.theorem(6), order=order, seed=12, tau=6 if order == "bounded" else None)
        np.testing.assert_array_equal(a.tasks, b.tasks)
        np.testing.assert_array_equal(a.objective, b.objective)
        assert not np.array_equal(a.tasks, c.tasks)


def test_progress_bar_does_not_change_the_run(capsys):
    mdp = random_mdp(6)
    quiet = ipmd.ipmd(mdp, 30, 0.5)
    loud = ipmd.ipmd(mdp, 30, 0.5, progress=True)
    np.testing.assert_array_equal(quiet.objective, loud.objective)


def test_to_frame():
    mdp = random_mdp(8, n_tasks=2)
    run = ipmd.ipmd(mdp, 10, steps.constant(0.5))
    frame = run.to_frame(optimum=2.5)
    assert list(frame.columns) == ["method", "k", "task", "step", "q_evaluations", "objective", "error"]
    assert len(frame) == 10
    np.testing.assert_array_equal(frame.task, [0, 1] * 5)
    np.testing.assert_allclose(frame.error, 2.5 - run.objective)
    assert "error" not in run.to_frame().columns


# --- task orders -------------------------------------------------------------------------------

def brute_force_tau(tasks, n_tasks):
    """Smallest τ with every task in every window [k − τ, k), k = τ..K, by checking windows."""
    K = len(tasks)
    for tau in range(1, K + 2):
        if all(set(range(n_tasks)) <= set(tasks[k - tau:k]) for k in range(tau, K + 1)):
            return tau
    return K + 1


@given(st.integers(1, 6), st.integers(0, 6), st.integers(0, 10**6), st.integers(1, 80))
def test_bounded_order_satisfies_assumption_1(n_tasks, extra, seed, K):
    tau = n_tasks + extra
    tasks = task_sequence("bounded", n_tasks, K, np.random.default_rng(seed), tau=tau)
    assert realised_tau(tasks, n_tasks) == brute_force_tau(list(tasks), n_tasks)
    if K >= tau:
        assert realised_tau(tasks, n_tasks) <= tau


@given(st.integers(1, 5), st.integers(0, 10**6), st.integers(1, 40))
def test_realised_tau_matches_brute_force(n_tasks, seed, K):
    tasks = np.random.default_rng(seed).integers(n_tasks, size=K)
    assert realised_tau(tasks, n_tasks) == brute_force_tau(list(tasks), n_tasks)


def test_bounded_order_is_random_not_cyclic():
    tasks = task_sequence("bounded", 4, 4000, np.random.default_rng(0), tau=8)
    assert realised_tau(tasks, 4) <= 8
    counts = np.bincount(tasks, minlength=4)
    assert np.all(np.abs(counts / 4000 - 0.25) < 0.03)
    assert len({tuple(tasks[i:i + 4]) for i in range(0, 4000, 4)}) > 50


def test_cyclic_and_shuffled_orders():
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(task_sequence("cyclic", 3, 7, rng), [0, 1, 2, 0, 1, 2, 0])
    shuffled = task_sequence("shuffled", 5, 50, rng)
    for block in shuffled.reshape(10, 5):
        assert sorted(block) == list(range(5))
    assert realised_tau(task_sequence("cyclic", 6, 600, rng), 6) == 6


# --- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(iterations=0), ValueError, "iterations must be >= 1"),
        (dict(iterations=2.5), TypeError, "iterations must be an integer"),
        (dict(step="big"), TypeError, "step must be a StepSize"),
        (dict(step=-1.0), ValueError, "step must be finite and > 0"),
        (dict(step=lambda k: 1.0 - k), ValueError, r"step sizes must be finite and > 0, got α_1 = 0"),
        (dict(step=steps.geometric(1.0, 1e10), iterations=40), ValueError, "step sizes must be finite"),
        (dict(step=lambda k: "x"), TypeError, "step\\(k\\) must return a real number"),
        (dict(order="sorted"), ValueError, "order must be one of"),
        (dict(order=3), TypeError, "order must be a string or a sequence"),
        (dict(order=[0, 1]), ValueError, "explicit order must be a 1-D sequence of 10"),
        (dict(order=[0, 1, 2, 3, 0, 1, 2, 3, 0, 1]), ValueError, r"task indices in order must lie in \[0, 2\]"),
        (dict(order=[0.5] * 10), TypeError, "integer task indices"),
        (dict(order="bounded"), ValueError, "needs tau"),
        (dict(order="bounded", tau=2), ValueError, "tau must be >= n_tasks = 3"),
        (dict(order="bounded", tau=4.0), TypeError, "tau must be an integer"),
        (dict(order="cyclic", tau=4), ValueError, "tau is only used with order in"),
        (dict(mirror="newton"), ValueError, "mirror must be one of"),
        (dict(pi0=np.full((5, 3), 1 / 3)), ValueError, r"pi0 must have shape"),
        (dict(pi0=np.tile([0.5, 0.5, 0.0], (6, 1))), ValueError, "pi0 must be strictly positive"),
        (dict(mdp="gridworld"), TypeError, "mdp must be a MultiTaskMDP"),
    ],
)
def test_bad_solver_input(kwargs, error, message):
    arguments = dict(mdp=random_mdp(2, n_tasks=3), iterations=10, step=0.5)
    arguments.update(kwargs)
    with pytest.raises(error, match=message):
        ipmd.ipmd(**arguments)


def test_bad_pmd_input():
    with pytest.raises(ValueError, match="iterations must be >= 1"):
        ipmd.pmd(random_mdp(2), 0, 0.5)
    with pytest.raises(ValueError, match="step must be finite and > 0"):
        ipmd.pmd(random_mdp(2), 5, 0.0)


@pytest.mark.parametrize(
    "factory, args, error, message",
    [
        (steps.theorem, (0,), ValueError, "tau must be >= 1"),
        (steps.theorem, (2.5,), TypeError, "tau must be an integer"),
        (steps.thesis_code, (0,), ValueError, "n_tasks must be >= 1"),
        (steps.constant, (0.0,), ValueError, "alpha must be finite and > 0"),
        (steps.constant, (np.inf,), ValueError, "alpha must be finite and > 0"),
        (steps.geometric, (1.0, -2.0), ValueError, "ratio must be finite and > 0"),
        (steps.geometric, ("1", 2.0), TypeError, "alpha0 must be a real number"),
    ],
)
def test_bad_step_sizes(factory, args, error, message):
    with pytest.raises(error, match=message):
        factory(*args)


def test_step_size_formulas():
    assert steps.theorem(6)(0) == pytest.approx(2 / np.sqrt(7), rel=1e-15)
    np.testing.assert_allclose(steps.thesis_code(6)(np.arange(13)), [1.0] * 6 + [2**-0.5] * 6 + [3**-0.5])
    assert steps.geometric(0.5, 2.0)(3) == 4.0
    np.testing.assert_array_equal(steps.constant(0.3)(np.arange(4)), 0.3)
    assert "sqrt" in repr(steps.theorem(6))


@given(st.integers(1, 8), st.integers(0, 10**6), st.integers(1, 200))
def test_shuffled_order_keeps_tau_below_2n(n_tasks, seed, K):
    tasks = task_sequence("shuffled", n_tasks, K, np.random.default_rng(seed))
    if K >= 2 * n_tasks:
        assert realised_tau(tasks, n_tasks) <= 2 * n_tasks - 1


# --- issue 29: the actor-critic's default records, Run.load of a missing file, progress bars ---

def _log_records(K):
    """The default records as actor_critic's docstring states them, by brute force: J =
    min(200, max(2, ⌈K/5,000⌉)), k_j = the largest integer k with k^(J−1) ≤ K^j (= ⌊K^{j/(J−1)}⌋),
    found by bisection over the integers; every update when K ≤ J."""
    J = min(200, max(2, -(-K // 5000)))
    if K <= J:
        return list(range(1, K + 1))
    records = set()
    for j in range(J):
        low, high = 1, K  # low^(J−1) ≤ K^j < (high + 1)^(J−1)
        while low < high:
            middle = (low + high + 1) // 2
            if middle ** (J - 1) <= K**j:
                low = middle
            else:
                high = middle - 1
        records.add(low)
    return sorted(records)


@pytest.mark.parametrize("K, expected", [
    (1, [1]), (2, [1, 2]), (10, [1, 10]), (5_000, [1, 5_000]), (5_001, [1, 5_001]),
    (10_201, [1, 101, 10_201]),              # J = 3: √10,201 = 101
    (15_625, [1, 25, 625, 15_625]),          # J = 4: 15,625^(1/3) = 25, exactly
    (20_000, [1, 27, 736, 20_000]),          # J = 4: 20,000^(1/3) = 27.14…, 20,000^(2/3) = 736.8…
    (100_000, [1, 3, 6, 11, 20, 37, 69, 127, 233, 428, 784, 1_438, 2_636, 4_832, 8_858, 16_237, 29_763,
               54_555, 100_000]),         # J = 20: ⌊10^(5j/19)⌋, j = 0 and 1 both give 1
])
def test_the_default_records_are_spaced_evenly_in_log_k(K, expected):
    run = ipmd.actor_critic(random_mdp(0, n_tasks=2, n_states=3, n_actions=2), K, 0.3, seed=1, epsilon=0.2)
    assert run.recorded.tolist() == expected == _log_records(K)
    assert run.samples.tolist() == run.q_evaluations.tolist() == expected
    assert run.settings["record_every"] is None and run.objective.shape == (len(expected),)


def test_the_default_records_of_long_runs_are_at_most_200_and_one_per_5000_transitions():
    records = importlib.import_module("ipmd.solvers.actor_critic").default_records
    for K in (10**5, 123_457, 10**6, 3 * 10**6 + 1, 10**8):
        got = records(K).tolist()
        assert got == _log_records(K), K
        assert got[0] == 1 and got[-1] == K and len(got) <= min(200, -(-K // 5000))
    assert records(10**6)[-2] == int(10 ** (6 * 198 / 199))  # 10^(6·198/199) = 932,930.6…


def test_the_recording_does_not_change_the_trajectory_or_the_policies():
    """The docstring's promise, across the default records, an even grid, one record and the
    sweeps' grid; K = 140,001 also spans three of the compiled loop's 65,536-transition segments."""
    mdp = random_mdp(4, n_tasks=3, n_states=4, n_actions=3, gamma=0.8)
    K = 140_001
    ac = importlib.import_module("ipmd.solvers.actor_critic")
    runs = [ipmd.actor_critic(mdp, K, steps.constant(0.02), seed=7, epsilon=0.2, record_every=r)
            for r in (None, 9_999, K, ac.grid_record_every(K))]
    # ⌊K/9,999⌋ = 14 and ⌊K/15⌋ = 9,333 grid points, each with K last; ⌈K/10⁴⌉ = 15
    assert [run.recorded.size for run in runs] == [len(_log_records(K)), 15, 1, 9_334]
    for run in runs[1:]:
        for name in ("policy", "log_policy", "tasks", "steps"):
            np.testing.assert_array_equal(getattr(run, name), getattr(runs[0], name))
        assert run.objective0 == runs[0].objective0
        # where two runs both recorded, they recorded the same value
        shared, mine, theirs = np.intersect1d(run.recorded, runs[0].recorded, return_indices=True)
        assert K in shared
        np.testing.assert_array_equal(run.objective[mine], runs[0].objective[theirs])
    assert runs[0].objective[-1] == pytest.approx(ipmd.objective(mdp, runs[0].policy), abs=1e-12)


def test_the_default_records_are_f_of_the_policies_after_those_updates():
    """Against a run that records every update (record_every=1), and against f of the kept
    policies, evaluated here."""
    mdp = random_mdp(5, n_tasks=2, n_states=3, n_actions=2, gamma=0.7)
    K = 12_000  # J = 3: updates 1, 109, 12,000
    every = ipmd.actor_critic(mdp, K, 0.3, seed=2, epsilon=0.2, record_every=1)
    run = ipmd.actor_critic(mdp, K, 0.3, seed=2, epsilon=0.2)
    assert run.recorded.tolist() == [1, 109, 12_000]
    np.testing.assert_array_equal(run.objective, every.objective[run.recorded - 1])
    kept = ipmd.actor_critic(mdp, 300, 0.3, seed=2, epsilon=0.2, keep_policies=True)
    assert kept.recorded.tolist() == [1, 300]
    np.testing.assert_allclose(kept.objective, [ipmd.objective(mdp, kept.policies[k]) for k in kept.recorded],
                               rtol=0, atol=1e-12)


def test_a_run_with_the_default_records_saves_and_loads(tmp_path):
    run = ipmd.actor_critic(random_mdp(1, n_tasks=2, n_states=3, n_actions=2), 30_000, 0.3, seed=0, epsilon=0.2)
    back = ipmd.Run.load(run.save(tmp_path / "ac"))
    np.testing.assert_array_equal(back.recorded, run.recorded)
    assert back.settings["record_every"] is None and back.recorded.tolist() == _log_records(30_000)


def test_the_sweeps_grid_is_the_former_default():
    """⌈K/10⁴⌉, written out."""
    grid = importlib.import_module("ipmd.solvers.actor_critic").grid_record_every
    assert [grid(K) for K in (1, 9_999, 10_000, 10_001, 500_000, 10**6 + 1)] == [1, 1, 1, 2, 50, 101]


@pytest.mark.parametrize("call, error, message", [
    (lambda f: f(0), ValueError, "iterations must be >= 1, got 0"),
    (lambda f: f(2.5), TypeError, "iterations must be an integer, got 2.5"),
    (lambda f: f(True), TypeError, "iterations must be an integer, got True"),
])
@pytest.mark.parametrize("name", ["default_records", "grid_record_every"])
def test_the_record_helpers_refuse_bad_iterations(name, call, error, message):
    function = getattr(importlib.import_module("ipmd.solvers.actor_critic"), name)
    with pytest.raises(error) as raised:
        call(function)
    assert message in str(raised.value)


def test_loading_a_missing_run_is_both_a_file_not_found_and_a_value_error(tmp_path):
    path = tmp_path / "missing.npz"
    with pytest.raises(FileNotFoundError) as as_missing:
        ipmd.Run.load(path)
    with pytest.raises(ValueError) as as_invalid:
        ipmd.Run.load(str(path))
    for raised in (as_missing, as_invalid):
        error = raised.value
        assert str(path) in str(error) and "no such file" in str(error)
        assert error.errno == errno.ENOENT and error.filename == str(path)
        assert isinstance(error, RunFileNotFoundError)
    again = pickle.loads(pickle.dumps(as_missing.value))  # as a worker process sends it back
    assert type(again) is RunFileNotFoundError and str(again) == str(as_missing.value)
    # a file that is there but is not a run stays a ValueError only
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError) as raised:
        ipmd.Run.load(tmp_path / "text.npz")
    assert not isinstance(raised.value, FileNotFoundError) and "text.npz" in str(raised.value)


def _solvers(progress):
    """Every solver with a progress bar, small, with ``progress`` given."""
    mdp = random_mdp(3, n_tasks=2, n_states=3, n_actions=2)
    baselines = importlib.import_module("ipmd.solvers.baselines")
    search = importlib.import_module("ipmd.theory.search")
    return {
        "IPMD": lambda: ipmd.ipmd(mdp, 5, 0.5, progress=progress),
        "PMD": lambda: ipmd.pmd(mdp, 5, 0.5, progress=progress),
        "aggregated IPMD": lambda: ipmd.aggregated_ipmd(mdp, 5, 0.5, progress=progress),
        "adaptive PMD": lambda: baselines.adaptive_pmd(mdp, 5, progress=progress),
        "federated NPG": lambda: baselines.federated_npg(mdp, 5, 0.5, progress=progress),
        "actor-critic": lambda: ipmd.actor_critic(mdp, 50, 0.5, seed=0, progress=progress),
        "screening": lambda: search.search_violations(states=(2,), actions=(2,), tasks=(1,), orders=("cyclic",),
                                                      pi0=("uniform",), horizon=20, screen_horizon=10,
                                                      population=5, generations=0, progress=progress),
    }


@pytest.mark.parametrize("name", list(_solvers(None)))
def test_progress_true_forces_a_bar_and_none_shows_one_only_on_a_terminal(name, capsys):
    """pytest's captured stderr is not a terminal: True still draws the bar (tqdm's
    disable=False), None and False draw nothing (disable=None: only on a terminal)."""
    _solvers(True)[name]()
    assert name in capsys.readouterr().err
    for progress in (None, False):
        _solvers(progress)[name]()
        assert capsys.readouterr().err == "", progress


def test_progress_none_draws_the_bar_on_a_terminal():
    """tqdm's disable=None asks the stream: a stream that is a terminal gets the bar."""
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    with mock.patch("sys.stderr", stream):
        ipmd.ipmd(random_mdp(3, n_tasks=2, n_states=3, n_actions=2), 5, 0.5, progress=None)
    assert "IPMD" in stream.getvalue()


@pytest.mark.parametrize("name", list(_solvers(None)))
@pytest.mark.parametrize("progress", ["yes", 1, 0.0])
def test_a_progress_that_is_not_a_bool_or_none_is_refused(name, progress):
    with pytest.raises(TypeError) as raised:
        _solvers(progress)[name]()
    assert f"progress must be a bool or None (None: a bar only on a terminal), got {progress!r}" in str(raised.value)
