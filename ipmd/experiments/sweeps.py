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
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import os
import platform
import re
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from .._core.io import atomic_path, atomic_write_text
from .._core.types import PathLike
from .._core.validate import progress_disable
from ..problems.mdp import MultiTaskMDP

__all__ = ["sweep", "load_spec", "expand", "notebook_sweep", "committed_sweep", "replicate_seed", "SPEC_KEYS",
           "MAX_RUNS"]

#: The most runs (settings × seeds) one sweep may hold. The parent keeps about a kilobyte per run
#: and ``runs/`` two files per run; a million runs is beyond any study here (the largest
#: committed sweep has 108) and still lists in seconds.
MAX_RUNS = 1_000_000

#: The dtype of ``seed`` in every table: replicate seeds are drawn from [0, 2⁶⁴).
SEED_DTYPE = "uint64"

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
#: Values of an option that mean "no effect" (its default where the method has it), which a
#: setting may carry for an option that does not apply to its method: a zipped list must give
#: every setting a value (``step = "adaptive"`` names adaptive PMD's own step).
NEUTRAL = {"order": ("cyclic",), "step": ("theorem", "adaptive"), "mirror": ("exact",), "graph": ("ring",),
           "c0": (1.0,), "epsilon": (0.0,)}
METHODS = ("ipmd", "pmd", "actor_critic", "aggregated_ipmd", "adaptive_pmd", "federated_npg")


#: The columns of runs.parquet that say how a run went, not what it was: left out of results.parquet.
_OUTCOMES = ("run", "status", "objective0", "objective", "optimum", "error", "wall_time", "worker", "versions",
             "blas_threads", "solver_time", "solver_used", "sha256")  # sha256: the record's digest (_store)


def load_spec(spec: PathLike | dict[str, Any]) -> dict[str, Any]:
    """A validated spec from a TOML path or a dict: unknown keys and wrong types are refused
    with an error that names the key, before anything runs."""
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"spec {str(path)!r} is not a file")
        try:
            spec = tomllib.loads(path.read_bytes().decode("utf-8"))
        except UnicodeDecodeError as error:
            raise ValueError(f"spec {str(path)!r} is not UTF-8 text (byte {error.start}: {error.reason})") from None
        except OSError as error:
            raise ValueError(f"spec {str(path)!r} cannot be read: {error.strerror or error}") from None
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"spec {str(path)!r} is not valid TOML: {error}") from None
    if not isinstance(spec, dict):
        raise TypeError(f"spec must be a TOML path or a dict, got {type(spec).__name__}")
    out: dict[str, Any] = {"problem": {}, "solver": {}}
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
    if out["master_seed"] < 0:  # numpy's SeedSequence would say "expected non-negative integer", naming nothing
        raise ValueError(f"spec master_seed must be an integer >= 0, got {out['master_seed']!r}")
    for key in ("iterations", "tau", "q_budget", "horizon"):  # counts: the runs would fail on each, one by one
        for count in _as_list(out["solver"].get(key, [])):
            if count < 1:
                raise ValueError(f"spec solver.{key} must be >= 1, got {count}")
    for target in _as_list(out.get("targets", [])):
        if not 0 < target < 1:
            raise ValueError(f"spec targets must lie in (0, 1) (fractions of the initial error), got {target!r}")
    zipped = _as_list(out.get("zip", []))
    twice = next((key for i, key in enumerate(zipped) if key in zipped[:i]), None)
    if twice is not None:
        raise ValueError(f"spec zip names {twice!r} twice; each key once")
    lengths = set()
    for key in zipped:
        home = next((name for name in ("problem", "solver") if key in out[name]), None)
        if home is None:
            raise ValueError(f"spec zip names {key!r}, which is not a problem or solver key of this spec")
        if not isinstance(out[home][key], list):
            raise ValueError(f"spec zip: {home}.{key} must be a list to be zipped")
        lengths.add(len(out[home][key]))
    if len(lengths) > 1:
        raise ValueError(f"spec zip: the zipped lists {zipped} must have equal lengths, got {sorted(lengths)}")
    if out["record"] not in ("log", "all"):
        raise ValueError(f"spec record must be 'log' or 'all', got {out['record']!r}")
    for method in _as_list(out["solver"]["method"]):
        if method not in METHODS:
            raise ValueError(f"spec solver.method must be one of {METHODS}, got {method!r}")
    from ..evaluation.linsolve import SOLVERS

    for linear in _as_list(out["solver"].get("solver", [])):
        if linear not in SOLVERS:
            raise ValueError(f"spec solver.solver must be one of {SOLVERS}, got {linear!r}")
    _check_strings(out)
    _check_size(out)
    _check_duplicates(out)
    _check_applicable(out)
    return out


def _check_strings(spec: dict) -> None:
    """Every ``tasks`` string parses (``{seed}`` in ``seed=``), γ lies in (0, 1), and every
    q_estimator is known."""
    from ..problems.specs import parse_task_spec
    from ..sampling.estimators import ESTIMATORS

    for tasks in _as_list(spec["problem"]["tasks"]):
        try:
            parse_task_spec(tasks)
        except ValueError as error:
            raise ValueError(f"spec problem.tasks: {error}") from None
    for gamma in _as_list(spec["problem"]["gamma"]):
        if not 0 < gamma < 1:
            raise ValueError(f"spec problem.gamma must lie in (0, 1), got {gamma!r}")
    for estimator in _as_list(spec["solver"].get("q_estimator", [])):
        if estimator not in ESTIMATORS:
            raise ValueError(f"spec solver.q_estimator must be one of {tuple(ESTIMATORS)}, got {estimator!r}")


def _n_settings(spec: dict) -> int:
    """The number of settings :func:`expand` would make, from the lists' lengths (a zip counts once)."""
    zipped = _as_list(spec.get("zip", []))
    count, zip_counted = 1, False
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if key in zipped:
                if not zip_counted:
                    count *= len(_as_list(value))
                    zip_counted = True
            else:
                count *= len(_as_list(value))
    return count


