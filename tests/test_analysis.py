import numpy as np
import pandas as pd
import pytest

from ipmd import analysis


def test_iterations_to_error():
    errors = [5.0, 0.5, 2.0, 0.4, 0.3]
    assert analysis.iterations_to_error(errors, 1.0) == 4  # stays below from update 4 on
    assert analysis.iterations_to_error(errors, 10.0) == 1
    assert analysis.iterations_to_error(errors, 0.35) == 5
    assert analysis.iterations_to_error(errors, 0.1) is None
    with pytest.raises(ValueError, match="target must be > 0"):
        analysis.iterations_to_error(errors, 0.0)
    with pytest.raises(ValueError, match="non-empty 1-D"):
        analysis.iterations_to_error([], 1.0)


def test_spread():
    frame = pd.DataFrame({"group": "g", "seed": np.repeat(range(5), 2), "x": np.tile([1, 2], 5),
                          "error": [1, 10, 2, 20, 3, 30, 4, 40, 5, 50]})
    bands = analysis.spread(frame, 0.0, 1.0)
    assert (bands["median"].tolist() == [3, 30] and bands["low"].tolist() == [1, 10]
            and bands["high"].tolist() == [5, 50])
    with pytest.raises(ValueError, match="missing the columns"):
        analysis.spread(frame.drop(columns="seed"))


def test_log_spaced():
    idx = analysis.log_spaced(10_000, 50)
    assert idx[0] == 0 and idx[-1] == 9_999 and np.all(np.diff(idx) > 0) and len(idx) <= 52
    assert analysis.log_spaced(1).tolist() == [0]
    with pytest.raises(ValueError, match="points >= 2"):
        analysis.log_spaced(10, 1)


def test_thin_keeps_every_column_and_the_ends():
    frame = pd.DataFrame({"group": ["a"] * 1000 + ["b"] * 10, "k": list(range(1000)) + list(range(10))})
    thinned = analysis.thin(frame, "group", 20)
    assert list(thinned.columns) == ["group", "k"]
    a = thinned[thinned.group == "a"].k
    assert a.iloc[0] == 0 and a.iloc[-1] == 999 and len(a) <= 22
    assert thinned[thinned.group == "b"].k.tolist() == list(range(10))


# Interval estimates (Agarwal et al., NeurIPS 2021): the IQM and the stratified percentile bootstrap.

def test_iqm_by_hand():
    # n = 8: ⌊8/4⌋ = 2 cut from each end, the mean of 3, 4, 5, 6
    assert analysis.iqm([100.0, 1, 7, 2, 6, 3, 5, 4]) == 4.5
    # n = 10: 2 cut from each end, the mean of the middle six: (3 + 4 + 5 + 6 + 7 + 8) / 6
    assert analysis.iqm(np.arange(1.0, 11.0)[::-1]) == pytest.approx(5.5)
    # n = 4: one from each end
    assert analysis.iqm([-50.0, 1.0, 2.0, 1e6]) == 1.5
    assert analysis.iqm([3.0]) == 3.0


def test_iqm_is_scipys_trim_mean_along_any_axis():
    from scipy.stats import trim_mean
    values = np.random.default_rng(0).standard_normal((7, 9, 11))
    for axis in (0, 1, 2, -1):
        np.testing.assert_allclose(analysis.iqm(values, axis=axis), trim_mean(values, 0.25, axis=axis), rtol=1e-13)
    assert analysis.iqm(values) == pytest.approx(trim_mean(values, 0.25, axis=None), rel=1e-13)


def test_iqm_rejects_bad_values():
    with pytest.raises(ValueError, match="empty"):
        analysis.iqm([])
    with pytest.raises(ValueError, match="NaN"):
        analysis.iqm([1.0, np.nan])
    with pytest.raises(TypeError, match="real numbers"):
        analysis.iqm(["a", "b"])


