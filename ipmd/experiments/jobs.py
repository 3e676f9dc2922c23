"""One job of a sweep, a (setting, seed), run in a worker process (:func:`execute`), and the f*
cache it reads: f* = f(π*) of each problem, kept in ``DIR/problems/<key>.json`` with its digest
and used only if it is plausible (:data:`OPTIMUM_TOLERANCE`). Workers compute and return; they
write nothing (:mod:`ipmd.experiments.store` does, in the sweep's process)."""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..problems.mdp import MultiTaskMDP
from .spec import applies

__all__: list[str] = []


#: How far below an objective recorded with it a cached f* may lie and still be used: f* must be at
#: least f(π) − OPTIMUM_TOLERANCE · max(1, |f*|) for every objective f(π) of its problem's runs (f* is
#: the maximum of f, Eq. (2.5); the exact evaluations agree with it to about 10⁻¹⁵ relative, and to
#: 10⁻¹¹ with an iterative linear solver at γ = 0.99). A cached f* lower than that is recomputed.
OPTIMUM_TOLERANCE = 1e-8

#: Why a finished run is not reused when it was written before cache entries carried a digest.
NO_DIGEST = "carries no digest (written by an older ipmd)"


def entry_digest(entry: Any) -> str:
    """The SHA-256 of a cache entry's key and value (JSON with sorted keys): a check against a
    file edited or damaged after it was written, not against someone who recomputes it."""
    return hashlib.sha256(json.dumps(entry, sort_keys=True).encode()).hexdigest()


