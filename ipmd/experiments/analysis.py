"""Small analyses over runs, returning tidy pandas DataFrames (used by the notebooks).

Results across seeds are reported as interval estimates (Agarwal et al., *Deep Reinforcement
Learning at the Edge of the Statistical Precipice*, NeurIPS 2021): a point estimate, by default
the interquartile mean (:func:`iqm`), with a 95% stratified percentile-bootstrap confidence
interval (:func:`interval_estimate`, :func:`interval_bands`). The estimators are those of the
authors' ``rliable`` library, written here on ``scipy.stats.bootstrap`` because ``rliable`` does
not fit the lock: it needs ``arch < 8`` (with statsmodels), seaborn and absl-py, and it draws its
resample indices from NumPy's global random state, so a seed cannot be passed to it as a
``numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import numpy.typing as npt
import pandas as pd
import scipy.stats

from ..solvers.run import Run

__all__ = ["iterations_to_error", "spread", "run_errors", "log_spaced", "thin", "linear_rate",
           "REQUIRED_SPREAD_COLUMNS", "iqm", "IntervalEstimate", "interval_estimate", "interval_bands",
           "STATISTICS", "BOOTSTRAP_REPS"]

BOOTSTRAP_REPS = 2_000
"""Bootstrap resamples per interval unless told otherwise (``rliable`` uses 50,000; at 2,000 the
Monte Carlo error of a 95% percentile end is about a tenth of the interval's width or less)."""


def log_spaced(n: int, points: int = 200) -> np.ndarray:
    """About ``points`` indices into a length-``n`` record, spaced evenly in log(k), always
    including the first and the last: for thinning long runs before they are written."""
    if n < 1 or points < 2:
        raise ValueError(f"need n >= 1 and points >= 2, got n={n}, points={points}")
    if n <= points:
        return np.arange(n)
    return np.unique(np.concatenate(([0], np.geomspace(1, n, points).astype(int) - 1, [n - 1])))


def iterations_to_error(errors: npt.ArrayLike, target: float) -> int | None:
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


def iqm(values: npt.ArrayLike, *, axis: int | None = None) -> float | np.ndarray:
    """The interquartile mean: the mean of the middle 50% of ``values``.

    IQM(x) = (1 / (n − 2⌊n/4⌋)) Σ_{i = ⌊n/4⌋+1}^{n − ⌊n/4⌋} x₍ᵢ₎, with x₍₁₎ ≤ … ≤ x₍ₙ₎ the sorted
    values: ``scipy.stats.trim_mean(values, 0.25, axis)``, the definition of ``rliable``'s
    ``aggregate_iqm`` (which trims over all runs and tasks at once: ``axis=None`` here). It is
    robust to outlying seeds, like the median, and uses half the sample rather than one or two
    order statistics, so it varies less between repetitions of an experiment.

    Parameters
    ----------
    values : array_like of real numbers, non-empty, no NaN
    axis : int or None
        The axis to reduce (None: all values at once, as ``rliable``).

    Returns
    -------
    float, or an array with ``axis`` removed.
    """
    values = _finite_reals(values, "values")
    if values.size == 0 or (axis is not None and values.shape[axis] == 0):
        raise ValueError("values must not be empty")
    result = _iqm(values, axis=axis)
    return float(result) if np.ndim(result) == 0 else result


def _iqm(values: np.ndarray, *, axis: int | None) -> np.ndarray:
    """:func:`iqm` without the checks (the bootstrap's statistic, called on every batch)."""
    values = values.ravel() if axis is None else np.moveaxis(values, axis, -1)
    n = values.shape[-1]
    cut = int(0.25 * n)  # ⌊n/4⌋ from each end, as trim_mean; a sort is faster than its partition here
    return np.sort(values, axis=-1)[..., cut:n - cut].mean(axis=-1)


def _median(values: np.ndarray, *, axis: int | None = None) -> np.ndarray:
    return np.median(values, axis=axis)


def _mean(values: np.ndarray, *, axis: int | None = None) -> np.ndarray:
    return np.mean(values, axis=axis)


_STATISTIC_OF: dict[str, Callable[..., np.ndarray]] = {"iqm": _iqm, "median": _median, "mean": _mean}
STATISTICS = tuple(_STATISTIC_OF)
"""The point estimates :func:`interval_estimate` and :func:`interval_bands` take by name."""


def _finite_reals(values: npt.ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(values)
    if array.dtype == object or not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {array.dtype}")
    if np.iscomplexobj(array):
        raise TypeError(f"{name} must be real, got dtype {array.dtype}")
    array = array.astype(np.float64)
    if np.isnan(array).any():
        raise ValueError(f"{name} must not contain NaN")
    return array


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate across seeds and its two-sided bootstrap confidence interval.

    ``estimate``, ``low`` and ``high`` are floats for one quantity, or arrays of one shape (the
    trailing shape of the values) when many quantities were estimated at once.
    """

    estimate: float | np.ndarray
    low: float | np.ndarray
    high: float | np.ndarray
    statistic: str
    confidence: float
    reps: int


def interval_estimate(values: npt.ArrayLike, *, seed: int, statistic: str = "iqm",
                      strata: npt.ArrayLike | None = None, reps: int = BOOTSTRAP_REPS,
                      confidence: float = 0.95) -> IntervalEstimate:
    """A point estimate over seeds with a stratified percentile-bootstrap confidence interval.

    The stratified bootstrap of Agarwal et al. (NeurIPS 2021, ``rliable``'s
    ``StratifiedBootstrap`` with ``task_bootstrap=False``): the seeds of each stratum (a task or a
    setting) are resampled with replacement, n_s from the n_s of stratum s, independently of the
    other strata, so a resample never moves a run from one stratum to another; the statistic is
    then computed over the pooled resample. With B resamples θ*₁, …, θ*_B the interval is
    [q_{(1−c)/2}, q_{(1+c)/2}] of the θ*_b (the percentile method), c = ``confidence``.
    ``scipy.stats.bootstrap`` does the resampling (one sample per stratum, which it resamples
    independently), vectorised over the resamples and over the trailing axes of ``values``.

    Parameters
    ----------
    values : array_like, shape (n_seeds, ...)
        Real numbers, no NaN; one row per run. Trailing axes (e.g. iterations k) are estimated
        independently, each from the same resampled rows.
    seed : int
        Seeds the ``numpy.random.Generator`` of the resampling: required, so that a table is the
        same every time it is made.
    statistic : {"iqm", "median", "mean"}
        The point estimate, computed over all rows at once (the IQM by default, ``rliable``'s
        recommendation).
    strata : array_like, shape (n_seeds,), optional
        A label per row; rows with one label form a stratum. None: one stratum.
    reps : int
        Bootstrap resamples B, at least 100.
    confidence : float
        The interval's coverage c, in (0, 1).

    Returns
    -------
    IntervalEstimate
        The statistic of ``values`` and the interval's ends.
    """
    array = _finite_reals(values, "values")
    if array.ndim == 0:
        raise ValueError("values must have an axis of seeds, got a scalar")
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {STATISTICS}, got {statistic!r}")
    if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
        raise TypeError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(reps, bool) or not isinstance(reps, Integral) or reps < 100:
        raise ValueError(f"reps must be an integer >= 100, got {reps!r}")
    if isinstance(confidence, bool) or not isinstance(confidence, Real) or not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if array.shape[0] == 0 or 0 in array.shape:
        raise ValueError(f"values must not be empty, got shape {array.shape}")
    labels = np.zeros(array.shape[0], dtype=int) if strata is None else np.asarray(strata)
    if labels.shape != (array.shape[0],):
        raise ValueError(f"strata must give one label per row of values ({array.shape[0]}), got shape {labels.shape}")
    _, which = np.unique(labels, return_inverse=True)
    samples = tuple(array[which == s] for s in range(which.max() + 1))
    small = [len(sample) for sample in samples if len(sample) < 2]
    if small:
        raise ValueError(f"every stratum needs at least 2 seeds to resample, got a stratum of {small[0]}")
    function = _STATISTIC_OF[statistic]
    point = function(array, axis=0)

    def pooled(*parts, axis):
        return function(np.concatenate(parts, axis=axis) if len(parts) > 1 else parts[0], axis=axis)

    # Resamples in batches of about 4·10⁶ values, so that long curves (many trailing values) fit in memory.
    batch = max(1, min(int(reps), 4_000_000 // max(1, array.size)))
    result = scipy.stats.bootstrap(samples, pooled, n_resamples=int(reps), batch=batch, vectorized=True, paired=False,
                                   axis=0, confidence_level=float(confidence), method="percentile",
                                   rng=np.random.default_rng(seed))
    low, high = result.confidence_interval
    # Where every seed gives the same value the interval is that value exactly (the resampled
    # statistic can differ from the point estimate in its last bit: other summation orders).
    constant = np.all(array == array[:1], axis=0)
    low, high = np.where(constant, point, low), np.where(constant, point, high)
    as_output = (lambda a: float(a)) if array.ndim == 1 else (lambda a: np.asarray(a, dtype=np.float64))
    return IntervalEstimate(as_output(point), as_output(low), as_output(high), statistic, float(confidence), int(reps))


def interval_bands(frame: pd.DataFrame, *, seed: int, statistic: str = "iqm", reps: int = BOOTSTRAP_REPS,
                   confidence: float = 0.95) -> pd.DataFrame:
    """Per ``group`` and ``x``: the statistic of ``error`` over seeds with its bootstrap interval.

    The interval-estimate counterpart of :func:`spread`. Each group's seeds are one stratum: a
    group is one setting, and its runs differ only by seed. Every x of a group must hold every
    seed of the group (as runs recorded at the same k do); the resampled rows (seeds) are the
    same at every x of a group, drawn at once (:func:`interval_estimate`).

    Parameters
    ----------
    frame : pandas.DataFrame
        Tidy, one row per (group, seed, x), with the columns ``REQUIRED_SPREAD_COLUMNS``.
    seed, statistic, reps, confidence
        As for :func:`interval_estimate`.

    Returns
    -------
    pandas.DataFrame
        Columns group, x, <statistic> (e.g. ``iqm``), ci_low, ci_high, median, seeds; the groups
        in their order of appearance, x ascending.
    """
    missing = set(REQUIRED_SPREAD_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"frame is missing the columns {sorted(missing)}")
    if frame.empty:
        raise ValueError("frame must not be empty")
    if frame.duplicated(["group", "seed", "x"]).any():
        raise ValueError("frame must hold one row per (group, seed, x)")
    parts = []
    for group, rows in frame.groupby("group", sort=False):
        table = rows.pivot(index="seed", columns="x", values="error")
        if table.isna().any().any():
            raise ValueError(f"group {group!r}: every x must hold every seed (some (seed, x) rows are missing)")
        values = table.to_numpy(dtype=np.float64)
        interval = interval_estimate(values, seed=seed, statistic=statistic, reps=reps, confidence=confidence)
        parts.append(pd.DataFrame({"group": group, "x": table.columns.to_numpy(),
                                   statistic: np.atleast_1d(interval.estimate), "ci_low": np.atleast_1d(interval.low),
                                   "ci_high": np.atleast_1d(interval.high), "median": np.median(values, axis=0),
                                   "seeds": values.shape[0]}))
    return pd.concat(parts, ignore_index=True)


def run_errors(run: Run, optimum: float, group: str, seed: object) -> pd.DataFrame:
    """A run's errors as tidy rows for :func:`spread` (x = iteration k, 1-based, of each
    recorded update)."""
    return pd.DataFrame({"group": group, "seed": seed, "x": run.updates, "error": optimum - run.objective})


def thin(frame: pd.DataFrame, by: Hashable | Sequence[Hashable], points: int = 200) -> pd.DataFrame:
    """Keep about ``points`` log-spaced rows of each group of ``frame`` (grouped by ``by``, in
    their order of appearance), with every column."""
    parts = [group.iloc[log_spaced(len(group), points)] for _, group in frame.groupby(by, sort=False)]
    return pd.concat(parts, ignore_index=True)


def linear_rate(x: npt.ArrayLike, error: npt.ArrayLike, low: float, high: float) -> float:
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