def _check_size(spec: dict) -> None:
    """Refuse a sweep of more than :data:`MAX_RUNS` runs, or whose tables would not fit in memory:
    about 2 KiB of bookkeeping a run, and a results row (8 bytes a column, 64 more for a string
    column) for each recorded k (at most 200 a run with ``record = "log"``, every k with "all")."""
    from .._core.validate import check_memory

    settings = _n_settings(spec)
    runs = settings * spec["seeds"]
    if runs > MAX_RUNS:
        raise ValueError(f"spec {spec['name']}: {runs:,} runs ({settings:,} settings × {spec['seeds']:,} seeds) "
                         f"are more than a sweep may hold ({MAX_RUNS:,}, ipmd.experiments.sweeps.MAX_RUNS)")
    iterations = max(_as_list(spec["solver"]["iterations"]))
    rows = min(iterations, 201) if spec["record"] == "log" else iterations
    keys = [value for section in ("problem", "solver") for value in spec[section].values()]
    strings = 1 + sum(isinstance(_as_list(value)[0], str) for value in keys)  # and the run id
    row_bytes = 8 * (len(keys) + 8) + 64 * strings  # the settings, seed, k, objective, error, …
    check_memory(f"spec {spec['name']}: {runs:,} runs of up to {rows:,} recorded rows",
                 runs * (2048 + rows * row_bytes))


def _canonical(key: str, value: Any) -> Any:
    """The value two list entries are compared by: a tasks string by its family and parameters
    (``maze:side=4,tasks=2`` is ``maze:tasks=2,side=4``), anything else as it is."""
    if key == "tasks":
        from ..problems.specs import parse_task_spec

        parsed = parse_task_spec(value)
        return parsed.family, tuple(sorted((name, str(item)) for name, item in parsed.parameters.items()))
    return value


def _check_duplicates(spec: dict) -> None:
    """Refuse a list that holds one value twice (or a zip that pairs the same values twice): each
    would run every setting twice under one label, doubling rows. Refused rather than merged, so
    the spec says what runs and the row counts the reader expects are those written."""
    zipped = _as_list(spec.get("zip", []))
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if isinstance(value, list) and key not in zipped:
                seen: dict[Any, Any] = {}
                for item in value:
                    canonical = _canonical(key, item)
                    if canonical in seen:
                        same = "" if seen[canonical] == item else f" (as {seen[canonical]!r})"
                        raise ValueError(f"spec {section}.{key} lists {item!r} twice{same}; each value once")
                    seen[canonical] = item
    if zipped:
        lists = [_as_list(spec["problem"].get(key, spec["solver"].get(key))) for key in zipped]
        seen_together: set[tuple[Any, ...]] = set()
        for values in zip(*lists):
            canonical = tuple(_canonical(key, item) for key, item in zip(zipped, values))
            if canonical in seen_together:
                raise ValueError(f"spec zip {zipped}: the values {list(values)} appear twice; each combination once")
            seen_together.add(canonical)


_ORDERED = ("ipmd", "aggregated_ipmd", "actor_critic")  # the methods that draw tasks in an order
_SAMPLED = ("ipmd", "aggregated_ipmd")  # the methods that take a q_estimator


def _applies(key: str, setting: dict) -> bool:
    """Whether option ``key`` changes the run of ``setting`` (as :func:`_execute` passes it on)."""
    method = setting.get("method", "ipmd")
    estimator = setting.get("q_estimator") if method in _SAMPLED else None
    if key == "order":
        return method in _ORDERED
    if key == "step":
        return method != "adaptive_pmd"
    if key == "tau":  # Theorem 3.6's τ in the theorem step, and the bounded and block orders' τ
        return ((method in _ORDERED and setting.get("order") in ("bounded", "block"))
                or (method not in ("adaptive_pmd", "federated_npg") and setting.get("step") == "theorem"))
    if key == "q_estimator":
        return method in _SAMPLED
    if key == "q_budget":
        return estimator is not None
    if key == "horizon":  # the Monte Carlo rollouts' truncation
        return estimator == "monte_carlo"
    if key == "epsilon":  # the actor-critic's and TD's exploration
        return method == "actor_critic" or estimator == "td"
    if key == "critic_step":
        return method == "actor_critic"
    if key == "mirror":
        return method in ("ipmd", "pmd")
    if key == "c0":
        return method == "adaptive_pmd"
    if key == "graph":
        return method == "federated_npg"
    return True


def _why_not(key: str, setting: dict) -> str:
    method = setting.get("method", "ipmd")
    needs = {"q_budget": "a q_estimator", "horizon": "q_estimator = 'monte_carlo'",
             "epsilon": "method 'actor_critic' or q_estimator = 'td'", "critic_step": "method 'actor_critic'",
             "c0": "method 'adaptive_pmd'", "graph": "method 'federated_npg'", "mirror": "method 'ipmd' or 'pmd'",
             "order": f"a method of {_ORDERED}", "q_estimator": f"a method of {_SAMPLED}",
             "tau": "step 'theorem' or order 'bounded'/'block'", "step": "a method other than 'adaptive_pmd'"}
    context = f"method {method!r}" + (f" with q_estimator {setting['q_estimator']!r}"
                                      if setting.get("q_estimator") and key in ("horizon", "epsilon") else "")
    return f"it has no effect on {context} (it needs {needs.get(key, 'another method')})"


