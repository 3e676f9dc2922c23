"""What the actor-critic's records cost (issue 29): run with ``.venv/bin/python benchmarks/bench_actor_critic.py``.

:func:`ipmd.actor_critic` evaluates f exactly, for the record, after some of its updates. This
script measures, in one process and in turns (each repetition runs every variant, the fastest of
each is kept, so that load on a shared machine hits them alike), on the thesis' mazes (γ = 0.99,
ε = 0.3, a constant step 0.01, seed 0), for K = 10⁵ and 10⁶ transitions:

- ``default``: the default records (spaced in log k, :func:`ipmd.solvers.actor_critic.default_records`);
- ``grid ⌈K/10⁴⌉``: ``record_every=⌈K/10⁴⌉``, the default before issue 29, which the sweeps keep;
- ``once``: ``record_every=K``, f recorded after the last update only, the baseline.

For each it prints the transitions per second (of CPU time: the runs use one core, BLAS on one
thread) and the share of the run that is not the transitions, three ways:

- ``vs once``: 1 − t(once)/t(variant), whole calls against the baseline (noisy on a loaded
  machine: two runs of the same variant differ by a few per cent);
- ``outside loop``: the call's time outside the compiled loop over transitions (timed directly
  around ``actor_critic_steps``) over the call's time: the records with everything they take
  (the exact evaluations, reading π out, ending and restarting the loop) and the set-up, which
  the ``once`` row shows alone;
- ``in f``: the time inside the exact evaluations of f (timed around ``Evaluator.solve``) over
  the call's time.

The target: the default's records at most 10% of its run time. The rows are written to
``build/bench/actor_critic.csv`` (atomically), with the target's verdict on the default's rows
(``in_f`` ≤ 10%); ``make bench`` runs it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the runs are single-threaded

import argparse  # noqa: E402
import importlib  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import pandas as pd  # noqa: E402

import ipmd  # noqa: E402
from ipmd import gridworld, steps  # noqa: E402
from ipmd._core.io import atomic_write_text  # noqa: E402
from ipmd.evaluation.exact import Evaluator  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "build" / "bench" / "actor_critic.csv"
#: The default records' share of a run (time in the evaluations of f) that issue 29 allows.
TARGET = 0.10

# The module, not the function of the same name that ipmd.solvers re-exports over it.
module = importlib.import_module("ipmd.solvers.actor_critic")
LOOP = module.actor_critic_steps


LOOP_SECONDS = [0.0]  # CPU seconds inside the compiled loop, this run


def timed_loop(*args, **kwargs):  # type: ignore[no-untyped-def]
    """The compiled loop of :func:`ipmd.actor_critic`, adding up the seconds it takes."""
    start = time.process_time()
    try:
        return LOOP(*args, **kwargs)
    finally:
        LOOP_SECONDS[0] += time.process_time() - start


class TimedEvaluator(Evaluator):
    """The evaluator of :func:`ipmd.actor_critic`, adding up the seconds its ``solve`` takes."""

    seconds = 0.0

    def solve(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        start = time.process_time()
        try:
            return super().solve(*args, **kwargs)
        finally:
            TimedEvaluator.seconds += time.process_time() - start


def timed_run(mdp, iterations: int, record_every: int | None) -> tuple[float, float, float, int]:
    """One run: CPU seconds of the whole call, inside the compiled loop and inside the evaluations
    of f, and the number of records."""
    TimedEvaluator.seconds, LOOP_SECONDS[0] = 0.0, 0.0
    start = time.process_time()
    run = ipmd.actor_critic(mdp, iterations, steps.constant(0.01), seed=0, epsilon=0.3, record_every=record_every)
    return time.process_time() - start, LOOP_SECONDS[0], TimedEvaluator.seconds, int(run.recorded.size)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="repetitions in turns; the fastest is kept (5)")
    parser.add_argument("--iterations", type=int, nargs="+", default=[100_000, 1_000_000],
                        help="the run lengths K (10⁵ and 10⁶)")
    args = parser.parse_args()
    mdp = gridworld.thesis_tasks()
    module.Evaluator = TimedEvaluator  # type: ignore[misc]  # time the evaluations inside actor_critic
    module.actor_critic_steps = timed_loop  # and its compiled loop
    ipmd.actor_critic(mdp, 1_000, steps.constant(0.01), seed=0, epsilon=0.3)  # compile (or load) the kernel
    print(f"actor-critic on the thesis' mazes (γ = 0.99, ε = 0.3), CPU time, fastest of {args.repeat} in turns")
    print(f"{'K':>10} {'records':<14} {'J':>6} {'M transitions/s':>16} {'vs once':>8} {'outside loop':>13} "
          f"{'in f':>6}")
    rows: list[dict] = []
    for iterations in args.iterations:
        variants = {"default": None, "grid ⌈K/10⁴⌉": module.grid_record_every(iterations), "once": iterations}
        best: dict[str, tuple[float, float, float, int]] = {}
        for _ in range(args.repeat):
            for name, record_every in variants.items():
                measured = timed_run(mdp, iterations, record_every)
                if name not in best or measured[0] < best[name][0]:
                    best[name] = measured
        baseline = best["once"][0]
        for name, (seconds, in_loop, in_f, records) in best.items():
            print(f"{iterations:>10,} {name:<14} {records:>6,} {iterations / seconds / 1e6:>16.2f} "
                  f"{1 - baseline / seconds:>8.1%} {1 - in_loop / seconds:>13.1%} {in_f / seconds:>6.1%}")
            rows.append({"iterations": iterations, "records": name, "J": records,
                         "mega_transitions_per_s": round(iterations / seconds / 1e6, 3),
                         "vs_once": round(1 - baseline / seconds, 4), "outside_loop": round(1 - in_loop / seconds, 4),
                         "in_f": round(in_f / seconds, 4),
                         "target": ("met" if in_f / seconds <= TARGET else "missed") if name == "default" else ""})
    OUT.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT, pd.DataFrame(rows).to_csv(index=False))
    missed = [row for row in rows if row["target"] == "missed"]
    print(f"wrote {OUT}: the default records' share of a run ≤ {TARGET:.0%}: "
          + ("met" if not missed else f"MISSED at K = {', '.join(str(row['iterations']) for row in missed)}"))


if __name__ == "__main__":
    main()
