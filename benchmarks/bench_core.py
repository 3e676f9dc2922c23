"""Benchmarks of the exact solver (issue: the ipmd core). Run with `make bench`.

Everything is measured in this one process, as ratios against baselines measured here too:

- the time per exact IPMD iteration on the thesis tasks, against one bare
  ``scipy.linalg.lu_factor`` + ``lu_solve`` of a 100×100 system (target: ratio ≤ 1.5);
- against Appendix A's own code on the same updates (target: ≥ 500× faster), when Tk and
  ``xvfb-run`` are available; otherwise against this package's SLSQP mode, which does the
  appendix's per-state SLSQP solves without its Tk-driven model building (a lower bound on the
  appendix's cost);
- the layout chosen for a problem (:func:`layout_benchmarks`, issue 30): an exact IPMD iteration
  on Taxi-v4 given dense (evaluated sparse by the layout rule) against Taxi given sparse
  (target: ratio ≤ 1.2), and against Taxi forced to the dense layout (LAPACK), on one BLAS thread;
- sampling throughput (:func:`sampling_benchmarks`): compiled TD on one trajectory against Monte
  Carlo at the same budget (their ratio, no target since issue 33), TD on many chains, and the compiled
  actor-critic (target ≥ 10⁶ transitions/s), in transitions per second.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.linalg import lu_factor, lu_solve

import ipmd
from ipmd import gridworld, steps

ROOT = Path(__file__).resolve().parents[1]
APPENDIX = ROOT / "reference" / "appendix_a"


def best_of(function, number: int, repeat: int = 7) -> float:
    """Seconds per call: the minimum over ``repeat`` timings of ``number`` calls."""
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def appendix_seconds_per_update(episodes: int = 1) -> float | None:
    """Mean seconds per update of Appendix A's code under Xvfb, or None if it cannot run here."""
    if shutil.which("xvfb-run") is None:
        return None
    try:
        import tkinter  # noqa: F401
    except ImportError:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.csv"
        subprocess.run(
            ["xvfb-run", "-a", sys.executable, "run_appendix.py", str(episodes), str(out)],
            cwd=APPENDIX, check=True, capture_output=True, timeout=600,
        )
        with out.open() as handle:
            seconds = [float(row["seconds"]) for row in csv.DictReader(handle) if int(row["k"]) >= 0]
    return float(np.mean(seconds))


def main() -> None:
    mdp = gridworld.thesis_tasks()
    schedule = steps.thesis_code(mdp.n_tasks)

    # Baseline: one factorization and solve of a 100×100 system with the tasks' 6 right-hand sides.
    system = np.eye(100) - 0.99 * np.einsum("sa,sat->st", ipmd.uniform_policy(mdp), mdp.P)
    rhs = np.random.default_rng(0).random((100, mdp.n_tasks))
    lu_seconds = best_of(lambda: lu_solve(lu_factor(system), rhs), number=2000)

    runs = [ipmd.ipmd(mdp, 600, schedule) for _ in range(7)]
    per_iteration = min(run.wall_time for run in runs) / 600
    total_600 = best_of(lambda: ipmd.ipmd(mdp, 600, schedule), number=1, repeat=5)
    long_run = ipmd.ipmd(mdp, 100_000, schedule)

    print("ipmd core benchmark (thesis tasks: N = 6, |S| = 100, |A| = 4, γ = 0.99)")
    print(f"  lu_factor + lu_solve, 100×100, 6 rhs : {lu_seconds * 1e6:9.1f} µs")
    print(f"  exact IPMD, per iteration (600 its)   : {per_iteration * 1e6:9.1f} µs")
    print(f"  ratio iteration / (lu_factor+lu_solve): {per_iteration / lu_seconds:9.2f}   (target ≤ 1.5)")
    print(f"  exact IPMD, 600 iterations in total   : {total_600 * 1e3:9.1f} ms")
    print(f"  exact IPMD, per iteration (10⁵ its)   : {long_run.wall_time / 1e5 * 1e6:9.1f} µs"
          f"  → 10⁶ iterations ≈ {long_run.wall_time * 10:.0f} s")

    slsqp = ipmd.ipmd(mdp, 6, schedule, mirror="slsqp")
    slsqp_per_iteration = slsqp.wall_time / 6
    print(f"  SLSQP mode, per iteration             : {slsqp_per_iteration * 1e3:9.1f} ms"
          f"  ({slsqp_per_iteration / per_iteration:,.0f}× the exact step)")
    appendix = appendix_seconds_per_update()
    if appendix is None:
        print("  Appendix A code: not run (needs tkinter and xvfb-run); the SLSQP mode above is a"
              " lower bound on its cost per update")
    else:
        print(f"  Appendix A code, per update (Xvfb)    : {appendix * 1e3:9.1f} ms"
              f"  → exact IPMD is {appendix / per_iteration:,.0f}× faster   (target ≥ 500×)")


