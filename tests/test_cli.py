import math
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ipmd.cli import main


def test_bound_prints_every_form(capsys):
    assert main(["bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600", "--r-min", "-1"]) == 0
    out = capsys.readouterr().out
    by_hand = (24 * 2**0.5 + 36 * (56 + math.log(600))) / (2e-6 * 600**0.5)  # gap0 = D0 = 0
    assert f"{by_hand:.10g}" in out and "proof's last display" in out and "1200" in out


def test_bound_prints_the_verdicts(capsys):
    assert main(["bound", "--N", "2", "--tau", "2", "--gamma", "0.5", "--k", "100"]) == 0
    out = capsys.readouterr().out
    for name, form in __import__("ipmd").bounds.FORMS.items():
        assert f"[{form.status}] {form.verdict}" in out, name
    assert main(["bound", "--N", "2", "--tau", "3", "--gamma", "0.5", "--k", "100", "--order", "bounded"]) == 0
    assert "not covered: repaired is proven for block orders only" in capsys.readouterr().out


def test_bound_at_k_1_has_no_proof_form(capsys):
    assert main(["bound", "--N", "1", "--tau", "1", "--gamma", "0.5", "--k", "1"]) == 0
    assert "undefined at k = 1" in capsys.readouterr().out


def test_run_writes_the_tidy_table(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["run", "--tasks", "thesis", "--order", "cyclic", "--step", "theorem", "--iterations", "60",
                 "--out", str(out)]) == 0
    frame = pd.read_csv(out)
    assert len(frame) == 60 and list(frame.task[:7]) == [0, 1, 2, 3, 4, 5, 0]
    assert "wrote" in capsys.readouterr().out
    assert main(["run", "--method", "pmd", "--step", "constant:0.1", "--iterations", "5"]) == 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["bound", "--N", "6", "--tau", "5", "--gamma", "0.99", "--k", "600"], "--tau must be an integer >= --N = 6"),
        (["bound", "--N", "6", "--gamma", "0.99", "--k", "600"], "required: --tau"),
        (["bound", "--N", "x", "--tau", "6", "--gamma", "0.99", "--k", "600"], "invalid int value"),
        (["run", "--step", "bogus"], "--step must be theorem, thesis"),
        (["run", "--step", "constant:-1"], "alpha must be finite and > 0"),
        (["run", "--tasks", "mars"], "--tasks must be one of"),
        (["run", "--order", "sideways"], "order must be one of"),
        (["run", "--order", "0,1,x"], "comma-separated task indices"),
        (["run", "--iterations", "0"], "iterations must be >= 1"),
        (["teleport"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_arguments_are_one_line_and_status_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_console_entry_point_and_module():
    done = subprocess.run([sys.executable, "-m", "ipmd", "bound", "--N", "2", "--tau", "1", "--gamma", "0.9",
                           "--k", "5"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    for command in (["bound", "--help"], ["run", "--help"], ["figures", "--help"]):
        done = subprocess.run([sys.executable, "-m", "ipmd", *command], capture_output=True, text=True)
        assert done.returncode == 0 and "usage: ipmd" in done.stdout


def test_run_on_generated_families(tmp_path, capsys):
    out = tmp_path / "maze.csv"
    assert main(["run", "--tasks", "maze:side=12,tasks=3,seed=4,density=0.1", "--iterations", "20",
                 "--out", str(out)]) == 0
    frame = pd.read_csv(out)
    assert len(frame) == 20 and "error" in frame
    assert main(["run", "--tasks", "garnet:states=50,actions=3,branching=4,tasks=2,seed=1", "--iterations", "10",
                 "--no-optimum"]) == 0
    printed = capsys.readouterr().out
    assert "f(π_10)" in printed and printed.count("f(π*)") == 1  # only the maze run computed the optimum


def test_the_first_n_thesis_mazes(tmp_path, capsys):
    import ipmd
    from ipmd import gridworld as gw

    out = tmp_path / "three.csv"
    assert main(["run", "--tasks", "thesis:n=3", "--gamma", "0.9", "--iterations", "12", "--out", str(out)]) == 0
    three = gw.multitask(10, gw.HELL_COORD[:3], gamma=0.9)
    expected = ipmd.ipmd(three, 12, ipmd.steps.theorem(3)).objective
    assert pd.read_csv(out).objective.to_numpy() == pytest.approx(expected, rel=1e-11)
    assert main(["run", "--tasks", "thesis:n=7"]) == 2
    assert "needs N in 1..6" in capsys.readouterr().err


ROOT = Path(__file__).parents[1]


def test_figures_from_a_wrong_directory_leaves_no_stray_stamps(tmp_path):
    wrong = tmp_path / "somewhere" / "else"
    wrong.mkdir(parents=True)
    for argv in (["figures", "--notebooks", "notebooks"], ["figures", "--fast", "--notebooks", "."]):
        done = subprocess.run([sys.executable, "-m", "ipmd", *argv], cwd=wrong, capture_output=True, text=True)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "notebooks directory" in done.stderr
    assert not list(tmp_path.rglob("paper_figures")) and not list(tmp_path.rglob(".stamps"))


def test_a_fast_build_writes_outside_paper_figures_by_default(tmp_path):
    """From any directory, `ipmd figures --fast` writes into build/figures-fast of the repository."""
    notebooks = tmp_path / "nb"
    notebooks.mkdir()
    name = f"cli_fast_probe_{os.getpid()}"
    (notebooks / f"{name}.py").write_text(
        f"# %%\nimport pandas as pd\nfrom ipmd.outputs import save_table\n"
        f"save_table(pd.DataFrame({{'a': [1]}}), {name!r})\n")
    fast_dir = ROOT / "build" / "figures-fast"
    provenance = fast_dir / "provenance.json"
    kept = provenance.read_bytes() if provenance.is_file() else None
    committed = sorted(p.name for p in (ROOT / "paper_figures").iterdir())
    try:
        done = subprocess.run([sys.executable, "-m", "ipmd", "figures", "--fast", "--quiet",
                               "--notebooks", str(notebooks)],
                              cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert str(fast_dir) in done.stdout
        assert (fast_dir / f"{name}.csv").is_file() and (fast_dir / ".stamps" / f"{name}.json").is_file()
    finally:
        (fast_dir / f"{name}.csv").unlink(missing_ok=True)
        (fast_dir / ".stamps" / f"{name}.json").unlink(missing_ok=True)
        if kept is not None:
            provenance.write_bytes(kept)
        else:
            provenance.unlink(missing_ok=True)
    assert sorted(p.name for p in (ROOT / "paper_figures").iterdir()) == committed
    assert not (ROOT / "paper_figures" / f"{name}.csv").exists() and not (tmp_path / "paper_figures").exists()


def test_version_and_the_help_of_every_run_option():
    import ipmd

    done = subprocess.run([sys.executable, "-m", "ipmd", "--version"], capture_output=True, text=True)
    assert (done.returncode, done.stdout.strip()) == (0, f"ipmd {ipmd.__version__}")
    helped = subprocess.run([sys.executable, "-m", "ipmd", "run", "--help"], capture_output=True, text=True).stdout
    options = [line.split()[0] for line in helped.splitlines() if line.startswith("  --")]
    assert {"--method", "--seed", "--mirror", "--iterations", "--tasks"} <= set(options)
    for block in helped.split("\n  --")[1:]:  # each option's entry: its flag, then words of help
        assert len(block.split()) > 2, f"--{block.split()[0]} has no help text"
