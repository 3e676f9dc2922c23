"""Small analyses over runs, returning tidy pandas DataFrames (used by the notebooks)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..solvers.run import Run

__all__ = ["iterations_to_error", "spread", "run_errors", "log_spaced", "thin", "linear_rate",
           "REQUIRED_SPREAD_COLUMNS"]


def log_spaced(n: int, points: int = 200) -> np.ndarray:
    """About ``points`` indices into a length-``n`` record, spaced evenly in log(k), always
    including the first and the last: for thinning long runs before they are written."""
    if n < 1 or points < 2:
        raise ValueError(f"need n >= 1 and points >= 2, got n={n}, points={points}")
    if n <= points:
        return np.arange(n)
    return np.unique(np.concatenate(([0], np.geomspace(1, n, points).astype(int) - 1, [n - 1])))


def iterations_to_error(errors, target: float) -> int | None:
    """The first k (1-based) from which ``errors[k-1:]`` all stay ≤ ``target``; None if the
    last error is above it. ``errors[k-1]`` is the error after update k (``Run.objective``)."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim != 1 or errors.size == 0:
        raise ValueError(f"errors must be a non-empty 1-D array, got shape {errors.shape}")
    if not target > 0:
        raise ValueError(f"target must be > 0, got {target}")
    above = np.flatnonzero(errors > target)
    if above.size == 0:
        return 1
    if above[-1] == errors.size - 1:
        return None
    return int(above[-1]) + 2


REQUIRED_SPREAD_COLUMNS = ("group", "seed", "x", "error")


def spread(frame: pd.DataFrame, low: float = 0.1, high: float = 0.9) -> pd.DataFrame:
    """Median and the [low, high] quantile band of ``error`` over seeds, per ``group`` and ``x``.

    ``frame`` is tidy, one row per (group, seed, x). Returns columns group, x, median, low, high,
    seeds.
    """
    missing = set(REQUIRED_SPREAD_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"frame is missing the columns {sorted(missing)}")
    grouped = frame.groupby(["group", "x"])["error"]
    out = pd.DataFrame({
        "median": grouped.median(),
        "low": grouped.quantile(low),
        "high": grouped.quantile(high),
        "seeds": grouped.size(),
    }).reset_index()
    return out


def run_errors(run: Run, optimum: float, group: str, seed) -> pd.DataFrame:
    """A run's errors as tidy rows for :func:`spread` (x = iteration k, 1-based, of each
    recorded update)."""
    return pd.DataFrame({"group": group, "seed": seed, "x": run.updates, "error": optimum - run.objective})


def thin(frame: pd.DataFrame, by, points: int = 200) -> pd.DataFrame:
    """Keep about ``points`` log-spaced rows of each group of ``frame`` (grouped by ``by``, in
    their order of appearance), with every column."""
    parts = [group.iloc[log_spaced(len(group), points)] for _, group in frame.groupby(by, sort=False)]
    return pd.concat(parts, ignore_index=True)


def linear_rate(x, error, low: float, high: float) -> float:
    """The linear rate r of ``error ≈ C·exp(−r·x)``: minus the least-squares slope of log(error)
    against x over the points with ``low ≤ error ≤ high`` (the window where a geometric decay
    is measured, above the floor of rounding and below the transient). NaN if fewer than three
    points fall in the window. For a sublinear method the number describes the window only."""
    x = np.asarray(x, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    if x.shape != error.shape or x.ndim != 1:
        raise ValueError(f"x and error must be 1-D arrays of one shape, got {x.shape} and {error.shape}")
    if not 0 < low < high:
        raise ValueError(f"need 0 < low < high, got low={low}, high={high}")
    keep = (error >= low) & (error <= high)
    if keep.sum() < 3:
        return float("nan")
    slope, _ = np.polyfit(x[keep], np.log(error[keep]), 1)
    return float(-slope)
