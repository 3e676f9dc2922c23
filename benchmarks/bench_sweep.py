"""Benchmark of a sweep's overhead (issue 20, part 4: sweeps at the cost of their runs).

Everything is measured in this one process, in CPU time (``time.process_time``), best of a few
repeats, each sweep in a fresh temporary directory:

- the serial sweep (``jobs=1``) of 40 runs of 50 iterations of exact IPMD with the theorem's step
  on the thesis tasks, as 40 seeds of one setting and as 4 seeds of 10 settings (the five orders ×
  two steps), against a plain loop that builds the problem and calls :func:`ipmd.ipmd` for the
  same runs (target: CPU per run ≤ 1.3× the loop's); and, since the sweep builds a problem once
  per worker, against the loop that builds it once too (the sweep's bookkeeping alone);
- the assembly of ``results.parquet`` and ``runs.parquet`` from the 40 runs' files at the end of
  the sweep (target ≤ 0.2 s);
- resuming the finished sweep (every run skipped: no run and no optimum recomputed).
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import time
from pathlib import Path

import ipmd
from ipmd import gridworld, steps
from ipmd.experiments import jobs, store
from ipmd.experiments import sweeps as experiments

ITERATIONS = 50

#: 40 runs as 40 seeds of one setting.
SEEDS = {"name": "bench-seeds", "seeds": 40, "master_seed": 0,
         "problem": {"tasks": "thesis", "gamma": 0.99},
         "solver": {"method": "ipmd", "order": "random", "step": "theorem", "iterations": ITERATIONS}}

#: 40 runs as 4 seeds of 10 settings.
SETTINGS = {"name": "bench-settings", "seeds": 4, "master_seed": 0,
            "problem": {"tasks": "thesis", "gamma": 0.99},
            "solver": {"method": "ipmd", "order": ["cyclic", "random", "shuffled", "bounded", "block"],
                       "step": ["theorem", "thesis"], "iterations": ITERATIONS}}


def plain_loop(spec: dict, rebuild: bool = True) -> None:
    """The runs of ``spec`` without a sweep: build the problem (once, unless ``rebuild``), call
    :func:`ipmd.ipmd`."""
    spec = experiments.load_spec(spec)
    built = gridworld.thesis_tasks(spec["problem"]["gamma"])
    for setting in experiments.expand(spec):
        for replicate in range(spec["seeds"]):
            seed = experiments.replicate_seed(spec["master_seed"], replicate)
            mdp = gridworld.thesis_tasks(setting["gamma"]) if rebuild else built
            step = steps.theorem(mdp.n_tasks) if setting["step"] == "theorem" else steps.thesis_code(mdp.n_tasks)
            options = {"tau": mdp.n_tasks} if setting["order"] in ("bounded", "block") else {}
            ipmd.ipmd(mdp, setting["iterations"], step, order=setting["order"], seed=seed, **options)


def cpu_seconds(function, repeat: int) -> float:
    """The least CPU time of ``repeat`` calls of ``function``."""
    return min(cpu_times({"": function}, repeat)[""])


def cpu_times(functions: dict, repeat: int) -> dict:
    """The CPU time of each of ``functions`` (name → function), ``repeat`` times each, taken in
    turn (so that a load on the machine weighs on them alike)."""
    times = {name: [] for name in functions}
    for _ in range(repeat):
        for name, function in functions.items():
            started = time.process_time()
            function()
            times[name].append(time.process_time() - started)
    return times


def sweep_benchmark(repeat: int = 7) -> dict:
    """Print, and return, the sweep's CPU per run against the plain loop's, and the assembly time."""
    numbers = {}
    print(f"sweep overhead benchmark (thesis tasks, exact IPMD, {ITERATIONS} iterations a run, serial; "
          f"CPU time, best of {repeat})")
    with tempfile.TemporaryDirectory() as tmp:
        fresh = iter(range(10**6))

        def sweep(spec):
            jobs._built_problem.cache_clear()  # a worker's first run builds the problem, as the loop does
            return experiments.sweep(spec, Path(tmp) / f"{spec['name']}-{next(fresh)}", jobs=1, progress=False)

        sweep(SEEDS)  # warm: imports, compiled kernels
        for label, spec in (("40 seeds × 1 setting", SEEDS), ("4 seeds × 10 settings", SETTINGS)):
            runs = spec["seeds"] * len(experiments.expand(experiments.load_spec(spec)))
            times = cpu_times({"loop": lambda spec=spec: plain_loop(spec),
                               "once": lambda spec=spec: plain_loop(spec, rebuild=False),
                               "sweep": lambda spec=spec: sweep(spec)}, repeat)
            loop, once, swept = (min(times[name]) / runs for name in ("loop", "once", "sweep"))
            numbers[label] = swept / loop
            print(f"  {label}: plain loop {loop * 1e3:6.2f} ms/run, sweep {swept * 1e3:6.2f} ms/run, "
                  f"ratio {swept / loop:5.2f} (target ≤ 1.3)")
            print(f"  {' ' * len(label)}  against the loop building the problem once ({once * 1e3:6.2f} ms/run): "
                  f"ratio {swept / once:5.2f}")

        out = Path(tmp) / "assembled"
        experiments.sweep(SEEDS, out, jobs=1, progress=False)
        # the assembly alone: the sweep's last step (a private function, timed here by name)
        all_runs = [jobs.run_id(setting, experiments.replicate_seed(0, j))
                    for setting in experiments.expand(experiments.load_spec(SEEDS)) for j in range(SEEDS["seeds"])]
        assembly = cpu_seconds(lambda: store.assemble(out, all_runs, SEEDS["name"]), repeat)
        numbers["assembly"] = assembly
        print(f"  assembling the tables: {assembly:.3f} s (target ≤ 0.2)")
        with contextlib.redirect_stderr(io.StringIO()):  # "all 40 runs already finished"
            resume = cpu_seconds(lambda: experiments.sweep(SEEDS, out, jobs=1, progress=False), repeat)
        numbers["resume"] = resume
        print(f"  resuming the finished sweep (40 runs skipped): {resume:.3f} s")
    return numbers


if __name__ == "__main__":
    sweep_benchmark()