def transitions_per_second(function) -> tuple[float, float]:
    """``function() -> transitions`` timed once: transitions per second of wall-clock time and
    per second of this process's CPU time (the second is what the code does on a core it has to
    itself; on a loaded machine the first is lower)."""
    wall, cpu = time.perf_counter(), time.process_time()
    transitions = function()
    return transitions / (time.perf_counter() - wall), transitions / (time.process_time() - cpu)


def sampling_benchmarks(repeat: int = 5) -> None:
    """Sampling throughput on thesis task 0 (γ = 0.99), in transitions/s, every method in this
    process and in turns (each repetition runs all of them, the best is kept), so that load on a
    shared machine hits them alike: ``monte_carlo_q`` and ``td_q`` on one trajectory (Algorithm
    2.2, compiled) at the same budget, 4 × 10⁶ transitions, under the uniform policy and under a
    random (Dirichlet) one (their ratio: since issue 33 compiled Monte Carlo rollouts outrun TD's
    one trajectory, and benchmarks/bench_monte_carlo.py holds Monte Carlo to a minimal compiled
    rollout); ``td_q`` on 1,000 chains
    sharing one table; and ``actor_critic`` (Algorithm 2.3, compiled; 10⁶ transitions recording f
    every 10⁵, and 10⁶ with the default records, log-spaced, 174 of them since issue 29; target
    ≥ 10⁶/s). Whole
    calls are timed, set-up included; the kernels are compiled (or loaded from numba's cache)
    before the clock starts."""
    from ipmd import sampling

    mdp = gridworld.thesis_tasks()
    uniform = ipmd.uniform_policy(mdp)
    dirichlet = np.random.default_rng(0).dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)
    sampling.td_q(mdp, uniform, 0, 1_000, seed=0)  # compile the kernels (or load them from the cache)
    ipmd.actor_critic(mdp, 1_000, steps.constant(0.01), seed=0, epsilon=0.3)
    runs = {}
    for label, pi in (("uniform π", uniform), ("Dirichlet π", dirichlet)):
        runs[f"monte_carlo_q, {label}"] = lambda pi=pi: sampling.monte_carlo_q(mdp, pi, 0, 4_000_000, seed=0)[1]
        runs[f"td_q, one trajectory, {label}"] = lambda pi=pi: sampling.td_q(mdp, pi, 0, 4_000_000, seed=0)[1]
    runs["td_q, chains = 1000, uniform π"] = lambda: sampling.td_q(mdp, uniform, 0, 4_000_000, seed=0, chains=1000)[1]
    runs["actor_critic, K = 10⁶, f every 10⁵"] = lambda: ipmd.actor_critic(
        mdp, 1_000_000, steps.constant(0.01), seed=0, epsilon=0.3, record_every=100_000).iterations
    critic = {
        "actor_critic, K = 10⁶, default records (log-spaced)": lambda: ipmd.actor_critic(
            mdp, 1_000_000, steps.constant(0.01), seed=0, epsilon=0.3).iterations,
    }
    best = {name: (0.0, 0.0) for name in (*runs, *critic)}
    for _ in range(repeat):
        for name, function in runs.items():
            best[name] = tuple(map(max, best[name], transitions_per_second(function)))
    for name, function in critic.items():  # long runs: once each
        best[name] = transitions_per_second(function)
    print(f"sampling throughput, M transitions/s (thesis task 0, γ = 0.99; wall-clock and CPU time, best of "
          f"{repeat} in turns; the last line once)")
    for name, (wall, cpu) in best.items():
        line = f"  {name:<45}: {wall / 1e6:6.2f} wall {cpu / 1e6:6.2f} cpu"
        if name.startswith("td_q, one"):
            mc_wall, mc_cpu = best["monte_carlo_q, " + name.split(", ")[-1]]
            line += f"   td/MC {wall / mc_wall:4.2f} wall {cpu / mc_cpu:4.2f} cpu   (no target: bench_monte_carlo.py)"
        elif name.startswith("actor_critic"):
            line += "   (target ≥ 1 M/s)"
        print(line)


