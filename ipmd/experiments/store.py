"""What a sweep keeps in its directory and checks before it reuses it: each finished run's table
and record with their digest (:func:`store_run`, :func:`kept_run`), the manifest, the
directory's contents (:func:`existing_spec`), and the tables ``results.parquet`` and
``runs.parquet`` assembled from the runs (:func:`assemble`). Only the sweep's process writes, and
atomically."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._core.io import atomic_path, atomic_write_text
from .jobs import (
    NO_DIGEST,
    below_objective,
    entry_digest,
    implausible,
    is_finite_number,
    optimum_entry,
    problem_key,
    problem_of,
)
from .spec import applies, as_list, load_spec

__all__: list[str] = []

#: The dtype of ``seed`` in every table: replicate seeds are drawn from [0, 2⁶⁴).
SEED_DTYPE = "uint64"


#: The columns of runs.parquet that say how a run went, not what it was: left out of results.parquet.
_OUTCOMES = ("run", "status", "objective0", "objective", "optimum", "error", "wall_time", "worker", "versions",
             "blas_threads", "solver_time", "solver_used", "sha256")  # sha256: the record's digest (store_run)


def _run_digest(record: dict, table_sha256: str) -> str:
    """The digest of a finished run: its record (the key, setting and seed, and its outcomes)
    and the SHA-256 of its table's bytes."""
    return entry_digest({"record": record, "table": table_sha256})


@dataclass(frozen=True)
class _Kept:
    """What ``runs/`` holds of one run: whether it is ``usable`` as finished; if not, the
    ``reason`` why the record there is not used (None: no record, or a failed run to retry);
    and the largest objective the run recorded (``best``), a lower bound on its problem's f*."""

    usable: bool
    reason: str | None = None
    best: float = -np.inf


