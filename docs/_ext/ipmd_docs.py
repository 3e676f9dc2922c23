"""The parts of the ipmd site generated at build time, offline and deterministically.

* **The notebooks, with their committed outputs.** ``notebooks/*.py`` are jupytext percent scripts
  that ``make figures`` executes (8 minutes); the site does not execute them. Each is converted to
  ``notebooks/<name>.ipynb`` beside the docs' hand-written ``notebooks/index.md`` (git ignores
  every ``.ipynb``), and every code cell that calls
  ``save_figure(<figure>, "name")`` or ``save_table(<frame>, "name")`` gets, as its output, the
  committed ``paper_figures/name.png`` (``image/png``) or the first rows of
  ``paper_figures/name.csv`` (``text/html``), in the order the calls appear. myst-nb renders them
  with ``nb_execution_mode = "off"``.
* **The command line's help**: ``ipmd --help`` and each command's, into ``_generated/cli/``.
* **Docstrings written for ``help()``**: they use Unicode mathematics with ``|𝒮|`` for sizes and
  ``|s)`` in conditionals, and set formulas off as indented displays. In reStructuredText ``|x|``
  is a substitution and an indented block a quotation; :func:`adapt_docstring` escapes the bars
  outside literal text and makes each display a literal block, so the page shows what ``help()``
  shows. The docstrings themselves are not changed.
* **Short module names in docstrings**: the package keeps ``ipmd.steps``, ``ipmd.bounds``, … as
  the same module objects as ``ipmd.schedules.steps``, ``ipmd.theory.bounds``, …, and the
  reference documents the canonical modules only. A Python cross-reference that does not resolve
  is looked up as a Python object: when that object is documented under its canonical name, the
  reference points there; when it exists in ipmd but is not part of the reference (a helper
  outside ``__all__``, something in ``ipmd._core``), it is shown as code without a link. A name
  that does not exist (a typo, a path a move left stale) still fails the strict build.
* **Constants without a doc comment** would show their type's docstring (a sympy expression:
  sympy's ``Add``); :func:`drop_type_docstrings` drops it, and the API pages describe them.

Files are rewritten only when their content changes, so incremental builds stay incremental.
"""

from __future__ import annotations

import ast
import base64
import contextlib
import html
import importlib
import inspect
import io
import os
import tempfile
import types
from pathlib import Path

from sphinx.application import Sphinx
from sphinx.util import logging

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
FIGURES = ROOT / "paper_figures"
GENERATED = "_generated"  # under the docs' source directory; git-ignored
SAVERS = {"save_figure": "png", "save_table": "csv"}
PREVIEW_ROWS = 10
CLI_COMMANDS = ((), ("bound",), ("run",), ("sweep",), ("figures",), ("cite",))
CLI_COLUMNS = "100"  # argparse wraps at the terminal's width: fixed here, so the page is too

NOTE = """\
:::{{note}}
This page is `notebooks/{name}.py` rendered **without executing it**. The outputs shown are the
committed figures and tables that `make figures` wrote into `paper_figures/` (a table: its first
{rows} rows), attached to the cell that saves them; lines the notebook prints are not shown.
To run it: `make lab` opens it in JupyterLab (double-click `notebooks/{name}.py`), `make figures`
re-executes every notebook into `paper_figures/`, and
`.venv/bin/jupytext --to notebook --execute notebooks/{name}.py` executes this one into an `.ipynb`.
:::
"""