def _check_applicable(spec: dict) -> None:
    """Refuse an option value that has no effect on any setting that holds it (unless it is the
    option's neutral value, :data:`NEUTRAL`): ``horizon`` with no Monte Carlo ``q_estimator``,
    ``q_estimator`` with ``pmd``, ``graph`` without ``federated_npg``, … would be ignored and
    still label the rows. A value that acts on some settings may ride along on the others
    (``epsilon`` for the actor-critic of a sweep that also runs PMD), but two settings that
    differ only in options with no effect on them are refused: the same run twice."""
    section_of = {key: section for section in ("problem", "solver") for key in spec[section]}
    effective: dict[Any, Any] = {}
    acts: dict[Any, Any] = {}  # acts: (key, value) → whether it acted anywhere, and a setting holding it
    for setting in expand(spec):
        for key, value in setting.items():
            if value in NEUTRAL.get(key, ()):
                continue
            name = (key, _canonical(key, value))
            acted, first = acts.get(name, (False, setting))
            acts[name] = (acted or _applies(key, setting), first)
        if _applies("q_estimator", setting) and setting.get("q_estimator"):
            if "q_budget" not in setting:
                raise ValueError(f"spec solver.q_estimator = {setting['q_estimator']!r} needs solver.q_budget, the "
                                 f"transitions each Q estimate may sample")
            if setting.get("mirror", "exact") != "exact":
                raise ValueError(f"spec solver.mirror = {setting['mirror']!r} does not apply with a q_estimator "
                                 f"(mirror 'exact' only)")
        kept = tuple((key, _canonical(key, value)) for key, value in setting.items() if _applies(key, setting))
        if kept in effective:
            other = effective[kept]
            differ = [f"{section_of[key]}.{key}" for key in setting if setting[key] != other[key]]
            raise ValueError(f"spec: two settings are the same run ({', '.join(differ)} differ but have no effect on "
                             f"method {setting['method']!r}; zip the lists to pair them): {other} and {setting}")
        effective[kept] = setting
    for (key, _), (acted, setting) in acts.items():
        if not acted:
            raise ValueError(f"spec {section_of[key]}.{key} = {setting[key]!r} does not apply: "
                             f"{_why_not(key, setting)}")


def _as_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


def _checked(section: str, key: str, value: Any) -> Any:
    name = f"{section}.{key}" if section else key
    if key not in SPEC_KEYS[section]:
        raise ValueError(f"unknown spec key {name!r}; expected one of {sorted(SPEC_KEYS[section])}")
    kind = SPEC_KEYS[section][key]
    if isinstance(value, tuple):
        value = list(value)
    values = value if isinstance(value, list) else [value]
    if isinstance(value, list) and (not value or key in ("name", "seeds", "master_seed", "record")):
        raise ValueError(f"spec {name} cannot be an {'empty ' if not value else ''}list")
    plain = []
    for item in values:  # numpy scalars as Python's (a spec goes into JSON and the run ids)
        if isinstance(item, (np.integer, np.floating, np.str_)):
            item = item.item()
        ok = isinstance(item, kind) and not isinstance(item, bool)
        if kind is float and isinstance(item, int) and not isinstance(item, bool):
            ok = True
        if not ok:
            plural = " or a list of them" if section else ""
            raise TypeError(f"spec {name} must be {kind.__name__}{plural}, got {item!r}")
        if kind is float:
            try:
                item = float(item)
            except OverflowError:
                item = float("inf")
            if not np.isfinite(item):
                raise ValueError(f"spec {name} must be finite, got {item!r}")
        plain.append(item)
    return plain if isinstance(value, list) else plain[0]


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


#: How far below an objective recorded with it a cached f* may lie and still be used: f* must be at
#: least f(π) − OPTIMUM_TOLERANCE · max(1, |f*|) for every objective f(π) of its problem's runs (f* is
#: the maximum of f, Eq. (2.5); the exact evaluations agree with it to about 10⁻¹⁵ relative, and to
#: 10⁻¹¹ with an iterative linear solver at γ = 0.99). A cached f* lower than that is recomputed.
OPTIMUM_TOLERANCE = 1e-8

#: Why a finished run is not reused when it was written before cache entries carried a digest.
_NO_DIGEST = "carries no digest (written by an older ipmd)"


def _entry_digest(entry: Any) -> str:
    """The SHA-256 of a cache entry's key and value (JSON with sorted keys): a check against a
    file edited or damaged after it was written, not against someone who recomputes it."""
    return hashlib.sha256(json.dumps(entry, sort_keys=True).encode()).hexdigest()


def _run_digest(record: dict, table_sha256: str) -> str:
    """The digest of a finished run: its record (the key, setting and seed, and its outcomes)
    and the SHA-256 of its table's bytes."""
    return _entry_digest({"record": record, "table": table_sha256})


def _implausible(optimum: float, objective: float) -> bool:
    """Whether ``objective`` lies above f* = ``optimum`` by more than :data:`OPTIMUM_TOLERANCE`."""
    return bool(objective > optimum + OPTIMUM_TOLERANCE * max(1.0, abs(optimum)))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite_number(value: Any) -> bool:
    """Whether ``value`` (read from JSON) is an int or float that is a finite float64."""
    try:
        return _is_number(value) and bool(np.isfinite(float(value)))
    except OverflowError:  # an integer beyond float64
        return False


@dataclass(frozen=True)
class _Kept:
    """What ``runs/`` holds of one run: whether it is ``usable`` as finished; if not, the
    ``reason`` why the record there is not used (None: no record, or a failed run to retry);
    and the largest objective the run recorded (``best``), a lower bound on its problem's f*."""

    usable: bool
    reason: str | None = None
    best: float = -np.inf