def sparse_benchmarks(sides=(100, 316)) -> None:
    """Sparse layout, random mazes (6 tasks): an exact IPMD iteration with each solver (the
    automatic choice first; its analysis done once per run, before the loop) against a bare
    SciPy SuperLU factorisation (its default: COLAMD, partial pivoting) plus 2-RHS solve of the
    same I − γP_π, measured in turns (targets: ≤ 1.15 at 10⁴, ≤ 0.8 at 10⁵, ≤ 0.5 at 10⁶; values
    within 10⁻¹⁰ of SuperLU's); ``optimal_policy`` in the dense and sparse layouts and against
    pymdptoolbox's value iteration; ``objective`` at N = 600 against one solve (target ≤ 1.5).
    ``IPMD_BENCH_LARGE=1`` adds side 1000 (10⁶ states)."""
    import os

    import scipy.sparse as sps
    from scipy.sparse.linalg import splu

    from ipmd import linsolve
    from ipmd.evaluation.exact import Evaluator, solver_name

    if os.environ.get("IPMD_BENCH_LARGE"):
        sides = (*sides, 1000)
    targets = {100: 1.15, 316: 0.8, 1000: 0.5}
    solvers = ["auto"] + [name for name in ("superlu", "umfpack", "pardiso") if linsolve.installed(name)]
    print(f"sparse layout (random mazes, 6 tasks, |A| = 4, γ = 0.99): an exact IPMD iteration against SciPy's "
          f"SuperLU factor + 2-RHS solve; solvers installed: {', '.join(solvers[1:])}")
    for side in sides:
        mdp = gridworld.random_mazes(side, 6, density=0.05, seed=1)
        S = mdp.n_states
        pi = ipmd.uniform_policy(mdp)
        system = Evaluator(mdp, mdp.R).system_matrix(pi)
        rhs = np.random.default_rng(0).random((S, 2))
        reference = splu(system).solve(rhs)
        repeat, iterations = (3, 3) if S <= 10**5 else (2, 2)
        bare, per_iteration = [], {name: [] for name in solvers}
        for _ in range(repeat):  # in turns, so that a slow spell of the machine hits every column
            started = time.perf_counter()
            splu(system).solve(rhs)
            bare.append(time.perf_counter() - started)
            for name in solvers:
                per_iteration[name].append(ipmd.ipmd(mdp, iterations, steps.theorem(6), solver=name).wall_time
                                           / iterations)
        bare_best = min(bare)
        chosen = solver_name(mdp)
        print(f"  S = {S:>9,}: SuperLU (SciPy's default) {bare_best * 1e3:9.1f} ms; auto chose {chosen}")
        for name in solvers:
            seconds = min(per_iteration[name])
            target = f"   (target ≤ {targets[side]})" if name == "auto" and side in targets else ""
            error = ""
            if name != "auto":
                values = linsolve.PatternSolver(system, rhs[:, 0], name).solve(system.data, rhs)
                error = f", max |Δ| against SuperLU {np.abs(values - reference).max():.1e}"
            print(f"    {name:<8} IPMD iteration {seconds * 1e3:9.1f} ms, ratio {seconds / bare_best:5.2f}"
                  f"{error}{target}")
    maze = gridworld.random_mazes(40, 6, density=0.05, seed=1)
    dense = maze.dense()
    ours = best_of(lambda: ipmd.optimal_policy(maze), number=1, repeat=5)
    ours_dense = best_of(lambda: ipmd.optimal_policy(dense), number=1, repeat=5)
    print(f"  optimal_policy, 40×40 maze: sparse layout {ours * 1e3:7.1f} ms, dense layout {ours_dense * 1e3:7.1f} ms, "
          f"ratio {ours_dense / ours:5.2f}   (target ≤ 1)")
    try:
        import mdptoolbox.mdp as toolbox
    except ImportError:
        print("  pymdptoolbox not installed (pip install pymdptoolbox) for the comparison")
    else:
        S, A = maze.n_states, maze.n_actions
        blocks = [sps.csr_matrix(maze.P_flat[np.arange(S) * A + a]) for a in range(A)]

        def theirs():
            solver = toolbox.ValueIteration(blocks, maze.reward_sum, maze.gamma, epsilon=1e-10)
            solver.run()

        seconds = best_of(theirs, number=1, repeat=3)
        print(f"  pymdptoolbox ValueIteration (ε = 1e-10) {seconds * 1e3:7.1f} ms: the sparse layout "
              f"{seconds / ours:5.1f}×, the dense layout {seconds / ours_dense:5.1f}× faster   (target > 1)")
    mdp = gridworld.random_mazes(30, 600, density=0.05, seed=2).dense()
    pi = ipmd.uniform_policy(mdp)
    one = best_of(lambda: ipmd.evaluation.solve_values(mdp, pi, mdp.reward_sum[None]), number=20)
    full = best_of(lambda: ipmd.objective(mdp, pi), number=20)
    layout = ipmd.evaluation.solver_choice(mdp).layout  # given dense, evaluated sparse (issue 30's layout rule)
    print(f"  objective, N = 600, S = 900 (given dense, evaluated {layout}): {full * 1e3:7.2f} ms against one solve "
          f"{one * 1e3:7.2f} ms, ratio {full / one:5.2f}   (target ≤ 1.5)")


