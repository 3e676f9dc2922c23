"""The sparse solvers side by side (issue 33). Run with `make bench`, or a section alone:
``python benchmarks/bench_solvers.py solvers`` (or ``choices``).

- ``solvers``: an exact IPMD iteration (Evaluator: one solve, two right-hand sides) with
  ``solver="auto"`` and with every solver offered (:data:`ipmd.linsolve.SOLVERS` installed here),
  in turns (in a random order each), on random mazes of 10⁴ states at γ = 0.9 and
  0.99, of 10⁵ states at γ = 0.9, and on a 2,000-state GARNET at γ = 0.99; medians of the
  repetitions, on one BLAS thread. Targets: auto within 1.2× of the fastest solver offered on
  each; auto at most 0.6× SuperLU on the 10⁵ maze at γ = 0.9. The table goes to
  ``build/bench/solvers.csv`` (with the machine), for the pages to quote.
  Every solver's V of the uniform policy against SciPy's SuperLU (its default: COLAMD, partial
  pivoting), relative to ‖V‖∞ (BiCGSTAB's certificate is relative: 10⁻¹⁰).
- ``choices``: for every problem that ``make figures`` runs live (not read from a committed
  sweep), auto's solver under this checkout's rule and under the rule of :data:`BASE` (the
  commit before issue 33, read with ``git show``), with the non-zeros of I − γP_π that decide.
  A problem whose choice is the same runs the same code, so its results are bit-identical.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

import ipmd
from ipmd import generators, gridworld, linsolve, steps
from ipmd._core.floating import single_threaded_blas
from ipmd._core.io import atomic_write_text
from ipmd.evaluation.exact import Evaluator, SparseSystem, evaluation_layout, solver_name

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "build" / "bench" / "solvers.csv"

#: The commit whose automatic rule ``choices`` compares with (the last before issue 33).
BASE = "43679f6"


def machine() -> str:
    """The processor, from lscpu (the numbers depend on it)."""
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown machine"
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    return f"{fields.get('Model name', '?').strip()}, {fields.get('CPU(s)', '?').strip()} CPUs"


def offered() -> list[str]:
    return [name for name in linsolve.SOLVERS if name != "auto" and linsolve.installed(name)]


def solver_benchmarks(repeat: int = 7) -> None:
    """The ``solvers`` section of the module docstring. Each turn runs the solvers in a random
    order (seeded), each timed run right after an untimed one-iteration run of the same solver
    (so that what ran before, a SuperLU filling 50 MB on the GARNET, is not charged to it); the
    slowest solvers (GMRES on the mazes, the direct ones on the GARNET, 4–140× the fastest) run
    fewer iterations: they decide nothing."""
    from scipy.sparse.linalg import splu

    # (problem, iterations per timed run, the slow solvers' iterations)
    problems = {"maze 10⁴, γ = 0.9": (gridworld.random_mazes(100, 6, seed=1, gamma=0.9, rho="uniform"), 10,
                                      {"gmres": 3}),
                "maze 10⁴, γ = 0.99": (gridworld.random_mazes(100, 6, seed=1, gamma=0.99, rho="uniform"), 10,
                                       {"gmres": 2}),
                "maze 10⁵, γ = 0.9": (gridworld.random_mazes(316, 6, seed=1, gamma=0.9, rho="uniform"), 3, {}),
                "GARNET 2,000, γ = 0.99": (generators.garnet(2000, 4, 5, 6, seed=0, gamma=0.99), 20,
                                           {"superlu": 2, "umfpack": 2})}
    rng = np.random.default_rng(0)
    names = ["auto", *offered()]
    rows = ["problem,n_states,nonzeros,solver,chosen,ms_per_iteration,of_fastest,relative_error,machine"]
    print(f"solvers side by side ({machine()}; one BLAS thread): an exact IPMD iteration (ms, median of {repeat} "
          f"runs in turns), ratio to the fastest offered; |ΔV|/‖V‖∞ against SciPy's SuperLU")
    with single_threaded_blas():
        for label, (mdp, iterations, slow) in problems.items():
            schedule = steps.theorem(mdp.n_tasks)
            seconds: dict[str, list[float]] = {name: [] for name in names}
            for name in names:  # the choice and the analysis, before the clock
                ipmd.ipmd(mdp, 1, schedule, solver=name)
            for _ in range(repeat):  # in turns, so that a slow spell of the machine hits every solver
                for name in rng.permutation(names):
                    count = slow.get(name, iterations)
                    ipmd.ipmd(mdp, 1, schedule, solver=name)
                    seconds[name].append(ipmd.ipmd(mdp, count, schedule, solver=name).wall_time / count)
            median = {name: float(np.median(values)) for name, values in seconds.items()}
            fastest = min(median[name] for name in names[1:])
            chosen = solver_name(mdp)
            evaluator = Evaluator(mdp, mdp.R)
            pi = ipmd.uniform_policy(mdp)
            system = evaluator.system_matrix(pi)
            rhs = np.column_stack([np.einsum("sa,sa->s", pi, mdp.reward_sum), np.einsum("sa,sa->s", pi, mdp.R[0])])
            reference = splu(system).solve(rhs)
            print(f"  {label} (S = {mdp.n_states:,}, nnz {system.nnz:,}): auto chose {chosen}")
            for name in names:
                error = ""
                line = f"    {name:<9} {median[name] * 1e3:9.1f} ms  ×{median[name] / fastest:5.2f} of the fastest"
                if name == "auto":
                    ratio = median["auto"] / fastest
                    line += f"   (target ≤ 1.2: {'met' if ratio <= 1.2 else 'NOT met'})"
                    if label == "maze 10⁵, γ = 0.9":
                        against = median["auto"] / median["superlu"]
                        line += f"; {against:4.2f} of SuperLU (target ≤ 0.6: {'met' if against <= 0.6 else 'NOT met'})"
                else:
                    values = linsolve.PatternSolver(system, rhs[:, 0], name).solve(system.data, rhs)
                    error = f"{np.abs(values - reference).max() / np.abs(reference).max():.1e}"
                    line += f"   |ΔV|/‖V‖∞ {error}"
                print(line, flush=True)
                rows.append(f'"{label}",{mdp.n_states},{system.nnz},{name},{chosen if name == "auto" else name},'
                            f'{median[name] * 1e3:.2f},{median[name] / fastest:.3f},{error},"{machine()}"')
    OUT.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT, "\n".join(rows) + "\n")
    print(f"  wrote {OUT.relative_to(ROOT)}")


# -- the problems make figures runs live ---------------------------------------------------------

#: The sweeps the notebooks run with experiments.notebook_sweep (outside the fast setting the
#: others are read from notebooks/sweeps/<name>/): grep notebooks/*.py for notebook_sweep.
LIVE_SWEEPS = ("aggregated_tuning", "aggregated_methods", "aggregated_random", "aggregated_rates",
               "aggregated_sampled", "orders", "gamma_n", "sample_mc_09", "sample_mc_099", "sample_td_09",
               "sample_td_099", "sample_mc_truncated_09", "sample_actor_critic_09")


def live_problems() -> dict[str, ipmd.MultiTaskMDP]:
    """Every problem the notebooks build themselves or sweep live, by a short name."""
    from ipmd.problems import gymnasium as gym_problems
    from ipmd.problems.specs import parse_task_spec

    found: dict[str, ipmd.MultiTaskMDP] = {}
    for name in LIVE_SWEEPS:
        problem = tomllib.loads((ROOT / "notebooks" / "sweeps" / f"{name}.toml").read_text())["problem"]
        tasks = problem["tasks"] if isinstance(problem["tasks"], list) else [problem["tasks"]]
        gammas = problem["gamma"] if isinstance(problem["gamma"], list) else [problem["gamma"]]
        for task in tasks:
            for gamma in gammas:
                found.setdefault(f"{task}, γ = {gamma}", parse_task_spec(task).build(gamma))
    for gamma in (0.5, 0.9, 0.95, 0.99):  # figure_4_*, theory, certificates, sample_complexity
        found[f"thesis, γ = {gamma} (notebooks)"] = gridworld.thesis_tasks(gamma)
    found["thesis-continuing (theory)"] = gridworld.thesis_tasks(continuing=True)
    for seed in range(8):  # certificates.py's local rate: GARNET(4, 3, 2, 2), γ = 0.7
        found[f"garnet 4 states, seed {seed} (certificates)"] = generators.garnet(4, 3, 2, 2, seed=seed, gamma=0.7)
    for seed in range(20):  # sample_scaling.py
        found[f"maze side 10, 2 tasks, seed {seed} (sample_scaling)"] = gridworld.random_mazes(
            10, 2, seed=seed, gamma=0.9, rho="uniform")
    for gamma in (0.9, 0.95, 0.99):
        found[f"multitask 10, N = 6, γ = {gamma} (aggregated)"] = gridworld.multitask(
            10, gridworld.HELL_COORD[:6], gamma=gamma)
    found["FrozenLake 8×8 (environments)"] = gym_problems.from_gymnasium("FrozenLake-v1", gamma=0.99, map_name="8x8")
    found["FrozenLake 4×4 (environments)"] = gym_problems.from_gymnasium("FrozenLake-v1", gamma=0.95)
    found["CliffWalking (environments)"] = gym_problems.from_gymnasium("CliffWalking-v1", gamma=0.95)
    found["FrozenLake goals (environments)"] = gym_problems.frozenlake_goals(gamma=0.99, map_name="8x8")
    found["CliffWalking penalties (environments)"] = gym_problems.cliffwalking_penalties(gamma=0.95)
    found["Taxi destinations (environments)"] = gym_problems.taxi_destinations(gamma=0.99)
    return found


def base_rule():
    """The automatic rule of :data:`BASE`: its linsolve module, loaded beside this one (or None
    without git)."""
    try:
        source = subprocess.run(["git", "show", f"{BASE}:ipmd/evaluation/linsolve.py"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = Path(tempfile.mkdtemp()) / "linsolve_base.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("ipmd.evaluation._linsolve_base", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def choice_listing() -> None:
    """The ``choices`` section of the module docstring."""
    base = base_rule()
    print(f"auto's solver for every problem make figures runs live: this checkout against {BASE} "
          f"(issue 33's base)")
    changed = 0
    for label, mdp in live_problems().items():
        chosen, evaluated = evaluation_layout(mdp)
        if chosen.name == "dense":
            now = before = "lapack"
            size = f"dense, S = {mdp.n_states}"
        else:
            system = SparseSystem(evaluated)
            uniform = np.full((evaluated.n_states, evaluated.n_actions), 1.0 / evaluated.n_actions)
            matrix = system.matrix(uniform)
            matrix.sort_indices()
            rhs = np.einsum("sa,sa->s", uniform, evaluated.reward_sum)
            now = system.solver_name
            before = "?" if base is None else base.PatternSolver(matrix, rhs, "auto").name
            size = f"sparse, S = {evaluated.n_states}, nnz {matrix.nnz:,}"
        changed += now != before
        print(f"  {label:<60} {size:<28} before {before:<8} after {now:<8} {'same' if now == before else 'CHANGED'}")
    print(f"  {changed} changed")


SECTIONS = {"solvers": solver_benchmarks, "choices": choice_listing}

if __name__ == "__main__":  # every section, or those named
    started = time.perf_counter()
    for section in sys.argv[1:] or SECTIONS:
        SECTIONS[section]()
    print(f"({time.perf_counter() - started:.0f} s)")
