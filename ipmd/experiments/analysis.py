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

import math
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
           "STATISTICS", "BOOTSTRAP_REPS", "MAX_RESAMPLED"]

BOOTSTRAP_REPS = 2_000
"""Bootstrap resamples per interval unless told otherwise (``rliable`` uses 50,000; at 2,000 the
Monte Carlo error of a 95% percentile end is about a tenth of the interval's width or less)."""

MAX_RESAMPLED = 100_000_000
"""At most this many resampled statistics (``reps`` × the quantities estimated at once) per
:func:`interval_estimate`: they are held in memory together (800 MB at this bound)."""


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
    order statistics, so it varies less between repetitions of an experiment. Values near the
    largest float are averaged scaled by a power of two, so the sum cannot overflow:
    ``iqm([1e308] * 4)`` is 1e308.

    Parameters
    ----------
    values : array_like of real numbers, non-empty, finite (no NaN, no ±inf)
    axis : int or None
        The axis to reduce, in [−ndim, ndim) (None: all values at once, as ``rliable``).

    Returns
    -------
    float, or an array with ``axis`` removed.

    Raises
    ------
    TypeError
        ``values`` not real numbers, or ``axis`` neither an integer nor None.
    ValueError
        ``values`` empty, ragged or not finite, or ``axis`` out of range.
    """
    values = _finite_reals(values, "values")
    if axis is not None:
        if isinstance(axis, bool) or not isinstance(axis, Integral):
            raise TypeError(f"axis must be an integer or None, got {axis!r}")
        if not -values.ndim <= axis < values.ndim:
            raise ValueError(f"axis {axis} is out of range for values of shape {values.shape} "
                             f"(expected -{values.ndim} <= axis < {values.ndim})" if values.ndim else
                             f"axis {axis} is out of range: values is a scalar (use axis=None)")
        axis = int(axis)
    if values.size == 0 or (axis is not None and values.shape[axis] == 0):
        raise ValueError(f"values must not be empty, got shape {values.shape}")
    scale = _power_of_two_scale(values, values.size if axis is None else values.shape[axis])
    if scale == 1.0:
        result = _iqm(values, axis=axis)
    else:  # scaled by 2⁻ᵏ (exact), then within the values' range (the scaled sum's rounding) and back
        scaled = values * scale
        result = np.clip(_iqm(scaled, axis=axis), scaled.min(axis=axis), scaled.max(axis=axis)) / scale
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
    """``values`` as a float64 array, or a TypeError/ValueError naming ``name``: real numbers only
    (booleans count as 0 and 1), rectangular, and finite: a NaN or an infinity has no IQM, mean or
    interval (the IQM of two +inf and two −inf would be NaN)."""
    try:
        array = np.asarray(values)
    except ValueError as error:  # ragged nesting: numpy's "inhomogeneous shape"
        raise ValueError(f"{name} must be a rectangular array of real numbers: {error}") from None
    if array.dtype.kind not in "biufc":
        raise TypeError(f"{name} must be an array of real numbers, got dtype {array.dtype}")
    if array.dtype.kind == "c":
        raise TypeError(f"{name} must be real, got dtype {array.dtype}")
    with np.errstate(over="ignore"):  # a long double beyond float64's range: reported below
        converted = array.astype(np.float64)
    bad = ~np.isfinite(converted)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        value = converted[where]
        shown = "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
        if np.isfinite(array[where]):  # e.g. a long double beyond float64's range
            shown = f"{array[where]!r}, beyond float64's range,"
        at = "" if not where else f" at index {where[0] if len(where) == 1 else where}"
        raise ValueError(f"{name} must be finite real numbers, got {shown}{at}")
    return converted


_LARGEST = float(np.finfo(np.float64).max)


def _power_of_two_scale(array: np.ndarray, count: int) -> float:
    """1.0, or the power of two 2⁻ᵏ that brings max|array| below ``_LARGEST / (4·count)``, so that no
    sum of ``count`` of the scaled values, no sum of two of them and no difference of two overflows.
    Multiplying by a power of two is exact (short of the subnormal range), so a statistic of the
    scaled values, multiplied back, is the statistic of the values, bit for bit."""
    largest = float(np.max(np.abs(array), initial=0.0))
    limit = _LARGEST / (4 * max(int(count), 2))
    if largest <= limit:
        return 1.0
    _, exponent = math.frexp(largest / limit)  # largest / limit < 2**exponent
    return math.ldexp(1.0, -exponent)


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
        Finite real numbers (no NaN, no ±inf); one row per run. Trailing axes (e.g. iterations
        k) are estimated independently, each from the same resampled rows.
    seed : int
        Seeds the ``numpy.random.Generator`` of the resampling: required, so that a table is the
        same every time it is made.
    statistic : {"iqm", "median", "mean"}
        The point estimate, computed over all rows at once (the IQM by default, ``rliable``'s
        recommendation).
    strata : array_like, shape (n_seeds,), optional
        A label per row; rows with one label form a stratum. None: one stratum.
    reps : int
        Bootstrap resamples B, at least 100, and at most ``MAX_RESAMPLED`` divided by the number of
        quantities (the trailing size of ``values``).
    confidence : float
        The interval's coverage c, in (0, 1).

    Returns
    -------
    IntervalEstimate
        The statistic of ``values`` and the interval's ends. Values near the largest float are
        resampled scaled by a power of two (exact), so no sum overflows.

    Raises
    ------
    TypeError
        ``values`` not real numbers, ``seed`` not a non-negative integer, or ``strata`` labels
        that do not sort.
    ValueError
        ``values`` empty, ragged or not finite; another argument out of its range.
    """
    array = _finite_reals(values, "values")
    if array.ndim == 0:
        raise ValueError("values must have an axis of seeds, got a scalar")
    if not isinstance(statistic, str) or statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {STATISTICS}, got {statistic!r}")
    if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
        raise TypeError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(reps, bool) or not isinstance(reps, Integral) or reps < 100:
        raise ValueError(f"reps must be an integer >= 100, got {reps!r}")
    if isinstance(confidence, bool) or not isinstance(confidence, Real) or not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if array.shape[0] == 0 or 0 in array.shape:
        raise ValueError(f"values must not be empty, got shape {array.shape}")
    quantities = array.size // array.shape[0]
    if reps * quantities > MAX_RESAMPLED:  # the B resampled statistics of every quantity are held at once
        raise ValueError(f"reps × the quantities estimated ({reps} × {quantities}) must be at most {MAX_RESAMPLED:,} "
                         f"(the resampled statistics are held in memory, 8 bytes each), got reps={reps}")
    labels = np.zeros(array.shape[0], dtype=int) if strata is None else _labels(strata)
    if labels.shape != (array.shape[0],):
        raise ValueError(f"strata must give one label per row of values ({array.shape[0]}), got shape {labels.shape}")
    try:
        _, which = np.unique(labels, return_inverse=True)
    except TypeError as error:  # labels of kinds that do not compare, e.g. 1 and "a"
        raise TypeError(f"strata must be labels of one kind that sort (all numbers or all text): {error}") from None
    # Values near the largest float: the whole computation on the values scaled by 2⁻ᵏ (exact), so
    # that no pooled sum, median or percentile difference overflows; the ends are multiplied back.
    scale = _power_of_two_scale(array, array.shape[0])
    if scale != 1.0:
        array = array * scale
    samples = tuple(array[which == s] for s in range(which.max() + 1))
    small = [len(sample) for sample in samples if len(sample) < 2]
    if small:
        raise ValueError(f"values must have at least 2 seeds (rows) in every stratum to resample, "
                         f"got a stratum of {small[0]}")
    function = _STATISTIC_OF[statistic]
    point = function(array, axis=0)

    def pooled(*parts, axis):
        return function(np.concatenate(parts, axis=axis) if len(parts) > 1 else parts[0], axis=axis)

    # Resamples in batches of about 4·10⁶ values, so that long curves (many trailing values) fit in memory.
    batch = max(1, min(int(reps), 4_000_000 // max(1, array.size)))
    with np.errstate(over="ignore"):  # the bootstrap's standard error (unused) squares values beyond 1e154
        result = scipy.stats.bootstrap(samples, pooled, n_resamples=int(reps), batch=batch, vectorized=True,
                                       paired=False, axis=0, confidence_level=float(confidence),
                                       method="percentile", rng=np.random.default_rng(seed))
    low, high = result.confidence_interval
    # scipy's quantile interpolates as (1 − g)·a + g·b, which for a = b can round an ulp away from a:
    # two ends on equal resampled statistics can come out inverted by an ulp. Then they are swapped.
    low, high = np.minimum(low, high), np.maximum(low, high)
    # Where every seed gives the same value the interval is that value exactly (the resampled
    # statistic can differ from the point estimate in its last bit: other summation orders).
    constant = np.all(array == array[:1], axis=0)
    low, high = np.where(constant, point, low), np.where(constant, point, high)
    if scale != 1.0:  # within the values' range (the scaled sums' rounding), then multiplied back
        smallest, largest = array.min(axis=0), array.max(axis=0)
        point, low, high = (np.clip(a, smallest, largest) / scale for a in (point, low, high))
    as_output = (lambda a: float(a)) if array.ndim == 1 else (lambda a: np.asarray(a, dtype=np.float64))
    return IntervalEstimate(as_output(point), as_output(low), as_output(high), statistic, float(confidence), int(reps))


def _labels(strata: npt.ArrayLike) -> np.ndarray:
    """``strata`` as an array of labels, or a ValueError/TypeError naming ``strata``."""
    try:
        labels = np.asarray(strata)
    except ValueError as error:
        raise ValueError(f"strata must be one label per row of values: {error}") from None
    if labels.dtype.kind == "f" and np.isnan(labels).any():
        raise ValueError("strata must not contain NaN (a missing label)")
    return labels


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

    Raises
    ------
    TypeError
        ``frame`` not a DataFrame, or its ``error`` column not real numbers.
    ValueError
        A required column missing, a missing group, seed or x, an ``error`` that is NaN or ±inf
        (named with its row), a (seed, x) row missing or repeated.
    """
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"frame must be a pandas DataFrame, got {type(frame).__name__}")
    missing = set(REQUIRED_SPREAD_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"frame is missing the columns {sorted(missing)}")
    if frame.empty:
        raise ValueError("frame must not be empty")
    for name in ("group", "seed", "x"):  # groupby would drop a missing group silently
        absent = frame[name].isna().to_numpy()
        if absent.any():
            raise ValueError(f"frame column {name!r} must not have missing values (NaN or None), "
                             f"got one in row {int(np.flatnonzero(absent)[0]) + 1}")
    errors = _error_column(frame)
    if frame.duplicated(["group", "seed", "x"]).any():
        raise ValueError("frame must hold one row per (group, seed, x)")
    frame = frame.assign(error=errors)
    parts = []
    for group, rows in frame.groupby("group", sort=False):
        table = rows.pivot(index="seed", columns="x", values="error")
        if table.isna().any().any():
            raise ValueError(f"group {group!r}: every x must hold every seed (some (seed, x) rows are missing)")
        if len(table) < 2:
            raise ValueError(f"group {group!r}: needs at least 2 seeds to resample, got {len(table)}")
        values = table.to_numpy(dtype=np.float64)
        interval = interval_estimate(values, seed=seed, statistic=statistic, reps=reps, confidence=confidence)
        scale = _power_of_two_scale(values, 2)  # the median of two values near the largest float overflows
        median = np.median(values, axis=0) if scale == 1.0 else np.median(values * scale, axis=0) / scale
        parts.append(pd.DataFrame({"group": group, "x": table.columns.to_numpy(),
                                   statistic: np.atleast_1d(interval.estimate), "ci_low": np.atleast_1d(interval.low),
                                   "ci_high": np.atleast_1d(interval.high), "median": median,
                                   "seeds": values.shape[0]}))
    return pd.concat(parts, ignore_index=True)


def _plain(value: object) -> object:
    """A numpy scalar as the Python number it holds (for messages)."""
    return value.item() if isinstance(value, np.generic) else value


def _error_column(frame: pd.DataFrame) -> np.ndarray:
    """The ``error`` column as float64, or a TypeError/ValueError naming the column and the row: real
    numbers (numeric dtype, or Python numbers in an object column), finite."""
    column = frame["error"]
    numeric = (pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_complex_dtype(column)
               and not isinstance(column.dtype, pd.CategoricalDtype))
    if not numeric:
        reals = column.dtype == object and all(isinstance(v, Real) for v in column)
        if not reals:
            first = next((i for i, v in enumerate(column) if not isinstance(v, Real)), 0)
            raise TypeError(f"frame column 'error' must hold real numbers, got dtype {column.dtype} "
                            f"({_plain(column.iloc[first])!r} in row {first + 1})")
    with np.errstate(over="ignore"):
        errors = column.to_numpy(dtype=np.float64, na_value=np.nan)
    bad = ~np.isfinite(errors)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        shown = "NaN" if np.isnan(errors[row]) else ("inf" if errors[row] > 0 else "-inf")
        labels = ", ".join(f"{name} {_plain(frame[name].iloc[row])!r}" for name in ("group", "seed", "x"))
        raise ValueError(f"frame column 'error' must be finite, got {shown} in row {row + 1} ({labels})")
    return errors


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
