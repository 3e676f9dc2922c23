"""The ``ipmd`` commands that the README and the docs' pages show, read from their shell blocks:
shared by ``tests/test_commands.py`` (each runs and exits 0) and ``benchmarks/bench_commands.py``
(how long each takes, against the duration the page states).

The commands are the lines of the pages' shell blocks (```bash, ```console, ```sh, ```shell) that
call ``ipmd`` or ``.venv/bin/ipmd``, a line ending in a backslash joined with the next; ``make``
targets and other programs are not collected. A command that takes longer than
:data:`STATED_LIMIT` says so with a comment on its line, ``# about 14 min`` (``about N s``,
``about N min`` or ``about N h``: the duration measured on this project's 2-core machine)."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
IPMD = Path(sys.executable).with_name("ipmd")
PROGRAMS = ("ipmd", ".venv/bin/ipmd")
#: Seconds a command without a duration note takes at most on this project's idle 2-core machine
#: (the pages' "each takes seconds"): ``make bench`` measures it (benchmarks/bench_commands.py);
#: no test times it.
STATED_LIMIT = 60
SHELL_BLOCK = re.compile(r"^```(?:bash|console|sh|shell)[ \t]*\n(.*?)^```", re.M | re.S)
DURATION = re.compile(r"\babout (\d+(?:\.\d+)?) (s|min|h)\b")
SECONDS = {"s": 1, "min": 60, "h": 3600}


@dataclass(frozen=True)
class Command:
    page: str  # relative to the repository root
    line: int  # the line of the page the command starts on
    text: str  # as shown, continuation lines joined, without its comment
    words: tuple[str, ...]
    comment: str  # the comment on its line ("" without one)

    @property
    def seconds(self) -> float | None:
        """The duration the comment states, or None."""
        found = DURATION.search(self.comment)
        return None if found is None else float(found[1]) * SECONDS[found[2]]


def comment_of(line: str) -> str:
    """What follows the line's first ``#`` that starts a word outside quotes (the shell's comment)."""
    quote = None
    for i, char in enumerate(line):
        if quote:
            quote = None if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == "#" and (i == 0 or line[i - 1].isspace()):
            return line[i + 1:].strip()
    return ""


def commands(pages=PAGES, root=ROOT) -> list[Command]:
    """Every ``ipmd`` command line of the pages' shell blocks."""
    found = []
    for page in pages:
        text = page.read_text()
        for block in SHELL_BLOCK.finditer(text):
            first = text.count("\n", 0, block.start(1)) + 1
            lines = block[1].splitlines()
            i = 0
            while i < len(lines):
                start, line = i, lines[i]
                while line.rstrip().endswith("\\") and i + 1 < len(lines):
                    i += 1
                    line = line.rstrip()[:-1] + " " + lines[i].strip()
                i += 1
                line = line.strip().removeprefix("$ ")
                words = tuple(shlex.split(line, comments=True))
                if not words or words[0] not in PROGRAMS:
                    continue
                found.append(Command(page=page.relative_to(root).as_posix(), line=first + start,
                                     text=shlex.join(("ipmd", *words[1:])), words=words, comment=comment_of(line)))
    return found


def inputs(command: Command) -> list[str]:
    """The repository files the command names, relative to the root."""
    named = []
    for word in command.words[1:]:
        path = Path(word)
        if not path.is_absolute() and ".." not in path.parts and (ROOT / path).is_file():
            named.append(path.as_posix())
    return named


def run(words, cwd: Path, timeout: float | None = None) -> subprocess.CompletedProcess:
    """The ``ipmd`` command ``words`` in ``cwd``, on one BLAS thread, its output captured."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(IPMD), *words[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def run_in_scratch(command: Command, scratch: Path, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``command`` run in the folder ``scratch``, which first gets copies of the repository files
    the command names (so that ``--out`` lands there, as in a fresh clone with no ``build/``)."""
    for name in inputs(command):
        (scratch / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, scratch / name)
    return run(command.words, scratch, timeout)
