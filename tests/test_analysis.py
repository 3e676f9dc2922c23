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
    ({"values": [1.0]}, ValueError, "at least 2 seeds"),
    ({"values": [1.0, 2.0, 3.0], "strata": [0, 0, 1]}, ValueError, "at least 2 seeds"),
    ({"values": [1.0, 2.0, 3.0], "strata": [0, 0]}, ValueError, "one label per row"),
    ({"values": ["x", "y"]}, TypeError, "real numbers"),
    ({"values": [1.0, 2.0], "confidence": 1.0}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "confidence": 0.0}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "confidence": 95}, ValueError, "confidence"),
    ({"values": [1.0, 2.0], "reps": 10}, ValueError, "reps"),
    ({"values": [1.0, 2.0], "reps": 1e4}, ValueError, "reps"),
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