def _kept_run(runs: Path, run: str, setting: dict) -> _Kept:
    """Whether ``runs`` holds a finished, usable result of ``run``: its record says ok, its
    outcomes are finite, its digest (:func:`_run_digest`) matches the record and the table, the
    table has the columns of this release (sample-based IPMD runs carry ``q_error``) and it is
    plausible: every objective at most the run's f* (:data:`OPTIMUM_TOLERANCE`), every error f*
    minus the objective, as :func:`_execute` computes them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        text = (runs / f"{run}.json").read_text()
    except FileNotFoundError:
        return _Kept(False)
    except (OSError, UnicodeDecodeError) as error:
        return _Kept(False, f"cannot be read ({type(error).__name__})")
    try:
        row = json.loads(text)
    except ValueError:
        return _Kept(False, "is not JSON (truncated or overwritten)")
    if not isinstance(row, dict) or row.get("run") != run or not isinstance(row.get("status"), str):
        return _Kept(False, "is not this run's record")
    if row["status"] != "ok":
        return _Kept(False)  # a run that failed: tried again
    for key in ("objective0", "objective", "optimum", "error"):
        if not _is_finite_number(row.get(key)):
            return _Kept(False, f"holds {key} = {row.get(key)!r}, not a finite number")
    try:
        data = (runs / f"{run}.parquet").read_bytes()
        with pq.ParquetFile(pa.BufferReader(data)) as file:  # a quarter of read_table's CPU
            names = set(file.schema_arrow.names)
            table = file.read(columns=[name for name in ("objective", "error") if name in names], use_threads=False)
    except FileNotFoundError:
        return _Kept(False, f"has no table {run}.parquet")
    except (OSError, ValueError):  # pyarrow's ArrowInvalid is a ValueError
        return _Kept(False, f"has a table {run}.parquet that cannot be read")
    digest = row.pop("sha256", None)
    if digest is None:
        return _Kept(False, _NO_DIGEST)
    if digest != _run_digest(row, hashlib.sha256(data).hexdigest()):
        return _Kept(False, "does not match its digest (the record or its table changed after they were written)")
    if not {"run", "k", "objective", "error"} <= names:
        return _Kept(False, "has a table without the columns k, objective and error")
    if setting.get("q_estimator") and setting.get("method", "ipmd") in ("ipmd", "aggregated_ipmd") \
            and "q_error" not in names:
        return _Kept(False, "has a table without q_error (written by an older ipmd)")
    optimum = row["optimum"]
    objective = table.column("objective").to_numpy(zero_copy_only=False)
    errors = table.column("error").to_numpy(zero_copy_only=False)
    best = max(float(np.max(objective, initial=-np.inf)), row["objective0"], row["objective"])
    if not np.isfinite(objective).all() or _implausible(optimum, best) or row["error"] != optimum - row["objective"] \
            or not np.array_equal(errors, optimum - objective):
        return _Kept(False, f"is not plausible: an objective lies above its f* = {optimum!r}, or an error is not f* "
                            f"minus the objective")
    return _Kept(True, best=best)


def _run_id(setting: dict, seed: int) -> str:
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


def _problem_key(problem: dict) -> str:
    """The name of a problem's cache file: a hash of its ``tasks`` (after the ``{seed}``
    substitution) and ``gamma``, which determine it."""
    return hashlib.sha256(json.dumps(problem, sort_keys=True).encode()).hexdigest()[:16]


def _compute_optimum(mdp: MultiTaskMDP) -> float:
    """f* = f(π*) of ``mdp``, the one computation that the problem cache saves (π* by policy
    iteration: 25 s a run at 10⁵ states)."""
    from ..evaluation.exact import optimal_objective

    return float(optimal_objective(mdp))


def _problem_of(setting: dict, seed: int) -> dict:
    """The problem of a run: its ``tasks`` after the ``{seed}`` substitution, and ``gamma``."""
    return {"tasks": setting["tasks"].replace("{seed}", str(seed)), "gamma": setting["gamma"]}


def _optimum_record(problem: dict, value: float) -> dict:
    """The f* cache entry of ``problem``: its value in decimal and hexadecimal, and the digest of
    the problem and the value (:func:`_entry_digest`)."""
    return {"problem": problem, "optimum": value, "optimum_hex": value.hex(),
            "sha256": _entry_digest({"problem": problem, "optimum_hex": value.hex()})}


def _optimum_entry(path: Path, problem: dict) -> tuple[float | None, str | None]:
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
        return None, _NO_DIGEST
    if digest != _entry_digest({"problem": problem, "optimum_hex": hexadecimal}):
        return None, "does not match its digest (changed after it was written)"
    return value, None


def _cached_optimum(path: Path, problem: dict) -> float | None:
    """The f* that ``path`` holds for ``problem``, or None (:func:`_optimum_entry`)."""
    return _optimum_entry(path, problem)[0]


def _below_objective(optimum: float, best: float, by: str) -> str:
    return (f"holds f* = {optimum!r}, below the objective {best!r} of {by} by more than OPTIMUM_TOLERANCE = "
            f"{OPTIMUM_TOLERANCE:g} × max(1, |f*|)")


def _optimum(mdp: MultiTaskMDP, problem: dict, out: Path,
             best: float) -> tuple[float, dict | None, tuple[str, str] | None]:
    """f* of the sweep's ``problem`` (``{"tasks": …, "gamma": …}``, built as ``mdp``), read from
    ``out/problems/<key>.json`` or computed; with the record for the caller to write there (None
    if it was read) and a note, (file, reason), that says why a file there was not used (None if
    it was, or there was none). The file is used if :func:`_cached_optimum` reads it and its f*
    is at least ``best``, the largest objective of this run, less the tolerance
    (:func:`_implausible`); the sweep's process has checked it against its finished runs
    (:func:`_unusable_optima`). Two workers that compute the same f* at once return the same
    record, written twice with the same bytes."""
    path = out / "problems" / f"{_problem_key(problem)}.json"
    cached = _cached_optimum(path, problem)
    if cached is not None and not _implausible(cached, best):
        return cached, None, None
    if cached is not None:
        note: tuple[str, str] | None = (str(path), _below_objective(cached, best, "this run"))
    else:
        reason = _optimum_entry(path, problem)[1]  # read again only when the file is not used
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


def _execute(job: dict, out: str) -> dict:
    """Run one (setting, seed) in this process with BLAS on one thread; return what
    :func:`_store` writes (the run's record ``row``, its table's ``columns`` and the f* record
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
            problem = _problem_of(setting, seed)
            mdp = _built_problem(problem["tasks"], problem["gamma"])
            step = None if setting["method"] in ("adaptive_pmd", "federated_npg") else \
                parse_step(setting["step"], mdp.n_tasks, setting.get("tau"))
            method = setting["method"]
            linear = setting.get("solver", "auto")  # the linear solver of the exact evaluations
            if method == "pmd":
                assert step is not None  # parsed for every method but adaptive PMD and federated NPG
                result = pmd(mdp, setting["iterations"], step, mirror=setting.get("mirror", "exact"),
                                  solver=linear)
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
                    estimator = setting.get("q_estimator")
                    if estimator is not None:
                        options.update(q_estimator=estimator, q_budget=setting.get("q_budget"))
                        extra = {key: setting[key] for key in ("horizon", "epsilon")
                                 if key in setting and _applies(key, setting)}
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
    return {"row": row, "columns": columns, "optimum": cache if row["status"] == "ok" else None,
            "note": note if row["status"] == "ok" else None}


def _store(out: Path, result: dict) -> dict:
    """Write one run's files atomically, in the sweep's process: the f* cache, the run's table,
    then its record with the digest of both (last: the run is finished). Returns the record."""
    from .._core.io import sha256

    row = result["row"]
    if result["optimum"] is not None:
        problem = result["optimum"]["problem"]
        atomic_write_text(out / "problems" / f"{_problem_key(problem)}.json", json.dumps(result["optimum"], indent=1))
    runs = out / "runs"
    table = runs / f"{row['run']}.parquet"
    _write_run_table(table, row["run"], result["columns"])
    record = json.loads(json.dumps(row, default=float))  # as it reads back: the digest is of that
    record["sha256"] = _run_digest(record, sha256(table))
    atomic_write_text(runs / f"{row['run']}.json", json.dumps(record))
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


def sweep(spec: PathLike | dict[str, Any], out: PathLike, jobs: int = 1, scheduler: str | None = None,
          progress: bool | None = None) -> pd.DataFrame:
    """Run every (setting, seed) of ``spec`` not yet finished in ``out``; returns the tidy
    results (``results.parquet``).

    Parameters
    ----------
    spec : path or dict
        See the module docstring.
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
    values are finite and plausible (see the module docstring); an entry that is not is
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
    previous = _existing_spec(out)
    if previous is not None:
        _compatible(previous, spec)
    seeds = [replicate_seed(spec["master_seed"], replicate) for replicate in range(spec["seeds"])]
    jobs_to_run, all_runs = [], []
    best: dict[str, tuple[float, str]] = {}  # problem key → the largest objective of its finished runs, and the run
    notes, no_digest = [], 0  # why kept runs are recomputed
    for setting in expand(spec):
        for seed in seeds:
            run = _run_id(setting, seed)
            all_runs.append(run)
            if previous is not None:
                kept = _kept_run(out / "runs", run, setting)
                if kept.usable:
                    key = _problem_key(_problem_of(setting, seed))
                    if key not in best or kept.best > best[key][0]:
                        best[key] = (kept.best, run)
                    continue
                if kept.reason == _NO_DIGEST:
                    no_digest += 1
                elif kept.reason is not None:
                    notes.append(f"{out / 'runs' / run}.json {kept.reason}; the run is recomputed")
            jobs_to_run.append({"setting": setting, "seed": seed, "run": run, "record": spec["record"],
                                "targets": _as_list(spec.get("targets", []))})
    if no_digest:
        notes.append(f"{no_digest} finished run{'s' if no_digest > 1 else ''} in {out / 'runs'} "
                     f"{_NO_DIGEST.replace('carries', 'carry' if no_digest > 1 else 'carries')}; recomputed")
    if previous is not None:
        _check_run_files(out, set(all_runs))
    workers = _workers(int(jobs), len(jobs_to_run))
    if scheduler is not None:
        engine = f"dask {scheduler}"
    else:
        engine = "serial" if workers == 1 else f"joblib loky, {workers} jobs"
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "manifest.json"
    atomic_write_text(manifest_path, json.dumps(_manifest(spec, engine), indent=1, default=str))
    (out / "runs").mkdir(exist_ok=True)
    (out / "problems").mkdir(exist_ok=True)
    _remove_temporaries(out)
    for note in notes + _unusable_optima(out, jobs_to_run, best):
        print(f"sweep {spec['name']}: {note}", file=sys.stderr)
    if not jobs_to_run:
        print(f"sweep {spec['name']}: all {len(all_runs)} runs already finished in {out}", file=sys.stderr)
        return _assemble(out, all_runs, spec["name"])
    try:
        with _quiet_trackers():  # the resource trackers start with tqdm's lock and the pool, keeping this environment
            _run_all(jobs_to_run, out, workers, scheduler, f"sweep {spec['name']}", disable)
    except _WorkerDied as error:
        try:
            _assemble(out, all_runs, spec["name"])
        except RuntimeError:  # failed runs as well: the worker's death is the news
            pass
        raise RuntimeError(f"sweep {spec['name']}: {error}; the finished runs are kept in {out}, and running the "
                           f"sweep again resumes it") from None
    return _assemble(out, all_runs, spec["name"])


def _unusable_optima(out: Path, jobs_to_run: list[dict], best: dict[str, tuple[float, str]]) -> list[str]:
    """Remove from ``out/problems`` each f* entry that the runs to do would read but may not use
    (:func:`_optimum_entry`, or below the largest objective ``best`` of its problem's finished
    runs: :func:`_implausible`), so that their workers recompute it; returns a line for each."""
    notes, seen = [], set()
    for job in jobs_to_run:
        problem = _problem_of(job["setting"], job["seed"])
        key = _problem_key(problem)
        if key in seen:
            continue
        seen.add(key)
        path = out / "problems" / f"{key}.json"
        value, reason = _optimum_entry(path, problem)
        if value is not None and key in best and _implausible(value, best[key][0]):
            reason = _below_objective(value, best[key][0], f"its finished run {best[key][1]}")
        if reason is not None:
            notes.append(f"{path} {reason}; f* is recomputed")
            path.unlink(missing_ok=True)
    return notes


def _run_all(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str | None, desc: str,
             disable: bool | None) -> None:
    """Dispatch the jobs and store each result as it arrives, with a progress bar (tqdm's
    ``disable``: None, only on a terminal); print the first note about each f* entry a worker did not use."""
    bar = tqdm(total=len(jobs_to_run), desc=desc, disable=disable, unit="run")
    noted: set[str] = set()

    def store(result: dict) -> None:
        note = result.get("note")
        if note is not None and note[0] not in noted:  # (file, reason): the first of each file's
            noted.add(note[0])
            bar.write(f"{desc}: {note[0]} {note[1]}; f* is recomputed", file=sys.stderr)
        _store(out, result)
        bar.update()

    try:
        _dispatch(jobs_to_run, out, workers, scheduler, store)
    finally:
        bar.close()


class _WorkerDied(Exception):
    """A worker process of the pool died (killed, out of memory): the pool is stopped."""


def _cores() -> int:
    """The cores this process may use (affinity and cgroup quotas, as loky counts them)."""
    from joblib.externals.loky import cpu_count

    return max(int(cpu_count()), 1)


def _workers(jobs: int, runs: int) -> int:
    """The worker processes to start: min(jobs, runs, cores), every core for jobs = −1."""
    cores = _cores()
    return max(1, min(cores if jobs == -1 else jobs, runs, cores))


_SWEEP_FILES = {"manifest.json": False, "results.parquet": False, "runs.parquet": False, "runs": True,
                "problems": True}  # name → is a directory
_RUN_FILE = re.compile(r"[0-9a-f]{16}\.(json|parquet)")
_PROBLEM_FILE = re.compile(r"[0-9a-f]{16}\.json")
_TEMPORARY = re.compile(r"\..+\.[0-9a-f]+\.tmp.*")  # what ipmd._core.io.atomic_path writes first


def _existing_spec(out: Path) -> dict | None:
    """The spec of the sweep in ``out`` (None if ``out`` is missing or empty), after checking
    that ``out`` holds only what a sweep writes: its manifest, tables, ``runs/`` and
    ``problems/`` (and a killed writer's temporary files). Anything else is refused by name."""
    if not out.is_dir():
        return None
    manifest = out / "manifest.json"
    for entry in sorted(out.iterdir()):
        name = entry.name
        if _TEMPORARY.fullmatch(name):
            continue
        if name not in _SWEEP_FILES or entry.is_dir() != _SWEEP_FILES[name]:
            raise ValueError(f"out {str(out)!r} holds {name!r}, which a sweep does not write; use a new or empty "
                             f"directory")
        if name in ("runs", "problems"):
            pattern = _RUN_FILE if name == "runs" else _PROBLEM_FILE
            for inner in sorted(entry.iterdir()):
                if not (_TEMPORARY.fullmatch(inner.name) or (pattern.fullmatch(inner.name) and inner.is_file())):
                    raise ValueError(f"out {str(out)!r} holds {name}/{inner.name}, which a sweep does not write; use a "
                                     f"new or empty directory")
    if not manifest.exists():
        made = [entry for entry in sorted(out.iterdir()) if not _TEMPORARY.fullmatch(entry.name)
                and not (entry.is_dir() and not any(entry.iterdir()))]
        if made:
            raise ValueError(f"out {str(out)!r} holds {made[0].name!r} but no manifest.json, so no sweep of this spec "
                             f"made it; use a new or empty directory")
        return None
    try:
        record = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ValueError(f"{manifest} is not a sweep manifest ({type(error).__name__}: {' '.join(str(error).split())});"
                         f" restore it, or use a new --out directory") from None
    if not isinstance(record, dict) or not isinstance(record.get("spec"), dict):
        raise ValueError(f"{manifest} is not a sweep manifest (it holds no spec); restore it, or use a new --out "
                         f"directory")
    try:
        return load_spec(record["spec"])
    except (ValueError, TypeError) as error:
        raise ValueError(f"{manifest} holds a spec that is not valid ({' '.join(str(error).split())}); restore it, "
                         f"or use a new --out directory") from None


def _check_run_files(out: Path, runs: set[str]) -> None:
    """Refuse a run file in ``out/runs`` that is no run of this spec (copied from another sweep)."""
    for path in sorted((out / "runs").glob("*")):
        if _RUN_FILE.fullmatch(path.name) and path.name.split(".")[0] not in runs:
            raise ValueError(f"out {str(out)!r} holds runs/{path.name}, which is no run of this spec; use a new "
                             f"--out directory")


def _remove_temporaries(out: Path) -> None:
    """Remove what a writer killed part way left (only this sweep's process writes here)."""
    for folder in (out, out / "runs", out / "problems"):
        for path in folder.iterdir():
            if _TEMPORARY.fullmatch(path.name) and path.is_file():
                path.unlink(missing_ok=True)


def _dispatch(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str | None,
              store: Callable[[dict], None]) -> None:
    """Run the jobs, passing each result to ``store`` (in this process) as it arrives."""
    if scheduler is not None:
        return _dispatch_dask(jobs_to_run, out, workers, scheduler, store)
    if workers == 1:
        for job in jobs_to_run:
            store(_execute(job, str(out)))
        return None
    return _dispatch_loky(jobs_to_run, out, workers, store)


def _worker_start() -> None:
    """In each loky worker: Ctrl-C at a terminal signals the whole process group; the sweep's
    process handles it (and stops the workers), so a worker ignores it instead of dying with
    a traceback part way through a run."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dispatch_loky(jobs_to_run: list[dict], out: Path, workers: int, store: Callable[[dict], None]) -> None:
    """On loky's reusable process pool (joblib's), with at most two runs a worker in flight (so a
    large sweep holds no million futures, and an interrupt finds few to drop)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from joblib.externals.loky import get_reusable_executor
    from joblib.externals.loky.process_executor import BrokenProcessPool

    executor = get_reusable_executor(max_workers=workers, timeout=300, initializer=_worker_start)
    try:
        queue, pending = iter(jobs_to_run), set()
        for job in itertools.islice(queue, 2 * workers):
            pending.add(executor.submit(_execute, job, str(out)))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                store(future.result())
                for job in itertools.islice(queue, 1):
                    pending.add(executor.submit(_execute, job, str(out)))
    except BrokenProcessPool as error:  # loky's TerminatedWorkerError among them, from a result or a submit
        _stop_loky(executor)
        raise _WorkerDied(_died(error)) from None
    except BaseException:
        _stop_loky(executor)
        raise


@contextmanager
def _quiet_trackers() -> Iterator[None]:
    """Within: processes started inherit ``PYTHONWARNINGS`` that silence the resource trackers'
    "leaked semaphore" warnings, which they print at exit after the pool's workers were killed
    (the trackers then free those semaphores themselves)."""
    previous = os.environ.get("PYTHONWARNINGS")
    quiet = "ignore:resource_tracker:UserWarning"
    os.environ["PYTHONWARNINGS"] = quiet if not previous else f"{previous},{quiet}"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = previous


def _died(error: BaseException) -> str:
    """One line for a dead worker: loky's several lines end with the workers' exit codes."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    codes = next((line for line in reversed(lines) if "exit code" in line), "")
    detail = f"; {codes[0].lower()}{codes[1:]}" if codes else ""
    return f"a worker process died (killed, or out of memory{detail})"


def _stop_loky(executor: Any) -> None:  # a loky executor (no annotations)
    """Kill the workers and wait until they are gone; the runs not started fail with them.
    (Cancelling the futures first would crash loky's manager thread, which then never kills
    the workers, and the interpreter's exit would wait on them for ever.)"""
    import threading
    import warnings

    hook = threading.excepthook

    # loky's manager thread may trip over the runs it is told to drop
    def quiet(arguments: threading.ExceptHookArgs) -> None:
        if arguments.thread is None or arguments.thread.name != "ExecutorManagerThread":
            hook(arguments)

    threading.excepthook = quiet
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            executor.shutdown(wait=True, kill_workers=True)
    finally:
        threading.excepthook = hook


def _dispatch_dask(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str,
                   store: Callable[[dict], None]) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as error:
        raise ModuleNotFoundError(f"scheduler {scheduler!r} needs dask.distributed, which is not installed "
                                  f"({error}): pip install ipmd[dask]", name="dask") from None
    import logging

    cluster = client = None
    futures = []
    try:
        if scheduler == "local":
            with _interrupts_blocked():  # its processes ignore Ctrl-C: this process stops them
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        futures = [client.submit(_dask_execute, job, str(out), pure=False) for job in jobs_to_run]
        for future in as_completed(futures):
            try:
                result = future.result()
            except Exception as error:
                if type(error).__name__ == "KilledWorker":
                    raise _WorkerDied(f"a Dask worker died running a run ({' '.join(str(error).split())})") from None
                raise
            store(result)
    finally:
        _stop_dask(client, cluster, futures)


@contextmanager
def _interrupts_blocked() -> Iterator[None]:
    """Within: SIGINT ignored, so that the processes started meanwhile ignore it for good (a
    terminal's Ctrl-C signals the whole process group, and a Dask worker would die of it with
    a page of traceback; this process stops them), and blocked, so that a Ctrl-C meanwhile
    stays pending (Linux keeps a blocked signal even when ignored) and is raised on leaving."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _stop_dask(client: Any, cluster: Any, futures: Any) -> None:  # distributed's objects (no annotations)
    """Cancel the futures, close the client and the local cluster (its processes), with
    distributed's loggers silenced meanwhile (closing a cluster mid-run logs dozens of lines)."""
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        if client is not None:
            if futures:
                try:
                    client.cancel(futures, force=True)
                except Exception:  # a client whose connection is gone has nothing to cancel
                    pass
            client.close()
        if cluster is not None:
            cluster.close()
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _dask_execute(job: dict, out: str) -> dict:
    from dask.distributed import get_worker

    return _execute({**job, "worker": get_worker().address}, out)


def _read_record(path: Path) -> dict | None:
    """A run's record, or None if missing; a record that cannot be read is named."""
    try:
        row = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ValueError(f"{path} is corrupt ({type(error).__name__}); delete it and run the sweep again to "
                         f"recompute the run") from None
    if not isinstance(row, dict) or not isinstance(row.get("status"), str) or "run" not in row:
        raise ValueError(f"{path} is corrupt (not a run's record); delete it and run the sweep again to recompute "
                         f"the run")
    row.pop("sha256", None)  # the record's digest (_store) is not part of the tables
    return row


def _assemble(out: Path, all_runs: list[str], name: str) -> pd.DataFrame:
    rows = [row for row in (_read_record(out / "runs" / f"{run}.json") for run in all_runs) if row is not None]
    runs = pd.DataFrame(rows)
    if len(runs):
        runs["seed"] = _exact_seeds(runs["seed"], "runs.parquet")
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


def _exact_seeds(seeds: pd.Series, where: str) -> pd.Series:
    """``seeds`` as :data:`SEED_DTYPE`, exactly: Python or numpy integers in [0, 2⁶⁴) only."""
    if seeds.dtype.kind in "iu":
        if seeds.dtype.kind == "i" and (seeds < 0).any():
            raise ValueError(f"{where}: a seed is negative")
        return seeds.astype(SEED_DTYPE)
    values = list(seeds)
    if not all(isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < 2**64
               for value in values):
        raise ValueError(f"{where}: the seeds are not integers in [0, 2**64) (dtype {seeds.dtype})")
    return pd.Series(np.array([int(value) for value in values], dtype=SEED_DTYPE), index=seeds.index, name=seeds.name)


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


def _scalar_kind(value: object) -> str:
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
    is missing there), with ``seed`` as :data:`SEED_DTYPE` in every run, computed with one
    concatenation per kind of run instead: runs whose tables have the same columns and types
    and whose settings have the same keys and value kinds go together, their tables are joined
    in Arrow and converted once. 40 runs: 0.05 s, against 0.4–1 s run by run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return pd.DataFrame()
    groups: dict[Any, Any] = {}
    order: list[Any] = []
    columns: dict[Any, Any] = {}  # columns: the union of the runs' columns in order of appearance
    for row in rows:
        path = runs / f"{row['run']}.parquet"
        try:
            with pq.ParquetFile(path) as file:  # a third of read_table's CPU
                table = file.read(use_threads=False).replace_schema_metadata(None)
        except (OSError, ValueError) as error:  # pyarrow's ArrowInvalid is a ValueError
            raise ValueError(f"{path} is corrupt ({' '.join(str(error).split())[:200]}); delete it and run the sweep "
                             f"again to recompute the run") from None
        if pa.large_string() in table.schema.types:  # as pandas wrote the run's name
            table = table.cast(pa.schema([(field.name, pa.string() if field.type == pa.large_string() else field.type)
                                          for field in table.schema]))
        settings = {key: value for key, value in row.items()  # the setting and seed, not the run's outcomes
                    if key not in _OUTCOMES and not key.startswith("k_to_")}
        signature = (tuple((field.name, str(field.type)) for field in table.schema),
                     tuple((key, SEED_DTYPE if key == "seed" else _scalar_kind(value))
                           for key, value in settings.items()))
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
        settings = pd.DataFrame(group["settings"])
        settings["seed"] = _exact_seeds(settings["seed"], "results.parquet")  # int64 and uint64 would make float64
        settings = settings.take(np.repeat(np.arange(sizes.size), sizes))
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


def _specs_dir(directory: PathLike | None) -> Path:
    """Where the notebooks' sweep specs are: ``directory`` or ``<repository>/notebooks/sweeps``."""
    if directory is not None:
        return Path(directory)
    from .._core.paths import require_repository_root

    return require_repository_root("the notebooks' sweep specs") / "notebooks" / "sweeps"


def notebook_sweep(name: str, fast: bool = False, fast_seeds: int = 2, fast_problem: dict | None = None, *,
                   directory: PathLike | None = None,
                   **fast_solver: Any) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any]]:
    """For the notebooks: run ``<directory>/<name>.toml`` (by default the repository's
    ``notebooks/sweeps``) on every core, keeping finished runs in ``<figures>/.sweeps/<name>``; in
    the fast setting in this process (no pool to start) with at most ``fast_seeds`` seeds, the
    ``fast_problem`` and ``fast_solver`` overrides, in ``.sweeps/<name>-fast``. Returns (results,
    runs, spec).

    The cache is emptied when the code that computes the runs changed
    (:func:`_forget_if_the_code_changed`); within it, a kept run or f* is reused only if its
    digest matches and its values are finite and plausible, as in any sweep (:func:`sweep`)."""
    from .outputs import figures_dir, record_sweep

    spec = load_spec(_specs_dir(directory) / f"{name}.toml")
    if fast:
        spec = _fast_spec(spec, fast_seeds, fast_problem, fast_solver)
    record_sweep(name, spec)
    out = figures_dir() / ".sweeps" / (name + ("-fast" if fast else ""))
    _forget_if_the_code_changed(out)
    # The fast variants are a few short runs: serially they finish before a process pool has started.
    results = sweep(spec, out, jobs=1 if fast else -1, progress=False)
    return results, pd.read_parquet(out / "runs.parquet"), spec


