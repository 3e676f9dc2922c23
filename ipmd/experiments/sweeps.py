"""Sweeps: many runs from one spec, in parallel on joblib or a Dask cluster, resumable, tidy.

A spec (a TOML file or the equivalent dict)::

    name = "orders"
    seeds = 20            # runs per setting
    master_seed = 0
    record = "log"        # "log": log-spaced k plus the last k; "all": every k
    targets = [0.01]      # optional: runs.parquet gets k_to_0.01, the first k from which the
                          # error stays below 1% of the initial error (NaN if never), and
                          # best_k_to_0.01, the first k at which it is below (the best iterate);
                          # sample-based runs also transitions_to_0.01, best_transitions_to_0.01
    [problem]
    tasks = "thesis"      # any value that `ipmd run --tasks` accepts; "{seed}" in it is
                          # replaced by the replicate's seed (a new random instance per seed)
    gamma = 0.99
    [solver]
    method = "ipmd"       # ipmd | pmd | actor_critic
    order = ["cyclic", "random", "shuffled"]
    step = "thesis"       # the CLI's step syntax
    iterations = 3000
    solver = "auto"       # optional: the linear solver of the exact evaluations (ipmd.linsolve);
                          # runs.parquet records the one used (solver_used), manifest.json the
                          # ones each problem used (solvers)
    certify = true        # optional, one bool (not swept; default false), for ipmd, pmd and
                          # aggregated_ipmd only: each run records C(π_{k+1}) ≥ f* − f(π_{k+1}),
                          # the reach certificate (ipmd.theory.certificate), and results.parquet
                          # gets the column certificate at the recorded k; objective is unchanged

Any value given as a list is swept; the settings are the Cartesian product of the lists. The
seed of replicate j is drawn from ``numpy.random.SeedSequence(master_seed)`` spawned at j (the
same j in every setting: common random numbers across settings), recorded as the integer
``seed`` that reproduces the run when passed to the API.

Every finished run is written atomically to ``DIR/runs/<run>.parquet`` and ``<run>.json``; the
tables ``results.parquet`` (one row per run and recorded k) and ``runs.parquet`` (one row per
run) are assembled from those files, with ``manifest.json``. Re-running skips finished runs.

What a sweep guarantees (``tests/test_sweep_integrity.py``):

- **Seeds exact.** ``seed`` is ``uint64`` in every table and every run (replicate seeds fill
  [0, 2⁶⁴)), so passing it to the API reproduces the run bit for bit.
- **Size checked first.** The number of runs (the product of the lists' lengths × seeds, never
  materialised) must be at most :data:`MAX_RUNS`, and the tables' memory must fit this machine
  (:func:`ipmd._core.validate.check_memory`), before anything is written.
- **One spec per directory, one row per run.** ``--out`` must be empty, new, or a sweep of a
  compatible spec holding nothing else; duplicate list values (and settings that differ only in
  options with no effect on them) are refused, as is an option that does not apply to a
  setting's method (``horizon`` without ``q_estimator = "monte_carlo"``, ``q_estimator`` with
  ``pmd``, …), by name. A corrupt manifest is named in one line; a corrupt run file is a run
  not finished, recomputed.
- **Nothing written after return.** Workers compute and return; only the calling process writes
  into ``DIR`` (atomically). An exception or interrupt in the caller (Ctrl-C, SIGTERM under the
  CLI) cancels the runs not started and kills the workers (loky's processes, a local Dask
  cluster) before it propagates.

The optimum f* = f(π*) of each distinct problem (its ``tasks`` after the ``{seed}`` substitution,
and ``gamma``) is computed once per sweep and kept in ``DIR/problems/<key>.json``, shared by every
seed and solver setting of that problem and by a resumed sweep; a worker keeps its last few built
problems in memory, and scans the BLAS libraries once (each run then pins them to one thread).

What is kept cannot poison the results (``tests/test_fuzz_sweeps.py``). Each f* entry and each
finished run's record carries the SHA-256 of its key and value (for a run: its record, which holds
its setting and seed, and its table's bytes). An entry is used only if that digest matches, its
numbers are finite, and it is plausible: f* at least every objective recorded with it (of its
problem's finished runs in ``DIR``, and of the run reading it) less :data:`OPTIMUM_TOLERANCE` ×
max(1, |f*|); a run's objectives at most its f* by as much, its errors f* minus its objectives.
Anything else (edited, truncated, NaN, infinite, written by an older ipmd without a digest) is
recomputed, with one line on stderr naming the file and the reason. The digest guards against
damage and edits, not against someone who recomputes it.

The sweep is built in one module per responsibility, each importing only those before it:
:mod:`~ipmd.experiments.spec` (load, validate, expand), :mod:`~ipmd.experiments.jobs` (one run
and the f* cache), :mod:`~ipmd.experiments.store` (the kept files, their integrity and the
tables), :mod:`~ipmd.experiments.dispatch` (serial, loky, Dask; signals and workers),
:mod:`~ipmd.experiments.runner` (:func:`sweep`) and :mod:`~ipmd.experiments.studies` (the
notebooks' sweeps). This module holds their public names.
"""

from __future__ import annotations

from .jobs import OPTIMUM_TOLERANCE as OPTIMUM_TOLERANCE
from .runner import sweep
from .spec import DEFAULTS as DEFAULTS
from .spec import MAX_RUNS, SPEC_KEYS, expand, load_spec, replicate_seed
from .spec import METHODS as METHODS
from .spec import NEUTRAL as NEUTRAL
from .spec import REQUIRED as REQUIRED
from .store import SEED_DTYPE as SEED_DTYPE
from .studies import committed_sweep, notebook_sweep

__all__ = ["sweep", "load_spec", "expand", "notebook_sweep", "committed_sweep", "replicate_seed", "SPEC_KEYS",
           "MAX_RUNS"]
