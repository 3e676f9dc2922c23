"""LICENSE and CITATION.cff: present, consistent with pyproject.toml and the package's one version
(ipmd/_core/version.py), and CITATION.cff shaped as the Citation File Format 1.2.0 requires (its
required keys, types and enumerations, checked on the parsed YAML), with the thesis as its
preferred citation."""

import ast
import re
import tomllib
from pathlib import Path

import pytest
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


# The Citation File Format 1.2.0 schema, as cffconvert 2.0.0 bundles it: cffconvert-2.0.0.tar.gz from
# PyPI (sha256 b4379ee415c6637dc9e3e7ba196605cb3cedcea24613e4ea242c607d9e98eb50), its
# cffconvert/schemas/1.2.0/schema.json ($id https://citation-file-format.github.io/1.2.0/schema.json).
SCHEMA = ROOT / "tests" / "data" / "cff-1.2.0.schema.json"
SCHEMA_SHA256 = "0b8d22140da702d766df318dcff3a91af2f39521298dcf36d76315fd99cc169b"


def _schema() -> dict:
    import hashlib
    import json

    assert hashlib.sha256(SCHEMA.read_bytes()).hexdigest() == SCHEMA_SHA256, "the schema file is the one recorded"
    schema = json.loads(SCHEMA.read_text())
    assert schema["$id"] == "https://citation-file-format.github.io/1.2.0/schema.json"
    return schema


def test_citation_validates_against_the_cff_1_2_0_schema():
    """What `cffconvert --validate` checks, with the jsonschema of the lock (cffconvert 2.0.0 pins
    jsonschema < 4, which the lock's Jupyter cannot have)."""
    import jsonschema

    validator = jsonschema.Draft7Validator(_schema(), format_checker=jsonschema.Draft7Validator.FORMAT_CHECKER)
    errors = sorted(validator.iter_errors(_cff()), key=lambda error: list(error.path))
    assert not errors, [f"{list(error.path)}: {error.message}" for error in errors]


def test_the_schema_check_can_fail():
    import jsonschema

    validator = jsonschema.Draft7Validator(_schema())
    for broken in ({**_cff(), "date-released": "17 December 2026"}, {**_cff(), "repository-code": "not a url"},
                   {key: value for key, value in _cff().items() if key != "authors"},
                   {**_cff(), "preferred-citation": {**_cff()["preferred-citation"], "type": "masters-thesis"}}):
        assert list(validator.iter_errors(broken))