def test_stratified_bootstrap_is_the_exact_bootstrap_distribution_on_a_tiny_case():
    """Two strata of two seeds: a stratified resample takes two of {0, 1} and two of {10, 12},
    16 equally likely resamples whose mean ranges from (0+0+10+10)/4 = 5 to (1+1+12+12)/4 = 6.5,
    each end with probability 1/16 > 2.5%: the 95% percentile interval is exactly [5, 6.5]. An
    unstratified resample can draw three or four from one stratum (P(at most one from the second)
    = 5/16), so its interval reaches below 5."""
    values, strata = [0.0, 1.0, 10.0, 12.0], ["a", "a", "b", "b"]
    stratified = analysis.interval_estimate(values, seed=1, statistic="mean", strata=strata, reps=20_000)
    assert (stratified.estimate, stratified.low, stratified.high) == (5.75, 5.0, 6.5)
    pooled = analysis.interval_estimate(values, seed=1, statistic="mean", reps=20_000)
    assert pooled.low < 4.0 and pooled.high > 7.0


def test_strata_never_mix_and_the_unstratified_interval_is_far_wider():
    """Five seeds near 0 and five near 100 (a task where every method scores high): any stratified
    resample holds five of each, so its mean lies between the two bounds below; an unstratified
    one holds Binomial(10, ½) of the second, whose mean spreads over tens."""
    rng = np.random.default_rng(5)
    low_task, high_task = rng.uniform(0, 1, 5), 100 + rng.uniform(0, 1, 5)
    values, strata = np.concatenate([low_task, high_task]), [0] * 5 + [1] * 5
    smallest, largest = (low_task.min() + high_task.min()) / 2, (low_task.max() + high_task.max()) / 2
    for statistic in ("mean", "iqm", "median"):
        stratified = analysis.interval_estimate(values, seed=2, statistic=statistic, strata=strata)
        unstratified = analysis.interval_estimate(values, seed=2, statistic=statistic)
        assert stratified.low <= stratified.estimate <= stratified.high, statistic
        if statistic == "mean":
            assert smallest <= stratified.low and stratified.high <= largest
        assert unstratified.high - unstratified.low > 10 * (stratified.high - stratified.low), statistic


def test_coverage_of_the_percentile_intervals():
    """Over m = 400 seeded experiments of n = 40 normal draws, the interval for the mean covers the
    true mean about c·m times. The percentile bootstrap of the mean is close to x̄ ± z·σ̂/√n with
    the plug-in σ̂, so its coverage is about P(|t₃₉| < z_{(1+c)/2}·√(39/40)) (0.940 at c = 0.95,
    0.888 at c = 0.9), a point below c: the accepted counts are those a binomial with coverage
    between that value less 0.01 and c gives with probability 0.999 at either end."""
    from scipy.stats import binom, norm, t
    m, n, true_mean = 400, 40, 3.0
    rng = np.random.default_rng(2021)
    covered = {0.95: 0, 0.9: 0}
    for i in range(m):
        draws = rng.normal(true_mean, 2.0, n)
        for confidence in covered:
            interval = analysis.interval_estimate(draws, seed=i, statistic="mean", reps=1_000, confidence=confidence)
            covered[confidence] += interval.low <= true_mean <= interval.high
    for confidence, count in covered.items():
        approximate = 2 * t.cdf(norm.ppf((1 + confidence) / 2) * np.sqrt((n - 1) / n), n - 1) - 1
        assert binom.ppf(0.0005, m, approximate - 0.01) <= count <= binom.ppf(0.9995, m, confidence), \
            (confidence, count)
    assert covered[0.9] < covered[0.95]


def test_interval_is_deterministic_in_its_seed():
    values = np.random.default_rng(3).exponential(size=(12, 5))
    first = analysis.interval_estimate(values, seed=7)
    again = analysis.interval_estimate(values, seed=7)
    other = analysis.interval_estimate(values, seed=8)
    np.testing.assert_array_equal(first.low, again.low)
    np.testing.assert_array_equal(first.high, again.high)
    assert not np.array_equal(first.low, other.low)
    np.testing.assert_allclose(first.estimate, analysis.iqm(values, axis=0))
    assert first.low.shape == (5,) and np.all(first.low <= first.estimate) and np.all(first.estimate <= first.high)


