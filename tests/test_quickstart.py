"""The quick start's examples print what the page says they print: its Python block is run and its
output compared line for line, and its command's table with the page's first rows."""

import contextlib
import io
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "guide" / "quickstart.md"
IPMD = Path(sys.executable).with_name("ipmd")


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", PAGE.read_text(), flags=re.S)


def test_the_python_example_prints_what_the_page_shows():
    source, shown = _blocks("python")[0], _blocks("text")[0]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(source, str(PAGE), "exec"), {})
    assert printed.getvalue().splitlines() == shown.splitlines()


def test_the_command_writes_the_table_the_page_shows(tmp_path):
    command = next(line for block in _blocks("bash") for line in block.splitlines() if line.startswith("ipmd run"))
    done = subprocess.run([str(IPMD), *shlex.split(command)[1:]], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    shown = _blocks("text")[1].splitlines()
    assert (tmp_path / "run.csv").read_text().splitlines()[:len(shown)] == shown
