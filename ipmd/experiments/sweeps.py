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

Any value given as a list is swept; the settings are the Cartesian product of the lists. The
seed of replicate j is drawn from ``numpy.random.SeedSequence(master_seed)`` spawned at j (the
same j in every setting: common random numbers across settings), recorded as the integer
``seed`` that reproduces the run when passed to the API.

Every finished run is written atomically to ``DIR/runs/<run>.parquet`` and ``<run>.json``; the
tables ``results.parquet`` (one row per run and recorded k) and ``runs.parquet`` (one row per
run) are assembled from those files, with ``manifest.json``. Re-running skips finished runs.

The optimum f* = f(π*) of each distinct problem (its ``tasks`` after the ``{seed}`` substitution,
and ``gamma``) is computed once per sweep and kept in ``DIR/problems/<key>.json``, shared by every
seed and solver setting of that problem and by a resumed sweep; a worker keeps its last few built
problems in memory, and scans the BLAS libraries once (each run then pins them to one thread).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import os
import platform
import socket
import subprocess
import sys
import time
import tomllib
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from .._core.io import atomic_path, atomic_write_text

__all__ = ["sweep", "load_spec", "expand", "notebook_sweep", "committed_sweep", "replicate_seed", "SPEC_KEYS"]

#: Every key a spec may hold, with the type of one value (a list of such values is swept).
SPEC_KEYS = {
    "": {"name": str, "seeds": int, "master_seed": int, "record": str, "targets": float, "zip": str},
    "problem": {"tasks": str, "gamma": float},
    "solver": {"method": str, "order": str, "step": str, "iterations": int, "tau": int, "q_estimator": str,
               "q_budget": int, "horizon": int, "epsilon": float, "critic_step": float, "mirror": str,
               "c0": float, "graph": str, "solver": str},
}
REQUIRED = {"": ("name", "seeds"), "problem": ("tasks",), "solver": ("iterations",)}
DEFAULTS = {"master_seed": 0, "record": "log", "gamma": 0.99, "method": "ipmd", "order": "cyclic", "step": "theorem"}
METHODS = ("ipmd", "pmd", "actor_critic", "aggregated_ipmd", "adaptive_pmd", "federated_npg")


#: The columns of runs.parquet that say how a run went, not what it was: left out of results.parquet.
_OUTCOMES = ("run", "status", "objective0", "objective", "optimum", "error", "wall_time", "worker", "versions",
             "blas_threads", "solver_time", "solver_used")


def load_spec(spec) -> dict:
    """A validated spec from a TOML path or a dict: unknown keys and wrong types are refused
    with an error that names the key, before anything runs."""
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"spec {str(path)!r} is not a file")
        try:
            spec = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"spec {str(path)!r} is not valid TOML: {error}") from None
    if not isinstance(spec, dict):
        raise TypeError(f"spec must be a TOML path or a dict, got {type(spec).__name__}")
    out = {"problem": {}, "solver": {}}
    for key, value in spec.items():
        if key in ("problem", "solver"):
            if not isinstance(value, dict):
                raise TypeError(f"spec [{key}] must be a table")
            for inner, inner_value in value.items():
                out[key][inner] = _checked(key, inner, inner_value)
        else:
            out[key] = _checked("", key, value)
    for section, keys in REQUIRED.items():
        where = out if section == "" else out[section]
        for key in keys:
            if key not in where:
                raise ValueError(f"spec needs {(section + '.') if section else ''}{key}")
    for key, value in DEFAULTS.items():
        section = "" if key in SPEC_KEYS[""] else ("problem" if key in SPEC_KEYS["problem"] else "solver")
        (out if section == "" else out[section]).setdefault(key, value)
    if isinstance(out["seeds"], list) or out["seeds"] < 1:
        raise ValueError(f"spec seeds must be one integer >= 1, got {out['seeds']!r}")
    for target in _as_list(out.get("targets", [])):
        if not 0 < target < 1:
            raise ValueError(f"spec targets must lie in (0, 1) (fractions of the initial error), got {target!r}")
    zipped = _as_list(out.get("zip", []))
    lengths = set()
    for key in zipped:
        section = next((name for name in ("problem", "solver") if key in out[name]), None)
        if section is None:
            raise ValueError(f"spec zip names {key!r}, which is not a problem or solver key of this spec")
        if not isinstance(out[section][key], list):
            raise ValueError(f"spec zip: {section}.{key} must be a list to be zipped")
        lengths.add(len(out[section][key]))
    if len(lengths) > 1:
        raise ValueError(f"spec zip: the zipped lists {zipped} must have equal lengths, got {sorted(lengths)}")
    if out["record"] not in ("log", "all"):
        raise ValueError(f"spec record must be 'log' or 'all', got {out['record']!r}")
    for method in _as_list(out["solver"]["method"]):
        if method not in METHODS:
            raise ValueError(f"spec solver.method must be one of {METHODS}, got {method!r}")
    for iterations in _as_list(out["solver"]["iterations"]):
        if iterations < 1:
            raise ValueError(f"spec solver.iterations must be >= 1, got {iterations}")
    from ..evaluation.linsolve import SOLVERS

    for linear in _as_list(out["solver"].get("solver", [])):
        if linear not in SOLVERS:
            raise ValueError(f"spec solver.solver must be one of {SOLVERS}, got {linear!r}")
    return out


