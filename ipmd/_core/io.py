"""Atomic file output: every file the package writes goes to a temporary file in the target's
directory and is renamed into place, so a failure part way (disk full, a file-size limit, an
exception, Ctrl-C) leaves the previous file intact and never half a file."""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .types import PathLike

__all__ = ["atomic_path", "atomic_write_text", "check_output_file", "check_output_dir", "sha256", "json_plain"]


@contextmanager
def atomic_path(path: PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically, on any
    exception it is removed and ``path`` is untouched. ``suffix`` defaults to ``path``'s own
    (writers such as matplotlib choose the format by it).

    Permissions are those a plain ``open(path, "w")`` would give: a new file gets
    0666 & ~umask, and a file replaced keeps its mode (``tempfile.mkstemp`` would make
    every file 0600, unreadable to collaborators on a shared file system)."""
    path = Path(path)
    suffix = path.suffix if suffix is None else suffix
    temporary, new_mode = _create_beside(path, suffix)
    try:
        yield temporary
        with open(temporary, "rb+") as stream:  # on disk before the rename makes it visible
            try:
                mode = stat.S_IMODE(os.stat(path).st_mode)  # a file replaced keeps its mode
            except FileNotFoundError:
                mode = new_mode
            os.fchmod(stream.fileno(), mode)
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _create_beside(path: Path, suffix: str) -> tuple[Path, int]:
    """Create an empty file with a fresh random name in ``path``'s directory, exclusively (as
    ``mkstemp``), and return it with the mode a new file gets here: created with 0666, the
    kernel applies the umask (and any default ACL) exactly as for ``open()``. Until it is
    renamed the temporary is also readable and writable by its owner, for the writer."""
    for _ in range(100):
        temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp{suffix}")
        try:
            handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:  # pragma: no cover - 2⁴⁸ names
            continue
        try:
            mode = stat.S_IMODE(os.fstat(handle).st_mode)
            os.fchmod(handle, mode | stat.S_IRUSR | stat.S_IWUSR)
        finally:
            os.close(handle)
        return temporary, mode
    raise FileExistsError(f"no free temporary name beside {str(path)!r}")  # pragma: no cover


def json_plain(value: object) -> Any:
    """A ``json.dumps`` ``default``: numpy scalars and arrays as their Python values, TypeError
    for anything else."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{value!r} ({type(value).__name__}) is not JSON-serialisable")


def atomic_write_text(path: PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as temporary:
        temporary.write_text(text)


def sha256(path: PathLike) -> str:
    """The SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_output_file(path: PathLike, flag: str = "path") -> Path:
    """Refuse, before any work is done, an output file that cannot be written: a directory, a
    missing or unwritable parent directory. Returns the path."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {str(path)!r} is a directory, not a file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"{flag} {str(path)!r}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(path)!r}: directory {str(parent)!r} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {str(path)!r} is not writable")
    return path


def check_output_dir(path: PathLike, flag: str = "directory") -> Path:
    """Refuse an output directory that is a file or cannot be created or written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {str(path)!r} is a file, not a directory")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(path)!r}: {str(existing)!r} is not a writable directory")
    return path