def test_interval_of_constant_values_is_the_value():
    interval = analysis.interval_estimate(np.full(6, 0.25), seed=0)
    assert (interval.estimate, interval.low, interval.high) == (0.25, 0.25, 0.25)
    # a column of equal values among varying ones, at a value whose mean of six copies rounds
    values = np.column_stack([np.full(5, 2.766921428836095), np.arange(5.0), np.full(5, 0.1)])
    curve = analysis.interval_estimate(np.tile(values, (1, 40)), seed=0)
    constant = np.tile([True, False, True], 40)
    np.testing.assert_allclose(curve.estimate[constant], np.tile(values[0], 40)[constant], rtol=1e-15)
    assert np.array_equal(curve.low[constant], curve.estimate[constant])
    assert np.array_equal(curve.high[constant], curve.estimate[constant])
    assert np.all(curve.low[~constant] < curve.high[~constant])


@pytest.mark.parametrize("kwargs, error, message", [
    ({"values": []}, ValueError, "empty"),
    ({"values": np.zeros((0, 3))}, ValueError, "empty"),
    ({"values": 1.0}, ValueError, "axis of seeds"),
    ({"values": [1.0, np.nan, 2.0]}, ValueError, "NaN"),
    ({"values": [1.0]}, ValueError, "values must have at least 2 seeds"),
    ({"values": [1.0, 2.0, 3.0], "strata": [0, 0, 1]}, ValueError, "at least 2 seeds"),
    ({"values": [1.0, 2.0, 3.0], "strata": [0, 0]}, ValueError, "one label per row"),
    ({"values": ["x", "y"]}, TypeError, "real numbers"),
    ({"values": [1.0, 2.0], "confidence": 1.0}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "confidence": 0.0}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "confidence": 95}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "reps": 10}, ValueError, "reps"),
    ({"values": [1.0, 2.0], "reps": 1e4}, ValueError, "reps"),
    ({"values": [1.0, 2.0], "reps": 2**70}, ValueError,
     r"^reps × the quantities estimated \(1180591620717411303424 × 1\)"),
    ({"values": np.zeros((2, 1000)), "reps": 100_001}, ValueError,
     r"^reps × the quantities estimated \(100001 × 1000\) must be at most 100,000,000"),
    ({"values": [1.0, 2.0], "statistic": "mode"}, ValueError, "statistic"),
    ({"values": [1.0, 2.0], "seed": None}, TypeError, "seed"),
    ({"values": [1.0, 2.0], "seed": 1.5}, TypeError, "seed"),
    ({"values": [1.0, 2.0], "seed": -1}, TypeError, "seed"),
])
def test_interval_estimate_rejects_bad_input(kwargs, error, message):
    kwargs = {"seed": 0, **kwargs}
    values = kwargs.pop("values")
    with pytest.raises(error, match=message):
        analysis.interval_estimate(values, **kwargs)


def tidy_runs() -> pd.DataFrame:
    rng = np.random.default_rng(11)
    rows = [{"group": group, "seed": seed, "x": x, "error": scale * rng.lognormal() / x}
            for group, scale in (("b", 10.0), ("a", 1.0)) for seed in range(8) for x in (1, 2, 5)]
    return pd.DataFrame(rows)


def test_interval_bands():
    frame = tidy_runs()
    bands = analysis.interval_bands(frame, seed=0)
    assert list(bands.columns) == ["group", "x", "iqm", "ci_low", "ci_high", "median", "seeds"]
    assert bands.group.tolist() == ["b"] * 3 + ["a"] * 3 and bands.x.tolist() == [1, 2, 5] * 2
    from scipy.stats import trim_mean
    expected = frame.groupby(["group", "x"], sort=False).error.agg(lambda e: trim_mean(e, 0.25))
    np.testing.assert_allclose(bands.set_index(["group", "x"])["iqm"], expected.loc[list(zip(bands.group, bands.x))])
    np.testing.assert_allclose(bands["median"], frame.groupby(["group", "x"], sort=False).error.median().to_numpy())
    assert (bands.seeds == 8).all()
    assert ((bands.ci_low <= bands.iqm) & (bands.iqm <= bands.ci_high) & (bands.ci_low < bands.ci_high)).all()
    # each interval lies within the range of its seeds' values
    lo = frame.groupby(["group", "x"], sort=False).error.min().to_numpy()
    hi = frame.groupby(["group", "x"], sort=False).error.max().to_numpy()
    assert (bands.ci_low >= lo).all() and (bands.ci_high <= hi).all()
    means = analysis.interval_bands(frame, seed=0, statistic="mean")
    assert "mean" in means.columns and "iqm" not in means.columns
    pd.testing.assert_frame_equal(analysis.interval_bands(frame, seed=0), bands)


