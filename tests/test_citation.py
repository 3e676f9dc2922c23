"""LICENSE and CITATION.cff: present, consistent with pyproject.toml and the package's one version
(ipmd/_core/version.py), and CITATION.cff shaped as the Citation File Format 1.2.0 requires (its
required keys, types and enumerations, checked on the parsed YAML), with the thesis as its
preferred citation."""

import ast
import re
import tomllib
from pathlib import Path

import yaml

import ipmd

ROOT = Path(__file__).parents[1]
THESIS = "Sample Complexity of Incremental Policy Gradient Methods for Solving Multi-Task Reinforcement Learning"
PAPER = "Finite-time complexity of incremental policy gradient methods for solving multi-task reinforcement learning"
# CFF 1.2.0, definitions.reference.type (an excerpt: the types a citation of this project uses or may use).
REFERENCE_TYPES = {"article", "book", "conference", "conference-paper", "data", "generic", "proceedings",
                   "report", "software", "software-code", "thesis", "website"}
DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


def _cff() -> dict:
    return yaml.safe_load((ROOT / "CITATION.cff").read_text())


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _version_source() -> str:
    """The string assigned to ``__version__`` in ipmd/_core/version.py, read as setuptools' ``attr:``
    reads it (statically, from the module's syntax tree), independently of importing ipmd."""
    tree = ast.parse((ROOT / "ipmd" / "_core" / "version.py").read_text())
    values = [node.value.value for node in tree.body if isinstance(node, ast.Assign)
              and [getattr(target, "id", None) for target in node.targets] == ["__version__"]]
    assert len(values) == 1 and isinstance(values[0], str), "one __version__ = '…' in ipmd/_core/version.py"
    return values[0]


def _check_authors(authors, where):
    assert isinstance(authors, list) and authors, f"{where}: authors must be a non-empty list"
    for author in authors:
        assert isinstance(author, dict), where
        person = {"family-names", "given-names"} & set(author)
        assert person or isinstance(author.get("name"), str), f"{where}: a person or an entity with a name"
        assert all(isinstance(value, str) and value for value in author.values() if not isinstance(value, dict)), where


def test_the_license_is_mit_as_pyproject_says():
    text = (ROOT / "LICENSE").read_text()
    assert text.splitlines()[0] == "MIT License"
    assert "Copyright (c) 2026 The ipmd developers" in text
    assert "THE SOFTWARE IS PROVIDED \"AS IS\"" in text
    project = _pyproject()["project"]
    # PEP 639: an SPDX expression and the licence file, and no License :: classifier beside them.
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert not [c for c in project["classifiers"] if c.startswith("License ::")]


def test_citation_has_the_required_keys_of_cff_1_2_0():
    cff = _cff()
    assert {"cff-version", "message", "title", "authors"} <= set(cff)
    assert cff["cff-version"] == "1.2.0"
    assert isinstance(cff["message"], str) and cff["message"].strip()
    assert isinstance(cff["title"], str) and cff["title"].strip()
    assert cff.get("type", "software") in {"software", "dataset"}
    _check_authors(cff["authors"], "software")
    for key in ("version", "license", "abstract", "date-released"):
        assert isinstance(cff[key], str), key
    assert DATE.match(cff["date-released"]), "date-released is YYYY-MM-DD"


def test_the_version_has_one_source():
    project = _pyproject()
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "ipmd._core.version.__version__"}
    assert ipmd.__version__ == _version_source()
    assert re.fullmatch(r"\d+\.\d+\.\d+", ipmd.__version__)


def test_citation_agrees_with_the_package():
    cff, project = _cff(), _pyproject()["project"]
    assert cff["version"] == _version_source() == ipmd.__version__
    assert cff["license"] == "MIT"
    assert cff["authors"] == [{"name": "The ipmd developers"}]
    assert project["authors"] == [{"name": author["name"]} for author in cff["authors"]]
    assert project["keywords"] == cff["keywords"]
    assert "repository-code" not in cff and "urls" not in project  # no project URL exists yet


def test_the_preferred_citation_is_the_thesis():
    cff = _cff()
    preferred = cff["preferred-citation"]
    assert {"type", "title", "authors"} <= set(preferred)
    assert preferred["type"] == "thesis" and preferred["type"] in REFERENCE_TYPES
    _check_authors(preferred["authors"], "preferred-citation")
    assert preferred["authors"] == [{"family-names": "Bai", "given-names": "Yitao"}]
    assert " ".join(preferred["title"].split()) == THESIS
    assert preferred["institution"] == {"name": "Virginia Tech"} and preferred["year"] == 2024
    assert preferred["thesis-type"] == "Master of Science thesis"
    # The README's "Citing, licence" section gives the same reference.
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"Yitao Bai, *{THESIS}*, Master of Science thesis, Virginia Tech, 2024" in readme
    # The same entry as the thesis under references, field for field.
    assert preferred == next(reference for reference in cff["references"] if reference["type"] == "thesis")
    assert "doi" not in preferred


def test_citation_cites_the_thesis_and_its_paper():
    references = _cff()["references"]
    for reference in references:
        assert {"type", "title", "authors"} <= set(reference), reference.get("title")
        assert reference["type"] in REFERENCE_TYPES
        _check_authors(reference["authors"], reference["title"])
        assert isinstance(reference["year"], int) and 2000 < reference["year"] < 2100
        assert reference["url"].startswith("https://")
        for key in ("date-published", "date-released"):
            if key in reference:
                assert isinstance(reference[key], str) and DATE.match(reference[key]), key
    by_type = {reference["type"]: reference for reference in references}
    thesis, paper = by_type["thesis"], by_type["conference-paper"]
    assert " ".join(thesis["title"].split()) == THESIS
    assert THESIS in (ROOT / "README.md").read_text().replace("\n", " ")
    assert thesis["institution"] == {"name": "Virginia Tech"} and thesis["year"] == 2024
    assert thesis["authors"] == [{"family-names": "Bai", "given-names": "Yitao"}]
    assert " ".join(paper["title"].split()) == PAPER
    assert [author["family-names"] for author in paper["authors"]] == ["Bai", "Doan"]
    assert "Learning for Dynamics & Control" in paper["collection-title"] and paper["volume"] == 242
    assert (paper["start"], paper["end"], paper["year"]) == (1046, 1057, 2024)
