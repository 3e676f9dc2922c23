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
