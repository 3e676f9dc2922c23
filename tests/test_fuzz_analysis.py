"""Property and fuzz tests of the analysis functions and of the figures check (issue 29).

Each test is derandomized (hypothesis draws the same cases every run), so none fails by chance.
A valid input must give the value an independent computation gives (exact rational arithmetic);
anything else must be refused with a TypeError or ValueError whose message names the argument,
the column or the file, with no other exception and no RuntimeWarning on the way.
"""

import json
import math
import statistics
import warnings
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ipmd import analysis
from ipmd.experiments.comparison import Tolerance, compare_figures, load_tolerances

FUZZ = settings(derandomize=True, deadline=None, max_examples=150, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
EPS = np.finfo(np.float64).eps

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(width=64)


def exact_iqm(values) -> Fraction:
    """The IQM by its definition, in exact rational arithmetic."""
    ordered = sorted(Fraction(float(v)) for v in np.ravel(values))
    cut = len(ordered) // 4
    middle = ordered[cut:len(ordered) - cut]
    return sum(middle) / len(middle)


def close_to(result: float, exact: Fraction, values) -> bool:
    """Within the rounding of a sum of the values: n·ε·max|x| (and a few subnormals)."""
    scale = max((abs(float(v)) for v in np.ravel(values)), default=0.0)
    return abs(Fraction(result) - exact) <= Fraction(4 * np.size(values) * EPS * scale) + Fraction(1e-300)


def refused(error: BaseException, *names: str) -> bool:
    """A TypeError/ValueError whose message starts by naming one of ``names``."""
    return isinstance(error, (TypeError, ValueError)) and str(error).startswith(names)


# iqm ------------------------------------------------------------------------------------------

@FUZZ
@given(st.lists(finite, min_size=1, max_size=40))
def test_the_iqm_of_any_finite_floats_is_the_exact_one_rounded(values):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = analysis.iqm(values)
    assert math.isfinite(result)  # and within the values' range up to rounding, as the exact IQM is:
    assert close_to(result, exact_iqm(values), values), (result, float(exact_iqm(values)))


@FUZZ
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=3, max_side=6), elements=finite),
       st.integers(-3, 2))
def test_the_iqm_along_an_axis_is_the_exact_one_of_each_slice(values, axis):
    if not -values.ndim <= axis < values.ndim:
        with pytest.raises(ValueError, match=f"^axis {axis} is out of range for values of shape"):
            analysis.iqm(values, axis=axis)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = analysis.iqm(values, axis=axis)
    moved = np.moveaxis(values, axis, -1)
    assert result.shape == moved.shape[:-1]
    for index in np.ndindex(result.shape):
        assert close_to(result[index], exact_iqm(moved[index]), moved[index])


junk_scalar = st.one_of(any_float, st.integers(-2**80, 2**80), st.booleans(), st.none(), st.text(max_size=3),
                        st.complex_numbers(max_magnitude=1e3, allow_nan=False, allow_infinity=False))
junk_values = st.recursive(junk_scalar, lambda inner: st.lists(inner, max_size=4), max_leaves=12)
junk_axis = st.one_of(st.none(), st.integers(-4, 4), st.booleans(), st.text(max_size=2), finite,
                      st.tuples(st.integers(0, 1)))


@FUZZ
@given(junk_values, junk_axis)
def test_iqm_of_anything_is_a_finite_result_or_an_error_naming_values_or_axis(values, axis):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            result = analysis.iqm(values, axis=axis)
        except Exception as error:  # noqa: BLE001 - the property: which exceptions, with which messages
            assert refused(error, "values ", "axis "), repr(error)
            return
    assert np.all(np.isfinite(result))


# interval_estimate ----------------------------------------------------------------------------

@st.composite
def seeds_by_strata(draw):
    rows = draw(st.integers(2, 12))
    columns = draw(st.sampled_from([None, 1, 3]))
    shape = (rows,) if columns is None else (rows, columns)
    values = draw(hnp.arrays(np.float64, shape, elements=finite))
    strata = draw(st.none() | st.lists(st.integers(0, 2), min_size=rows, max_size=rows))
    return values, strata


