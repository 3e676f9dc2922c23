"""BibTeX from CITATION.cff (``ipmd cite``): the thesis, the software and the other references,
each with a real key (``bai2024sample``, ``ipmd2026``) and year.

cffconvert's own BibTeX export names every entry ``YourReferenceHere`` and exports only the
software, so the command line writes its own, from the same file. The keys are BibTeX's habit:
the first author's family name (or, for the software, its name: the title before the colon),
the year and the title's first word that is not an article or preposition.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path
from typing import Any

__all__ = ["load_cff", "bibtex", "bibtex_key"]

#: CFF reference types and the BibTeX entry types they export as (anything else: ``@misc``).
ENTRY_TYPES = {"software": "software", "thesis": "mastersthesis", "conference-paper": "inproceedings",
               "article": "article", "book": "book", "report": "techreport"}
_SKIPPED_WORDS = {"a", "an", "the", "on", "of", "for", "and", "in", "to"}


def load_cff(path: str | Path) -> dict[str, Any]:
    """The parsed CITATION.cff at ``path`` (needs PyYAML, in the ``dev`` extra)."""
    try:
        import yaml  # type: ignore[import-untyped]  # no stubs in the lock
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("reading CITATION.cff needs PyYAML: pip install pyyaml") from error
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--cff {str(path)!r} is not a file")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise ValueError(f"--cff {str(path)!r} is not YAML: {' '.join(str(error).split())}") from None
    if not isinstance(data, dict) or data.get("cff-version") is None or "title" not in data:
        raise ValueError(f"--cff {str(path)!r} is not a CITATION.cff (no cff-version and title)")
    return data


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
    """``family + year + first word``: ``bai2024sample``; the software: ``name + year``, ``ipmd2026``."""
    title = " ".join(str(entry["title"]).split())
    if entry.get("type", "software") == "software":
        return _ascii_word(title.split(":")[0]) + str(_year(entry))
    first = entry["authors"][0]
    family = _ascii_word(first.get("family-names") or first.get("name", "anonymous").split()[-1])
    word = next((_ascii_word(w) for w in title.split() if _ascii_word(w) not in _SKIPPED_WORDS | {""}), "")
    return f"{family}{_year(entry)}{word}"


def _escape(text: str) -> str:
    return " ".join(str(text).split()).replace("\\", r"\textbackslash{}").replace("&", r"\&").replace("%", r"\%")


def _authors(authors: list[dict[str, Any]]) -> str:
    names = []
    for author in authors:
        if "family-names" in author:
            names.append(", ".join(part for part in (author["family-names"], author.get("given-names")) if part))
        else:
            names.append("{" + author["name"] + "}")  # an entity: braced, so BibTeX does not split it
    return " and ".join(_escape(name) for name in names)


def _entry(entry: dict[str, Any]) -> str:
    kind = entry.get("type", "software")
    fields: list[tuple[str, str]] = [("author", _authors(entry["authors"])),
                                     ("title", "{" + _escape(entry["title"]) + "}")]
    if kind == "thesis":
        fields += [("school", _escape(entry["institution"]["name"])), ("type", _escape(entry.get("thesis-type", "")))]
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
        fields += [("license", _escape(entry["license"]))] if "license" in entry else []
    fields.append(("year", str(_year(entry))))
    date = entry.get("date-released") or entry.get("date-published")
    if date:
        fields.append(("date", str(date)))
    for key in ("doi", "url", "repository-code"):
        if key in entry:
            fields.append(("url" if key == "repository-code" else key, str(entry[key])))
    body = ",\n".join(f"  {name} = {{{value}}}" for name, value in fields if value)
    return f"@{ENTRY_TYPES.get(kind, 'misc')}{{{bibtex_key(entry)},\n{body}\n}}\n"


def bibtex(cff: dict[str, Any]) -> str:
    """Every entry of ``cff`` as BibTeX: the preferred citation first, then the software, then
    the references that are not the preferred citation again."""
    software = {key: value for key, value in cff.items() if key not in ("preferred-citation", "references")}
    entries = [cff["preferred-citation"]] if "preferred-citation" in cff else []
    entries.append(software)
    entries += [reference for reference in cff.get("references", []) if reference not in entries]
    return "\n".join(_entry(entry) for entry in entries)
