"""Execute the notebooks that regenerate the thesis' figures (``make figures``, ``ipmd figures``).

The notebooks are jupytext percent scripts (``notebooks/*.py``). Each is executed headless with
nbclient on the ``python3`` kernel of this environment; a failing assertion in any cell fails
the build. A notebook is re-executed only when it or the package changed since its last
successful run (a SHA-256 stamp in ``<output>/.stamps``), unless ``force``.
"""

from __future__ import annotations

import hashlib
import os
from contextlib import contextmanager
from pathlib import Path

__all__ = ["notebook_paths", "execute_notebook", "build"]

PACKAGE = Path(__file__).resolve().parent


def notebook_paths(notebooks_dir: Path) -> list[Path]:
    """The notebooks of ``notebooks_dir``: every ``*.py`` not starting with ``_``, sorted."""
    notebooks_dir = Path(notebooks_dir)
    if not notebooks_dir.is_dir():
        raise ValueError(f"notebooks directory {str(notebooks_dir)!r} does not exist")
    return sorted(p for p in notebooks_dir.glob("*.py") if not p.name.startswith("_"))


def _digest(notebook: Path, fast: bool) -> str:
    hasher = hashlib.sha256(notebook.read_bytes())
    for source in sorted(PACKAGE.rglob("*.py")):
        hasher.update(source.name.encode())
        hasher.update(source.read_bytes())
    hasher.update(b"fast" if fast else b"full")
    return hasher.hexdigest()


@contextmanager
def _environment(**variables):
    saved = {key: os.environ.get(key) for key in variables}
    os.environ.update({key: str(value) for key, value in variables.items()})
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def execute_notebook(notebook: Path, output_dir: Path, fast: bool = False, timeout: int = 3600):
    """Execute one notebook; its figures and CSVs land in ``output_dir``. Returns the executed
    notebook (an ``nbformat.NotebookNode``); raises ``nbclient.exceptions.CellExecutionError``
    when a cell (an assertion) fails."""
    import jupytext
    from nbclient import NotebookClient

    notebook = Path(notebook).resolve()
    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(notebook)
    client = NotebookClient(
        nb, kernel_name="python3", timeout=timeout, resources={"metadata": {"path": str(notebook.parent)}}
    )
    with _environment(IPMD_FIGURES_DIR=output_dir, IPMD_FAST="1" if fast else "0", MPLBACKEND="Agg",
                      SOURCE_DATE_EPOCH="0", PYDEVD_DISABLE_FILE_VALIDATION="1"):
        client.execute()
    return nb


def build(notebooks_dir="notebooks", output_dir="paper_figures", fast=False, force=False, log=print) -> list[Path]:
    """Execute every notebook whose stamp is out of date; returns the notebooks executed."""
    output_dir = Path(output_dir)
    stamps = output_dir / ".stamps"
    stamps.mkdir(parents=True, exist_ok=True)
    executed = []
    for notebook in notebook_paths(Path(notebooks_dir)):
        digest = _digest(notebook, fast)
        stamp = stamps / f"{notebook.stem}.sha256"
        if not force and stamp.exists() and stamp.read_text() == digest:
            log(f"{notebook.name}: up to date")
            continue
        log(f"{notebook.name}: executing{' (fast)' if fast else ''} …")
        stamp.unlink(missing_ok=True)
        execute_notebook(notebook, output_dir, fast=fast)
        stamp.write_text(digest)
        executed.append(notebook)
    return executed
