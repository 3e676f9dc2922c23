"""Compare a figures build with the committed one, within stated tolerances (``make check-figures``).

``make figures`` gives the committed bytes only where the kernels are the same: the pinned ones
(:data:`ipmd.experiments.notebooks.PINNED_KERNELS`) on x86-64 with AVX2. Elsewhere (another
architecture, another BLAS, or a kernel forced on purpose with ``OPENBLAS_CORETYPE``) the last
bits move, and :func:`compare_figures` says by how much: every CSV cell of the build against the
committed one: real numbers within ``|built − committed| ≤ atol + rtol·|committed|``, text, truth
values and integer columns (seeds, counts) exactly.
The tolerances live in ``notebooks/tolerances.toml``, each with the difference measured when it
was set; the figures (PNG, PDF) are redrawn from the tables and reported, not judged.
"""

from __future__ import annotations

import fnmatch
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["Tolerance", "load_tolerances", "compare_figures", "summarise"]


@dataclass(frozen=True)
class Tolerance:
    """How far a numeric cell may move: ``|built − committed| ≤ atol + rtol·|committed|``.

    ``file`` and ``column`` are glob patterns (``*`` matches every table or column); ``where``
    restricts the rule to the rows whose columns equal the given text (e.g. one line of
    Figure 4.2). Of the rules that match a cell, the last one in the file applies. ``skip``
    leaves the cells it matches unjudged, numbers and text alike (a column that names where a
    near-tie was won, which another kernel may win elsewhere); they are reported as moved.
    ``reason`` says why the tolerance is what it is, with the difference measured."""

    file: str = "*"
    column: str = "*"
    where: dict[str, str] = field(default_factory=dict)
    rtol: float = 0.0
    atol: float = 0.0
    skip: bool = False
    reason: str = ""

    def __post_init__(self) -> None:
        for name in ("file", "column", "reason"):
            value = getattr(self, name)
            if not isinstance(value, str):
                what = "text" if name == "reason" else "a glob pattern (text)"
                raise TypeError(f"tolerance {name} must be {what}, got {value!r}")
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value) or value < 0:
                shown = repr(value)
                shown = shown if len(shown) <= 40 else f"{shown[:20]}… ({len(shown)} characters)"
                raise ValueError(f"tolerance {name} must be a finite number ≥ 0, got {shown}")
        if not isinstance(self.skip, bool):
            raise TypeError(f"tolerance skip must be true or false, got {self.skip!r}")
        if not isinstance(self.where, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                                       for k, v in self.where.items()):
            raise TypeError(f"tolerance where must map column names to text, got {self.where!r}")


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond float's range
        return False


def load_tolerances(path: str | Path) -> list[Tolerance]:
    """The rules of a tolerances file: a TOML list ``[[tolerance]]`` of :class:`Tolerance` fields.

    Raises
    ------
    ValueError
        Naming the file (and the rule and field where there is one): a missing or unreadable
        file, one that is not UTF-8 (as TOML must be), bad TOML, ``tolerance`` that is not a list
        of tables, an unknown field, or a field of the wrong type or range.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        document = tomllib.loads(text)
    except OSError as error:
        raise ValueError(f"tolerances file {str(path)!r}: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise ValueError(f"tolerances file {str(path)!r} is not UTF-8 text (TOML must be): byte "
                         f"{error.object[error.start:error.start + 1]!r} at offset {error.start}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"tolerances file {str(path)!r}: {error}") from None
    unknown = set(document) - {"tolerance"}
    if unknown:
        raise ValueError(f"tolerances file {str(path)!r}: unknown table(s) {sorted(unknown)}, expected [[tolerance]]")
    entries = document.get("tolerance", [])
    if not isinstance(entries, list):
        raise ValueError(f"tolerances file {str(path)!r}: field 'tolerance' must be a list of tables, each "
                         f"written [[tolerance]], got {entries!r}")
    rules = []
    for index, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ValueError(f"tolerances file {str(path)!r}, rule {index + 1}: field 'tolerance' must hold tables "
                             f"of fields ([[tolerance]]), got {entry!r}")
        try:
            rules.append(Tolerance(**entry))
        except (TypeError, ValueError) as error:
            raise ValueError(f"tolerances file {str(path)!r}, rule {index + 1}: {error}") from None
    return rules


def _row(file: str, column: str, status: str, cells: int = 0, exceeding: int = 0, max_abs: float = 0.0,
         max_rel: float = 0.0, detail: str = "") -> dict:
    return {"file": file, "column": column, "status": status, "cells": cells, "exceeding": exceeding,
            "max_abs": max_abs, "max_rel": max_rel, "detail": detail}


def _allowed(rules: list[Tolerance], file: str, column: str,
             frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (rtol, atol, skip) of every row of ``column`` of ``file``: the last matching rule wins."""
    rtol = np.zeros(len(frame))
    atol = np.zeros(len(frame))
    skip = np.zeros(len(frame), dtype=bool)
    for rule in rules:
        if not (fnmatch.fnmatchcase(file, rule.file) and fnmatch.fnmatchcase(column, rule.column)):
            continue
        rows = np.ones(len(frame), dtype=bool)
        for name, value in rule.where.items():
            rows &= (frame[name].astype(str) == value).to_numpy() if name in frame else False
        rtol[rows] = rule.rtol
        atol[rows] = rule.atol
        skip[rows] = rule.skip
    return rtol, atol, skip