@FUZZ
@given(seeds_by_strata(), st.sampled_from(analysis.STATISTICS), st.integers(0, 2**64), st.floats(0.5, 0.99))
def test_an_interval_of_finite_values_is_finite_ordered_and_within_the_values(case, statistic, seed, confidence):
    values, strata = case
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            interval = analysis.interval_estimate(values, seed=seed, statistic=statistic, strata=strata, reps=100,
                                                  confidence=confidence)
        except ValueError as error:
            counts = np.unique(strata, return_counts=True)[1] if strata is not None else [len(values)]
            assert min(counts) < 2 and str(error).startswith("values must have at least 2 seeds"), error
            return
    low, high, estimate = (np.atleast_1d(a) for a in (interval.low, interval.high, interval.estimate))
    smallest, largest = values.min(axis=0), values.max(axis=0)
    assert np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low <= high)
    with np.errstate(over="ignore"):  # the bounds of this test, not of the code, may overflow to ±inf
        slack = 4 * len(values) * EPS * np.abs(values).max(axis=0)  # a resampled mean of equal values, rounded
        assert np.all(smallest - slack <= low) and np.all(high <= largest + slack)
        assert np.all(smallest - slack <= estimate) and np.all(estimate <= largest + slack)
    for j in range(estimate.size):
        column = values if values.ndim == 1 else values[:, j]
        exact = {"iqm": exact_iqm(column), "mean": sum(map(Fraction, column)) / len(column),
                 "median": statistics.median(map(Fraction, column))}[statistic]
        assert close_to(estimate[j], exact, column), (statistic, estimate[j], float(exact))


junk_argument = st.one_of(st.none(), any_float, st.integers(-2**70, 2**70), st.booleans(), st.text(max_size=4),
                          st.lists(st.integers(0, 3), max_size=5), st.dictionaries(st.text(max_size=1), st.integers(),
                                                                                      max_size=2))


@FUZZ
@given(st.sampled_from(["seed", "statistic", "reps", "confidence", "strata", "values"]), junk_argument)
def test_interval_estimate_refuses_a_bad_argument_naming_it(name, value):
    arguments = {"values": [1.0, 2.0, 4.0, 8.0], "seed": 0, "statistic": "iqm", "reps": 100, "confidence": 0.9,
                 "strata": None, name: value}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            interval = analysis.interval_estimate(arguments.pop("values"), **arguments)
        except Exception as error:  # noqa: BLE001
            assert refused(error, f"{name} ", "values must have at least 2 seeds"), repr(error)
            return
    assert math.isfinite(interval.low) and interval.low <= interval.high


# interval_bands -------------------------------------------------------------------------------

CORRUPTIONS = ["none", "nan error", "inf error", "text error", "object error", "missing group", "missing seed",
               "missing x", "repeated row", "dropped row", "not a frame", "no error column"]


@st.composite
def tidy_frames(draw):
    groups = draw(st.lists(st.sampled_from(["a", "b", "c"]), min_size=1, max_size=3, unique=True))
    rows = []
    for group in groups:
        seeds, xs = draw(st.integers(2, 4)), draw(st.lists(st.integers(1, 9), min_size=1, max_size=3, unique=True))
        rows += [{"group": group, "seed": seed, "x": x, "error": draw(finite)} for seed in range(seeds) for x in xs]
    return pd.DataFrame(rows), draw(st.sampled_from(CORRUPTIONS)), draw(st.integers(0, 10**6))


def corrupt(frame: pd.DataFrame, how: str, where: int):
    row = where % len(frame)
    frame = frame.copy()
    if how in ("nan error", "inf error"):
        frame.loc[row, "error"] = np.nan if how == "nan error" else -np.inf
    elif how in ("text error", "object error"):
        frame["error"] = frame["error"].astype(object)
        frame.loc[row, "error"] = "high" if how == "text error" else None
    elif how.startswith("missing "):
        column = how.split()[1]
        frame[column] = frame[column].astype(object)
        frame.loc[row, column] = None
    elif how == "repeated row":
        frame = pd.concat([frame, frame.iloc[[row]]], ignore_index=True)
    elif how == "dropped row":
        frame = frame.drop(index=row)
    elif how == "not a frame":
        return frame.to_dict("list")
    elif how == "no error column":
        frame = frame.drop(columns="error")
    return frame