def _computation_digest() -> str:
    """The SHA-256 of what a run's numbers depend on besides its setting and seed: the package's
    sources, the versions of the numerical libraries, and the BLAS and numpy SIMD kernels this
    process loaded (the sweep's workers inherit its environment, hence its kernels)."""
    from importlib import metadata

    from .._core.floating import loaded_kernels
    from .._core.paths import source_digest

    versions: dict[str, str | None] = {}
    for name in ("numpy", "scipy", "numba", "kvxopt", "pypardiso"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    kernels = loaded_kernels()  # the threads are the workers' own (one each): not part of the key
    blas = sorted(json.dumps({key: library[key] for key in ("internal_api", "version", "architecture")},
                             sort_keys=True) for library in kernels["blas"])
    record = {"sources": source_digest(), "versions": versions, "blas": blas, "simd": kernels["numpy_simd"]}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def _forget_if_the_code_changed(out: Path) -> None:
    """Empty a notebook sweep's cache ``out`` made by other package sources, other numerical
    libraries or other CPU kernels (:func:`_computation_digest`): a run id names a setting and a
    seed, not the code, so runs kept from older code would be resumed as finished and their
    numbers would outlive the change (they did: the aggregated tables kept SuperLU's pivoting for
    a release after the solvers changed). The temporary files a process killed while writing the
    stamp left beside it are removed."""
    import shutil

    stamp, digest = out.with_name(out.name + ".sources.sha256"), _computation_digest()  # beside it: out is the sweep's
    if stamp.parent.is_dir():  # what a process killed while writing the stamp left (atomic_path's temporaries)
        for path in stamp.parent.iterdir():
            if _TEMPORARY.fullmatch(path.name) and path.name.startswith(f".{stamp.name}.") and path.is_file():
                path.unlink(missing_ok=True)
    try:
        kept = stamp.read_text().strip()
    except (OSError, UnicodeDecodeError):
        kept = None
    if kept != digest:
        shutil.rmtree(out, ignore_errors=True)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(stamp, digest + "\n")


def committed_sweep(name: str, fast: bool = False, fast_seeds: int = 2, fast_problem: dict | None = None, *,
                    directory: PathLike | None = None,
                    **fast_solver: Any) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any]]:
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
    try:
        made_by = json.loads((out / "manifest.json").read_text()).get("spec")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        raise ValueError(f"{out / 'manifest.json'} is not a sweep manifest; recompute it with: {command}") from None
    if made_by != json.loads(json.dumps(spec)):
        raise ValueError(f"{out} was made by a different {path}; recompute it with: {command}")
    runs = pd.read_parquet(out / "runs.parquet")
    if (runs.status != "ok").any() or len(runs) != _n_settings(spec) * spec["seeds"]:
        raise ValueError(f"{out} is incomplete or has failed runs; finish it with: {command}")
    results = _committed_seeds(pd.read_parquet(out / "results.parquet"), runs, out)
    runs["seed"] = _exact_seeds(runs["seed"], str(out / "runs.parquet"))
    from .outputs import record_sweep

    record_sweep(name, spec)
    return results, runs, spec