def kept_run(runs: Path, run: str, setting: dict) -> _Kept:
    """Whether ``runs`` holds a finished, usable result of ``run``: its record says ok, its
    outcomes are finite, its digest (:func:`_run_digest`) matches the record and the table, the
    table has the columns of this release (sample-based IPMD runs carry ``q_error``; a setting with
    ``certify = true`` carries ``certificate``, finite and ≥ 0) and it is
    plausible: every objective at most the run's f* (:data:`OPTIMUM_TOLERANCE`), every error f*
    minus the objective, as :func:`execute` computes them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    certified = bool(setting.get("certify")) and applies("certify", setting)
    certificate = ("certificate",) if certified else ()  # read only for certified runs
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
        if not is_finite_number(row.get(key)):
            return _Kept(False, f"holds {key} = {row.get(key)!r}, not a finite number")
    try:
        data = (runs / f"{run}.parquet").read_bytes()
        with pq.ParquetFile(pa.BufferReader(data)) as file:  # a quarter of read_table's CPU
            names = set(file.schema_arrow.names)
            table = file.read(columns=[name for name in ("objective", "error", *certificate) if name in names],
                              use_threads=False)
    except FileNotFoundError:
        return _Kept(False, f"has no table {run}.parquet")
    except (OSError, ValueError):  # pyarrow's ArrowInvalid is a ValueError
        return _Kept(False, f"has a table {run}.parquet that cannot be read")
    digest = row.pop("sha256", None)
    if digest is None:
        return _Kept(False, NO_DIGEST)
    if digest != _run_digest(row, hashlib.sha256(data).hexdigest()):
        return _Kept(False, "does not match its digest (the record or its table changed after they were written)")
    if not {"run", "k", "objective", "error"} <= names:
        return _Kept(False, "has a table without the columns k, objective and error")
    if setting.get("q_estimator") and setting.get("method", "ipmd") in ("ipmd", "aggregated_ipmd") \
            and "q_error" not in names:
        return _Kept(False, "has a table without q_error (written by an older ipmd)")
    if certified:
        if "certificate" not in names:
            return _Kept(False, "has a table without certificate, which its setting (certify = true) records")
        certificates = table.column("certificate").to_numpy(zero_copy_only=False)
        if not (np.isfinite(certificates).all() and (certificates >= 0).all()):
            return _Kept(False, "holds a certificate that is not a finite number >= 0")
    optimum = row["optimum"]
    objective = table.column("objective").to_numpy(zero_copy_only=False)
    errors = table.column("error").to_numpy(zero_copy_only=False)
    best = max(float(np.max(objective, initial=-np.inf)), row["objective0"], row["objective"])
    if not np.isfinite(objective).all() or implausible(optimum, best) or row["error"] != optimum - row["objective"] \
            or not np.array_equal(errors, optimum - objective):
        return _Kept(False, f"is not plausible: an objective lies above its f* = {optimum!r}, or an error is not f* "
                            f"minus the objective")
    return _Kept(True, best=best)


def store_run(out: Path, result: dict) -> dict:
    """Write one run's files atomically, in the sweep's process: the f* cache, the run's table,
    then its record with the digest of both (last: the run is finished). Returns the record."""
    from .._core.io import sha256

    row = result["row"]
    if result["optimum"] is not None:
        problem = result["optimum"]["problem"]
        atomic_write_text(out / "problems" / f"{problem_key(problem)}.json", json.dumps(result["optimum"], indent=1))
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


def manifest_record(spec: dict, engine: str) -> dict:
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


def check_compatible(old: dict, new: dict, path: str = "") -> None:
    """Refuse a changed spec, unless only seeds or swept lists grew."""
    for key in sorted(set(old) | set(new)):
        name = f"{path}{key}"
        if key not in old or key not in new:
            change = "added" if key in new else "removed"
            raise ValueError(f"the spec of this sweep changed: key {name!r} was {change}; use a new --out directory")
        a, b = old[key], new[key]
        if isinstance(a, dict) and isinstance(b, dict):
            check_compatible(a, b, f"{name}.")
        elif key == "seeds" and path == "":
            if b < a:
                raise ValueError(f"the spec of this sweep changed: seeds went from {a} to {b}; "
                                 f"use a new --out directory")
        elif a != b and not (isinstance(b, list) and all(item in b for item in as_list(a))):
            raise ValueError(f"the spec of this sweep changed: {name} was {a!r}, now {b!r} (only seeds and swept lists "
                             f"may grow); use a new --out directory")


def unusable_optima(out: Path, jobs_to_run: list[dict], best: dict[str, tuple[float, str]]) -> list[str]:
    """Remove from ``out/problems`` each f* entry that the runs to do would read but may not use
    (:func:`optimum_entry`, or below the largest objective ``best`` of its problem's finished
    runs: :func:`implausible`), so that their workers recompute it; returns a line for each."""
    notes, seen = [], set()
    for job in jobs_to_run:
        problem = problem_of(job["setting"], job["seed"])
        key = problem_key(problem)
        if key in seen:
            continue
        seen.add(key)
        path = out / "problems" / f"{key}.json"
        value, reason = optimum_entry(path, problem)
        if value is not None and key in best and implausible(value, best[key][0]):
            reason = below_objective(value, best[key][0], f"its finished run {best[key][1]}")
        if reason is not None:
            notes.append(f"{path} {reason}; f* is recomputed")
            path.unlink(missing_ok=True)
    return notes


_SWEEP_FILES = {"manifest.json": False, "results.parquet": False, "runs.parquet": False, "runs": True,
                "problems": True}  # name → is a directory
_RUN_FILE = re.compile(r"[0-9a-f]{16}\.(json|parquet)")
_PROBLEM_FILE = re.compile(r"[0-9a-f]{16}\.json")
TEMPORARY = re.compile(r"\..+\.[0-9a-f]+\.tmp.*")  # what ipmd._core.io.atomic_path writes first


def existing_spec(out: Path) -> dict | None:
    """The spec of the sweep in ``out`` (None if ``out`` is missing or empty), after checking
    that ``out`` holds only what a sweep writes: its manifest, tables, ``runs/`` and
    ``problems/`` (and a killed writer's temporary files). Anything else is refused by name."""
    if not out.is_dir():
        return None
    manifest = out / "manifest.json"
    for entry in sorted(out.iterdir()):
        name = entry.name
        if TEMPORARY.fullmatch(name):
            continue
        if name not in _SWEEP_FILES or entry.is_dir() != _SWEEP_FILES[name]:
            raise ValueError(f"out {str(out)!r} holds {name!r}, which a sweep does not write; use a new or empty "
                             f"directory")
        if name in ("runs", "problems"):
            pattern = _RUN_FILE if name == "runs" else _PROBLEM_FILE
            for inner in sorted(entry.iterdir()):
                if not (TEMPORARY.fullmatch(inner.name) or (pattern.fullmatch(inner.name) and inner.is_file())):
                    raise ValueError(f"out {str(out)!r} holds {name}/{inner.name}, which a sweep does not write; use a "
                                     f"new or empty directory")
    if not manifest.exists():
        made = [entry for entry in sorted(out.iterdir()) if not TEMPORARY.fullmatch(entry.name)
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


def check_run_files(out: Path, runs: set[str]) -> None:
    """Refuse a run file in ``out/runs`` that is no run of this spec (copied from another sweep)."""
    for path in sorted((out / "runs").glob("*")):
        if _RUN_FILE.fullmatch(path.name) and path.name.split(".")[0] not in runs:
            raise ValueError(f"out {str(out)!r} holds runs/{path.name}, which is no run of this spec; use a new "
                             f"--out directory")


def remove_temporaries(out: Path) -> None:
    """Remove what a writer killed part way left (only this sweep's process writes here)."""
    for folder in (out, out / "runs", out / "problems"):
        for path in folder.iterdir():
            if TEMPORARY.fullmatch(path.name) and path.is_file():
                path.unlink(missing_ok=True)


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
    row.pop("sha256", None)  # the record's digest (store_run) is not part of the tables
    return row


def assemble(out: Path, all_runs: list[str], name: str) -> pd.DataFrame:
    rows = [row for row in (_read_record(out / "runs" / f"{run}.json") for run in all_runs) if row is not None]
    runs = pd.DataFrame(rows)
    if len(runs):
        runs["seed"] = exact_seeds(runs["seed"], "runs.parquet")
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


def exact_seeds(seeds: pd.Series, where: str) -> pd.Series:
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
        settings["seed"] = exact_seeds(settings["seed"], "results.parquet")  # int64 and uint64 would make float64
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
