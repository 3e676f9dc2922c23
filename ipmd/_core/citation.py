"""BibTeX from CITATION.cff (``ipmd cite``): the thesis, the software and the other references,
each with a real key (``bai2024sample``, ``ipmd2026``) and year.

cffconvert's own BibTeX export names every entry ``YourReferenceHere`` and exports only the
software, so the command line writes its own, from the same file. The keys are BibTeX's habit:
the first author's family name (or, for the software, its name: the title before the colon),
the year and the title's first word that is not an article or preposition.

The package carries the citation with it, so that ``ipmd cite`` works from an installed wheel
with the core dependencies only (PyYAML is not one of them): :data:`PACKAGED_CFF`, a copy of the
repository's ``CITATION.cff`` (the one source: the copy is held byte for byte to it), and
:data:`PACKAGED_BIBTEX`, what :func:`bibtex` makes of it (held to that by
``tests/test_citation.py``, which says how to regenerate both). Reading any other CITATION.cff
(``ipmd cite --cff FILE``) needs PyYAML. Every malformed field of such a file is refused by
:func:`check_cff` with a ``ValueError``/``TypeError`` naming the file and the field, before any
BibTeX is made.
"""

from __future__ import annotations

import datetime
import re
import unicodedata
from pathlib import Path
from typing import Any

__all__ = ["PACKAGED_CFF", "PACKAGED_BIBTEX", "load_cff", "check_cff", "bibtex", "bibtex_key"]

#: The repository's CITATION.cff as the package ships it (package data; equal to the root file).
PACKAGED_CFF = Path(__file__).with_name("CITATION.cff")
#: ``bibtex(load_cff(PACKAGED_CFF))``, shipped so that printing it needs no YAML parser.
PACKAGED_BIBTEX = Path(__file__).with_name("citation.bib")

#: CFF reference types and the BibTeX entry types they export as (anything else: ``@misc``).
ENTRY_TYPES = {"software": "software", "thesis": "mastersthesis", "conference-paper": "inproceedings",
               "article": "article", "book": "book", "report": "techreport"}
_SKIPPED_WORDS = {"a", "an", "the", "on", "of", "for", "and", "in", "to"}
# Fields printed as they are: text, or a number (YAML reads `volume: 242` and `version: 0.1` as numbers).
_TEXT_FIELDS = ("type", "title", "version", "thesis-type", "department", "collection-title", "volume", "start",
                "end", "doi", "url", "repository-code")