def _exactly(file: str, column: str, new: pd.Series, old: pd.Series, kind: str, skip: np.ndarray) -> dict:
    """Text, truth values and integers: equal, or the first cell that differs (outside ``skip``)."""
    if kind == "integers":
        differ = new.to_numpy() != old.to_numpy()
    else:
        differ = (new.astype(str) != old.astype(str)).to_numpy()
    if not differ.any():
        return _row(file, column, "identical", len(new))
    if not (differ & ~skip).any():
        return _row(file, column, "within", len(new), detail=f"{int(differ.sum())} cells moved, not judged")
    differ = differ & ~skip
    first = int(np.flatnonzero(differ)[0])
    return _row(file, column, "exceeds", len(new), int(differ.sum()),
                detail=f"{kind}: differs first at row {first + 1}: {new.iloc[first]!r} against {old.iloc[first]!r}")


def _read_table(path: Path) -> pd.DataFrame:
    """A CSV table, or a ValueError naming the file (empty, not UTF-8, not CSV)."""
    try:
        return pd.read_csv(path, keep_default_na=False, na_values=[""])
    except pd.errors.EmptyDataError:
        raise ValueError(f"table {str(path)!r} is empty: no header row") from None
    except UnicodeDecodeError as error:
        raise ValueError(f"table {str(path)!r} is not UTF-8 text: byte {error.object[error.start:error.start + 1]!r}"
                         ) from None
    except (pd.errors.ParserError, ValueError) as error:
        raise ValueError(f"table {str(path)!r} cannot be read as CSV: {_one_line(error)}") from None


