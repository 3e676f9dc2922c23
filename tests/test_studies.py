"""Every number in the README's study sections ("Scaling", "Aggregated IPMD and the baselines")
comes from a CSV the notebooks wrote: the tables are rebuilt here from the CSVs and must appear
in the README line for line, and no other number may appear in those sections untested."""

import re

import numpy as np
import pandas as pd
import pytest
from test_claims import FIGURES, NUMBER, fixed, sci, section, whole

SCALING = "Scaling: S, N, τ and 1/(1 − γ), measured"
AGGREGATED = "Aggregated IPMD and the baselines"
DIMENSIONS = {"S": "S", "N": "N", "τ": "τ", "1/(1−γ)": "1/(1 − γ)"}
SLOPES = ["k_to_0.01", "k_to_0.001", "theorem_3_6_k_to_0.01", "corrected_k_to_0.01", "repaired_k_to_0.01"]
AGGREGATED_PROBLEMS = ["thesis mazes", "thesis mazes, continuing", "random maze, S = 1,024",
                       "GARNET, S = 200", "random maze, S = 10,000, ρ uniform", "GARNET, S = 10,000",
                       "random maze, S = 99,856, ρ uniform", "GARNET, S = 100,000"]
AGGREGATED_METHODS = ["IPMD, α = 2/√(k+τ+1) (Theorem 3.6)", "IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)",
                      "IPMD, α = 6 = N·1 (constant)", "IPMD, α = 0.6 = N·0.1 (constant, tuned)",
                      "aggregated IPMD, α = 1", "aggregated IPMD, α = 10 (tuned)", "aggregated IPMD, α = γ^(−k/N)",
                      "PMD, α = 1/√(k+1)", "PMD, α = γ^(−k) (Xiao 2022)", "PMD, adaptive (Johnson et al. 2023)",
                      "federated NPG, α = 1, ring", "federated NPG, α = 1, complete"]
# the constant-step lines, cyclic against i.i.d. random order (aggregated_random.csv)
CONSTANT_METHODS = ["aggregated IPMD, α = 1", "IPMD, α = 6 = N·1 (constant)", "aggregated IPMD, α = 10 (tuned)",
                    "IPMD, α = 0.6 = N·0.1 (constant, tuned)"]
SMALL_PROBLEMS = AGGREGATED_PROBLEMS[:4]
# the tuning runs the README names: (method, step) in aggregated_tuning.csv
TUNING = {"IPMD, α = 0.6": ("ipmd", "constant:0.6"), "IPMD, α = 6": ("ipmd", "constant:6"),
          "aggregated IPMD, α = 10": ("aggregated_ipmd", "constant:10"),
          "aggregated IPMD, α = 1": ("aggregated_ipmd", "constant:1")}


def scaling() -> pd.DataFrame:
    return pd.read_csv(FIGURES / "scaling.csv")


def exponents() -> pd.DataFrame:
    return pd.read_csv(FIGURES / "scaling_exponents.csv")


def cell(value, render) -> str:
    return "—" if not np.isfinite(value) else render(value)


def slope_lines() -> list[str]:
    table = exponents().set_index(["dimension", "column"]).slope
    lines = []
    for key, name in DIMENSIONS.items():
        cells = [cell(table.get((key, column), np.nan), fixed(2)) for column in SLOPES]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def iteration_lines() -> list[str]:
    table = scaling()
    lines = []
    for key, name in DIMENSIONS.items():
        rows = table[table.dimension == key]
        xs = ", ".join(whole(x) if x >= 1000 else f"{x:g}" for x in rows.x)
        ones = ", ".join(cell(v, whole) for v in rows["k_to_0.01"])
        tenths = ", ".join(cell(v, whole) for v in rows["k_to_0.001"])
        lines.append(f"| {name} | {xs} | {ones} | {tenths} |")
    return lines


def largest() -> dict:
    curves = pd.read_csv(FIGURES / "scaling_curves.csv")
    largest = curves[curves.n_states == curves.n_states.max()].sort_values("k")
    sizes = scaling()[scaling().dimension == "S"].set_index("x")
    return {"states": whole(largest.n_states.iloc[0]), "iterations": whole(largest.k.iloc[-1]),
            "error": sci(largest.relative_error.iloc[-1], 2),
            "seconds": f"{sizes.seconds_per_iteration.iloc[-1]:.1f}",
            "time_slope": fixed(2)(exponents().set_index(["dimension", "column"])
                                   .slope[("S", "seconds_per_iteration")])}


def relative(value: float) -> str:
    """sci(value, 2), and "< 10⁻¹⁵" at the level of rounding (where it may even be negative)."""
    return "< 10⁻¹⁵" if value < 1e-15 else sci(value, 2)


