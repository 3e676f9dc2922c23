"""The documentation site (``make docs``): it builds strictly and offline, its key pages are there,
every notebook is rendered with its committed figure, and its API reference holds every public
name (every name in the ``__all__`` of every public module).

The site is built once per test session (once per xdist run, whichever worker gets there first)
with the options of the Makefile's ``docs`` recipe, read from the Makefile, into a temporary
directory.
"""

from __future__ import annotations

import fcntl
import importlib
import io
import os
import pkgutil
import posixpath
import re
import runpy
import shlex
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: Pages every build must have (besides one per notebook and the pages of docs/*.md).
KEY_PAGES = (
    "index.html", "guide/quickstart.html", "guide/index.html", "guide/problems.html", "guide/solvers.html",
    "guide/theory.html", "guide/cli.html", "guide/layout.html", "findings/index.html", "notebooks/index.html",
    "api/index.html", "contributing/index.html", "objects.inv",
)


def makefile_sphinx_options() -> list[str]:
    """The sphinx-build options of the Makefile's ``docs`` recipe (its source and output excluded)."""
    recipe = re.search(r"^docs:.*\n((?:\t.*\n)+)", (ROOT / "Makefile").read_text(), re.MULTILINE)
    assert recipe, "the Makefile has no docs target"
    line = next(line for line in recipe.group(1).splitlines() if "-m sphinx" in line)
    words = shlex.split(line.split("-m sphinx", 1)[1])
    assert words[-2:] == ["docs", "build/docs"], words
    return words[:-2]


def build_site(out: Path) -> tuple[subprocess.CompletedProcess, float]:
    options = makefile_sphinx_options()
    if "-d" in options:  # the doctrees beside the output, not in the checkout's build/
        options[options.index("-d") + 1] = str(out / "doctrees")
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "sphinx", *options, str(DOCS), str(out / "html")],
                            cwd=ROOT, capture_output=True, text=True, timeout=600)
    return result, time.perf_counter() - start


@pytest.fixture(scope="session")
def site(tmp_path_factory) -> dict:
    """The built site: ``html`` (its directory), ``returncode``, ``output`` and ``seconds``.

    Under xdist the workers share one build: the first builds under a lock in the run's common
    temporary directory, the others read its result.
    """
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = tmp_path_factory.getbasetemp().parent / "docs-site"
    else:
        shared = tmp_path_factory.mktemp("docs-site")
    shared.mkdir(exist_ok=True)
    with open(shared / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        status = shared / "returncode"
        if not status.exists():
            result, seconds = build_site(shared)
            (shared / "output").write_text(result.stdout + result.stderr)
            (shared / "seconds").write_text(f"{seconds:.1f}")
            status.write_text(str(result.returncode))
    return {"html": shared / "html", "returncode": int(status.read_text()),
            "output": (shared / "output").read_text(), "seconds": float((shared / "seconds").read_text())}


def test_makefile_builds_strictly_and_offline():
    """make docs turns warnings into errors (-W), reports all of them (--keep-going), resolves every
    cross-reference (-n), builds from scratch (-E); conf.py fetches nothing."""
    options = makefile_sphinx_options()
    for option in ("-W", "--keep-going", "-n", "-E"):
        assert option in options
    conf = runpy.run_path(str(DOCS / "conf.py"))
    assert "sphinx.ext.intersphinx" not in conf["extensions"]
    assert conf["nb_execution_mode"] == "off"  # the notebooks are not executed: their outputs are attached


def test_site_builds_strictly(site):
    assert site["returncode"] == 0, f"sphinx-build failed:\n{site['output']}"
    html = site["html"]
    missing = [page for page in KEY_PAGES if not (html / page).is_file()]
    assert not missing, missing
    for page in sorted(DOCS.glob("*.md")):  # the measured pages the README links to
        assert (html / page.with_suffix(".html").name).is_file(), page.name
    print(f"docs built in {site['seconds']} s")


def test_every_notebook_is_rendered_with_its_figures(site):
    """One page per jupytext source; each shows the committed PNG of every save_figure call and a
    preview of the CSV of every save_table call, and says that the outputs are the committed ones."""
    html = site["html"]
    sources = sorted((ROOT / "notebooks").glob("*.py"))
    assert sources
    for source in sources:
        page = (html / "notebooks" / f"{source.stem}.html").read_text()
        text = source.read_text()
        figures = re.findall(r"save_figure\([^\n]*?,\s*\"([\w-]+)\"\)", text)
        tables = re.findall(r"save_table\([^\n]*,\s*\"([\w-]+)\"\)", text)
        assert figures or tables, source.name
        assert page.count("<img") >= len(figures), source.name
        for table in tables:
            assert f"paper_figures/{table}.csv" in page, (source.name, table)
        words = " ".join(re.sub(r"<[^>]+>", " ", page).split())
        assert "without executing it" in words and "make figures" in words, source.name


def test_findings_show_every_committed_figure(site):
    page = (site["html"] / "findings" / "index.html").read_text()
    for png in sorted((ROOT / "paper_figures").glob("*.png")):
        assert f"_images/{png.name}" in page, png.name


# --- the API reference ------------------------------------------------------------------------

def public_modules() -> list[types.ModuleType]:
    """ipmd and every module and package below it whose dotted name has no part starting with _."""
    import ipmd

    names = {info.name for info in pkgutil.walk_packages(ipmd.__path__, "ipmd.")}
    names = sorted(name for name in names if not any(part.startswith("_") for part in name.split(".")))
    return [ipmd, *(importlib.import_module(name) for name in names)]


def documented_as(modules: list[types.ModuleType]) -> dict[str, set[str]]:
    """For every public module and every ``module.name`` of an ``__all__``, the names under which the
    reference may hold it: a module under its own name; a class or function under the module that defines it; and any
    object under every public module that exports it (a constant lives where it is exported)."""
    wanted = {module.__name__: {module.__name__} for module in modules}  # every public module has its page
    for module in modules:
        for name in module.__all__:
            obj = getattr(module, name)
            if isinstance(obj, types.ModuleType):
                wanted[f"{module.__name__}.{name}"] = {obj.__name__}
                continue
            names = {f"{other.__name__}.{name}" for other in modules
                     if name in getattr(other, "__all__", ()) and getattr(other, name) is obj}
            home, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
            if isinstance(home, str) and isinstance(qualname, str) and callable(obj):
                names.add(f"{home}.{qualname}")
            wanted[f"{module.__name__}.{name}"] = names
    return wanted


def missing_from(reference: set[str], wanted: dict[str, set[str]]) -> list[str]:
    """The exported names of which the reference holds none of the acceptable names."""
    return sorted(name for name, names in wanted.items() if not names & reference)


def python_objects(inventory: Path) -> set[str]:
    from sphinx.util.inventory import InventoryFile

    data = InventoryFile.load(io.BytesIO(inventory.read_bytes()), "", posixpath.join)
    return {name for kind, entries in data.items() if kind.startswith("py:") for name in entries}


def test_every_public_module_has_all():
    """Without an __all__ the coverage check below would have nothing to hold a module to."""
    lacking = [module.__name__ for module in public_modules() if not hasattr(module, "__all__")]
    assert not lacking, lacking


def test_api_reference_holds_every_public_name(site):
    reference = python_objects(site["html"] / "objects.inv")
    wanted = documented_as(public_modules())
    assert len(wanted) > 100
    assert not missing_from(reference, wanted), missing_from(reference, wanted)


def test_a_name_left_out_of_the_reference_is_caught(site):
    """The check itself can fail: take one function and one module out of the built reference."""
    reference = python_objects(site["html"] / "objects.inv")
    wanted = documented_as(public_modules())
    for dropped, exported in (("ipmd.theory.bounds.repaired", "ipmd.theory.bounds.repaired"),
                              ("ipmd.schedules.steps", "ipmd.steps")):
        assert dropped in reference
        assert exported in missing_from(reference - {dropped}, wanted)