def _as_list(value) -> list:
    return value if isinstance(value, list) else [value]


def _checked(section: str, key: str, value):
    name = f"{section}.{key}" if section else key
    if key not in SPEC_KEYS[section]:
        raise ValueError(f"unknown spec key {name!r}; expected one of {sorted(SPEC_KEYS[section])}")
    kind = SPEC_KEYS[section][key]
    values = value if isinstance(value, list) else [value]
    if isinstance(value, list) and (not value or key in ("name", "seeds", "master_seed", "record")):
        raise ValueError(f"spec {name} cannot be an {'empty ' if not value else ''}list")
    for item in values:
        ok = isinstance(item, kind) and not isinstance(item, bool)
        if kind is float and isinstance(item, int) and not isinstance(item, bool):
            ok = True
        if not ok:
            plural = " or a list of them" if section else ""
            raise TypeError(f"spec {name} must be {kind.__name__}{plural}, got {item!r}")
    if kind is float:
        return [float(v) for v in value] if isinstance(value, list) else float(value)
    return value


def expand(spec: dict) -> list[dict]:
    """The settings: the Cartesian product of every swept (list) value, in spec order; the keys
    named in ``zip`` vary together (their lists are paired element by element), as one factor
    placed where the first of them stands."""
    zipped = _as_list(spec.get("zip", []))
    factors = []  # each a list of {key: value} choices
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if key not in zipped:
                factors.append([{key: choice} for choice in _as_list(value)])
            elif key == next(k for k in zipped if k in spec["problem"] or k in spec["solver"]):
                lists = [spec["problem"].get(k, spec["solver"].get(k)) for k in zipped]
                factors.append([dict(zip(zipped, values)) for values in zip(*lists)])
    settings = []
    for combination in itertools.product(*factors):
        setting = {}
        for part in combination:
            setting.update(part)
        order = [key for section in ("problem", "solver") for key in spec[section]]
        settings.append({key: setting[key] for key in order})
    return settings


def replicate_seed(master_seed: int, replicate: int) -> int:
    """The integer seed of replicate j: ``SeedSequence(master_seed)`` spawned at j."""
    sequence = np.random.SeedSequence(master_seed, spawn_key=(replicate,))
    return int(sequence.generate_state(1, np.uint64)[0])


