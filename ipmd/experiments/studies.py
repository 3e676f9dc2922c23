"""The notebooks' sweeps: :func:`notebook_sweep` runs a spec of ``notebooks/sweeps`` into the
figures' cache, emptied when the code that computes the runs changed; :func:`committed_sweep`
reads the tables committed beside a spec, refusing tables made by another spec."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._core.io import atomic_write_text
from .._core.types import PathLike
from .runner import sweep
from .spec import load_spec, n_settings
from .store import TEMPORARY, exact_seeds

__all__ = ["notebook_sweep", "committed_sweep"]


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
            if TEMPORARY.fullmatch(path.name) and path.name.startswith(f".{stamp.name}.") and path.is_file():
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
    if (runs.status != "ok").any() or len(runs) != n_settings(spec) * spec["seeds"]:
        raise ValueError(f"{out} is incomplete or has failed runs; finish it with: {command}")
    results = _committed_seeds(pd.read_parquet(out / "results.parquet"), runs, out)
    runs["seed"] = exact_seeds(runs["seed"], str(out / "runs.parquet"))
    from .outputs import record_sweep

    record_sweep(name, spec)
    return results, runs, spec


def _committed_seeds(results: pd.DataFrame, runs: pd.DataFrame, out: Path) -> pd.DataFrame:
    """``results`` with each row's seed taken, by run id, from ``runs`` (exact) as
    :data:`SEED_DTYPE`. Tables written before seeds were stored as one dtype hold float64 seeds
    in results.parquet when a sweep mixed seeds below and above 2⁶³ (a float cannot hold them:
    they are rounded to 53 bits), while runs.parquet kept the integers; the rounded value is
    checked against the integer it stands for, so a table from another sweep is refused."""
    exact = exact_seeds(runs.set_index("run")["seed"], f"{out}/runs.parquet")
    if not results["run"].isin(exact.index).all():
        raise ValueError(f"{out}/results.parquet holds runs that runs.parquet does not")
    seeds = exact.loc[results["run"]].to_numpy()
    stored = results["seed"].to_numpy()
    if stored.dtype.kind == "f":
        agree = seeds.astype(np.float64) == stored
    else:
        agree = seeds == exact_seeds(results["seed"], f"{out}/results.parquet").to_numpy()
    if not agree.all():
        raise ValueError(f"{out}/results.parquet and runs.parquet disagree on the seeds of some runs")
    return results.assign(seed=seeds)


def _fast_spec(spec: dict, fast_seeds: int, fast_problem: dict | None, fast_solver: dict) -> dict:
    return {**spec, "seeds": min(spec["seeds"], fast_seeds), "problem": {**spec["problem"], **(fast_problem or {})},
            "solver": {**spec["solver"], **fast_solver}}