def layout_benchmarks(iterations: int = 200, repeat: int = 5) -> None:
    """Taxi-v4 (501 states with the absorbing one, 6 actions, P 0.2% non-zero, γ = 0.99): the time
    per exact IPMD iteration given dense, which the layout rule evaluates sparse, against given
    sparse (target: ratio ≤ 1.2) and against the dense layout forced (IPMD_LAYOUT=dense: LAPACK, the
    only layout before issue 30), all in this process on one BLAS thread; and the objectives of
    the three runs against each other."""
    import os

    from ipmd._core.floating import single_threaded_blas
    from ipmd.evaluation.exact import solver_choice

    try:
        taxi = ipmd.problems.from_gymnasium("Taxi-v4", gamma=0.99)
    except ImportError:
        print("layout: Taxi-v4 needs gymnasium (pip install 'ipmd[gym]'): not run")
        return
    sparse = taxi.sparse()
    schedule = steps.constant(1.0)

    def per_iteration(mdp, count=iterations):
        return min(ipmd.ipmd(mdp, count, schedule).wall_time for _ in range(repeat)) / count

    choice = solver_choice(taxi)
    with single_threaded_blas():
        given_dense, given_sparse = per_iteration(taxi), per_iteration(sparse)
        runs = {"dense": ipmd.ipmd(taxi, 20, schedule), "sparse": ipmd.ipmd(sparse, 20, schedule)}
        saved = os.environ.get("IPMD_LAYOUT")
        os.environ["IPMD_LAYOUT"] = "dense"
        try:
            forced = per_iteration(taxi, max(iterations // 4, 1))
            runs["forced dense"] = ipmd.ipmd(taxi, 20, schedule)
        finally:
            if saved is None:
                del os.environ["IPMD_LAYOUT"]
            else:
                os.environ["IPMD_LAYOUT"] = saved
    ratio = given_dense / given_sparse
    print(f"layout (Taxi-v4, S = {taxi.n_states}, |A| = {taxi.n_actions}, γ = 0.99; one BLAS thread): "
          f"{choice.layout_reason}, solver {choice.solver}")
    print(f"  exact IPMD iteration, Taxi given dense : {given_dense * 1e3:7.3f} ms")
    print(f"  exact IPMD iteration, Taxi given sparse: {given_sparse * 1e3:7.3f} ms")
    print(f"  ratio dense / sparse                   : {ratio:7.2f}   (target ≤ 1.2: "
          f"{'met' if ratio <= 1.2 else 'NOT met'})")
    print(f"  the dense layout forced (LAPACK)       : {forced * 1e3:7.3f} ms, {forced / given_sparse:5.1f}× the "
          f"sparse layout")
    gap = max(float(np.abs(run.objective - runs["forced dense"].objective).max()
                    / np.abs(runs["forced dense"].objective).max()) for run in (runs["dense"], runs["sparse"]))
    print(f"  objectives of 20 iterations against the forced dense layout: max relative difference {gap:.1e}")


def late_run_benchmark(side: int = 316) -> None:
    """SuperLU late in a run, where π puts probabilities down to 10⁻⁴⁰ on bad actions and the LU
    factors of I − γP_π fill with subnormal numbers: a bare factorisation against one with them
    flushed to zero (ipmd._floating, target: flushed faster), and an exact IPMD iteration from
    that policy against the flushed factorisation (target ≤ 1.3)."""
    from scipy.sparse.linalg import splu

    from ipmd._core import floating as _floating
    from ipmd.evaluation.exact import Evaluator
    from ipmd.linsolve import PatternSolver

    mdp = gridworld.random_mazes(side, 6, seed=1, gamma=0.9, rho="uniform")
    late = ipmd.ipmd(mdp, 10, steps.constant(5.0)).policy
    rhs = np.random.default_rng(0).random((mdp.n_states, 2))
    print(f"late in a run (random maze, S = {mdp.n_states:,}, 6 tasks, γ = 0.9; π after 10 steps of α = 5, "
          f"smallest probability {late[late > 0].min():.0e})")

    evaluator = Evaluator(mdp, mdp.R)
    for name, pi in (("π₀ (uniform)", ipmd.uniform_policy(mdp)), ("late π", late)):
        system = evaluator.system_matrix(pi)
        bare = best_of(lambda system=system: splu(system).solve(rhs), number=1, repeat=3)
        ours = PatternSolver(system, rhs[:, 0], "superlu")  # no pivoting, ordered once, subnormals flushed
        flush = best_of(lambda system=system, ours=ours: ours.solve(system.data, rhs), number=1, repeat=3)
        print(f"  {name:<13}: SciPy's SuperLU {bare * 1e3:7.1f} ms, the package's SuperLU {flush * 1e3:7.1f} ms: "
              f"{bare / flush:4.2f}× faster   (target > 1 late in a run)")
    if not _floating.supported():
        print("  (flush-to-zero is not available on this machine: both columns are the bare SuperLU)")
    per_iteration = min(ipmd.ipmd(mdp, 3, steps.theorem(6), pi0=late, solver="superlu").wall_time
                        for _ in range(3)) / 3
    print(f"  IPMD iteration from the late π (SuperLU): {per_iteration * 1e3:7.1f} ms, ratio to the package's "
          f"factorisation {per_iteration / flush:5.2f}   (target ≤ 1.3)")


def garnet_benchmarks(sizes=(1_000, 2_000)) -> None:
    """GARNET MDPs (4 actions, branching 5, 6 tasks): an exact IPMD iteration with the automatic
    choice (GMRES: it converges within the probe) against the same with SuperLU, whose LU factors
    fill in almost completely on random transitions (target: auto faster)."""
    from ipmd import generators
    from ipmd.evaluation.exact import solver_name

    print("GARNET (|A| = 4, branching 5, 6 tasks, γ = 0.99): exact IPMD iteration, auto against SuperLU")
    for n in sizes:
        mdp = generators.garnet(n, 4, 5, 6, seed=0)
        seconds = {solver: min(ipmd.ipmd(mdp, 3, steps.theorem(6), solver=solver).wall_time for _ in range(3)) / 3
                   for solver in ("superlu", "auto")}
        print(f"  S = {n:>7,}: SuperLU {seconds['superlu'] * 1e3:9.1f} ms, auto ({solver_name(mdp)}) "
              f"{seconds['auto'] * 1e3:8.1f} ms per iteration: {seconds['superlu'] / seconds['auto']:6.1f}× faster"
              f"   (target > 1)")


SECTIONS = {"core": lambda: main(), "sampling": lambda: sampling_benchmarks(), "sparse": lambda: sparse_benchmarks(),
            "layout": lambda: layout_benchmarks(), "late": lambda: late_run_benchmark(),
            "garnet": lambda: garnet_benchmarks()}

if __name__ == "__main__":  # every section, or those named: python benchmarks/bench_core.py sparse garnet
    for section in sys.argv[1:] or SECTIONS:
        SECTIONS[section]()
