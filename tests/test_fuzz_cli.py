"""Fuzz cases of the command line's inputs (issue 29): malformed CITATION.cff files given to
``ipmd cite --cff`` and malformed ``IPMD_MEMORY_LIMIT`` values. Each must be one line on stderr
and exit status 2 from the command line, and a ValueError/TypeError from the API, naming the
file (or variable) and the field."""

import copy
import os
from pathlib import Path

import pytest
import yaml

from ipmd._core.citation import bibtex, check_cff, load_cff
from ipmd._core.validate import memory_limit
from ipmd.cli import main

ROOT = Path(__file__).parents[1]


def _root_cff() -> dict:
    return yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))


def _edited(edit):
    """The repository's CITATION.cff with ``edit`` applied (to a deep copy), as YAML text."""
    def text():
        cff = copy.deepcopy(_root_cff())
        edit(cff)
        return yaml.safe_dump(cff, allow_unicode=True, sort_keys=False)
    return text


def _set(path, value):
    """An edit that sets (or, with value ``...``, deletes) the field at ``path`` (keys and indices)."""
    def edit(cff):
        *parents, last = path
        for key in parents:
            cff = cff[key]
        if value is ...:
            del cff[last]
        else:
            cff[last] = value
    return _edited(edit)


def _raw(data: bytes):
    return lambda: data


# (case, the file's text or bytes, the exception the API raises, the field the message names)
MALFORMED = [
    ("no authors", _set(["authors"], ...), ValueError, "authors is missing"),
    ("an empty author list", _set(["authors"], []), ValueError, "authors must list at least one author"),
    ("authors as a string", _set(["authors"], "The ipmd developers"), TypeError, "authors must be a list"),
    ("an author as a string", _set(["authors"], ["The ipmd developers"]), TypeError, "authors[0] must be a mapping"),
    ("an author without a name", _set(["authors"], [{"given-names": "Yitao"}]), ValueError,
     "authors[0] has neither family-names nor name"),
    ("an author's empty name", _set(["authors"], [{"name": " "}]), ValueError, "authors[0].name must not be empty"),
    ("a reference's author as a list", _set(["references", 1, "authors", 1, "family-names"], ["Doan"]), TypeError,
     "references[1].authors[1].family-names must be text"),
    ("preferred-citation as a string", _set(["preferred-citation"], "the thesis"), TypeError,
     "preferred-citation must be a mapping"),
    ("preferred-citation without authors", _set(["preferred-citation", "authors"], ...), ValueError,
     "preferred-citation.authors is missing"),
    ("references as a mapping", _set(["references"], {"a": 1}), TypeError, "references must be a list"),
    ("a reference as a number", _set(["references"], [1]), TypeError, "references[0] must be a mapping"),
    ("a reference without a title", _set(["references", 0, "title"], ...), ValueError,
     "references[0].title is missing"),
    ("year: abc", _set(["year"], "abc"), ValueError, "year must be a year"),
    ("the preferred citation's year: abc", _set(["preferred-citation", "year"], "abc"), ValueError,
     "preferred-citation.year must be a year"),
    ("a reference's year as a list", _set(["references", 1, "year"], [2024]), ValueError,
     "references[1].year must be a year"),
    ("a year as true", _set(["references", 1, "year"], True), ValueError, "references[1].year must be a year"),
    ("date-released not a date", _set(["date-released"], "17 December 2026"), ValueError,
     "date-released must be a date YYYY-MM-DD"),
    ("no year or date at all", _set(["date-released"], ...), ValueError,
     "the software has no year, date-released or date-published"),
    ("the institution as a string", _set(["preferred-citation", "institution"], "Virginia Tech"), TypeError,
     "preferred-citation.institution must be a mapping with a name"),
    ("a publisher without a name", _set(["references", 1, "publisher"], {"city": "x"}), ValueError,
     "references[1].publisher has no name"),
    ("the title as a list", _set(["title"], ["ipmd", "x"]), TypeError, "title must be text"),
    ("the version as a mapping", _set(["version"], {"major": 0}), TypeError, "version must be text"),
    ("the licence as a mapping", _set(["license"], {"spdx": "MIT"}), TypeError, "license must be text"),
    ("a volume as null", _set(["references", 1, "volume"], None), TypeError, "references[1].volume must be text"),
    ("a non-UTF-8 file", _raw("cff-version: 1.2.0\ntitle: caf\xe9\n".encode("latin-1")), ValueError,
     "is not UTF-8 text"),
    ("YAML nested too deeply", _raw(b"[" * 1_000), ValueError, "nested too deeply"),
    ("not YAML", _raw(b"title: [unclosed"), ValueError, "is not YAML"),
    ("a YAML list", _raw(b"- cff-version: 1.2.0\n"), ValueError, "is not a CITATION.cff"),
]


