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


# docs/sampling.md, "Learning from samples": the sample-complexity table of
# notebooks/sample_complexity.py (paper_figures/sample_complexity.csv), IQM [95% CI] over seeds.

COMPLEXITY_SECTION = "Learning from samples (`ipmd.sampling`)"
#: (γ, the CSV's method) → the page's label of the row
COMPLEXITY_ROWS = {
    (0.9, "MC geometric, 8k/estimate"): "MC geometric, 8k budget per estimate, 3,000 its",
    (0.9, "MC geometric, 40k/estimate"): "MC geometric, 40k budget per estimate",
    (0.9, "MC truncated H=40, 16k/estimate"): "MC truncated H = 40, 16k per estimate",
    (0.9, "TD (Alg. 2.2), 20k/estimate"): "TD (Alg. 2.2), 20k per estimate, 1,000 its",
    (0.9, "actor-critic (Alg. 2.3, ε = 0.3)"): "actor-critic (Alg. 2.3), ε = 0.3",
    (0.99, "MC geometric, 80k/estimate"): "MC geometric, 80k budget per estimate, 600 its",
    (0.99, "MC geometric, 320k/estimate"): "MC geometric, 320k budget per estimate",
    (0.99, "TD (Alg. 2.2), 20k/estimate"): "TD (Alg. 2.2), 20k per estimate, 300 its",
}


def complexity_section() -> str:
    text = (ROOT / "docs" / "sampling.md").read_text()
    start = text.index(f"## {COMPLEXITY_SECTION}")
    return text[start:text.find("\n## ", start + 1)]


def error(value: float) -> str:
    """As the page rounds errors: three decimals below 1, three significant digits above; – for NaN."""
    if not np.isfinite(value):
        return "–"
    return f"{value:.3f}" if abs(value) < 1 else f"{value:.3g}"


def complexity_table() -> pd.DataFrame:
    table = pd.read_csv(FIGURES / "sample_complexity.csv")
    return table.set_index([table.gamma.round(2), table.method])


def complexity_lines() -> list[str]:
    table = complexity_table()
    lines = []
    for (gamma, method), label in COMPLEXITY_ROWS.items():
        row = table.loc[(gamma, method)]
        reached = row["transitions to target (IQM)"]
        target = "not reached" if not np.isfinite(reached) else f"{sci(reached)} to {row['target error']:g}"
        lines.append(f"| {gamma:g} | {label} | {sci(row.transitions)} | {error(row['IQM final error'])} "
                     f"[{error(row['IQM 95% CI low'])}, {error(row['IQM 95% CI high'])}] | "
                     f"{error(row['exact-Q error at the same k'])} | {target} |")
    return lines


def complexity_prose() -> list[str]:
    """The fitted slopes of the IQM curves, the medians set against an earlier version's, and the
    interval that the earlier median of the 320k run lies outside."""
    table = complexity_table()
    slope = "slope of log IQM error vs log transitions (last 2/3)"
    mc = [(0.9, "MC geometric, 8k/estimate"), (0.9, "MC geometric, 40k/estimate"),
          (0.9, "MC truncated H=40, 16k/estimate")]
    slopes = [f"{table.loc[key, slope]:.2f}".replace("-", "−") for key in mc]
    medians = [error(table.loc[key, "median final error"]) for key in
               [(0.9, "MC geometric, 8k/estimate"), (0.99, "MC geometric, 320k/estimate")]]
    wide = table.loc[(0.99, "MC geometric, 320k/estimate")]
    return [f"fitted slopes of the IQM {slopes[0]}, {slopes[1]} and {slopes[2]} for the three Monte Carlo runs",
            f"against medians of {medians[0]} and {medians[1]} here",
            f"outside the IQM's [{error(wide['IQM 95% CI low'])}, {error(wide['IQM 95% CI high'])}]"]


@pytest.mark.parametrize("render", [complexity_lines, complexity_prose])
def test_sample_complexity_table_and_prose_match_the_csv(render):
    text = " ".join(complexity_section().split())
    for line in render():
        assert " ".join(line.split()) in text, f"docs/sampling.md §{COMPLEXITY_SECTION} should contain {line!r}"


def test_the_interval_ends_bracket_the_iqm_in_the_csv():
    table = complexity_table()
    assert len(table) == len(COMPLEXITY_ROWS) and set(COMPLEXITY_ROWS) == set(table.index)
    assert (table["IQM 95% CI low"] <= table["IQM final error"]).all()
    assert (table["IQM final error"] <= table["IQM 95% CI high"]).all()
    assert (table.seeds >= 10).all()


def test_a_changed_interval_is_caught(monkeypatch):
    """One interval end moved by 0.01 is no longer found in the page."""
    table = pd.read_csv(FIGURES / "sample_complexity.csv")
    table.loc[0, "IQM 95% CI high"] += 0.01
    original = pd.read_csv
    monkeypatch.setattr(pd, "read_csv", lambda path, *a, **k: table if Path(path).name ==
                        "sample_complexity.csv" else original(path, *a, **k))
    text = " ".join(complexity_section().split())
    assert not all(" ".join(line.split()) in text for line in complexity_lines())
