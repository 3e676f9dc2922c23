"""Every ``ipmd`` command the README and the docs' pages show runs, with the settings it shows, in the
time it states (issue 23), and every example of Python on those pages runs.

The commands are the lines of the pages' shell blocks (```bash, ```console, ```sh, ```shell) that
call ``ipmd`` or ``.venv/bin/ipmd``, a line ending in a backslash joined with the next; ``make``
targets and other programs are not collected. A command that takes longer than :data:`TIMEOUT`
says so with a comment on its line, ``# about 14 min`` (``about N s``, ``about N min`` or
``about N h``: the duration measured on this project's 2-core machine). Such a command is not
run; the test checks the form of its note, and for a sweep whose tables exist
(``notebooks/sweeps/NAME/`` committed, or ``paper_figures/.sweeps/NAME/`` after ``make figures``)
that the note agrees with its runs' recorded wall times shared by the machine's two cores: from
half of that to twice it and a minute of start-up. Every other command is run, each in a scratch
folder holding copies of the repository files it names (so that ``--out`` lands in the scratch
folder, as in a fresh clone with no ``build/``, and a spec is read from its copy), under
:data:`TIMEOUT`, and must exit 0. A command shown only in running text, in backquotes, must also be
in a shell block, except the refusals of :data:`REFUSALS`, which are run and must be refused as
the page says.

The quick start page's ``ipmd run`` and its Python are run by ``tests/test_quickstart.py``, which
also compares their output with the page; they are not run again here. About 35 s in all."""

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
IPMD = Path(sys.executable).with_name("ipmd")
PROGRAMS = ("ipmd", ".venv/bin/ipmd")
#: Seconds a command without a duration note may take (the slowest shown runs in about 7 s).
TIMEOUT = 60
#: The machine's cores, which a sweep's ``--jobs -1`` (or a two-worker cluster) shares its runs between.
CORES = 2
#: Seconds a sweep may take beyond its runs: starting the workers (a Dask cluster), building the
#: problems and their f*, assembling the tables.
START_UP = 60
SHELL_BLOCK = re.compile(r"^```(?:bash|console|sh|shell)[ \t]*\n(.*?)^```", re.M | re.S)
PYTHON_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```", re.M | re.S)
# `ipmd figures` is what make figures runs: its duration is make figures' (the README's Set up)
INLINE = re.compile(r"(?<!`)`((?:\.venv/bin/)?ipmd (?:run|bound|sweep) [^`]*--[^`]*)`(?!`)")
DURATION = re.compile(r"\babout (\d+(?:\.\d+)?) (s|min|h)\b")
SECONDS = {"s": 1, "min": 60, "h": 3600}
#: Run by another test, which also compares what they print with the page.
ELSEWHERE = {
    "ipmd run --tasks thesis:n=3 --step theorem --iterations 300 --out run.csv": "tests/test_quickstart.py",
}
PYTHON_ELSEWHERE = {"docs/guide/quickstart.md": "tests/test_quickstart.py"}
#: Commands shown in running text as what the command line refuses: (status, what stderr says).
REFUSALS = {
    "ipmd run --iterations 10000000000000": (2, "would need 582 TiB"),
}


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


def _comment(line: str) -> str:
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
                                     text=shlex.join(("ipmd", *words[1:])), words=words, comment=_comment(line)))
    return found


COMMANDS = commands()
#: The commands with a duration note, not run here.
LONG = [c for c in COMMANDS if c.seconds is not None]
#: The others, each once.
RUN = sorted({c.text: c for c in COMMANDS if c.seconds is None and c.text not in ELSEWHERE}.values(),
             key=lambda c: (c.page, c.line))


def _where(command: Command) -> str:
    return f"{command.page}:{command.line}"


def test_the_scan_finds_the_pages_commands():
    texts = {c.text for c in COMMANDS}
    readme = [c for c in COMMANDS if c.page == "README.md"]
    assert {c.words[1] for c in readme} == {"run", "bound", "sweep"}, readme  # the quick start's four
    assert "ipmd bound --N 6 --tau 6 --gamma 0.99 --k 600 --gap0 53.22 --D0 1.386 --r-min -1" in texts
    assert set(ELSEWHERE) <= texts, "a command run by another test is no longer shown"
    assert LONG and RUN


def test_the_scan_joins_continuations_and_reads_the_duration_note(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("text `ipmd run` here\n\n```bash\nsource .venv/bin/activate\n"
                    "ipmd run --tasks 'maze:side=5,tasks=2' \\\n    --iterations 3   # quick\n"
                    ".venv/bin/ipmd sweep s.toml --out o --jobs -1   # 9 runs: about 2.5 min on 2 cores\n"
                    "make test   # about 4 min\n```\n\n```python\nipmd = 1  # about 3 h\n```\n")
    first, second = commands([page], tmp_path)
    assert (first.line, first.text, first.comment, first.seconds) == (
        5, "ipmd run --tasks maze:side=5,tasks=2 --iterations 3", "quick", None)
    assert (second.line, second.text, second.seconds) == (7, "ipmd sweep s.toml --out o --jobs -1", 150.0)


def _inputs(command: Command) -> list[str]:
    """The repository files the command names, relative to the root."""
    named = []
    for word in command.words[1:]:
        path = Path(word)
        if not path.is_absolute() and ".." not in path.parts and (ROOT / path).is_file():
            named.append(path.as_posix())
    return named


def _run(words, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(IPMD), *words[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("command", RUN, ids=[c.text for c in RUN])
def test_every_command_shown_runs_in_the_time_it_states(command, tmp_path):
    for name in _inputs(command):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, tmp_path / name)
    done = _run(command.words, tmp_path, TIMEOUT)  # a command past the timeout raises TimeoutExpired
    assert done.returncode == 0, f"{_where(command)}: {command.text}\n{done.stderr[-2000:]}"


def test_every_long_command_states_its_duration_in_the_form_the_test_reads():
    # a note that the pattern misreads ("about 3 hours", "~3 h") would make the command run here, and
    # time out; a long note must also name a positive duration
    for command in COMMANDS:
        if re.search(r"\babout\b|~|\bhours?\b|\bminutes?\b", command.comment):
            assert command.seconds is not None and command.seconds > 0, (_where(command), command.comment)
    assert all(command.seconds > 0 for command in LONG)


def _recorded_seconds(command: Command) -> float | None:
    """A sweep's duration from the tables it wrote: its runs' wall times shared by the machine's cores.
    The tables are the committed ones (``notebooks/sweeps/NAME/``), else a checkout's own
    (``paper_figures/.sweeps/NAME/``, after ``make figures``)."""
    if command.words[1] != "sweep":
        return None
    name = Path(command.words[2]).stem
    for folder in (ROOT / "notebooks" / "sweeps" / name, ROOT / "paper_figures" / ".sweeps" / name):
        if (folder / "runs.parquet").is_file():
            break
    else:
        return None
    jobs = command.words[command.words.index("--jobs") + 1] if "--jobs" in command.words else None
    workers = 1 if jobs == "1" or (jobs is None and "--scheduler" not in command.words) else CORES
    return float(pd.read_parquet(folder / "runs.parquet", columns=["wall_time"])["wall_time"].sum()) / workers


def test_a_sweeps_stated_duration_agrees_with_its_committed_runs():
    checked = 0
    for command in LONG:
        recorded = _recorded_seconds(command)
        if recorded is not None:
            assert recorded / 2 <= command.seconds <= recorded * 2 + START_UP, (
                f"{_where(command)} says {command.comment!r}; its recorded runs took {recorded / 60:.1f} min "
                f"on {CORES} cores")
            checked += 1
    assert checked >= 2  # the scaling and sample-complexity sweeps the pages show


def test_every_command_in_running_text_is_in_a_shell_block_or_a_refusal():
    shown = {c.text for c in COMMANDS}
    for page in PAGES:
        for inline in INLINE.findall(page.read_text()):
            words = shlex.split(inline)
            if "…" in inline or len(words) < 4:  # a pattern, or an option named (`ipmd run --out`)
                continue
            text = shlex.join(("ipmd", *words[1:]))
            assert text in shown or text in REFUSALS, f"{page.relative_to(ROOT)}: `{inline}` is in no shell block"


@pytest.mark.parametrize("text", sorted(REFUSALS))
def test_a_refusal_in_running_text_is_refused_as_the_page_says(text, tmp_path):
    status, message = REFUSALS[text]
    assert any(f"`{text}`" in page.read_text() and message in page.read_text() for page in PAGES)
    done = _run(shlex.split(text), tmp_path, TIMEOUT)
    assert done.returncode == status and message in done.stderr, done.stderr
    assert list(tmp_path.iterdir()) == []  # refused before anything is written


def _python_blocks() -> list[tuple[str, int, str]]:
    blocks = []
    for page in PAGES:
        name = page.relative_to(ROOT).as_posix()
        if name in PYTHON_ELSEWHERE:
            continue
        text = page.read_text()
        for block in PYTHON_BLOCK.finditer(text):
            blocks.append((name, text.count("\n", 0, block.start(1)) + 1, block[1]))
    return blocks


PYTHON = _python_blocks()


@pytest.mark.parametrize(("page", "line", "source"), PYTHON, ids=[f"{p}:{n}" for p, n, _ in PYTHON])
def test_every_python_example_runs(page, line, source, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # whatever an example writes lands here
    exec(compile("\n" * (line - 1) + source, str(ROOT / page), "exec"), {"__name__": "__example__"})


def test_the_scan_finds_the_python_examples():
    pages = {page for page, _, _ in PYTHON}
    assert {"README.md", "docs/guide/solvers.md", "docs/guide/theory.md", "docs/performance.md"} <= pages
