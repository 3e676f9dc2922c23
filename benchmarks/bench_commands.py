"""How long each ``ipmd`` command of the README and the docs' pages takes (issue 29).

The pages say that every command they show "takes seconds", except where its comment states a
duration (``# about 14 min``). ``tests/test_commands.py`` runs each such command and checks that it
exits 0, but times nothing: a timed unit test fails on a loaded machine (the 60 s timeout was hit at
a load of 7–10). This script times them instead, one at a time, each in a fresh scratch folder, as
the best of ``--repeats`` runs in wall-clock time (a command is a whole process: start-up, imports
and the compiled kernels' cache included), and writes ``build/bench/commands.csv``:

``page, line, command, stated_s, best_s, median_s, runs, verdict``

``verdict`` is ``ok`` when a command without a note took at most
:data:`page_commands.STATED_LIMIT` seconds, ``over`` when it took longer (the page must then
state its duration), and ``noted`` for a command whose note states a duration: those are not run
here (they take minutes to hours; ``--long`` runs the ones under ten minutes once and records
them against their note). Exit status 1 if any command is ``over``.

Run it on an idle machine: ``python benchmarks/bench_commands.py [--repeats 3] [--long]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from page_commands import ROOT, STATED_LIMIT, commands, run_in_scratch  # noqa: E402

from ipmd._core.io import atomic_write_text  # noqa: E402

OUT = ROOT / "build" / "bench" / "commands.csv"
#: Noted commands run by ``--long``: at most this many seconds by their note.
LONG_UP_TO = 600


def _time(command, repeats: int) -> list[float]:
    seconds = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as scratch:
            start = time.perf_counter()
            done = run_in_scratch(command, Path(scratch))
            seconds.append(time.perf_counter() - start)
        if done.returncode != 0:
            raise SystemExit(f"{command.page}:{command.line}: {command.text} exited {done.returncode}\n"
                             f"{done.stderr[-2000:]}")
    return seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each command (the best is kept)")
    parser.add_argument("--long", action="store_true", help=f"also run the noted commands of at most {LONG_UP_TO} s")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    rows, seen = [], set()
    for command in commands():
        if command.text in seen:
            continue
        seen.add(command.text)
        stated = command.seconds
        if stated is not None and not (args.long and stated <= LONG_UP_TO):
            rows.append({"page": command.page, "line": command.line, "command": command.text, "stated_s": stated,
                         "best_s": None, "median_s": None, "runs": 0, "verdict": "noted"})
            continue
        seconds = _time(command, 1 if stated is not None else args.repeats)
        best = min(seconds)
        limit = STATED_LIMIT if stated is None else 2 * stated + 60
        verdict = "ok" if best <= limit else "over"
        rows.append({"page": command.page, "line": command.line, "command": command.text, "stated_s": stated,
                     "best_s": round(best, 3), "median_s": round(statistics.median(seconds), 3),
                     "runs": len(seconds), "verdict": verdict})
        print(f"{verdict:5} {best:8.2f} s  {command.page}:{command.line}  {command.text}", flush=True)
    frame = pd.DataFrame(rows)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT, frame.to_csv(index=False))
    over = frame[frame.verdict == "over"]
    print(f"wrote {OUT.relative_to(ROOT)}: {len(frame)} commands, {int((frame.runs > 0).sum())} timed, "
          f"{len(over)} over {STATED_LIMIT} s without a note")
    return 1 if len(over) else 0


if __name__ == "__main__":
    raise SystemExit(main())