@FUZZ
@given(tidy_frames())
def test_interval_bands_of_any_frame_is_exact_or_an_error_naming_the_frame(case):
    frame, how, where = case
    given_frame = corrupt(frame, how, where)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            bands = analysis.interval_bands(given_frame, seed=0, reps=100)
        except Exception as error:  # noqa: BLE001
            assert refused(error, "frame ", "group "), repr(error)
            assert how != "none", repr(error)
            return
    assert how in ("none", "dropped row") or how == "missing x", how  # a dropped row can leave a whole x out
    for _, band in bands.iterrows():
        errors = given_frame[(given_frame.group == band.group) & (given_frame.x == band.x)].error.to_numpy(float)
        assert close_to(band.iqm, exact_iqm(errors), errors)
        assert close_to(band["median"], statistics.median(map(Fraction, errors)), errors)
        assert band.seeds == len(errors) and band.ci_low <= band.ci_high


# the figures check ----------------------------------------------------------------------------

FIELDS = ["file", "column", "where", "rtol", "atol", "skip", "reason", "columns", "tolerance"]
bare_key = st.text("abcxyz_-", min_size=1, max_size=4)


def toml_value(value) -> str:
    """A TOML rendering of a Python value (strings as basic strings)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value == math.inf else "-inf" if value == -math.inf
                                                else repr(value))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(map(toml_value, value)) + "]"
    return "{" + ", ".join(f"{key} = {toml_value(item)}" for key, item in value.items()) + "}"


toml_scalars = st.one_of(st.booleans(), st.integers(-2**70, 2**70), any_float, st.text(max_size=6))
toml_values = st.recursive(toml_scalars, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(bare_key, inner, max_size=2), max_leaves=6)
plausible_rules = st.fixed_dictionaries({}, optional={
    "file": st.sampled_from(["*", "figure.csv", "*_checks.csv"]), "column": st.sampled_from(["*", "error", "k"]),
    "where": st.dictionaries(bare_key, st.text(max_size=3), max_size=2), "rtol": st.floats(0, 1) | st.integers(0, 3),
    "atol": st.floats(0, 1), "skip": st.booleans(), "reason": st.text(max_size=5)})
rules = st.dictionaries(st.sampled_from(FIELDS), toml_values, max_size=4) | plausible_rules


@st.composite
def tolerance_files(draw) -> bytes:
    kind = draw(st.sampled_from(["rules", "top-level value", "bytes"]))
    if kind == "bytes":
        return draw(st.binary(max_size=60))
    if kind == "top-level value":
        return f"{draw(st.sampled_from(['tolerance', 'other']))} = {toml_value(draw(toml_values))}\n".encode()
    return "".join("[[tolerance]]\n" + "".join(f"{key} = {toml_value(value)}\n" for key, value in rule.items())
                   for rule in draw(st.lists(rules, max_size=3))).encode()


@FUZZ
@given(tolerance_files())
def test_a_tolerances_file_loads_or_is_refused_naming_it(tmp_path, content):
    path = tmp_path / "tolerances.toml"
    path.write_bytes(content)
    try:
        loaded = load_tolerances(path)
    except Exception as error:  # noqa: BLE001
        assert refused(error, f"tolerances file {str(path)!r}"), repr(error)
        return
    assert all(isinstance(rule, Tolerance) for rule in loaded)
    for rule in loaded:
        assert isinstance(rule.file, str) and isinstance(rule.column, str) and isinstance(rule.reason, str)
        assert all(math.isfinite(t) and t >= 0 for t in (rule.rtol, rule.atol))


csv_text = st.lists(st.sampled_from(list("ab1.5e-,\n\"") + ["nan", "inf", "True", "\xff"]), max_size=30).map("".join)


@FUZZ
@given(st.sampled_from(["table", "settings"]), st.sampled_from(["built", "committed"]),
       csv_text.map(lambda text: text.encode("utf-8")) | st.binary(max_size=40))
def test_the_check_compares_any_files_or_refuses_naming_the_file(tmp_path_factory, which, side, content):
    root = tmp_path_factory.mktemp("check")
    for directory in ("built", "committed"):
        (root / directory).mkdir()
        (root / directory / "t.csv").write_text("line,k,error\nexact,1,0.5\n")
        (root / directory / "t.settings.json").write_text('{"gamma": 0.9}')
    path = root / side / ("t.csv" if which == "table" else "t.settings.json")
    path.write_bytes(content)
    try:
        report = compare_figures(root / "built", root / "committed", [Tolerance(rtol=1e-11)])
    except Exception as error:  # noqa: BLE001
        assert isinstance(error, ValueError) and f"{str(path)!r}" in str(error), repr(error)
        return
    assert set(report.status) <= {"identical", "within", "exceeds"}