def _finished(runs: Path, run: str, setting: dict) -> bool:
    """Whether ``runs`` holds a finished, usable result of ``run``: its record says ok and its
    table exists, with the ``q_error`` column that sample-based IPMD runs have carried since
    they record their estimates' errors (a table from an older release lacks it and is re-run)."""
    record, table = runs / f"{run}.json", runs / f"{run}.parquet"
    if not (record.exists() and table.exists() and json.loads(record.read_text()).get("status") == "ok"):
        return False
    if setting.get("q_estimator") and setting.get("method", "ipmd") in ("ipmd", "aggregated_ipmd"):
        import pyarrow.parquet as pq

        return "q_error" in pq.read_schema(table).names
    return True


def _run_id(setting: dict, seed: int) -> str:
    text = json.dumps({"setting": setting, "seed": seed}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _problem(tasks: str, gamma: float):
    """The problem a spec's ``tasks`` string names (:func:`ipmd.problems.specs.parse_tasks`)."""
    from ..problems.specs import parse_tasks

    return parse_tasks(tasks, gamma)


@functools.lru_cache(maxsize=2)
def _built_problem(tasks: str, gamma: float):
    """:func:`_problem`, kept for the next runs of this worker: the settings and seeds of one
    problem follow each other in a sweep, and problems are immutable. Two at most, since a large
    one holds hundreds of megabytes."""
    return _problem(tasks, gamma)


def _problem_key(problem: dict) -> str:
    """The name of a problem's cache file: a hash of its ``tasks`` (after the ``{seed}``
    substitution) and ``gamma``, which determine it."""
    return hashlib.sha256(json.dumps(problem, sort_keys=True).encode()).hexdigest()[:16]


def _compute_optimum(mdp) -> float:
    """f* = f(π*) of ``mdp``, the one computation that the problem cache saves (π* by policy
    iteration: 25 s a run at 10⁵ states)."""
    from ..evaluation.exact import optimal_objective

    return float(optimal_objective(mdp))


def _cached_optimum(path: Path, problem: dict) -> float | None:
    """The f* that ``path`` holds for ``problem``, or None if the file is missing, unreadable,
    for another problem or inconsistent (its decimal and hexadecimal values disagree)."""
    try:
        record = json.loads(path.read_text())
        value = float.fromhex(record["optimum_hex"])
        consistent = float(record["optimum"]).hex() == value.hex()
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None
    return value if consistent and record.get("problem") == problem else None


def _optimum(mdp, problem: dict, out: Path) -> float:
    """f* of the sweep's ``problem`` (``{"tasks": …, "gamma": …}``, built as ``mdp``): read from
    ``out/problems/<key>.json``, or computed and written there atomically. A file that cannot
    be read back to the same problem and a consistent value is recomputed and replaced. Two
    workers that compute the same f* at once write the same bytes, each atomically."""
    path = out / "problems" / f"{_problem_key(problem)}.json"
    value = _cached_optimum(path, problem)
    if value is None:
        value = _compute_optimum(mdp)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"problem": problem, "optimum": value, "optimum_hex": value.hex()},
                                           indent=1))
    return value


class _OneBlasThread:
    """BLAS on one thread for each run of this process, and how many threads that left.

    threadpoolctl finds the loaded BLAS and OpenMP libraries by scanning the process's shared
    objects (2–4 ms); the scan is done once per worker process and again only when modules were
    imported since (a library loaded late, such as a sparse solver's, is then found). Limiting
    and reading the found libraries costs microseconds, and the limit is lifted after each run,
    so a serial sweep leaves the caller's threads as they were."""

    def __init__(self):
        self._controller, self._modules, self._pid = None, -1, None

    def _current(self):
        from threadpoolctl import ThreadpoolController

        if self._controller is None or self._modules != len(sys.modules) or self._pid != os.getpid():
            import scipy.linalg  # noqa: F401  (the libraries a run uses, loaded before the scan)
            import scipy.sparse.linalg  # noqa: F401

            self._controller, self._modules, self._pid = ThreadpoolController(), len(sys.modules), os.getpid()
        return self._controller

    @contextmanager
    def limit(self):
        """Within: BLAS on one thread; yields the largest thread count of any found library."""
        controller = self._current()
        with controller.limit(limits=1):
            yield max((lib.get("num_threads", 1) for lib in controller.info()), default=1)


