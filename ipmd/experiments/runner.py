"""The sweep: :func:`sweep` plans the runs of a spec that ``out`` does not hold finished (the
spec, :mod:`ipmd.experiments.spec`; the kept runs, :mod:`ipmd.experiments.store`), dispatches
them (:mod:`ipmd.experiments.dispatch`) and assembles the tables. What it guarantees:
:mod:`ipmd.experiments.sweeps`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._core.io import atomic_write_text
from .._core.types import PathLike
from .._core.validate import progress_disable
from .dispatch import WorkerDied, n_workers, quiet_trackers, run_all
from .jobs import NO_DIGEST, problem_key, problem_of, run_id
from .spec import as_list, expand, load_spec, replicate_seed
from .store import (
    assemble,
    check_compatible,
    check_run_files,
    existing_spec,
    kept_run,
    manifest_record,
    remove_temporaries,
    unusable_optima,
)

__all__ = ["sweep"]


def sweep(spec: PathLike | dict[str, Any], out: PathLike, jobs: int = 1, scheduler: str | None = None,
          progress: bool | None = None) -> pd.DataFrame:
    """Run every (setting, seed) of ``spec`` not yet finished in ``out``; returns the tidy
    results (``results.parquet``).

    Parameters
    ----------
    spec : path or dict
        See :mod:`ipmd.experiments.sweeps`.
    out : path
        The sweep's directory (created). An existing one must hold the same spec, or one whose
        seeds or swept lists only grew, and nothing a sweep does not write.
    jobs : int
        1 runs in this process; N > 1 uses loky's process pool (joblib's) with at most N workers
        (never more than the runs to do or the cores); −1 every core. With ``scheduler="local"``,
        the number of Dask worker processes (bounded the same way).
    scheduler : str, optional
        ``"tcp://host:8786"``: an existing Dask cluster; ``"local"``: a ``LocalCluster`` of
        processes started for this sweep. Needs ``pip install ipmd[dask]``.
    progress : bool, optional
        A tqdm bar over the runs on stderr: None (the default) only when stderr is a terminal
        (tqdm's ``disable=None``, so a log file gets no updates), True always, False never.

    Finished runs and f* are kept in ``out`` and reused only if their digests match and their
    values are finite and plausible (see :mod:`ipmd.experiments.sweeps`); an entry that is not is
    recomputed, with one line on stderr that names its file and says why.

    A run that raises is recorded with its error in ``runs.parquet`` (``status``) and the sweep
    goes on; :func:`sweep` then raises ``RuntimeError`` with a one-line summary after writing
    the tables, as it does when a worker process dies. Any exception in this process, Ctrl-C
    included, stops every worker before it propagates; only this process writes into ``out``.
    """
    spec = load_spec(spec)
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs == 0 or jobs < -1:
        raise ValueError(f"jobs must be a positive integer or -1, got {jobs!r}")
    if scheduler is not None and not isinstance(scheduler, str):
        raise TypeError(f"scheduler must be 'local' or an address tcp://host:port, got {type(scheduler).__name__}")
    disable = progress_disable(progress)
    out = Path(out)
    from .._core.io import check_output_dir

    check_output_dir(out, "out")
    previous = existing_spec(out)
    if previous is not None:
        check_compatible(previous, spec)
    seeds = [replicate_seed(spec["master_seed"], replicate) for replicate in range(spec["seeds"])]
    jobs_to_run, all_runs = [], []
    best: dict[str, tuple[float, str]] = {}  # problem key → the largest objective of its finished runs, and the run
    notes, no_digest = [], 0  # why kept runs are recomputed
    for setting in expand(spec):
        for seed in seeds:
            run = run_id(setting, seed)
            all_runs.append(run)
            if previous is not None:
                kept = kept_run(out / "runs", run, setting)
                if kept.usable:
                    key = problem_key(problem_of(setting, seed))
                    if key not in best or kept.best > best[key][0]:
                        best[key] = (kept.best, run)
                    continue
                if kept.reason == NO_DIGEST:
                    no_digest += 1
                elif kept.reason is not None:
                    notes.append(f"{out / 'runs' / run}.json {kept.reason}; the run is recomputed")
            jobs_to_run.append({"setting": setting, "seed": seed, "run": run, "record": spec["record"],
                                "targets": as_list(spec.get("targets", []))})
    if no_digest:
        notes.append(f"{no_digest} finished run{'s' if no_digest > 1 else ''} in {out / 'runs'} "
                     f"{NO_DIGEST.replace('carries', 'carry' if no_digest > 1 else 'carries')}; recomputed")
    if previous is not None:
        check_run_files(out, set(all_runs))
    workers = n_workers(int(jobs), len(jobs_to_run))
    if scheduler is not None:
        engine = f"dask {scheduler}"
    else:
        engine = "serial" if workers == 1 else f"joblib loky, {workers} jobs"
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "manifest.json"
    atomic_write_text(manifest_path, json.dumps(manifest_record(spec, engine), indent=1, default=str))
    (out / "runs").mkdir(exist_ok=True)
    (out / "problems").mkdir(exist_ok=True)
    remove_temporaries(out)
    for note in notes + unusable_optima(out, jobs_to_run, best):
        print(f"sweep {spec['name']}: {note}", file=sys.stderr)
    if not jobs_to_run:
        print(f"sweep {spec['name']}: all {len(all_runs)} runs already finished in {out}", file=sys.stderr)
        return assemble(out, all_runs, spec["name"])
    try:
        with quiet_trackers():  # the resource trackers start with tqdm's lock and the pool, keeping this environment
            run_all(jobs_to_run, out, workers, scheduler, f"sweep {spec['name']}", disable)
    except WorkerDied as error:
        try:
            assemble(out, all_runs, spec["name"])
        except RuntimeError:  # failed runs as well: the worker's death is the news
            pass
        raise RuntimeError(f"sweep {spec['name']}: {error}; the finished runs are kept in {out}, and running the "
                           f"sweep again resumes it") from None
    return assemble(out, all_runs, spec["name"])