def test_interval_bands_rejects_bad_frames():
    frame = tidy_runs()
    with pytest.raises(ValueError, match="missing the columns"):
        analysis.interval_bands(frame.drop(columns="seed"), seed=0)
    with pytest.raises(ValueError, match="every x must hold every seed"):
        analysis.interval_bands(frame.iloc[1:], seed=0)
    with pytest.raises(ValueError, match="one row per"):
        analysis.interval_bands(pd.concat([frame, frame.iloc[:1]]), seed=0)
    with pytest.raises(ValueError, match="empty"):
        analysis.interval_bands(frame.iloc[:0], seed=0)


# Issue 29: non-finite, huge, ragged and mistyped input, each refused naming what is wrong or
# computed right, with no RuntimeWarning on the way.

LARGEST = np.finfo(np.float64).max


def _exact_iqm(values) -> float:
    """The IQM in exact rational arithmetic, rounded once: the definition, not the code."""
    from fractions import Fraction
    ordered = sorted(Fraction(float(v)) for v in np.ravel(values))
    cut = len(ordered) // 4
    middle = ordered[cut:len(ordered) - cut]
    return float(sum(middle) / len(middle))


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("bad, shown", [(np.inf, "inf"), (-np.inf, "-inf"), (np.nan, "NaN")])
def test_non_finite_values_are_refused_by_every_statistic_naming_values(bad, shown):
    values = [1.0, 2.0, bad, 3.0]
    with pytest.raises(ValueError, match=f"^values must be finite real numbers, got {shown} at index 2$"):
        analysis.iqm(values)
    for statistic in analysis.STATISTICS:
        with pytest.raises(ValueError, match=f"^values must be finite real numbers, got {shown} at index 2$"):
            analysis.interval_estimate(values, seed=0, statistic=statistic)
    with pytest.raises(ValueError, match=r"values must be finite real numbers, got -?inf at index \(1, 0\)"):
        analysis.iqm([[1.0, 2.0], [-np.inf if bad != np.inf else np.inf, 0.0]], axis=0)
    with pytest.raises(ValueError, match="values must be finite real numbers, got inf at index 0"):
        analysis.iqm([np.inf, np.inf, -np.inf, -np.inf])  # its IQM would be NaN


@pytest.mark.filterwarnings("error")
def test_values_beyond_float64_are_named_as_such():
    if np.finfo(np.longdouble).max <= LARGEST:
        pytest.skip("long double is float64 here")
    with pytest.raises(ValueError, match="values must be finite real numbers, got .*beyond float64's range"):
        analysis.iqm(np.array([1.0, np.longdouble("1e400")]))


@pytest.mark.filterwarnings("error")
def test_the_iqm_of_values_near_the_largest_float_does_not_overflow():
    assert analysis.iqm([1e308] * 4) == 1e308
    assert analysis.iqm([-LARGEST] * 5) == -LARGEST
    assert analysis.iqm([LARGEST, LARGEST, 0.0, LARGEST]) == LARGEST
    rng = np.random.default_rng(29)
    for n in (2, 4, 7, 12):
        values = rng.uniform(0.5, 1.0, n) * LARGEST * rng.choice([-1.0, 1.0], n)
        assert analysis.iqm(values) == pytest.approx(_exact_iqm(values), rel=4e-16 * n, abs=0)
    table = rng.uniform(0.9, 1.0, (6, 3)) * LARGEST
    expected = [_exact_iqm(table[:, j]) for j in range(3)]
    np.testing.assert_allclose(analysis.iqm(table, axis=0), expected, rtol=1e-15, atol=0)