_BLAS = _OneBlasThread()


def _execute(job: dict, out: str) -> dict:
    """Run one (setting, seed) in this process with BLAS on one thread; write its files."""
    from ..problems.specs import parse_step
    from ..solvers import baselines
    from ..solvers.actor_critic import actor_critic
    from ..solvers.methods import aggregated_ipmd, ipmd, pmd

    setting, seed, run, record = job["setting"], job["seed"], job["run"], job["record"]
    started = time.perf_counter()
    row = {"run": run, **setting, "seed": seed, "worker": job.get("worker") or f"{socket.gethostname()}:{os.getpid()}"}
    with _BLAS.limit() as blas_threads:
        row["blas_threads"] = blas_threads
        try:
            problem = {"tasks": setting["tasks"].replace("{seed}", str(seed)), "gamma": setting["gamma"]}
            mdp = _built_problem(problem["tasks"], problem["gamma"])
            step = None if setting["method"] in ("adaptive_pmd", "federated_npg") else \
                parse_step(setting["step"], mdp.n_tasks, setting.get("tau"))
            method = setting["method"]
            linear = setting.get("solver", "auto")  # the linear solver of the exact evaluations
            if method == "pmd":
                result = pmd(mdp, setting["iterations"], step, mirror=setting.get("mirror", "exact"),
                                  solver=linear)
            elif method == "adaptive_pmd":
                result = baselines.adaptive_pmd(mdp, setting["iterations"], c0=setting.get("c0", 1.0), solver=linear)
            elif method == "federated_npg":
                result = baselines.federated_npg(mdp, setting["iterations"], _constant(setting["step"]),
                                                 graph=setting.get("graph", "ring"), solver=linear)
            else:
                options = {"solver": linear}
                if setting["order"] in ("bounded", "block"):
                    options["tau"] = setting.get("tau", mdp.n_tasks)
                if method in ("ipmd", "aggregated_ipmd"):
                    estimator = setting.get("q_estimator")
                    if estimator is not None:
                        options.update(q_estimator=estimator, q_budget=setting.get("q_budget"))
                        extra = {key: setting[key] for key in ("horizon", "epsilon") if key in setting}
                        if extra:  # the estimator's options: a rollout horizon, TD's exploration
                            options["estimator_options"] = extra
                    if method == "ipmd":
                        result = ipmd(mdp, setting["iterations"], step, order=setting["order"], seed=seed,
                                           mirror=setting.get("mirror", "exact"), **options)
                    else:
                        result = aggregated_ipmd(mdp, setting["iterations"], step, order=setting["order"],
                                                      seed=seed, **options)
                else:
                    result = actor_critic(mdp, setting["iterations"], step, order=setting["order"], seed=seed,
                                               critic_step=setting.get("critic_step"),
                                               epsilon=setting.get("epsilon", 0.0), **options)
            row["solver_used"] = result.settings["solver"]
            optimum = _optimum(mdp, problem, Path(out))
            from .analysis import iterations_to_error, log_spaced

            updates = result.updates  # the k of each recorded f: every k, or the actor-critic's record_every grid
            index = np.arange(updates.size) if record == "all" else log_spaced(updates.size)
            columns = {"k": updates[index], "objective": result.objective[index],
                       "error": optimum - result.objective[index]}
            if result.samples is not None:
                columns["transitions"] = result.samples[index]
            if result.q_errors is not None:  # ε_k, and its running maximum over updates 1, …, k
                columns["q_error"] = result.q_errors[updates[index] - 1]
                columns["q_error_max"] = np.maximum.accumulate(result.q_errors)[updates[index] - 1]
            errors, initial = optimum - result.objective, optimum - result.objective0
            for target in job.get("targets", []):  # the first k from which the error stays ≤ target·e₀
                k = iterations_to_error(errors, target * initial) if initial > 0 else 0
                row[f"k_to_{target:g}"] = np.nan if k is None else float(updates[k - 1] if k else 0)
                # and the first k at which the best iterate so far is within target·e₀
                reached = np.flatnonzero(errors <= target * initial)
                best = 0 if initial <= 0 else (int(reached[0]) + 1 if reached.size else None)
                row[f"best_k_to_{target:g}"] = np.nan if best is None else float(updates[best - 1] if best else 0)
                if result.samples is not None:  # the same two in transitions sampled
                    row[f"transitions_to_{target:g}"] = np.nan if k is None else \
                        float(result.samples[k - 1] if k else 0)
                    row[f"best_transitions_to_{target:g}"] = np.nan if best is None else \
                        float(result.samples[best - 1] if best else 0)
            row.update(status="ok", objective0=float(result.objective0), objective=float(result.objective[-1]),
                       optimum=float(optimum), error=float(errors[-1]),
                       solver_time=float(result.wall_time), wall_time=time.perf_counter() - started)
        except Exception as error:  # recorded, and the sweep goes on
            columns = {"k": np.empty(0, np.int64), "objective": np.empty(0), "error": np.empty(0)}
            row.update(status=f"{type(error).__name__}: {' '.join(str(error).split())}", objective0=np.nan,
                       objective=np.nan, optimum=np.nan, error=np.nan, wall_time=time.perf_counter() - started)
    row["versions"] = _versions_text()
    runs = Path(out) / "runs"
    _write_run_table(runs / f"{run}.parquet", run, columns)
    atomic_write_text(runs / f"{run}.json", json.dumps(row, default=float))  # last: the run is finished
    return row