def load_cff(path: str | Path) -> dict[str, Any]:
    """The parsed CITATION.cff at ``path``, checked by :func:`check_cff` (needs PyYAML, in the
    ``dev`` extra).

    Raises ``ValueError`` naming the file when it is missing, not UTF-8, not YAML or not a
    CITATION.cff, and ``ValueError``/``TypeError`` naming the file and the field when a field
    that the BibTeX needs is missing or malformed.
    """
    try:
        import yaml  # type: ignore[import-untyped]  # no stubs in the lock
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("reading CITATION.cff needs PyYAML: pip install pyyaml") from error
    path = Path(path)
    source = f"--cff {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{source} is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(f"{source} is not UTF-8 text (CFF files are UTF-8): byte {error.object[error.start]:#04x} "
                         f"at offset {error.start}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f"{source} is not YAML: {' '.join(str(error).split())}") from None
    except RecursionError:
        raise ValueError(f"{source} is not a CITATION.cff: its YAML is nested too deeply") from None
    if not isinstance(data, dict) or data.get("cff-version") is None or "title" not in data:
        raise ValueError(f"{source} is not a CITATION.cff (no cff-version and title)")
    check_cff(data, source=source)
    return data


def _kind(value: object) -> str:
    return "null" if value is None else type(value).__name__


def _check_text(value: object, field: str, source: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise TypeError(f"{source}: {field} must be text, got {_kind(value)} {value!r}")
    if not str(value).strip():
        raise ValueError(f"{source}: {field} must not be empty")


def _check_year(value: object, field: str, source: str) -> None:
    if isinstance(value, int) and not isinstance(value, bool):
        return
    if isinstance(value, str) and re.fullmatch(r"\s*\d{1,4}\s*", value):
        return
    raise ValueError(f"{source}: {field} must be a year (an integer such as 2024), got {value!r}")


def _check_date(value: object, field: str, source: str) -> None:
    # YAML reads an unquoted 2024-04-05 as a date; CFF asks for the quoted string YYYY-MM-DD.
    if isinstance(value, datetime.date) or isinstance(value, str) and re.match(r"\d{4}-\d{2}-\d{2}$", value):
        return
    raise ValueError(f"{source}: {field} must be a date YYYY-MM-DD, got {value!r}")


def _check_name(value: object, field: str, source: str) -> None:
    """A mapping with a non-empty ``name`` (an institution, a publisher)."""
    if not isinstance(value, dict):
        raise TypeError(f"{source}: {field} must be a mapping with a name, got {_kind(value)} {value!r}")
    if "name" not in value:
        raise ValueError(f"{source}: {field} has no name")
    _check_text(value["name"], f"{field}.name", source)


def _check_authors(authors: object, field: str, source: str) -> None:
    if not isinstance(authors, list):
        raise TypeError(f"{source}: {field} must be a list of persons (family-names, given-names) or entities "
                        f"(name), got {_kind(authors)} {authors!r}")
    if not authors:
        raise ValueError(f"{source}: {field} must list at least one author, got an empty list")
    for i, author in enumerate(authors):
        where = f"{field}[{i}]"
        if not isinstance(author, dict):
            raise TypeError(f"{source}: {where} must be a mapping with family-names or name, "
                            f"got {_kind(author)} {author!r}")
        if author.get("family-names") is None and author.get("name") is None:
            raise ValueError(f"{source}: {where} has neither family-names nor name")
        for key in ("family-names", "given-names", "name"):
            if author.get(key) is not None:
                _check_text(author[key], f"{where}.{key}", source)


def _check_entry(entry: object, field: str, source: str) -> None:
    """One entry (the software, the preferred citation, a reference): every field the BibTeX reads."""
    if not isinstance(entry, dict):
        raise TypeError(f"{source}: {field} must be a mapping (an entry with type, title and authors), "
                        f"got {_kind(entry)} {entry!r}")
    prefix = f"{field}." if field else ""
    for key in ("title", "authors"):
        if key not in entry:
            raise ValueError(f"{source}: {prefix}{key} is missing")
    _check_authors(entry["authors"], f"{prefix}authors", source)
    for key in _TEXT_FIELDS:
        if key in entry:
            _check_text(entry[key], prefix + key, source)
    license_ = entry.get("license")
    if license_ is not None:  # an SPDX identifier, or a list of them
        for i, item in enumerate(license_ if isinstance(license_, list) else [license_]):
            _check_text(item, f"{prefix}license" + (f"[{i}]" if isinstance(license_, list) else ""), source)
    for key in ("institution", "publisher"):
        if key in entry:
            _check_name(entry[key], prefix + key, source)
    if "year" in entry:
        _check_year(entry["year"], f"{prefix}year", source)
    for key in ("date-released", "date-published"):
        if key in entry:
            _check_date(entry[key], prefix + key, source)
    if not {"year", "date-released", "date-published"} & set(entry):
        raise ValueError(f"{source}: {field or 'the software'} has no year, date-released or date-published")


def check_cff(cff: dict[str, Any], *, source: str = "CITATION.cff") -> None:
    """Refuse a CITATION.cff whose fields :func:`bibtex` cannot read, naming ``source`` (the
    file) and the field: ``authors`` (missing: ``ValueError``; not a list: ``TypeError``; empty:
    ``ValueError``), ``preferred-citation.year`` (not a year: ``ValueError``),
    ``references[2]`` (not a mapping: ``TypeError``), and so on. The software's fields are
    the file's top level; ``preferred-citation`` is one entry, ``references`` a list of them."""
    if not isinstance(cff, dict):
        raise TypeError(f"{source} must be a mapping of CITATION.cff fields, got {_kind(cff)}")
    _check_entry({key: value for key, value in cff.items() if key not in ("preferred-citation", "references")},
                 "", source)
    if "preferred-citation" in cff:
        _check_entry(cff["preferred-citation"], "preferred-citation", source)
    references = cff.get("references", [])
    if not isinstance(references, list):
        raise TypeError(f"{source}: references must be a list of entries, got {_kind(references)} {references!r}")
    for i, reference in enumerate(references):
        _check_entry(reference, f"references[{i}]", source)


def _ascii_word(text: str) -> str:
    return re.sub(r"[^a-z0-9]", "", unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode().lower())


def _year(entry: dict[str, Any]) -> int:
    if "year" in entry:
        return int(entry["year"])
    for key in ("date-released", "date-published"):
        if key in entry:
            return int(str(entry[key])[:4])
    raise ValueError(f"{entry.get('title', 'an entry')!r} has no year, date-released or date-published")


def bibtex_key(entry: dict[str, Any]) -> str:
    """``family + year + first word``: ``bai2024sample``; the software: ``name + year``, ``ipmd2026``.

    ``entry`` is one entry of a CITATION.cff that :func:`check_cff` accepts."""
    title = " ".join(str(entry["title"]).split())
    if entry.get("type", "software") == "software":
        return _ascii_word(title.split(":")[0]) + str(_year(entry))
    first = entry["authors"][0]
    family = _ascii_word(str(first.get("family-names") or str(first["name"]).split()[-1]))
    word = next((_ascii_word(w) for w in title.split() if _ascii_word(w) not in _SKIPPED_WORDS | {""}), "")
    return f"{family}{_year(entry)}{word}"


def _escape(text: object) -> str:
    return " ".join(str(text).split()).replace("\\", r"\textbackslash{}").replace("&", r"\&").replace("%", r"\%")


def _authors(authors: list[dict[str, Any]]) -> str:
    names = []
    for author in authors:
        if author.get("family-names") is not None:
            names.append(", ".join(str(part) for part in (author["family-names"], author.get("given-names")) if part))
        else:
            names.append("{" + str(author["name"]) + "}")  # an entity: braced, so BibTeX does not split it
    return " and ".join(_escape(name) for name in names)


def _entry(entry: dict[str, Any]) -> str:
    kind = entry.get("type", "software")
    fields: list[tuple[str, str]] = [("author", _authors(entry["authors"])),
                                     ("title", "{" + _escape(entry["title"]) + "}")]
    if kind == "thesis":
        if "institution" in entry:
            fields.append(("school", _escape(entry["institution"]["name"])))
        fields.append(("type", _escape(entry.get("thesis-type", ""))))
    if kind == "conference-paper":
        fields += [("booktitle", _escape(entry.get("collection-title", "")))]
        if "publisher" in entry:
            fields.append(("publisher", _escape(entry["publisher"]["name"])))
        if "volume" in entry:
            fields.append(("volume", str(entry["volume"])))
        if "start" in entry and "end" in entry:
            fields.append(("pages", f"{entry['start']}--{entry['end']}"))
    if kind == "software":
        fields += [("version", _escape(entry["version"]))] if "version" in entry else []
        if "license" in entry:
            license_ = entry["license"]
            fields.append(("license", _escape(" and ".join(map(str, license_)) if isinstance(license_, list)
                                              else license_)))
    fields.append(("year", str(_year(entry))))
    date = entry.get("date-released") or entry.get("date-published")
    if date:
        fields.append(("date", str(date)))
    for key in ("doi", "url", "repository-code"):
        if key in entry:
            fields.append(("url" if key == "repository-code" else key, str(entry[key])))
    body = ",\n".join(f"  {name} = {{{value}}}" for name, value in fields if value)
    return f"@{ENTRY_TYPES.get(kind, 'misc')}{{{bibtex_key(entry)},\n{body}\n}}\n"


def bibtex(cff: dict[str, Any], *, source: str = "CITATION.cff") -> str:
    """Every entry of ``cff`` as BibTeX: the preferred citation first, then the software, then
    the references, each printed once (a reference that renders as an entry already printed,
    such as the preferred citation again, is left out).

    ``cff`` is checked first (:func:`check_cff`; its errors name ``source`` and the field)."""
    check_cff(cff, source=source)
    software = {key: value for key, value in cff.items() if key not in ("preferred-citation", "references")}
    entries = [cff["preferred-citation"]] if "preferred-citation" in cff else []
    entries.append(software)
    entries += cff.get("references", [])
    texts: list[str] = []
    for entry in entries:
        text = _entry(entry)
        if text not in texts:
            texts.append(text)
    return "\n".join(texts)