def _read_settings(path: Path) -> object:
    """A settings JSON file, or a ValueError naming the file."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as error:
        raise ValueError(f"settings file {str(path)!r} is not UTF-8 text: byte "
                         f"{error.object[error.start:error.start + 1]!r} at offset {error.start}") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"settings file {str(path)!r} is not valid JSON: {error}") from None
    except RecursionError:
        raise ValueError(f"settings file {str(path)!r} nests too deeply to be read") from None


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def _compare_table(file: str, built: Path, committed: Path, rules: list[Tolerance]) -> list[dict]:
    new = _read_table(built)
    old = _read_table(committed)
    if list(new.columns) != list(old.columns) or len(new) != len(old):
        return [_row(file, "*", "exceeds", detail=f"shape {len(new)}×{list(new.columns)} against the committed "
                                                  f"{len(old)}×{list(old.columns)}")]
    rows = []
    for column in old.columns:
        a, b = new[column], old[column]
        numeric = all(pd.api.types.is_numeric_dtype(c) and not pd.api.types.is_bool_dtype(c) for c in (a, b))
        integers = all(pd.api.types.is_integer_dtype(c) for c in (a, b))  # seeds, counts: beyond float64's 2⁵³
        if integers or not numeric:
            rows.append(_exactly(file, column, a, b, "integers" if integers else "text",
                                 _allowed(rules, file, column, old)[2]))
            continue
        x, y = a.to_numpy(dtype=float), b.to_numpy(dtype=float)
        same = (x == y) | (np.isnan(x) & np.isnan(y))  # an infinity or a NaN only equals itself
        finite = np.isfinite(x) & np.isfinite(y)
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = np.where(finite & ~same, np.abs(x - y), 0.0)
            relative = np.where((delta > 0) & (y != 0), delta / np.abs(y), 0.0)  # of a committed 0: none
        rtol, atol, skip = _allowed(rules, file, column, old)
        exceeding = ~same & ~skip & (~finite | (delta > atol + rtol * np.abs(np.where(finite, y, 0.0))))
        status = "exceeds" if exceeding.any() else ("identical" if not delta.any() else "within")
        detail = ""
        if exceeding.any():
            first = int(np.flatnonzero(exceeding)[0])
            detail = (f"first at row {first + 1}: {x[first]!r} against {y[first]!r} "
                      f"(allowed {atol[first] + rtol[first] * abs(y[first]):.3g})")
        rows.append(_row(file, column, status, len(x), int(exceeding.sum()), float(delta.max(initial=0.0)),
                         float(relative.max(initial=0.0)), detail))
    return rows


def compare_figures(built: str | Path, committed: str | Path,
                    tolerances: list[Tolerance] | None = None) -> pd.DataFrame:
    """Compare the build in ``built`` with the committed figures in ``committed``.

    Returns one row per CSV column (``status``: identical, within, exceeds), per settings file
    and per figure (identical, or redrawn: judged through its tables), with the number of cells,
    those exceeding their tolerance, the largest absolute and relative difference and a detail
    naming the first offending cell. A file the committed directory has and the build lacks, or
    the reverse, exceeds. ``provenance.json`` is not compared: it records the machine."""
    built, committed = Path(built), Path(committed)
    for name, directory in (("built", built), ("committed", committed)):
        if not directory.is_dir():
            raise ValueError(f"{name} directory {str(directory)!r} does not exist")
    rules = list(tolerances or [])
    for index, rule in enumerate(rules):
        if not isinstance(rule, Tolerance):
            raise TypeError(f"tolerances must be Tolerance rules, got {type(rule).__name__} at index {index}")
    patterns = ("*.csv", "*.json", "*.png", "*.pdf")
    names = {p.name for pattern in patterns for directory in (built, committed) for p in directory.glob(pattern)}
    names.discard("provenance.json")
    rows: list[dict] = []
    for name in sorted(names):
        new, old = built / name, committed / name
        if not new.is_file() or not old.is_file():
            rows.append(_row(name, "", "exceeds", detail="missing from the build" if old.is_file()
                             else "not in the committed figures"))
        elif name.endswith(".csv"):
            rows += _compare_table(name, new, old, rules)
        elif new.read_bytes() == old.read_bytes():
            rows.append(_row(name, "", "identical"))
        elif name.endswith(".json"):
            same = _read_settings(new) == _read_settings(old)
            rows.append(_row(name, "", "identical" if same else "exceeds",
                             detail="" if same else "the recorded settings differ"))
        else:
            rows.append(_row(name, "", "redrawn", detail="drawn from the tables above"))
    return pd.DataFrame(rows, columns=list(_row("", "", "")))


def summarise(report: pd.DataFrame) -> list[str]:
    """One line per file of a :func:`compare_figures` report: identical, within tolerance (with the
    largest difference), redrawn, or what exceeds its tolerance and by how much."""
    lines = []
    for file, rows in report.groupby("file", sort=True):
        bad = rows[rows.status == "exceeds"]
        if len(bad):
            for _, row in bad.iterrows():
                where = f" column {row.column!r}" if row.column not in ("", "*") else ""
                count = f" {row.exceeding} of {row.cells} cells," if row.cells else ""
                lines.append(f"EXCEEDS {file}{where}:{count} max |Δ| {row.max_abs:.3g}, "
                             f"max relative {row.max_rel:.3g}; {row.detail}".rstrip("; "))
        elif (rows.status == "within").any():
            within = rows[rows.status == "within"]
            worst = within.loc[within.max_rel.idxmax()]
            lines.append(f"within  {file}: {len(within)} column(s) moved, at most {worst.max_rel:.3g} relative "
                         f"(column {worst.column!r}, max |Δ| {within.max_abs.max():.3g})")
        elif (rows.status == "redrawn").any():
            lines.append(f"redrawn {file}")
        else:
            lines.append(f"same    {file}")
    return lines