def _write_run_table(path: Path, run: str, columns: dict) -> None:
    """Write one run's recorded rows (``run``, then ``columns``: name → (J,) array) atomically,
    with pyarrow directly: a quarter of the CPU of building a DataFrame and writing it with
    pandas (0.5 ms against 2 ms). The column types are those pandas wrote (int64, float64; the
    run as a string), so tables written by either read back to the same frame."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    size = len(columns["k"])
    table = pa.table({"run": pa.array([run] * size, pa.string()), **columns})
    with atomic_path(path) as temporary:
        pq.write_table(table, temporary)


def _constant(text: str) -> float:
    """The α of a ``constant:ALPHA`` step (federated NPG takes a constant step only)."""
    name, _, value = text.partition(":")
    try:
        if name == "constant":
            return float(value)
    except ValueError:
        pass
    raise ValueError(f"federated_npg takes a constant step, constant:ALPHA, got step {text!r}")


@functools.lru_cache(maxsize=1)
def _versions_text() -> str:
    import scipy

    from .._core.version import __version__

    return (f"ipmd {__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"python {platform.python_version()}")


def _manifest(spec: dict, engine: str) -> dict:
    from threadpoolctl import threadpool_info

    try:
        revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                  cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        revision = None
    import scipy

    blas = [{key: lib.get(key) for key in ("internal_api", "version", "num_threads")} for lib in threadpool_info()]
    return {"spec": spec, "engine": engine, "python": sys.version.split()[0], "numpy": np.__version__,
            "scipy": scipy.__version__, "blas": blas, "git_revision": revision}


def _compatible(old: dict, new: dict, path: str = "") -> None:
    """Refuse a changed spec, unless only seeds or swept lists grew."""
    for key in sorted(set(old) | set(new)):
        name = f"{path}{key}"
        if key not in old or key not in new:
            change = "added" if key in new else "removed"
            raise ValueError(f"the spec of this sweep changed: key {name!r} was {change}; use a new --out directory")
        a, b = old[key], new[key]
        if isinstance(a, dict) and isinstance(b, dict):
            _compatible(a, b, f"{name}.")
        elif key == "seeds" and path == "":
            if b < a:
                raise ValueError(f"the spec of this sweep changed: seeds went from {a} to {b}; "
                                 f"use a new --out directory")
        elif a != b and not (isinstance(b, list) and all(item in b for item in _as_list(a))):
            raise ValueError(f"the spec of this sweep changed: {name} was {a!r}, now {b!r} (only seeds and swept lists "
                             f"may grow); use a new --out directory")


def sweep(spec, out, jobs: int = 1, scheduler=None, progress: bool = True) -> pd.DataFrame:
    """Run every (setting, seed) of ``spec`` not yet finished in ``out``; returns the tidy
    results (``results.parquet``).

    Parameters
    ----------
    spec : path or dict
        See the module docstring.
    out : path
        The sweep's directory (created). An existing one must hold the same spec, or one whose
        seeds or swept lists only grew.
    jobs : int
        1 runs in this process; N > 1 uses joblib's process backend (loky) with N workers;
        −1 every core. With ``scheduler="local"``, the number of Dask worker processes.
    scheduler : str, optional
        ``"tcp://host:8786"``: an existing Dask cluster; ``"local"``: a ``LocalCluster`` of
        processes started for this sweep.

    A run that raises is recorded with its error in ``runs.parquet`` (``status``) and the sweep
    goes on; :func:`sweep` then raises ``RuntimeError`` with a one-line summary after writing
    the tables.
    """
    spec = load_spec(spec)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs == 0 or jobs < -1:
        raise ValueError(f"jobs must be a positive integer or -1, got {jobs!r}")
    out = Path(out)
    from .._core.io import check_output_dir

    check_output_dir(out, "out")
    if scheduler is not None:
        engine = f"dask {scheduler}"
    else:
        engine = "serial" if jobs == 1 else f"joblib loky, {jobs} jobs"
    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        _compatible(json.loads(manifest_path.read_text())["spec"], spec)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "problems").mkdir(exist_ok=True)
    atomic_write_text(manifest_path, json.dumps(_manifest(spec, engine), indent=1, default=str))
    settings = expand(spec)
    jobs_to_run, all_runs = [], []
    for setting in settings:
        for replicate in range(spec["seeds"]):
            seed = replicate_seed(spec["master_seed"], replicate)
            run = _run_id(setting, seed)
            all_runs.append(run)
            if _finished(out / "runs", run, setting):
                continue
            jobs_to_run.append({"setting": setting, "seed": seed, "run": run, "record": spec["record"],
                                "targets": _as_list(spec.get("targets", []))})
    if not jobs_to_run:
        print(f"sweep {spec['name']}: all {len(all_runs)} runs already finished in {out}", file=sys.stderr)
    else:
        bar = tqdm(total=len(jobs_to_run), desc=f"sweep {spec['name']}", disable=not progress, unit="run")
        for _ in _dispatch(jobs_to_run, str(out), jobs, scheduler):
            bar.update()
        bar.close()
    return _assemble(out, all_runs, spec["name"])


def _dispatch(jobs_to_run, out: str, jobs: int, scheduler):
    if scheduler is not None:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler == "local":
            workers = os.cpu_count() if jobs == -1 else max(jobs, 1)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            futures = [client.submit(_dask_execute, job, out, pure=False) for job in jobs_to_run]
            for future in as_completed(futures):
                yield future.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if jobs == 1:
        for job in jobs_to_run:
            yield _execute(job, out)
        return
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    yield from parallel(delayed(_execute)(job, out) for job in jobs_to_run)


def _dask_execute(job: dict, out: str) -> dict:
    from dask.distributed import get_worker

    return _execute({**job, "worker": get_worker().address}, out)


def _assemble(out: Path, all_runs: list[str], name: str) -> pd.DataFrame:
    rows = []
    for run in all_runs:
        try:
            rows.append(json.loads((out / "runs" / f"{run}.json").read_text()))
        except FileNotFoundError:
            continue
    runs = pd.DataFrame(rows)
    _record_solvers(out / "manifest.json", rows)
    results = _results_table(out / "runs", [row for row in rows if row["status"] == "ok"])
    with atomic_path(out / "results.parquet") as temporary:
        results.to_parquet(temporary, index=False)
    with atomic_path(out / "runs.parquet") as temporary:
        runs.to_parquet(temporary, index=False)
    failed = runs[runs.status != "ok"] if len(runs) else runs
    if len(failed):
        raise RuntimeError(f"sweep {name}: {len(failed)} of {len(runs)} runs failed, e.g. run {failed.run.iloc[0]}: "
                           f"{failed.status.iloc[0]} (see runs.parquet)")
    return results


def _record_solvers(manifest: Path, rows: list[dict]) -> None:
    """Add to the manifest the linear solver each problem's runs used (``Run.settings["solver"]``,
    the automatic choice unless the spec names one): ``"solvers"``, problem → sorted names."""
    used: dict[str, set] = {}
    for row in rows:
        if "solver_used" in row:
            used.setdefault(f"{row['tasks']} (gamma = {row['gamma']})", set()).add(row["solver_used"])
    if not used or not manifest.exists():
        return
    record = json.loads(manifest.read_text())
    record["solvers"] = {problem: sorted(names) for problem, names in sorted(used.items())}
    atomic_write_text(manifest, json.dumps(record, indent=1, default=str))


def _scalar_kind(value):
    """The class of a JSON value that decides the dtype pandas gives a column filled with it:
    an int is int64 if it fits, uint64 above 2⁶³ − 1 (most replicate seeds) and object beyond."""
    if type(value) is int:
        return "int64" if -2**63 <= value < 2**63 else ("uint64" if 0 <= value < 2**64 else "object")
    return type(value).__name__


def _results_table(runs: Path, rows: list[dict]) -> pd.DataFrame:
    """results.parquet from the finished runs' ``rows`` (their JSON records) and their tables:
    each table's rows with the run's setting and seed, in the order of ``rows``.

    It is the frame that concatenating, run by run, each table with its setting assigned as
    columns gives (same columns in the same order, dtypes and rows; a column that some runs lack
    is missing there, and int64 and uint64 seeds together make float64), computed with one
    concatenation per kind of run instead: runs whose tables have the same columns and types
    and whose settings have the same keys and value kinds go together, their tables are joined
    in Arrow and converted once. 40 runs: 0.05 s, against 0.4–1 s run by run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return pd.DataFrame()
    groups, order, columns = {}, [], {}  # columns: the union of the runs' columns in order of appearance
    for row in rows:
        with pq.ParquetFile(runs / f"{row['run']}.parquet") as file:  # a third of read_table's CPU
            table = file.read(use_threads=False).replace_schema_metadata(None)
        if pa.large_string() in table.schema.types:  # as pandas wrote the run's name
            table = table.cast(pa.schema([(field.name, pa.string() if field.type == pa.large_string() else field.type)
                                          for field in table.schema]))
        settings = {key: value for key, value in row.items()  # the setting and seed, not the run's outcomes
                    if key not in _OUTCOMES and not key.startswith("k_to_")}
        signature = (tuple((field.name, str(field.type)) for field in table.schema),
                     tuple((key, _scalar_kind(value)) for key, value in settings.items()))
        group = groups.setdefault(signature, {"tables": [], "settings": []})
        order.append((signature, len(group["tables"])))
        group["tables"].append(table)
        group["settings"].append(settings)
        for column in ("run", *settings, *[c for c in table.column_names if c != "run"]):
            columns.setdefault(column, None)
    frames, spans, start = [], {}, 0  # spans[signature][i]: the rows of the group's i-th run in the concatenation
    for signature, group in groups.items():
        sizes = np.array([table.num_rows for table in group["tables"]])
        data = pa.concat_tables(group["tables"]).to_pandas()
        settings = pd.DataFrame(group["settings"]).take(np.repeat(np.arange(sizes.size), sizes))
        settings.index = data.index
        frames.append(pd.concat([data[["run"]], settings, data.drop(columns="run")], axis=1))
        ends = start + np.cumsum(sizes)
        spans[signature] = np.stack([ends - sizes, ends], axis=1)
        start += int(sizes.sum())
    if len(frames) == 1:
        results = frames[0]
    else:  # concatenated group by group, then put back in the order of the runs
        results = pd.concat(frames, ignore_index=True)
        in_order = np.concatenate([np.arange(*spans[signature][i]) for signature, i in order])
        results = results.take(in_order).reset_index(drop=True)
    return results[list(columns)]


