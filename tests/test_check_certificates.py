"""``ipmd.outputs.check_certificates``: the notebooks' check of 0 ≤ error ≤ certificate (issue 31)."""

import math

import numpy as np
import pytest

from ipmd.outputs import CERTIFICATE_SLACK, check_certificates


def test_a_valid_run_is_summarised_by_its_ratios() -> None:
    row = check_certificates("run", [4.0, 2.0, 1.0, 0.0], [8.0, 3.0, 1.0, 0.0], optimum=10.0)
    assert row["run"] == "run" and row["iterates"] == 4 and row["ratios over"] == 3  # the 0 error says nothing
    assert (row["smallest certificate / error"], row["median certificate / error"],
            row["largest certificate / error"]) == (1.0, 1.5, 2.0)
    assert row["largest error"] == 4.0 and row["smallest certificate"] == 0.0


def test_rounding_within_the_allowance_passes_and_beyond_it_fails() -> None:
    f_star = 1e3  # the allowance scales with max(1, |f*|)
    check_certificates("run", [1.0 + 0.5 * CERTIFICATE_SLACK * f_star], [1.0], optimum=f_star)
    check_certificates("run", [-0.5 * CERTIFICATE_SLACK * f_star], [0.0], optimum=-f_star)
    with pytest.raises(AssertionError, match=r"seed 3: an error above its certificate at recorded iterate 1"):
        check_certificates("seed 3", [2.0, 1.0 + 2 * CERTIFICATE_SLACK * f_star], [2.0, 1.0], optimum=f_star)
    with pytest.raises(AssertionError, match=r"an error below 0 .* at recorded iterate 0"):
        check_certificates("run", [-2 * CERTIFICATE_SLACK], [1.0], optimum=0.5)


def test_no_informative_iterate_gives_no_ratio() -> None:
    row = check_certificates("optimal", [0.0, 0.0], [0.0, 1.0], optimum=[1.0, 2.0])
    assert row["ratios over"] == 0 and math.isnan(row["median certificate / error"])


@pytest.mark.parametrize(("error", "certificate", "optimum", "message"), [
    ([], [], 1.0, "error and certificate must be"),
    ([1.0, 2.0], [1.0], 1.0, "error and certificate must be"),
    ([np.nan], [1.0], 1.0, "must be finite"),
    ([1.0], [np.inf], 1.0, "must be finite"),
    ([1.0], [1.0], np.nan, "must be finite"),
])
def test_bad_arrays_are_refused_naming_them(error, certificate, optimum, message) -> None:
    with pytest.raises(ValueError, match=message):
        check_certificates("run", error, certificate, optimum=optimum)


def test_a_sweep_is_checked_over_all_its_runs() -> None:
    import pandas as pd

    from ipmd.outputs import check_sweep_certificates

    runs = pd.DataFrame({"run": ["a", "b"], "optimum": [1.0, 2e3]})
    results = pd.DataFrame({"run": ["a", "a", "b"], "error": [0.5, 0.25, 1.0], "certificate": [1.0, 1.0, 1.0]})
    row = check_sweep_certificates("orders", results, runs)
    assert row["runs"] == 2 and row["iterates"] == 3 and row["largest certificate / error"] == 4.0
    # within b's allowance (10⁻⁹ · 2·10³), beyond a's (10⁻⁹)
    check_sweep_certificates("orders", results.assign(error=[0.5, 0.25, 1.0 + 1e-6]), runs)
    with pytest.raises(AssertionError, match="orders: an error above its certificate at recorded iterate 0"):
        check_sweep_certificates("orders", results.assign(error=[1.0 + 1e-6, 0.25, 1.0]), runs)
    with pytest.raises(ValueError, match="no certificate column; run the sweep with certify = true"):
        check_sweep_certificates("orders", results.drop(columns="certificate"), runs)
    with pytest.raises(ValueError, match="name runs that runs does not hold"):
        check_sweep_certificates("orders", results.assign(run=["a", "a", "c"]), runs)
    # a run without any certificate (a baseline of a mixed sweep) is left out and counted
    mixed = check_sweep_certificates("mixed", results.assign(certificate=[1.0, 1.0, np.nan]), runs)
    assert mixed["runs"] == 1 and mixed["runs without certificates"] == 1 and mixed["iterates"] == 2
    with pytest.raises(ValueError, match="must be finite"):  # a certified run missing one value
        check_sweep_certificates("orders", results.assign(certificate=[1.0, np.nan, 1.0]), runs)
    with pytest.raises(ValueError, match="no run of 'orders' recorded a certificate"):
        check_sweep_certificates("orders", results.assign(certificate=np.nan), runs)


def test_the_committed_certificate_tables_hold_and_say_what_the_docs_say() -> None:
    """paper_figures/*_certificates.csv, written by the notebooks: no error above its certificate
    (the smallest ratio is at least 1 up to the notebooks' rounding allowance), and docs/theory.md's
    paragraph "In the notebooks" quotes their totals."""
    from pathlib import Path

    import pandas as pd

    root = Path(__file__).resolve().parents[1]
    tables = {path.name: pd.read_csv(path) for path in sorted((root / "paper_figures").glob("*_certificates.csv"))}
    assert len(tables) == 7
    rows = pd.concat(tables.values(), ignore_index=True)
    assert (rows["smallest certificate / error"].dropna() >= 1 - 1e-6).all()
    page = " ".join((root / "docs" / "theory.md").read_text(encoding="utf-8").split())
    assert f"Over the {int(rows.iterates.sum()):,} recorded iterates" in page
    assert f"The smallest certificate/error is {rows['smallest certificate / error'].min():.2f}" in page
    medians = rows["median certificate / error"].dropna()
    assert f"between {medians.min():.2f} and {medians.max():.0f}" in page
    largest = rows["largest certificate / error"].max()
    mantissa, exponent = f"{largest:.1e}".split("e")
    superscript = str(int(exponent)).translate(str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
    assert f"The largest is {mantissa} × 10{superscript}" in page
    environments = tables["environments_certificates.csv"]
    family = environments.problem.str.extract(r"^(\w+)")[0]
    ranges = environments.groupby(family)["median certificate / error"].agg(["min", "max"])
    for name, low, high in (("FrozenLake", 1, 0), ("CliffWalking", 1, 1), ("Taxi", 0, 0)):
        quoted = f"{ranges.loc[name, 'min']:.{low}f}–{ranges.loc[name, 'max']:.{high}f} on {name}"
        assert quoted in page, quoted
