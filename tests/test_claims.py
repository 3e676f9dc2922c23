"""Every number in the README's theory sections comes from a CSV a notebook wrote.

Each claim below names a value in ``paper_figures/*.csv`` and how the README prints it; the test
renders the value and looks for it in the README section. Editing a number in the README, or
changing what the notebooks compute (and so the committed CSVs), makes it fail. A second test
scans the sections for numbers no claim accounts for, so a new number cannot slip in untested.
"""

import re
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).parents[1]
FIGURES = ROOT / "paper_figures"
SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def sci(value: float, digits: int = 3) -> str:
    """4.65 × 10⁷ (``digits`` significant digits)."""
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa} × 10{str(int(exponent)).translate(SUPERSCRIPT)}"


def whole(value: float) -> str:
    """23,839"""
    return f"{round(value):,}"


def fixed(digits: int):
    """0.270; negative values with the README's minus sign, −1.73."""
    return lambda value: f"{value:.{digits}f}".replace("-", "−")


def documented(title: str):
    """The page holding the section ``## title``: the README or a page of docs/."""
    for page in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        if f"\n## {title}" in page.read_text():
            return page
    raise AssertionError(f"no README or docs/ page has a section {title!r}")


def section(title: str) -> str:
    text = documented(title).read_text()
    start = text.index(f"\n## {title}") + 1
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


THEORY = "Theorem 3.6 as code"
ELSE = "What else the thesis gets wrong"
HEADLINE = "Headline findings"  # the README's one table


def theory_claims() -> pd.Series:
    return pd.read_csv(FIGURES / "theory_claims.csv").set_index("claim").value


def checks_table() -> pd.DataFrame:
    return pd.read_csv(FIGURES / "theory_checks.csv")


def search_table() -> pd.DataFrame:
    return pd.read_csv(FIGURES / "theory_search.csv").set_index(["form", "iterate"])


def sample_slope(against: str, method: str, column: str = "slope") -> float:
    table = pd.read_csv(FIGURES / "sample_scaling_slopes.csv")
    rows = table[(table.against == against) & (table.method == method)]
    assert len(rows) == 1, (against, method)
    return float(rows[column].iloc[0])


def _check(problem: str, prefix: str) -> float:
    table = checks_table()
    rows = table[(table.problem == problem) & table.check.str.startswith(prefix)]
    assert len(rows) == 1, (problem, prefix)
    return float(rows["worst slack"].iloc[0])


