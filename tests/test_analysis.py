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
    assert bands["median"].tolist() == [3, 30] and bands["low"].tolist() == [1, 10] and bands["high"].tolist() == [5, 50]
    with pytest.raises(ValueError, match="missing the columns"):
        analysis.spread(frame.drop(columns="seed"))