def test_cffconvert_validates_it():
    """The real cffconvert 2.0.0, in a virtual environment of its own under build/ (made once, from
    PyPI; skipped when PyPI cannot be reached)."""
    import shutil
    import subprocess
    import sys

    venv = ROOT / "build" / "cffconvert-2.0.0"
    venv.parent.mkdir(parents=True, exist_ok=True)
    cffconvert = venv / "bin" / "cffconvert"
    if not cffconvert.exists():
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True)
        done = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet",
                               "--disable-pip-version-check", "--timeout", "20", "cffconvert==2.0.0"],
                              capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            shutil.rmtree(venv, ignore_errors=True)
            pytest.skip(f"cffconvert 2.0.0 could not be installed from PyPI: {done.stderr.strip()[-300:]}")
    done = subprocess.run([str(cffconvert), "--validate", "-i", str(ROOT / "CITATION.cff")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Citation metadata are valid according to schema version 1.2.0." in done.stdout


def _bibtex_entries(text: str) -> dict:
    """{key: (type, {field: value})} of a BibTeX text, by a parser written here, brace by brace."""
    entries, position = {}, 0
    while (start := text.find("@", position)) >= 0:
        kind, rest = text[start + 1:].split("{", 1)
        key, rest = rest.split(",", 1)
        depth, end = 1, 0
        while depth:
            depth += {"{": 1, "}": -1}.get(rest[end], 0)
            end += 1
        body, fields = rest[:end - 1], {}
        for match in re.finditer(r"(\w+) = \{", body):
            depth, i = 1, match.end()
            while depth:
                depth += {"{": 1, "}": -1}.get(body[i], 0)
                i += 1
            fields[match.group(1)] = body[match.end():i - 1]
        entries[key.strip()] = (kind.strip(), fields)
        position = start + 1 + len(kind) + 1 + len(key) + end
    return entries


def test_ipmd_cite_prints_bibtex_with_real_keys_and_no_placeholder(capsys):
    from ipmd.cli import main

    assert main(["cite"]) == 0
    text = capsys.readouterr().out
    assert "YourReferenceHere" not in text and "None" not in text
    assert text.count("{") == text.count("}")
    entries = _bibtex_entries(text)
    assert list(entries) == ["bai2024sample", "ipmd2026", "bai2024finitetime"]  # the preferred citation first
    kind, thesis = entries["bai2024sample"]
    assert kind == "mastersthesis"
    assert thesis["author"] == "Bai, Yitao" and thesis["title"] == "{" + THESIS + "}"
    assert (thesis["school"], thesis["year"], thesis["type"]) == ("Virginia Tech", "2024", "Master of Science thesis")
    kind, software = entries["ipmd2026"]
    cff = _cff()
    assert kind == "software" and software["author"] == "{The ipmd developers}"
    assert software["version"] == ipmd.__version__ and software["year"] == cff["date-released"][:4]
    assert software["title"] == "{" + cff["title"] + "}" and software["date"] == cff["date-released"]
    kind, paper = entries["bai2024finitetime"]
    assert kind == "inproceedings" and paper["author"] == "Bai, Yitao and Doan, Thinh"
    assert paper["pages"] == "1046--1057" and r"Dynamics \& Control" in paper["booktitle"]
    for key, (_kind, fields) in entries.items():
        assert {"author", "title", "year"} <= set(fields) and all(fields.values()), key


def test_ipmd_cite_cff_prints_the_file_and_refuses_what_is_not_one(tmp_path, capsys):
    from ipmd.cli import main

    assert main(["cite", "--format", "cff"]) == 0
    assert capsys.readouterr().out == (ROOT / "CITATION.cff").read_text()
    for text, message in (("title: [unclosed", "is not YAML"), ("just: a mapping\n", "is not a CITATION.cff")):
        (tmp_path / "bad.cff").write_text(text)
        assert main(["cite", "--cff", str(tmp_path / "bad.cff")]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert main(["cite", "--cff", str(tmp_path / "missing.cff")]) == 2
    assert "is not a file" in capsys.readouterr().err


def test_the_readme_and_the_cli_page_name_ipmd_cite():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Citing"):]
    assert "`ipmd cite`" in section.split("\n## ")[0]
    assert "## `ipmd cite`" in (ROOT / "docs" / "guide" / "cli.md").read_text()


REGENERATE = ("regenerate the package's copies: cp CITATION.cff ipmd/_core/CITATION.cff && .venv/bin/python -c "
              "\"from ipmd._core.citation import *; PACKAGED_BIBTEX.write_text(bibtex(load_cff('CITATION.cff')))\"")


def test_the_package_carries_the_citation_file_unchanged():
    """``ipmd cite --format cff`` from a wheel prints the package's copy: the root file, byte for byte."""
    from ipmd._core.citation import PACKAGED_CFF

    assert PACKAGED_CFF.read_bytes() == (ROOT / "CITATION.cff").read_bytes(), REGENERATE


def test_the_package_carries_the_bibtex_of_the_citation_file():
    """``ipmd cite`` prints the package's BibTeX (no YAML parser in the core dependencies): what
    the root CITATION.cff gives, read here with PyYAML. Its fields are checked against the file
    independently by test_ipmd_cite_prints_bibtex_with_real_keys_and_no_placeholder."""
    from ipmd._core.citation import PACKAGED_BIBTEX, bibtex, load_cff

    assert PACKAGED_BIBTEX.read_text(encoding="utf-8") == bibtex(load_cff(ROOT / "CITATION.cff")), REGENERATE


def test_ipmd_cite_needs_no_yaml_parser(monkeypatch, capsys):
    import sys

    from ipmd.cli import main

    monkeypatch.setitem(sys.modules, "yaml", None)  # import yaml raises ImportError
    assert main(["cite"]) == 0
    assert list(_bibtex_entries(capsys.readouterr().out)) == ["bai2024sample", "ipmd2026", "bai2024finitetime"]
    assert main(["cite", "--format", "cff"]) == 0
    assert capsys.readouterr().out == (ROOT / "CITATION.cff").read_text()