def aggregated_lines() -> list[str]:
    table = pd.read_csv(FIGURES / "aggregated_methods.csv").set_index(["method", "problem"]).relative_error
    lines = []
    for method in AGGREGATED_METHODS:
        cells = [cell(table.get((method, problem), np.nan), relative) for problem in AGGREGATED_PROBLEMS]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return lines


def rate_lines() -> list[str]:
    rates = pd.read_csv(FIGURES / "aggregated_rates.csv")
    medians = rates.groupby(["gamma", "order", "n_tasks"]).factor_per_pass.median()
    lines = []
    for gamma in sorted(rates.gamma.unique()):
        for order in ("cyclic", "shuffled", "random"):
            cells = [cell(medians.get((gamma, order, n), np.nan), fixed(3)) for n in sorted(rates.n_tasks.unique())]
            lines.append(f"| {gamma:g} | {order} | " + " | ".join(cells) + " |")
    return lines


def random_lines() -> list[str]:
    """| method | order | cells per small problem |: the relative error after 6,000 evaluations and the
    factor per pass, cyclic (the one run of aggregated_methods) and random (median over seeds)."""
    table = pd.read_csv(FIGURES / "aggregated_random.csv")
    grouped = table.groupby(["method", "problem"])
    medians = grouped[["relative_error", "factor_per_pass"]].median()
    cyclic = grouped[["cyclic_relative_error", "cyclic_factor_per_pass"]].first()
    lines = []
    for method in CONSTANT_METHODS:
        for order, (error, factor) in [("cyclic", ("cyclic_relative_error", "cyclic_factor_per_pass")),
                                       ("random", ("relative_error", "factor_per_pass"))]:
            source = cyclic if order == "cyclic" else medians
            cells = [f"{cell(source[error].get((method, p), np.nan), relative)} "
                     f"({cell(source[factor].get((method, p), np.nan), fixed(3))})" for p in SMALL_PROBLEMS]
            lines.append(f"| {method} | {order} | " + " | ".join(cells) + " |")
    return lines


def random_worst() -> dict:
    """The largest relative error over the random-order seeds, per (method, problem), as sci(·, 2)."""
    table = pd.read_csv(FIGURES / "aggregated_random.csv")
    return {key: relative(value) for key, value in table.groupby(["method", "problem"]).relative_error.max().items()}


def tuning_values() -> dict:
    table = pd.read_csv(FIGURES / "aggregated_tuning.csv").set_index(["method", "step"])
    return {name: relative(table.relative_error[key]) for name, key in TUNING.items()}


def sampled_error(value: float) -> str:
    """An error as the README gives it: 0.248; 5.8 × 10⁻³ below 0.01; 0 for an exact 0."""
    if value == 0:
        return "0"
    return fixed(3)(value) if value >= 0.01 else sci(value, 2)


def sampled_values() -> dict:
    """Per method, the IQM of the error over the seeds after the last iteration and its 95% CI,
    "0.248 [0.181, 0.322]" (aggregated_sampled.csv's iqm, ci_low and ci_high)."""
    bands = pd.read_csv(FIGURES / "aggregated_sampled.csv")
    last = bands[bands.x == bands.groupby("group").x.transform("max")].set_index("group")
    return {group: f"{sampled_error(row['iqm'])} [{sampled_error(row['ci_low'])}, {sampled_error(row['ci_high'])}]"
            for group, row in last.iterrows()}


def checks_passed() -> tuple[int, int]:
    checks = pd.read_csv(FIGURES / "aggregated_checks.csv")
    return int(checks.passed.sum()), len(checks)


def rendered(title: str) -> list[str]:
    if title == SCALING:
        return slope_lines() + iteration_lines() + list(largest().values())
    passed, total = checks_passed()
    return (aggregated_lines() + rate_lines() + random_lines() + list(sampled_values().values())
            + list(tuning_values().values()) + list(random_worst().values()) + [whole(passed), whole(total)])


def test_scaling_tables_match_the_csvs():
    text = section(SCALING)
    for line in slope_lines() + iteration_lines():
        assert line in text, f"README §{SCALING} should have {line!r}"


def test_the_largest_run_matches_its_csv():
    text = section(SCALING)
    for name, value in largest().items():
        assert value in text, f"README §{SCALING}: {name} should read {value!r}"


def test_aggregated_tables_match_the_csvs():
    text = section(AGGREGATED)
    for line in aggregated_lines() + rate_lines() + random_lines():
        assert line in text, f"README §{AGGREGATED} should have {line!r}"


