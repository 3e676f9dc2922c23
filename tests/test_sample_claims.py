"""The numbers of the sample-complexity section of docs/sampling.md come from the CSVs that
notebooks/sample_scaling.py wrote (paper_figures/sample_scaling*.csv): the tables are rendered
here from the CSVs and must appear in the page as they are; editing a number in the page,
or changing what the notebook computes, makes this fail."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).parents[1]
FIGURES = ROOT / "paper_figures"
SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
SECTION = "Sample complexity, measured"
METHODS = ("MC geometric, 4 rounds", "MC truncated, 2 rounds", "TD (Alg. 2.2)", "actor-critic (Alg. 2.3)")


def section() -> str:
    text = (ROOT / "docs" / "sampling.md").read_text()
    start = text.index(f"## {SECTION}")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def sci(value: float) -> str:
    """1.2 × 10⁶; "not reached" for +inf (the median replicate never got there)."""
    if not np.isfinite(value):
        return "not reached"
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa} × 10{str(int(exponent)).translate(SUPERSCRIPT)}"


def slope_cell(row) -> str:
    if not np.isfinite(row.slope):
        return "–"
    text = f"{row.slope:.2f}".replace("-", "−")
    if np.isfinite(row.low):
        text += f" [{row.low:.2f}, {row.high:.2f}]".replace("-", "−")
    return text


def slopes_table() -> str:
    slopes = pd.read_csv(FIGURES / "sample_scaling_slopes.csv")
    columns = (*METHODS, "bound (sample_complexity)")
    lines = ["| log T against | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for against, group in slopes.groupby("against", sort=False):
        cells = group.set_index("method")
        lines.append(f"| {against} | " + " | ".join(slope_cell(cells.loc[m]) for m in columns) + " |")
    return "\n".join(lines)


def transitions_table() -> str:
    table = pd.read_csv(FIGURES / "sample_scaling.csv")
    best = table[(table.iterate == "best") & (table.dimension == "gamma") & (table.n_tasks == 2)]
    header = ["method", "γ", "T(0.3)", "T(0.1)", "T(0.03)", "bound's T(0.1)"]
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for method in METHODS:
        for gamma in (0.9, 0.99):
            rows = best[(best.method == method) & np.isclose(best.gamma, gamma)].set_index("target")
            cells = [sci(rows.loc[t, "median"]) for t in (0.3, 0.1, 0.03)]
            lines.append(f"| {method} | {gamma:g} | " + " | ".join(cells) + f" | {sci(rows.loc[0.1, 'bound'])} |")
    return "\n".join(lines)


def bound_checks_line() -> str:
    checks = pd.read_csv(FIGURES / "sample_scaling_bound.csv")
    return (f"all {int(checks.runs.sum())} runs held; the largest ratio of the best error to the bound was "
            f"{checks.largest_ratio.max():.1e}, and the bound stayed at least "
            f"{np.floor(checks.smallest_bound_over_trivial.min() * 10) / 10:.1f}× the trivial bound")


def gap_line() -> str:
    """How far the bound's T(ε) lies above the measured median, over the settings both reach."""
    table = pd.read_csv(FIGURES / "sample_scaling.csv")
    rows = table[(table.iterate == "best") & np.isfinite(table["median"]) & np.isfinite(table.bound)]
    ratio = np.log10(rows.bound / rows["median"])
    return (f"the bound's T(ε) is {10 ** (ratio.min() % 1):.0f} × 10{str(int(ratio.min())).translate(SUPERSCRIPT)} "
            f"to {10 ** (ratio.max() % 1):.0f} × 10{str(int(ratio.max())).translate(SUPERSCRIPT)} times the "
            f"measured median, over the {len(rows)} (method, setting, target) cells that both reach")


@pytest.mark.parametrize("render", [slopes_table, transitions_table, bound_checks_line, gap_line])
def test_readme_sample_complexity_numbers_match_the_csvs(render):
    assert " ".join(render().split()) in " ".join(section().split()), \
        f"docs/sampling.md §{SECTION} should contain:\n{render()}"


def test_a_changed_number_is_caught(monkeypatch):
    """The comparison can fail: one slope moved by 0.01 is no longer found in the README."""
    slopes = pd.read_csv(FIGURES / "sample_scaling_slopes.csv")
    finite = slopes.index[np.isfinite(slopes.slope)][0]
    slopes.loc[finite, "slope"] += 0.01
    original = pd.read_csv
    monkeypatch.setattr(pd, "read_csv", lambda path, *a, **k: slopes if Path(path).name ==
                        "sample_scaling_slopes.csv" else original(path, *a, **k))
    assert " ".join(slopes_table().split()) not in " ".join(section().split())