def _specs_dir(directory) -> Path:
    """Where the notebooks' sweep specs are: ``directory`` or ``<repository>/notebooks/sweeps``."""
    if directory is not None:
        return Path(directory)
    from .._core.paths import require_repository_root

    return require_repository_root("the notebooks' sweep specs") / "notebooks" / "sweeps"


def notebook_sweep(name: str, fast: bool = False, fast_seeds: int = 2, fast_problem: dict | None = None, *,
                   directory=None, **fast_solver):
    """For the notebooks: run ``<directory>/<name>.toml`` (by default the repository's
    ``notebooks/sweeps``) on every core, keeping finished runs in ``<figures>/.sweeps/<name>``; in
    the fast setting in this process (no pool to start) with at most ``fast_seeds`` seeds, the
    ``fast_problem`` and ``fast_solver`` overrides, in ``.sweeps/<name>-fast``. Returns (results,
    runs, spec)."""
    from .outputs import figures_dir, record_sweep

    spec = load_spec(_specs_dir(directory) / f"{name}.toml")
    if fast:
        spec = _fast_spec(spec, fast_seeds, fast_problem, fast_solver)
    record_sweep(name, spec)
    out = figures_dir() / ".sweeps" / (name + ("-fast" if fast else ""))
    # The fast variants are a few short runs: serially they finish before a process pool has started.
    results = sweep(spec, out, jobs=1 if fast else -1, progress=False)
    return results, pd.read_parquet(out / "runs.parquet"), spec