def implausible(optimum: float, objective: float) -> bool:
    """Whether ``objective`` lies above f* = ``optimum`` by more than :data:`OPTIMUM_TOLERANCE`."""
    return bool(objective > optimum + OPTIMUM_TOLERANCE * max(1.0, abs(optimum)))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` (read from JSON) is an int or float that is a finite float64."""
    try:
        return _is_number(value) and bool(np.isfinite(float(value)))
    except OverflowError:  # an integer beyond float64
        return False


def run_id(setting: dict, seed: int) -> str:
    text = json.dumps({"setting": setting, "seed": seed}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _problem(tasks: str, gamma: float) -> MultiTaskMDP:
    """The problem a spec's ``tasks`` string names (:func:`ipmd.problems.specs.parse_tasks`)."""
    from ..problems.specs import parse_tasks

    return parse_tasks(tasks, gamma)


@functools.lru_cache(maxsize=2)
def _built_problem(tasks: str, gamma: float) -> MultiTaskMDP:
    """:func:`_problem`, kept for the next runs of this worker: the settings and seeds of one
    problem follow each other in a sweep, and problems are immutable. Two at most, since a large
    one holds hundreds of megabytes."""
    return _problem(tasks, gamma)


def problem_key(problem: dict) -> str:
    """The name of a problem's cache file: a hash of its ``tasks`` (after the ``{seed}``
    substitution) and ``gamma``, which determine it."""
    return hashlib.sha256(json.dumps(problem, sort_keys=True).encode()).hexdigest()[:16]


def _compute_optimum(mdp: MultiTaskMDP) -> float:
    """f* = f(π*) of ``mdp``, the one computation that the problem cache saves (π* by policy
    iteration: 25 s a run at 10⁵ states)."""
    from ..evaluation.exact import optimal_objective

    return float(optimal_objective(mdp))


def problem_of(setting: dict, seed: int) -> dict:
    """The problem of a run: its ``tasks`` after the ``{seed}`` substitution, and ``gamma``."""
    return {"tasks": setting["tasks"].replace("{seed}", str(seed)), "gamma": setting["gamma"]}


def _optimum_record(problem: dict, value: float) -> dict:
    """The f* cache entry of ``problem``: its value in decimal and hexadecimal, and the digest of
    the problem and the value (:func:`entry_digest`)."""
    return {"problem": problem, "optimum": value, "optimum_hex": value.hex(),
            "sha256": entry_digest({"problem": problem, "optimum_hex": value.hex()})}


def optimum_entry(path: Path, problem: dict) -> tuple[float | None, str | None]:
    """The f* that ``path`` holds for ``problem``, or None with the reason it is not used
    (None, None: no file). Used only if the file is a record of this problem whose decimal and
    hexadecimal values are the same finite number and whose digest matches; an entry without a
    digest (written before entries carried one) is not used either."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as error:
        return None, f"cannot be read ({type(error).__name__})"
    try:
        record = json.loads(text)
    except ValueError:
        return None, "is not JSON (truncated or overwritten)"
    if not isinstance(record, dict):
        return None, "is not an f* record"
    if record.get("problem") != problem:
        return None, "is the f* of another problem"
    decimal: Any = record.get("optimum")
    hexadecimal: Any = record.get("optimum_hex")
    try:
        if not _is_number(decimal) or not isinstance(hexadecimal, str):
            raise ValueError
        value, stated = float.fromhex(hexadecimal), float(decimal)
    except (ValueError, OverflowError):
        return None, f"holds f* = {decimal!r} ({hexadecimal!r}), not a number"
    if not (np.isfinite(value) and np.isfinite(stated)):
        return None, f"holds f* = {decimal!r} ({hexadecimal!r}), not finite"
    if stated.hex() != value.hex():
        return None, f"holds two values of f*, {decimal!r} and {hexadecimal!r}"
    digest = record.get("sha256")
    if digest is None:
        return None, NO_DIGEST
    if digest != entry_digest({"problem": problem, "optimum_hex": hexadecimal}):
        return None, "does not match its digest (changed after it was written)"
    return value, None


def _cached_optimum(path: Path, problem: dict) -> float | None:
    """The f* that ``path`` holds for ``problem``, or None (:func:`optimum_entry`)."""
    return optimum_entry(path, problem)[0]


def below_objective(optimum: float, best: float, by: str) -> str:
    return (f"holds f* = {optimum!r}, below the objective {best!r} of {by} by more than OPTIMUM_TOLERANCE = "
            f"{OPTIMUM_TOLERANCE:g} × max(1, |f*|)")


def _optimum(mdp: MultiTaskMDP, problem: dict, out: Path,
             best: float) -> tuple[float, dict | None, tuple[str, str] | None]:
    """f* of the sweep's ``problem`` (``{"tasks": …, "gamma": …}``, built as ``mdp``), read from
    ``out/problems/<key>.json`` or computed; with the record for the caller to write there (None
    if it was read) and a note, (file, reason), that says why a file there was not used (None if
    it was, or there was none). The file is used if :func:`_cached_optimum` reads it and its f*
    is at least ``best``, the largest objective of this run, less the tolerance
    (:func:`implausible`); the sweep's process has checked it against its finished runs
    (:func:`unusable_optima`). Two workers that compute the same f* at once return the same
    record, written twice with the same bytes."""
    path = out / "problems" / f"{problem_key(problem)}.json"
    cached = _cached_optimum(path, problem)
    if cached is not None and not implausible(cached, best):
        return cached, None, None
    if cached is not None:
        note: tuple[str, str] | None = (str(path), below_objective(cached, best, "this run"))
    else:
        reason = optimum_entry(path, problem)[1]  # read again only when the file is not used
        note = None if reason is None else (str(path), reason)
    value = _compute_optimum(mdp)
    return value, _optimum_record(problem, value), note


class _OneBlasThread:
    """BLAS on one thread for each run of this process, and how many threads that left.

    threadpoolctl finds the loaded BLAS and OpenMP libraries by scanning the process's shared
    objects (2–4 ms); the scan is done once per worker process and again only when modules were
    imported since (a library loaded late, such as a sparse solver's, is then found). Limiting
    and reading the found libraries costs microseconds, and the limit is lifted after each run,
    so a serial sweep leaves the caller's threads as they were."""

    def __init__(self) -> None:
        self._controller: Any = None  # a threadpoolctl.ThreadpoolController (no annotations)
        self._modules: int = -1
        self._pid: int | None = None

    def _current(self) -> Any:
        from threadpoolctl import ThreadpoolController

        if self._controller is None or self._modules != len(sys.modules) or self._pid != os.getpid():
            import scipy.linalg  # noqa: F401  (the libraries a run uses, loaded before the scan)
            import scipy.sparse.linalg  # noqa: F401

            self._controller, self._modules, self._pid = ThreadpoolController(), len(sys.modules), os.getpid()
        return self._controller

    @contextmanager
    def limit(self) -> Iterator[int]:
        """Within: BLAS on one thread; yields the largest thread count of any found library."""
        controller = self._current()
        with controller.limit(limits=1):
            yield max((lib.get("num_threads", 1) for lib in controller.info()), default=1)


_BLAS = _OneBlasThread()


def execute(job: dict, out: str) -> dict:
    """Run one (setting, seed) in this process with BLAS on one thread; return what
    :func:`store_run` writes (the run's record ``row``, its table's ``columns`` and the f* record
    ``optimum`` to cache, if computed) and a ``note`` saying why a cached f* was not used, for
    the sweep's process to print. Workers write and print nothing: only the sweep's process does."""
    from ..problems.specs import parse_step
    from ..solvers import baselines
    from ..solvers.actor_critic import actor_critic, grid_record_every
    from ..solvers.methods import aggregated_ipmd, ipmd, pmd

    setting, seed, run, record = job["setting"], job["seed"], job["run"], job["record"]
    started = time.perf_counter()
    cache = note = None
    row = {"run": run, **setting, "seed": seed, "worker": job.get("worker") or f"{socket.gethostname()}:{os.getpid()}"}
    with _BLAS.limit() as blas_threads:
        row["blas_threads"] = blas_threads
        try:
            problem = problem_of(setting, seed)
            mdp = _built_problem(problem["tasks"], problem["gamma"])
            step = None if setting["method"] in ("adaptive_pmd", "federated_npg") else \
                parse_step(setting["step"], mdp.n_tasks, setting.get("tau"))
            method = setting["method"]
            linear = setting.get("solver", "auto")  # the linear solver of the exact evaluations
            # C(π_k) at the updates the table records (every one, or log-spaced): passed only when
            # asked, so other runs call as before
            from .analysis import iterations_to_error, log_spaced

            certified: dict[str, Any] = {}
            if setting.get("certify") and applies("certify", setting):
                certified["certify"] = True if record == "all" else log_spaced(setting["iterations"]) + 1
            if method == "pmd":
                assert step is not None  # parsed for every method but adaptive PMD and federated NPG
                result = pmd(mdp, setting["iterations"], step, mirror=setting.get("mirror", "exact"),
                                  solver=linear, **certified)
            elif method == "adaptive_pmd":
                result = baselines.adaptive_pmd(mdp, setting["iterations"], c0=setting.get("c0", 1.0), solver=linear)
            elif method == "federated_npg":
                result = baselines.federated_npg(mdp, setting["iterations"], _constant(setting["step"]),
                                                 graph=setting.get("graph", "ring"), solver=linear)
            else:
                assert step is not None
                options: dict[str, Any] = {"solver": linear}
                if setting["order"] in ("bounded", "block"):
                    options["tau"] = setting.get("tau", mdp.n_tasks)
                if method in ("ipmd", "aggregated_ipmd"):
                    options.update(certified)
                    estimator = setting.get("q_estimator")
                    if estimator is not None:
                        options.update(q_estimator=estimator, q_budget=setting.get("q_budget"))
                        extra = {key: setting[key] for key in ("horizon", "epsilon")
                                 if key in setting and applies(key, setting)}
                        if extra:  # the estimator's options: a rollout horizon, TD's exploration
                            options["estimator_options"] = extra
                    if method == "ipmd":
                        result = ipmd(mdp, setting["iterations"], step, order=setting["order"], seed=seed,
                                           mirror=setting.get("mirror", "exact"), **options)
                    else:
                        result = aggregated_ipmd(mdp, setting["iterations"], step, order=setting["order"],
                                                      seed=seed, **options)
                else:
                    # on the grid of ⌈K/10⁴⌉ updates, as before the solver's default records were log-spaced:
                    # record = "all" keeps every one, "log" thins them (log_spaced), as for the other methods
                    result = actor_critic(mdp, setting["iterations"], step, order=setting["order"], seed=seed,
                                          critic_step=setting.get("critic_step"), epsilon=setting.get("epsilon", 0.0),
                                          record_every=grid_record_every(setting["iterations"]), **options)
            row["solver_used"] = result.settings["solver"]
            highest = max(float(np.max(result.objective, initial=-np.inf)), float(result.objective0))
            optimum, cache, note = _optimum(mdp, problem, Path(out), highest)
            updates = result.updates  # the k of each recorded f: every k, or the actor-critic's record_every grid
            index = np.arange(updates.size) if record == "all" else log_spaced(updates.size)
            columns = {"k": updates[index], "objective": result.objective[index],
                       "error": optimum - result.objective[index]}
            if result.samples is not None:
                columns["transitions"] = result.samples[index]
            if result.q_errors is not None:  # ε_k, and its running maximum over updates 1, …, k
                columns["q_error"] = result.q_errors[updates[index] - 1]
                columns["q_error_max"] = np.maximum.accumulate(result.q_errors)[updates[index] - 1]
            if result.certificate is not None:  # C(π_{k+1}) ≥ f* − f(π_{k+1}), at the positions of objective
                columns["certificate"] = result.certificate[index]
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
    return {"row": row, "columns": columns, "optimum": cache if row["status"] == "ok" else None,
            "note": note if row["status"] == "ok" else None}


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