def _committed_seeds(results: pd.DataFrame, runs: pd.DataFrame, out: Path) -> pd.DataFrame:
    """``results`` with each row's seed taken, by run id, from ``runs`` (exact) as
    :data:`SEED_DTYPE`. Tables written before seeds were stored as one dtype hold float64 seeds
    in results.parquet when a sweep mixed seeds below and above 2⁶³ (a float cannot hold them:
    they are rounded to 53 bits), while runs.parquet kept the integers; the rounded value is
    checked against the integer it stands for, so a table from another sweep is refused."""
    exact = _exact_seeds(runs.set_index("run")["seed"], f"{out}/runs.parquet")
    if not results["run"].isin(exact.index).all():
        raise ValueError(f"{out}/results.parquet holds runs that runs.parquet does not")
    seeds = exact.loc[results["run"]].to_numpy()
    stored = results["seed"].to_numpy()
    if stored.dtype.kind == "f":
        agree = seeds.astype(np.float64) == stored
    else:
        agree = seeds == _exact_seeds(results["seed"], f"{out}/results.parquet").to_numpy()
    if not agree.all():
        raise ValueError(f"{out}/results.parquet and runs.parquet disagree on the seeds of some runs")
    return results.assign(seed=seeds)


def _fast_spec(spec: dict, fast_seeds: int, fast_problem: dict | None, fast_solver: dict) -> dict:
    return {**spec, "seeds": min(spec["seeds"], fast_seeds), "problem": {**spec["problem"], **(fast_problem or {})},
            "solver": {**spec["solver"], **fast_solver}}
