"""What the README and the docs' pages say about the repository's own files holds (issue 23): every
relative link and image names a file of the repository (one that the sdist ships, as
``tests/test_packaging.py`` checks of every source file), every block marked as a copy of a
committed file matches that file, and the README's test count is the number of tests collected.

A copy is marked by an HTML comment on the line before its fenced block (hidden on GitHub and in the
built site)::

    <!-- snippet: notebooks/sweeps/orders.toml -->

A TOML copy may add comments and must give the same keys and values (it is compared parsed); any
other copy must give the file's lines. Every TOML block on the pages must be such a copy."""

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
# [text](target) and ![alt](target), the target up to a space (a title) or the closing parenthesis
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
# MyST's {figure} and {image} directives name their file on the fence line
DIRECTIVE = re.compile(r"^```\{(?:figure|image)\}\s+(\S+)", re.M)
SNIPPET = re.compile(r"^<!-- snippet: (\S+)[^\n]*-->\n```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)
FENCE = re.compile(r"^```(\w+)[^\n]*\n", re.M)
TEST_COUNT = re.compile(r"\b(\d{1,3}(?:,\d{3})*|\d+) tests took\b")


def _tracked() -> set[str] | None:
    """The files git tracks, or None outside a checkout (an unpacked sdist holds only sources)."""
    if not (ROOT / ".git").exists() or shutil.which("git") is None:
        return None
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return {name for name in listed.decode().split("\0") if name}


def links(page: Path) -> list[str]:
    """The relative targets of the page's links, images and figure directives, without #fragments."""
    text = page.read_text()
    targets = LINK.findall(text) + DIRECTIVE.findall(text)
    relative = [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.I) and not t.startswith("#")]
    return [t.split("#", 1)[0] for t in relative]


def test_the_link_scan_finds_links_images_and_figures(tmp_path):
    page = tmp_path / "page.md"
    page.write_text('See [a](docs/a.md#part), ![b](img/b.png "title"), [c](https://example.org), [d](#here)\n'
                    "and [e](mailto:x@example.org).\n\n```{figure} ../f.png\n:alt: f\n```\n")
    assert links(page) == ["docs/a.md", "img/b.png", "../f.png"]
    assert "paper_figures/figure_4_2.png" in links(ROOT / "README.md")
    assert "docs/theory.md" in links(ROOT / "README.md")


def test_every_relative_link_and_image_names_a_file_of_the_repository():
    tracked = _tracked()
    broken, untracked, count = [], [], 0
    for page in PAGES:
        for target in links(page):
            path = (page.parent / target).resolve()
            count += 1
            if not path.is_relative_to(ROOT) or not path.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
            elif tracked is not None and path.is_file() and path.relative_to(ROOT).as_posix() not in tracked:
                untracked.append(f"{page.relative_to(ROOT)}: {target}")  # there here, gone from a fresh clone
    assert count > 20
    assert broken == [], "links to no file"
    assert untracked == [], "links to a file git does not track"


def test_a_link_to_a_missing_file_is_caught(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("[gone](docs/no_such_page.md)\n")
    assert not (ROOT / links(page)[0]).exists()


def _snippets() -> list[tuple[str, str, str, str]]:
    return [(page.relative_to(ROOT).as_posix(), name, language, body)
            for page in PAGES for name, language, body in SNIPPET.findall(page.read_text())]


def test_every_toml_block_is_a_marked_copy():
    marked = {(page, body) for page, _, language, body in _snippets() if language == "toml"}
    for page in PAGES:
        text = page.read_text()
        for fence in FENCE.finditer(text):
            if fence[1] == "toml":
                body = text[fence.end():text.index("\n```", fence.end()) + 1]
                assert (page.relative_to(ROOT).as_posix(), body) in marked, (
                    f"{page.relative_to(ROOT)}: a TOML block without a snippet marker")
    assert marked  # docs/sweeps.md's orders.toml


SNIPPETS = _snippets()


@pytest.mark.parametrize(("page", "name", "language", "body"), SNIPPETS, ids=[f"{p}:{n}" for p, n, _, _ in SNIPPETS])
def test_every_marked_copy_matches_the_committed_file(page, name, language, body):
    source = (ROOT / name).read_text()
    if language == "toml":
        assert tomllib.loads(body) == tomllib.loads(source), f"{page}'s copy of {name} differs from it"
    else:
        assert body.splitlines() == source.splitlines(), f"{page}'s copy of {name} differs from it"


def test_a_copy_with_a_stale_value_is_caught():
    (page, name, language, body), *_ = [s for s in _snippets() if s[1] == "notebooks/sweeps/orders.toml"]
    stale = body.replace('step = "theorem"', 'step = "thesis"')
    assert stale != body and tomllib.loads(stale) != tomllib.loads((ROOT / name).read_text())


def _collected(request) -> int:
    """The number of tests pytest collects from tests/: this session's, when it collected them all
    (as make test does), else counted by a separate ``pytest --collect-only``."""
    items = request.session.items
    files = {Path(str(item.path)).name for item in items}
    if files >= {path.name for path in (ROOT / "tests").glob("test_*.py")} and not request.config.option.keyword \
            and not request.config.option.markexpr:
        return len(items)
    done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                           str(ROOT / "tests")], cwd=ROOT, capture_output=True, text=True)
    found = re.search(r"^(\d+) tests? collected", done.stdout, re.M)
    assert found, done.stdout[-2000:] + done.stderr[-2000:]
    return int(found[1])


def test_the_readme_states_the_number_of_tests_collected(request):
    (stated,) = TEST_COUNT.findall((ROOT / "README.md").read_text())
    collected = _collected(request)
    assert int(stated.replace(",", "")) == collected, (
        f"the README says {stated} tests; pytest collects {collected:,} (update it with the measured time)")