# (README section, rendered text, value source). The value source is a callable returning the number.
CLAIMS = [
    (THEORY, sci, lambda: theory_claims()["thesis_printed"]),
    (THEORY, sci, lambda: theory_claims()["thesis_repaired"]),
    (THEORY, whole, lambda: theory_claims()["thesis_trivial"]),
    (THEORY, fixed(3), lambda: theory_claims()["thesis_gap0"]),
    (THEORY, fixed(3), lambda: theory_claims()["thesis_error_appendix_step"]),
    (THEORY, fixed(3), lambda: theory_claims()["thesis_error_theorem_step"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["thesis_informative_theorem_3_6"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["thesis_informative_corrected"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["thesis_informative_repaired"]),
    (THEORY, fixed(3), lambda: theory_claims()["two_state_first_error"]),
    (THEORY, whole, lambda: theory_claims()["two_state_k_fail"]),
    (THEORY, whole, lambda: theory_claims()["simplification_small_k_max"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["simplification_large_k"]),
    (THEORY, fixed(1), lambda: theory_claims()["printed_at_1e13"]),
    (THEORY, fixed(1), lambda: theory_claims()["display_at_1e13"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["two_state_simplification_k"]),
    (THEORY, fixed(2), lambda: theory_claims()["negative_gap"]),
    (THEORY, whole, lambda: theory_claims()["negative_gap_k"]),
    (THEORY, fixed(4), lambda: theory_claims()["skewed_plateau"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["skewed_theorem_3_6_below_from"]),
    (THEORY, lambda v: sci(v, 2), lambda: theory_claims()["skewed_corrected_below_from"]),
    (THEORY, fixed(2), lambda: _check("random MDP", "Eq. (3.5) printed")),
    (THEORY, lambda v: sci(v, 2), lambda: _check("thesis tasks", "Eq. (3.5) printed")),
    (THEORY, fixed(3), lambda: _check("step sizes", "Σ α_{t+1}")),
    (THEORY, fixed(2), lambda: _check("step sizes", "Σ α²")),
    (THEORY, fixed(3), lambda: _check("step sizes", "Σ (α")),
    (ELSE, fixed(3), lambda: theory_claims()["f_star_09"]),
    (ELSE, fixed(3), lambda: theory_claims()["common_path_09"]),
    (ELSE, whole, lambda: theory_claims()["path_moves_09"]),
    (ELSE, whole, lambda: theory_claims()["continuing_rho_star_states"]),
    (HEADLINE, fixed(3), lambda: theory_claims()["thesis_error_appendix_step"]),
    (HEADLINE, fixed(3), lambda: theory_claims()["thesis_error_theorem_step"]),
    (HEADLINE, whole, lambda: theory_claims()["two_state_k_fail"]),
    (HEADLINE, sci, lambda: theory_claims()["thesis_printed"]),
    (HEADLINE, whole, lambda: theory_claims()["thesis_trivial"]),
    (HEADLINE, sci, lambda: theory_claims()["thesis_repaired"]),
    (HEADLINE, lambda v: sci(v, 2), lambda: theory_claims()["thesis_informative_repaired"]),
    (HEADLINE, fixed(3), lambda: theory_claims()["common_path_09"]),
    (HEADLINE, fixed(3), lambda: theory_claims()["f_star_09"]),
    (HEADLINE, fixed(2), lambda: sample_slope("1/ε", "MC geometric, 4 rounds")),
    (HEADLINE, fixed(2), lambda: sample_slope("1/ε", "MC geometric, 4 rounds", "low")),
    (HEADLINE, fixed(2), lambda: sample_slope("1/ε", "MC geometric, 4 rounds", "high")),
    (HEADLINE, fixed(2), lambda: sample_slope("1/ε", "bound (sample_complexity)")),
]


def search_claims():
    table = search_table()
    for (form, iterate), row in table.iterrows():
        yield (THEORY, fixed(3), lambda row=row: row.ratio, f"search {form} {iterate}")
        yield (THEORY, whole, lambda row=row: row.k, f"search {form} {iterate} k")


def _rendered():
    for section_title, render, source in CLAIMS:
        yield section_title, render(source())
    for section_title, render, source, _ in search_claims():
        yield section_title, render(source())


@pytest.mark.parametrize("index", range(len(CLAIMS)))
def test_readme_number_matches_its_csv(index):
    section_title, render, source = CLAIMS[index]
    text = render(source())
    assert text in section(section_title), f"README §{section_title} should say {text!r}"


def test_search_table_in_the_readme_matches_theory_search_csv():
    text = section(THEORY)
    table = search_table()
    for (form, iterate), row in table.iterrows():
        line = f"| `{form}` | {iterate} | {row.ratio:.3f} | {whole(row.k)} |"
        assert line in text, f"README search table should have {line!r}"


def test_exponents_and_statuses_in_the_readme():
    claims = theory_claims()
    text = section(THEORY)
    words = {3: "cubic", 4: "quartic"}
    for form in ("theorem_3_6", "corrected", "repaired"):
        exponent = round(claims[f"horizon_exponent_{form}"])
        assert abs(claims[f"horizon_exponent_{form}"] - exponent) < 0.01
        assert f"`{form}` is {words[exponent]}" in text
    assert claims["thesis_rho_star_informative"] == 0 and "f(π) = 0 for *every* π" in text
    moves = {round(claims[f"path_moves_{tag}"]) for tag in ("097", "099")}
    assert moves == {36} and round(claims["path_moves_095"]) == 18 and round(claims["path_hits_09"]) == 3


NUMBER = re.compile(r"(?<![\w.])(\d[\d,]*(?:\.\d+)?(?: × 10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)?)")
# Numbers that are settings or names, not results: equation/lemma numbers, the problem's parameters.
STRUCTURAL = {"0", "1", "2", "3", "4", "5", "6", "7", "0.1", "0.5", "0.9", "0.95", "0.97", "0.99", "0.999", "0.9999",
              "0.4", "0.6", "0.001", "2.1", "2.2", "2.3", "2.5", "3.1", "3.2", "3.3", "3.4", "3.5", "3.6",
              "3.7", "4.1", "4.2", "10", "20", "36", "100", "600", "10¹³", "10⁵", "10⁶", "10¹⁸", "1.5", "2.0",
              "2,000", "95"}  # 2,000: the length of the random-MDP run in notebooks/theory.py; 95: a 95% interval


def test_no_untested_number_in_the_theory_sections():
    rendered = {text for _, text in _rendered()}
    for title in (THEORY, ELSE, HEADLINE):
        text = section(title)
        text = re.sub(r"`[^`]*`", "", text)  # code spans name functions and files
        text = re.sub(r"\([^()]*\.(?:csv|md|py)[^()]*\)", "", text)
        for token in NUMBER.findall(text):
            token = token.rstrip(",")
            assert token in STRUCTURAL or any(token in r for r in rendered), (
                f"README §{title}: {token!r} is not read from a CSV by tests/test_claims.py")


def test_a_changed_number_is_caught(tmp_path, monkeypatch):
    """The test itself can fail: alter one README number and the matching claim no longer holds."""
    page = documented(THEORY)
    readme = page.read_text()
    target = sci(theory_claims()["thesis_printed"])
    assert target in readme
    altered = readme.replace(target, target.replace(target[0], str((int(target[0]) + 1) % 10), 1))
    (tmp_path / "docs").mkdir()
    for other in (ROOT / "README.md", *(ROOT / "docs").glob("*.md")):  # the pages, one of them altered
        copy = tmp_path / other.relative_to(ROOT)
        copy.write_text(altered if other == page else other.read_text())
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    with pytest.raises(AssertionError):
        test_readme_number_matches_its_csv(0)


def test_committed_claims_match_the_code():
    """The cheap claims, recomputed from the package: a change to what the code computes makes
    the committed CSV (and so the README) stale, and this test fail."""
    import math

    import ipmd
    from ipmd import bounds

    claims = theory_claims()
    thesis = ipmd.gridworld.thesis_tasks()
    uniform = ipmd.uniform_policy(thesis)
    gap0 = ipmd.optimal_objective(thesis) - ipmd.objective(thesis, uniform)
    D0 = math.log(4)
    assert claims["thesis_gap0"] == pytest.approx(gap0, rel=1e-10)
    assert claims["thesis_printed"] == pytest.approx(bounds.theorem_3_6(6, 6, 0.99, 600, gap0, D0), rel=1e-10)
    assert claims["thesis_repaired"] == pytest.approx(bounds.repaired(6, 6, 0.99, 600, gap0, D0, r_min=-1), rel=1e-10)
    found = bounds.informative_from(6, 6, 0.99, gap0, D0, r_min=-1, form="repaired")
    assert claims["thesis_informative_repaired"] == found.k
    assert claims["printed_at_1e13"] == pytest.approx(bounds.theorem_3_6(6, 6, 0.99, 10**13, gap0, D0), rel=1e-10)
    k = int(claims["simplification_large_k"])
    assert bounds.theorem_3_6(6, 6, 0.99, k, gap0, D0) < bounds.proof_final(6, 6, 0.99, k, gap0, D0)
    assert bounds.theorem_3_6(6, 6, 0.99, k - 1, gap0, D0) >= bounds.proof_final(6, 6, 0.99, k - 1, gap0, D0)
    assert claims["f_star_09"] == pytest.approx(ipmd.optimal_objective(ipmd.gridworld.thesis_tasks(0.9)), rel=1e-10)
    assert claims["common_path_09"] == pytest.approx(6 * 0.9**35, rel=1e-10)
