"""Deterministic figure and table output for the notebooks.

Figures go to the directory named by the environment variable ``IPMD_FIGURES_DIR`` (``ipmd
figures`` sets it), as PDF and PNG without timestamps or version strings, so the same numbers give
the same bytes. The numbers behind each figure go next to it as CSV, and beside every CSV
``<name>.settings.json`` records what produced it: the notebook's setting (fast or full), the
settings it registered with :func:`record_settings` and the sweep specs it ran or read (which
:func:`ipmd.experiments.notebook_sweep` and ``committed_sweep`` register). A notebook run by hand
(JupyterLab, ``jupytext --execute``) writes into ``build/figures/`` of the repository, never into
the committed ``paper_figures/`` unless ``IPMD_FIGURES_DIR`` says so.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import matplotlib
import pandas as pd

from .._core.io import atomic_path, atomic_write_text, json_plain
from .._core.paths import repository_root, scratch

__all__ = ["figures_dir", "fast", "save_figure", "save_table", "record_settings", "record_sweep"]


def figures_dir() -> Path:
    """Where figures are written: ``$IPMD_FIGURES_DIR`` (a relative path is taken from the
    repository root, not from the working directory), else ``<root>/build/figures`` (or
    ``build/figures-fast`` with ``IPMD_FAST``), else, outside a clone, ``./ipmd-figures``."""
    root = repository_root()
    configured = os.environ.get("IPMD_FIGURES_DIR")
    if configured:
        path = Path(configured)
        if not path.is_absolute() and root is not None:
            path = root / path
    elif root is not None:
        path = scratch("figures-fast" if fast() else "figures")
    else:
        path = Path.cwd() / "ipmd-figures"
    path.mkdir(parents=True, exist_ok=True)
    return path


def fast() -> bool:
    """True when ``IPMD_FAST`` is set: notebooks then run a small setting (for ``make test``)."""
    return os.environ.get("IPMD_FAST", "") not in ("", "0")


def _record(path: Path) -> None:
    """Note an output in ``$IPMD_OUTPUT_MANIFEST`` (set by ``ipmd figures``), whose stamp then
    vouches for the file's hash."""
    manifest = os.environ.get("IPMD_OUTPUT_MANIFEST")
    if manifest:
        with open(manifest, "a") as stream:
            stream.write(f"{path.name}\n")


def save_figure(fig, name: str) -> list[Path]:
    """Write ``name.pdf`` and ``name.png``, byte-for-byte reproducible, each atomically."""
    matplotlib.rcParams["svg.hashsalt"] = "ipmd"
    out = figures_dir()
    paths = [out / f"{name}.pdf", out / f"{name}.png"]
    with atomic_path(paths[0]) as temporary:
        fig.savefig(temporary, bbox_inches="tight",
                    metadata={"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None})
    with atomic_path(paths[1]) as temporary:
        fig.savefig(temporary, bbox_inches="tight", dpi=150, metadata={"Software": None})
    for path in paths:
        _record(path)
    return paths


#: What this process' notebook registered so far (:func:`record_settings`).
_SETTINGS: dict = {}


def record_settings(**settings) -> None:
    """Register settings behind the tables this notebook writes next (iterations, γ, step, …):
    :func:`save_table` writes them beside each CSV. Values must be JSON-serialisable (numpy
    scalars are converted); a key registered again is replaced. ``sweeps`` is reserved for the
    sweep specs, which the sweep helpers register by name."""
    if "sweeps" in settings:
        raise ValueError("record_settings: 'sweeps' is reserved for the sweep specs the notebook runs")
    try:
        _SETTINGS.update(json.loads(json.dumps(settings, default=json_plain)))
    except TypeError as error:
        raise TypeError(f"record_settings: {error}") from None


def record_sweep(name: str, spec: dict) -> None:
    """Register the spec of sweep ``name`` that the notebook ran or read (beside its tables)."""
    _SETTINGS.setdefault("sweeps", {})[name] = json.loads(json.dumps(spec, default=json_plain))


def save_table(frame: pd.DataFrame, name: str) -> Path:
    """Write ``name.csv`` with 12 significant digits and ``name.settings.json`` beside it (the
    settings registered so far, see :func:`record_settings`), each atomically."""
    out = figures_dir()
    path = out / f"{name}.csv"
    with atomic_path(path) as temporary:
        frame.to_csv(temporary, index=False, float_format="%.12g")
    _record(path)
    sidecar = out / f"{name}.settings.json"
    record = {"table": path.name, "setting": "fast" if fast() else "full", **_SETTINGS}
    atomic_write_text(sidecar, json.dumps(record, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
    _record(sidecar)
    return path