def committed_sweep(name: str, fast: bool = False, fast_seeds: int = 2, fast_problem: dict | None = None, *,
                    directory=None, **fast_solver):
    """For studies too long for ``make figures``: the tables that ``ipmd sweep
    notebooks/sweeps/<name>.toml --out notebooks/sweeps/<name>`` wrote, committed next to the spec
    (``directory`` replaces ``notebooks/sweeps``). Refused, with the command that recomputes them,
    if they are missing or were made by another spec. In the fast setting the small variant runs
    as in :func:`notebook_sweep`. Returns (results, runs, spec)."""
    if fast:
        return notebook_sweep(name, True, fast_seeds, fast_problem, directory=directory, **fast_solver)
    specs = _specs_dir(directory)
    path = specs / f"{name}.toml"
    spec, out = load_spec(path), specs / name
    command = f"ipmd sweep notebooks/sweeps/{name}.toml --out notebooks/sweeps/{name} --jobs -1"
    tables = [out / "results.parquet", out / "runs.parquet", out / "manifest.json"]
    if not all(table.is_file() for table in tables):
        raise FileNotFoundError(f"the committed results of {path} are missing; recompute them with: {command}")
    if json.loads((out / "manifest.json").read_text())["spec"] != json.loads(json.dumps(spec)):
        raise ValueError(f"{out} was made by a different {path}; recompute it with: {command}")
    runs = pd.read_parquet(out / "runs.parquet")
    if (runs.status != "ok").any() or len(runs) != len(expand(spec)) * spec["seeds"]:
        raise ValueError(f"{out} is incomplete or has failed runs; finish it with: {command}")
    from .outputs import record_sweep

    record_sweep(name, spec)
    return pd.read_parquet(out / "results.parquet"), runs, spec


def _fast_spec(spec: dict, fast_seeds: int, fast_problem: dict | None, fast_solver: dict) -> dict:
    return {**spec, "seeds": min(spec["seeds"], fast_seeds), "problem": {**spec["problem"], **(fast_problem or {})},
            "solver": {**spec["solver"], **fast_solver}}