def test_sampled_results_and_checks_match_the_csvs():
    text = section(AGGREGATED)
    for group, value in sampled_values().items():
        assert f"{group}: {value}" in text, f"README §{AGGREGATED} should say {group}: {value}"
    passed, total = checks_passed()
    assert f"{passed} of {total} pass checks" in text


def test_the_tuning_and_its_outcome_match_the_csvs():
    """The steps the README calls tuned are the tuning sweep's argmin per method, and its errors are
    the CSV's; the README's claim that no IPMD step reaches 10⁻¹⁰ on the tuning problem holds."""
    text = section(AGGREGATED)
    table = pd.read_csv(FIGURES / "aggregated_tuning.csv")
    best = table.loc[table.groupby("method").relative_error.idxmin()].set_index("method").step
    assert best.to_dict() == {"ipmd": TUNING["IPMD, α = 0.6"][1],
                              "aggregated_ipmd": TUNING["aggregated IPMD, α = 10"][1]}
    for name, value in tuning_values().items():
        assert f"{name}: {value}" in text, f"README §{AGGREGATED} should say {name}: {value}"
    assert table[table.method == "ipmd"]["k_to_1e-10"].isna().all()
    assert "no step of plain IPMD gets below 10⁻¹⁰" in text


def test_the_exponents_are_the_slopes_of_the_medians():
    """scaling_exponents.csv is the least-squares slope of scaling.csv's finite medians."""
    table, slopes = scaling(), exponents().set_index(["dimension", "column"]).slope
    for (dimension, column), value in slopes.items():
        rows = table[(table.dimension == dimension) & np.isfinite(table[column])]
        if len(rows) < 2:
            assert np.isnan(value)
            continue
        x, y = np.log(rows.x.to_numpy(float)), np.log(rows[column].to_numpy(float))
        expected = ((x - x.mean()) * (y - y.mean())).sum() / ((x - x.mean()) ** 2).sum()
        assert value == pytest.approx(expected, rel=1e-9, abs=1e-12), (dimension, column)


# Settings, not results: the study's parameters as the specs state them.
STRUCTURAL = {"0", "1", "2", "3", "4", "5", "6", "10", "16", "100", "200", "0.1", "0.3", "0.9", "0.99", "0.15", "1%",
              "0.1%", "10²", "10⁴", "10⁵", "10⁶", "3.1", "3.2", "3.6", "2.1", "2.2", "600", "1,000", "6,000",
              "8,000", "1,500", "20,000", "100,000", "2021", "2023", "2024", "2022", "2007", "2012", "10⁻¹⁰", "10⁻²",
              "25",
              "0.8", "0.95", "0.98", "0.995", "12", "24", "48", "96", "32", "64", "8", "316", "1,024", "99,856",
              "10,000", "1,000,000", "2τ", "2.3", "10⁻¹⁵", "10⁻¹²", "10³", "1000", "60", "3,000", "90", "1.8"}


@pytest.mark.parametrize("title", [SCALING, AGGREGATED])
def test_no_untested_number_in_the_study_sections(title):
    numbers = rendered(title)
    text = section(title)
    text = re.sub(r"`[^`]*`", "", text)
    text = re.sub(r"\([^()]*\.(?:csv|md|py|toml)[^()]*\)", "", text)
    for token in NUMBER.findall(text):
        token = token.rstrip(",")
        assert token in STRUCTURAL or any(token in r for r in numbers), (
            f"README §{title}: {token!r} is not read from a CSV by tests/test_studies.py")


def test_the_sampled_claims_hold_in_the_csv():
    """What the README says of the intervals: IPMD with Appendix A's step ends above every constant
    step (its interval above all of theirs), and each pair of IPMD with Nα and aggregated IPMD with
    α has overlapping intervals."""
    bands = pd.read_csv(FIGURES / "aggregated_sampled.csv")
    last = bands[bands.x == bands.groupby("group").x.transform("max")].set_index("group")
    appendix = "IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)"
    assert last.loc[appendix, "ci_low"] > last.drop(appendix).ci_high.max()
    for alpha, n_alpha in (("0.1", "0.6 = N·0.1 (constant, tuned)"), ("0.3", "1.8 = N·0.3 (constant)"),
                           ("1", "6 = N·1 (constant)")):
        ipmd, aggregated = last.loc[f"IPMD, α = {n_alpha}"], last.loc[f"aggregated IPMD, α = {alpha}"]
        assert ipmd.ci_low <= aggregated.ci_high and aggregated.ci_low <= ipmd.ci_high, alpha
    assert ((last.ci_low <= last.iqm) & (last.iqm <= last.ci_high)).all()