@pytest.mark.filterwarnings("error")
def test_an_interval_near_the_largest_float_is_the_exact_one_scaled():
    """The tiny two-strata case above (the 95% percentile interval of the mean is exactly [5, 6.5],
    the mean 5.75), every value times 2¹⁰²⁰: the values sum to 23·2¹⁰²⁰, beyond the largest float
    (just under 2¹⁰²⁴), yet the interval is the same one times 2¹⁰²⁰, which is representable."""
    scale = 2.0 ** 1020
    values, strata = np.array([0.0, 1.0, 10.0, 12.0]) * scale, ["a", "a", "b", "b"]
    assert sum(values.tolist()) == np.inf  # the overflow the scaling avoids
    interval = analysis.interval_estimate(values, seed=1, statistic="mean", strata=strata, reps=20_000)
    assert (interval.estimate, interval.low, interval.high) == (5.75 * scale, 5.0 * scale, 6.5 * scale)
    for statistic in analysis.STATISTICS:  # wide values: no NaN end from a difference that overflows
        wide = analysis.interval_estimate([-LARGEST, LARGEST, -LARGEST / 2, LARGEST / 2, 0.0], seed=0,
                                          statistic=statistic)
        assert -LARGEST <= wide.low <= wide.high <= LARGEST, statistic
    same = analysis.interval_estimate([LARGEST] * 3, seed=0, statistic="mean")
    assert (same.estimate, same.low, same.high) == (LARGEST, LARGEST, LARGEST)


@pytest.mark.parametrize("values, axis, error, message", [
    ([1.0, 2.0], 1, ValueError, r"^axis 1 is out of range for values of shape \(2,\) \(expected -1 <= axis < 1\)$"),
    ([1.0, 2.0], -2, ValueError, r"^axis -2 is out of range for values of shape \(2,\)"),
    (np.zeros((2, 3)), 2, ValueError, r"^axis 2 is out of range for values of shape \(2, 3\)"),
    (3.0, 0, ValueError, r"^axis 0 is out of range: values is a scalar"),
    ([1.0, 2.0], "0", TypeError, r"^axis must be an integer or None, got '0'$"),
    ([1.0, 2.0], True, TypeError, r"^axis must be an integer or None, got True$"),
    ([1.0, 2.0], 0.0, TypeError, r"^axis must be an integer or None, got 0.0$"),
    ([1.0, 2.0], (0,), TypeError, r"^axis must be an integer or None"),
])
def test_iqm_names_a_bad_axis(values, axis, error, message):
    with pytest.raises(error, match=message):
        analysis.iqm(values, axis=axis)


def test_a_numpy_integer_is_an_axis():
    values = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(analysis.iqm(values, axis=np.int64(1)), [1.5, 5.5, 9.5])  # middle two of each row


@pytest.mark.parametrize("call", [
    lambda v: analysis.iqm(v),
    lambda v: analysis.interval_estimate(v, seed=0),
])
def test_ragged_values_are_named(call):
    with pytest.raises(ValueError, match="^values must be a rectangular array of real numbers: .*inhomogeneous"):
        call([[1.0, 2.0], [3.0]])
    with pytest.raises(TypeError, match="^values must be an array of real numbers, got dtype object"):
        call([1.0, None])
    with pytest.raises(TypeError, match="^values must be real, got dtype complex128"):
        call([1.0, 2j])


@pytest.mark.parametrize("strata, error, message", [
    ([[0, 1], [0], [1]], ValueError, "^strata must be one label per row of values: .*inhomogeneous"),
    ([0, "a", 1], TypeError, "^strata must be labels of one kind that sort"),
    ([0.0, np.nan, 1.0], ValueError, "^strata must not contain NaN"),
    ([[0, 1], [0, 1], [0, 1]], ValueError, r"^strata must give one label per row of values \(3\)"),
])
def test_bad_strata_are_named(strata, error, message):
    with pytest.raises(error, match=message):
        analysis.interval_estimate([1.0, 2.0, 3.0], seed=0, strata=np.array(strata, dtype=object)
                                   if isinstance(strata[1], str) else strata)


