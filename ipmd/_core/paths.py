"""Where the repository's files are. Every default path of the package (the notebooks, the
committed ``paper_figures/``, scratch output) is resolved from the repository root, the
directory above the package in a clone (``pip install -e .``), never from the working
directory, so a command run from elsewhere writes where it would from the root."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["PACKAGE", "repository_root", "require_repository_root", "paper_figures", "scratch", "source_digest"]

PACKAGE = Path(__file__).resolve().parents[1]  # ipmd/, above ipmd/_core/


def repository_root() -> Path | None:
    """The clone this package runs from (it holds ``pyproject.toml`` and ``notebooks/``), or
    None when the package was installed from a wheel."""
    root = PACKAGE.parent
    if (root / "pyproject.toml").is_file() and (root / "notebooks").is_dir():
        return root
    return None


def require_repository_root(what: str) -> Path:
    """The repository root, or a ``ValueError`` naming ``what`` needed it."""
    root = repository_root()
    if root is None:
        raise ValueError(f"{what}: ipmd is not running from a clone of its repository (no pyproject.toml and "
                         f"notebooks/ beside {PACKAGE}); give the paths explicitly")
    return root


def paper_figures() -> Path:
    """``<root>/paper_figures``: the committed artifact. Written only by a full ``ipmd figures``
    (``make figures``) or by an explicit ``--output``/``IPMD_FIGURES_DIR``."""
    return require_repository_root("the default output directory") / "paper_figures"


def scratch(name: str) -> Path:
    """``<root>/build/<name>``: output that is not the artifact (``build/`` is ignored by git)."""
    return require_repository_root("the default output directory") / "build" / name


def source_digest() -> str:
    """The SHA-256 of the package's sources (every ``ipmd/**/*.py``, path and bytes): what a
    result computed by this code depends on, so a cache keyed by it is never stale."""
    hasher = hashlib.sha256()
    for source in sorted(PACKAGE.rglob("*.py")):
        hasher.update(source.relative_to(PACKAGE).as_posix().encode())
        hasher.update(source.read_bytes())
    return hasher.hexdigest()