def _write(tmp_path: Path, content) -> Path:
    data = content()
    path = tmp_path / "bad CITATION.cff"  # a space: the message quotes the name
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    return path


@pytest.mark.parametrize("case, content, kind, field", MALFORMED, ids=[case[0] for case in MALFORMED])
def test_a_malformed_citation_is_refused_naming_the_file_and_the_field(case, content, kind, field, tmp_path):
    path = _write(tmp_path, content)
    with pytest.raises(kind) as raised:
        load_cff(path)
    message = str(raised.value)
    assert f"--cff {str(path)!r}" in message and field in message, message


@pytest.mark.parametrize("case, content, kind, field", MALFORMED, ids=[case[0] for case in MALFORMED])
@pytest.mark.parametrize("form", ["bibtex", "cff"])
def test_ipmd_cite_refuses_a_malformed_citation_in_one_line_with_status_2(case, content, kind, field, form, tmp_path,
                                                                         capsys):
    path = _write(tmp_path, content)
    assert main(["cite", "--cff", str(path), "--format", form]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert captured.err.startswith("ipmd: error: ") and str(path) in captured.err and field in captured.err


def test_the_edits_are_of_a_file_that_is_accepted(tmp_path):
    """The cases above edit the repository's CITATION.cff, which is accepted as it is (so each
    refusal is the edit's), also after a round trip through yaml.safe_dump."""
    path = _write(tmp_path, _edited(lambda cff: None))
    assert load_cff(path) == _root_cff()


def test_the_api_names_the_field_without_a_file():
    cff = _root_cff()
    del cff["preferred-citation"]["authors"]
    with pytest.raises(ValueError, match=r"^CITATION.cff: preferred-citation.authors is missing$"):
        bibtex(cff)
    with pytest.raises(TypeError, match="mine.cff: references must be a list"):
        check_cff({**_root_cff(), "references": "none"}, source="mine.cff")
    with pytest.raises(TypeError, match="CITATION.cff must be a mapping"):
        check_cff(["not", "a", "mapping"])  # type: ignore[arg-type]


def test_a_citation_in_the_forms_yaml_allows_is_read(tmp_path, capsys):
    """What YAML and CFF allow besides the repository's own forms: an unquoted date (a
    datetime.date to YAML), a year given as a string, a number as the version, a person with a
    family name only, a licence list. The expected BibTeX is written out by hand."""
    path = tmp_path / "CITATION.cff"
    path.write_text("cff-version: 1.2.0\nmessage: cite it\ntitle: 'Tool: a thing'\nversion: 2.5\n"
                    "license: [MIT, Apache-2.0]\nauthors:\n  - family-names: Émile\n"
                    "date-released: 2021-03-04\nreferences:\n  - type: article\n    title: The first word\n"
                    "    authors:\n      - family-names: Ng\n        given-names: A.\n    year: '1999'\n",
                    encoding="utf-8")
    assert main(["cite", "--cff", str(path)]) == 0
    assert capsys.readouterr().out == (
                    "@software{tool2021,\n  author = {Émile},\n  title = {{Tool: a thing}},\n  version = {2.5},\n"
                    "  license = {MIT and Apache-2.0},\n  year = {2021},\n  date = {2021-03-04}\n}\n\n"
                    "@article{ng1999first,\n  author = {Ng, A.},\n  title = {{The first word}},\n  year = {1999}\n}\n")


@pytest.mark.parametrize("value", ["abc", "1.5e9", "2 GiB", "-1", "0", "0x10"])
def test_a_malformed_memory_limit_names_the_variable(value, monkeypatch):
    monkeypatch.setenv("IPMD_MEMORY_LIMIT", value)
    with pytest.raises(ValueError, match=r"^IPMD_MEMORY_LIMIT must be a positive whole number of bytes") as raised:
        memory_limit()
    assert repr(value) in str(raised.value)


@pytest.mark.parametrize("value, limit", [("4096", 4096), (" 4096\n", 4096), ("2_000_000_000", 2 * 10**9)])
def test_a_memory_limit_is_a_whole_number_of_bytes(value, limit, monkeypatch):
    monkeypatch.setenv("IPMD_MEMORY_LIMIT", value)
    assert memory_limit() == limit


@pytest.mark.parametrize("value", [None, "", "  "])
def test_no_memory_limit_is_the_machines_memory(value, monkeypatch):
    if value is None:
        monkeypatch.delenv("IPMD_MEMORY_LIMIT", raising=False)
    else:
        monkeypatch.setenv("IPMD_MEMORY_LIMIT", value)
    assert memory_limit() == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def test_the_cli_reports_a_malformed_memory_limit_in_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("IPMD_MEMORY_LIMIT", "abc")
    out = tmp_path / "run.csv"
    assert main(["run", "--tasks", "maze:side=8,tasks=2,seed=0", "--iterations", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "IPMD_MEMORY_LIMIT" in err and "'abc'" in err
    assert not out.exists()