@pytest.mark.parametrize("change, error, message", [
    (lambda f: f.assign(error=f.error.where(f.index != 4, np.nan)), ValueError,
     r"^frame column 'error' must be finite, got NaN in row 5 \(group 'b', seed 1, x 2\)$"),
    (lambda f: f.assign(error=f.error.where(f.index != 0, -np.inf)), ValueError,
     r"^frame column 'error' must be finite, got -inf in row 1 \(group 'b', seed 0, x 1\)$"),
    (lambda f: f.assign(error=f.error.astype(str)), TypeError,
     r"^frame column 'error' must hold real numbers, got dtype (object|str) \('[0-9.]+' in row 1\)$"),
    (lambda f: f.assign(error=[1.0] * 3 + ["high"] + [1.0] * (len(f) - 4)), TypeError,
     r"^frame column 'error' must hold real numbers, got dtype object \('high' in row 4\)$"),
    (lambda f: f.assign(error=f.error + 1j), TypeError,
     r"^frame column 'error' must hold real numbers, got dtype complex"),
    (lambda f: f.assign(group=f.group.where(f.index != 7, None)), ValueError,
     r"^frame column 'group' must not have missing values \(NaN or None\), got one in row 8$"),
    (lambda f: f.assign(seed=f.seed.where(f.index != 2, np.nan)), ValueError, r"^frame column 'seed' must not have"),
    (lambda f: f.assign(x=f.x.astype(object).where(f.index != 1, "two")), ValueError,
     r"^group 'b': every x must hold every seed \(some \(seed, x\) rows are missing\)$"),
    (lambda f: f.to_dict(), TypeError, "^frame must be a pandas DataFrame, got dict$"),
])
def test_interval_bands_names_the_column_and_what_is_wrong(change, error, message):
    with pytest.raises(error, match=message):
        analysis.interval_bands(change(tidy_runs()), seed=0)


def test_interval_bands_takes_an_object_column_of_numbers_and_huge_errors():
    frame = tidy_runs()
    as_objects = analysis.interval_bands(frame.assign(error=frame.error.astype(object)), seed=0)
    pd.testing.assert_frame_equal(as_objects, analysis.interval_bands(frame, seed=0))
    huge = pd.DataFrame({"group": "g", "seed": [0, 1, 2, 3], "x": 1, "error": [LARGEST, LARGEST, LARGEST / 2, LARGEST]})
    with np.errstate(all="raise"):
        bands = analysis.interval_bands(huge, seed=0, statistic="median")
    # median of four: the mean of the middle two, LARGEST and LARGEST
    assert bands["median"].tolist() == [LARGEST] and bands["ci_high"].tolist() == [LARGEST]
    assert LARGEST / 2 <= bands["ci_low"].iloc[0] < LARGEST  # a resample's median: LARGEST/2 at the least


def test_interval_ends_on_equal_resampled_statistics_are_never_inverted():
    """Found by tests/test_fuzz_analysis.py: ten seeds at v and one at 0, where both ends fall between
    resampled IQMs equal to v. scipy's quantile, (1 − g)·a + g·b with a = b = v, rounds the two ends
    an ulp apart on either side of v, the low one above: the ends are put in order."""
    v = 37.18667689313785
    interval = analysis.interval_estimate([0.0] + [v] * 10, seed=0, reps=100, confidence=0.7972515301259182)
    assert interval.low <= interval.high
    ulp = np.spacing(v)
    assert abs(interval.low - v) <= ulp and abs(interval.high - v) <= ulp


def test_interval_bands_names_a_group_of_one_seed():
    frame = tidy_runs()
    one = frame[(frame.group == "b") | (frame.seed == 0)]
    with pytest.raises(ValueError, match=r"^group 'a': needs at least 2 seeds to resample, got 1$"):
        analysis.interval_bands(one, seed=0)