def write_if_changed(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` unless it already holds exactly that, atomically."""
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    # Atomically: make docs and tests/test_docs.py may build at the same time from one source tree.
    with tempfile.NamedTemporaryFile("w", encoding="utf-8", dir=path.parent, suffix=".tmp", delete=False) as file:
        file.write(text)
    os.replace(file.name, path)


# --- the notebooks ------------------------------------------------------------------------------

def saved_outputs(source: str, where: str) -> list[tuple[str, str]]:
    """The ``(kind, name)`` of every ``save_figure``/``save_table`` call in a cell, in source order.

    ``kind`` is ``"png"`` or ``"csv"``. The name must be a literal string (every notebook's is):
    anything else is reported, since the output could not be found.
    """
    calls = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        called = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None
        if called not in SAVERS:
            continue
        name = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == "name"), None)
        if not (isinstance(name, ast.Constant) and isinstance(name.value, str)):
            logger.warning("%s: %s(...) without a literal name; its output cannot be attached", where, called,
                           location=where)
            continue
        calls.append((node.lineno, node.col_offset, SAVERS[called], name.value))
    return [(kind, name) for *_, kind, name in sorted(calls)]


def figure_output(name: str, where: str):
    import nbformat

    path = FIGURES / f"{name}.png"
    if not path.is_file():
        logger.warning("%s: the committed figure paper_figures/%s.png is missing", where, name, location=where)
        return None
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return nbformat.v4.new_output("display_data", data={"image/png": data, "text/plain": f"paper_figures/{name}.png"})


def table_output(name: str, where: str):
    import nbformat
    import pandas as pd

    path = FIGURES / f"{name}.csv"
    if not path.is_file():
        logger.warning("%s: the committed table paper_figures/%s.csv is missing", where, name, location=where)
        return None
    # The CSV's own text, cell for cell (no float re-formatting), so the preview is what is committed.
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    shown = frame.head(PREVIEW_ROWS)
    caption = (f"paper_figures/{name}.csv: {len(frame):,} rows × {frame.shape[1]} columns"
               + (f", the first {len(shown)} shown" if len(shown) < len(frame) else ""))
    table = shown.to_html(index=False, border=0, classes="ipmd-table-preview", escape=True)
    text = shown.to_string(index=False)
    return nbformat.v4.new_output(
        "display_data",
        data={"text/html": f'<p class="ipmd-table-caption"><code>{html.escape(caption)}</code></p>\n{table}',
              "text/plain": f"{caption}\n{text}"},
    )


def notebook_with_outputs(source: Path, srcdir: Path):
    """The notebook of one jupytext source, its save calls given the committed outputs."""
    import jupytext
    import nbformat

    notebook = jupytext.read(source)
    where = str(source.relative_to(ROOT))
    cells = list(notebook.cells)
    note = nbformat.v4.new_markdown_cell(NOTE.format(name=source.stem, rows=PREVIEW_ROWS))
    # After the title cell, so that the title stays the page's first heading.
    cells.insert(1 if cells and cells[0].cell_type == "markdown" else 0, note)
    for index, cell in enumerate(cells):
        cell.id = f"cell-{index}"  # jupytext draws random ids: fixed ones keep the output deterministic
        cell.metadata = {}
        if cell.cell_type != "code":
            continue
        cell.execution_count = None
        outputs = []
        for kind, name in saved_outputs(cell.source, where):
            output = figure_output(name, where) if kind == "png" else table_output(name, where)
            if output is not None:
                outputs.append(output)
        cell.outputs = outputs
    notebook.cells = cells
    notebook.metadata = {
        "kernelspec": {"name": "python3", "display_name": "Python 3 (ipmd)", "language": "python"},
        "language_info": {"name": "python", "pygments_lexer": "ipython3"},
    }
    nbformat.validate(notebook)
    return notebook


def generate_notebooks(app: Sphinx) -> None:
    import nbformat

    out = Path(app.srcdir) / "notebooks"
    wanted = set()
    for source in sorted(NOTEBOOKS.glob("*.py")):
        target = out / f"{source.stem}.ipynb"
        write_if_changed(target, nbformat.writes(notebook_with_outputs(source, Path(app.srcdir))) + "\n")
        wanted.add(target)
    for stale in out.glob("*.ipynb"):  # a notebook removed from notebooks/ leaves the site too
        if stale not in wanted:
            stale.unlink()


# --- the command line's help ----------------------------------------------------------------------

def cli_help(command: tuple[str, ...]) -> str:
    """What ``ipmd <command> --help`` prints, at a fixed width."""
    from ipmd.cli import main

    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = CLI_COLUMNS
    buffer = io.StringIO()
    try:
        with contextlib.redirect_stdout(buffer), contextlib.suppress(SystemExit):
            main([*command, "--help"])
    finally:
        if previous is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = previous
    return buffer.getvalue()


def generate_cli_help(app: Sphinx) -> None:
    out = Path(app.srcdir) / GENERATED / "cli"
    for command in CLI_COMMANDS:
        text = cli_help(command)
        if not text.startswith("usage: ipmd"):
            logger.warning("ipmd %s --help printed no usage", " ".join(command))
        write_if_changed(out / f"{'-'.join(('ipmd', *command))}.txt", text)


def generate(app: Sphinx) -> None:
    generate_notebooks(app)
    generate_cli_help(app)


# --- docstrings written for help() ------------------------------------------------------------

def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _escape_bars(line: str) -> str:
    """``|`` → ``\\|`` outside inline literals (````…````); a line with an unclosed literal is left alone."""
    parts = line.split("``")
    if len(parts) % 2 == 0:
        return line
    return "``".join(part if index % 2 else part.replace("|", "\\|") for index, part in enumerate(parts))


def literal_lines(lines: list[str]) -> list[bool]:
    """Which lines are literal text: ``::`` blocks, doctest blocks, and indented displays.

    A display is a block indented deeper than the paragraph before it, after a blank line, where
    that paragraph does not end in ``::``; :func:`adapt_docstring` gives it the ``::``.
    """
    literal = [False] * len(lines)
    index = 0
    while index < len(lines):
        line = lines[index]
        if line.lstrip().startswith(">>>"):  # a doctest block runs to the next blank line
            while index < len(lines) and lines[index].strip():
                literal[index] = True
                index += 1
            continue
        if line.rstrip().endswith("::"):
            base, index = _indent(line), index + 1
            while index < len(lines) and (not lines[index].strip() or _indent(lines[index]) > base):
                literal[index] = True
                index += 1
            continue
        index += 1
    return literal


def adapt_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    """Make a docstring written for ``help()`` valid reStructuredText, in place (see the module)."""
    literal = literal_lines(lines)
    previous = None  # the last non-blank line outside literal text
    for index, line in enumerate(lines):
        if not line.strip() or literal[index]:
            continue
        starts_display = (previous is not None and index > 0 and not lines[index - 1].strip()
                          and _indent(line) > _indent(lines[previous])
                          and not set(lines[previous].strip()) <= set("-="))  # not a section underline
        if starts_display:
            lines[previous] = lines[previous].rstrip() + (":" if lines[previous].rstrip().endswith(":") else " ::")
            literal = literal_lines(lines)
            continue
        previous = index
    for index, line in enumerate(lines):
        if not literal[index]:
            lines[index] = _escape_bars(line)


def drop_type_docstrings(app, what, name, obj, options, lines: list[str]) -> None:
    """A constant without a doc comment of its own gets its type's docstring from autodoc (a sympy
    expression: sympy's ``Add``, with its own cross-references); drop that, keep the page's text."""
    if what not in ("data", "attribute") or not lines or isinstance(obj, type):
        return
    inherited = inspect.getdoc(type(obj))
    first = next((line.strip() for line in lines if line.strip()), "")
    if inherited and first == inherited.strip().splitlines()[0].strip():
        lines.clear()


# --- short names in cross-references ------------------------------------------------------------

def lookup(target: str):
    """The module and attribute path ``target`` names, imported: ``(modules, values)`` with one
    entry per dotted part from the longest importable module on, or None."""
    parts = target.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        except Exception:  # noqa: BLE001 - a module failing to import is autodoc's to report
            return None
        break
    else:
        return None
    found = [obj]
    for part in parts[cut:]:
        fields = getattr(obj, "__dataclass_fields__", {})
        if hasattr(obj, part):
            obj = getattr(obj, part)
        elif part in fields:  # a dataclass field without a default: no class attribute, still a name
            obj = fields[part]
        else:
            return None
        found.append(obj)
    return parts[:cut], parts[cut:], found


def canonical_name(target: str) -> str | None:
    """The name under which the object ``target`` names is documented, if it is another name.

    ``ipmd.steps.theorem`` → ``ipmd.schedules.steps.theorem``; ``ipmd.evaluate`` →
    ``ipmd.evaluation.exact.evaluate``. Parts that are not objects of their own (a dataclass
    field, a constant) are appended to the canonical name of the deepest object before them.
    """
    looked = lookup(target)
    if looked is None:
        return None
    _, attributes, found = looked
    canonical, rest = found[0].__name__, attributes
    for index, obj in enumerate(found[1:]):
        module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
        if isinstance(obj, types.ModuleType):
            canonical, rest = obj.__name__, attributes[index + 1:]
        elif isinstance(module, str) and isinstance(qualname, str) and "<" not in qualname:
            canonical, rest = f"{module}.{qualname}", attributes[index + 1:]
    resolved = ".".join([canonical, *rest])
    return resolved if resolved != target else None


def resolve_short_names(app: Sphinx, env, node, contnode):
    """``missing-reference``: a Python reference the domain could not resolve.

    If the name is another name of a documented object, link to it. If it names an object of
    ipmd that exists but is not part of the reference (a helper outside ``__all__``, a dataclass
    field), show it as code without a link. Anything else (a name that does not exist, a stale
    path) stays unresolved and fails the strict build.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    module, klass = node.get("py:module"), node.get("py:class")
    candidates = [target]
    if module and klass:
        candidates.append(f"{module}.{klass}.{target}")
    if module:
        candidates.append(f"{module}.{target}")
    domain = env.get_domain("py")
    refdoc = node.get("refdoc", "")
    for candidate in candidates:
        name = canonical_name(candidate)
        if name is None:
            continue
        for objtype in dict.fromkeys((node.get("reftype", "obj"), "obj")):
            resolved = domain.resolve_xref(env, refdoc, app.builder, objtype, name, node, contnode)
            if resolved is not None:
                return resolved
    for candidate in candidates:
        if candidate.split(".")[0] == "ipmd" and lookup(candidate) is not None:
            return contnode
    return None


def setup(app: Sphinx) -> dict:
    app.connect("builder-inited", generate)
    app.connect("autodoc-process-docstring", drop_type_docstrings, priority=300)
    app.connect("autodoc-process-docstring", adapt_docstring, priority=400)  # before numpydoc's (500)
    app.connect("missing-reference", resolve_short_names)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
