"""Deterministic figure and table output for the notebooks.

Figures go to the directory named by the environment variable ``IPMD_FIGURES_DIR`` (default
``paper_figures/`` beside ``notebooks/``), as PDF and PNG without timestamps or version strings,
so the same numbers give the same bytes. The numbers behind each figure go next to it as CSV.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import pandas as pd

__all__ = ["figures_dir", "fast", "save_figure", "save_table", "THESIS_COLORS"]

#: Appendix A, maze_env.py.
THESIS_COLORS = {
    "goal": "#D8B25C",
    "agent": "#A5AB81",
    "wall": "#F24F5C",
    "grid": "#595959",
    "path": "#90EE90",  # the thesis' figures draw paths light green (maze_env.py: "#4169E1")
    "line": "#94B6D2",  # IPMD.py's line_color
}


def figures_dir() -> Path:
    """Where figures are written: ``$IPMD_FIGURES_DIR`` or ``./paper_figures``."""
    path = Path(os.environ.get("IPMD_FIGURES_DIR", Path.cwd().parent / "paper_figures"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def fast() -> bool:
    """True when ``IPMD_FAST`` is set: notebooks then run a small setting (for ``make test``)."""
    return os.environ.get("IPMD_FAST", "") not in ("", "0")


def save_figure(fig, name: str) -> list[Path]:
    """Write ``name.pdf`` and ``name.png``, byte-for-byte reproducible."""
    matplotlib.rcParams["svg.hashsalt"] = "ipmd"
    out = figures_dir()
    paths = [out / f"{name}.pdf", out / f"{name}.png"]
    fig.savefig(paths[0], bbox_inches="tight", metadata={"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None})
    fig.savefig(paths[1], bbox_inches="tight", dpi=150, metadata={"Software": None})
    return paths


def save_table(frame: pd.DataFrame, name: str) -> Path:
    """Write ``name.csv`` with 12 significant digits."""
    path = figures_dir() / f"{name}.csv"
    frame.to_csv(path, index=False, float_format="%.12g")
    return path
