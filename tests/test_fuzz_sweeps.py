"""The sweeps' caches under tampering, and the fuzz cases of issue 29 on the sweep surface.

A kept f* (``DIR/problems/<key>.json``) or a kept run (``DIR/runs/<run>.json`` and ``.parquet``,
also in a notebook sweep's ``<figures>/.sweeps/<name>``) is used only if its digest matches and its
values are finite and plausible; otherwise it is recomputed, with one line on stderr that names the
file and why. Each case tampers with one entry and shows that the sweep's tables equal those of a
clean sweep, that f* is what ``ipmd.optimal_objective`` gives the problem built by hand, and that
the line is printed. The digests a case forges are computed here with hashlib, from the format the
module docstring of ``ipmd.experiments.sweeps`` states, not with the module's own helpers.
"""

import hashlib
import io
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import ipmd
from ipmd.experiments import jobs, sweeps

ROOT = Path(__file__).parents[1]
BASE = {"name": "fuzz", "seeds": 2, "master_seed": 3,
        "problem": {"tasks": "thesis:n=2", "gamma": 0.9},
        "solver": {"order": ["cyclic", "random"], "step": "theorem", "iterations": 4}}
TINY_TOML = ('name = "tiny"\nseeds = 2\nmaster_seed = 3\n[problem]\ntasks = "thesis:n=2"\ngamma = 0.9\n'
             '[solver]\norder = ["cyclic", "random"]\nstep = "theorem"\niterations = 4\n')  # BASE's


def sorted_results(results):
    return results.drop(columns=["solver_time"], errors="ignore").sort_values(["run", "k"]).reset_index(drop=True)


def sorted_runs(out):
    runs = pd.read_parquet(Path(out) / "runs.parquet").drop(columns=["worker", "wall_time", "solver_time"])
    return runs.sort_values("run").reset_index(drop=True)


def optimum_by_hand():
    """f* of BASE's problem, from the thesis' gridworld built directly (not through the sweep)."""
    return ipmd.optimal_objective(ipmd.gridworld.multitask(10, ipmd.gridworld.HELL_COORD[:2], gamma=0.9))


def digest(entry):
    return hashlib.sha256(json.dumps(entry, sort_keys=True).encode()).hexdigest()


def sealed_optimum(record):
    """``record`` (an f* entry) with the digest of its problem and hexadecimal value."""
    return {**record, "sha256": digest({"problem": record["problem"], "optimum_hex": record["optimum_hex"]})}


def sealed_run(record, table_path):
    """``record`` (a run's) with the digest of the record and of its table's bytes."""
    plain = {key: value for key, value in record.items() if key != "sha256"}
    table = hashlib.sha256(Path(table_path).read_bytes()).hexdigest()
    return {**plain, "sha256": digest({"record": plain, "table": table})}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """BASE swept once: the tables a sweep must give whatever was done to its caches."""
    out = tmp_path_factory.mktemp("clean") / "out"
    results = sweeps.sweep(BASE, out, progress=False)
    return sorted_results(results), sorted_runs(out)


@pytest.fixture
def computed(monkeypatch):
    """The problems whose f* a sweep computed instead of reading it."""
    calls = []
    compute = jobs._compute_optimum
    monkeypatch.setattr(jobs, "_compute_optimum", lambda mdp: calls.append(mdp.gamma) or compute(mdp))
    return calls


# -- the f* cache -----------------------------------------------------------------------------------

def shifted(record, by, seal):
    value = record["optimum"] + by
    changed = {**record, "optimum": value, "optimum_hex": value.hex()}
    return json.dumps(sealed_optimum(changed) if seal else changed)


OPTIMUM_TAMPERING = {  # name → (the file's new text from its record and text, the reason the line gives)
    "minus-1-hex-matching": (lambda r, t: shifted(r, -1.0, seal=False), "does not match its digest"),
    "minus-1-hex-and-digest-matching": (lambda r, t: shifted(r, -1.0, seal=True), "below the objective"),
    "wrong-digest": (lambda r, t: json.dumps({**r, "sha256": "0" * 64}), "does not match its digest"),
    "infinity": (lambda r, t: json.dumps({**r, "optimum": float("inf"), "optimum_hex": "inf"}), "not finite"),
    "infinity-sealed": (lambda r, t: json.dumps(sealed_optimum({**r, "optimum": float("inf"), "optimum_hex": "inf"})),
                        "not finite"),
    "nan": (lambda r, t: json.dumps({**r, "optimum": float("nan"), "optimum_hex": "nan"}), "not finite"),
    "not-a-number": (lambda r, t: json.dumps({**r, "optimum": "abc"}), "not a number"),
    "hex-not-a-number": (lambda r, t: json.dumps({**r, "optimum_hex": "0xzz"}), "not a number"),
    "huge-integer": (lambda r, t: json.dumps({**r, "optimum": 10**400}), "not a number"),
    "truncated": (lambda r, t: t[: len(t) // 2], "is not JSON"),
    "no-digest": (lambda r, t: json.dumps({key: value for key, value in r.items() if key != "sha256"}),
                  "carries no digest (written by an older ipmd)"),
}


@pytest.mark.parametrize("forget", ["one-run", "every-run"])
@pytest.mark.parametrize("tamper", list(OPTIMUM_TAMPERING), ids=list(OPTIMUM_TAMPERING))
def test_a_tampered_optimum_is_recomputed_with_one_line(tmp_path, clean, computed, capsys, tamper, forget):
    """One run forgotten: the sweep checks the entry against the three finished runs of its
    problem. Every run forgotten: no finished run is left, and the run that reads the entry
    checks it against its own objectives."""
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    (entry,) = (out / "problems").glob("*.json")
    good = entry.read_text()
    change, reason = OPTIMUM_TAMPERING[tamper]
    entry.write_text(change(json.loads(good), good))
    records = sorted((out / "runs").glob("*.json"))
    for record in records[:1] if forget == "one-run" else records:
        record.unlink()
    computed.clear()
    capsys.readouterr()
    results = sweeps.sweep(BASE, out, progress=False)
    assert computed == [0.9]  # recomputed, once
    assert entry.read_text() == good  # and replaced by the entry the clean sweep wrote
    pd.testing.assert_frame_equal(sorted_results(results), clean[0], check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(out), clean[1], check_exact=True)
    assert (sorted_runs(out).optimum == optimum_by_hand()).all()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"sweep fuzz: {entry} ") and reason in lines[0] and lines[0].endswith(
        "; f* is recomputed"), lines[0]


def test_the_tampered_optimum_would_have_shifted_every_error():
    """What the cache check prevents, computed by hand: f* − 1 makes every error 1.0 smaller,
    and the smallest negative (issue 29)."""
    mdp = ipmd.gridworld.multitask(10, ipmd.gridworld.HELL_COORD[:2], gamma=0.9)
    run = ipmd.ipmd(mdp, 4, ipmd.steps.theorem(2), order="cyclic")
    errors = optimum_by_hand() - run.objective
    assert errors.min() > 0 and (errors - 1.0).min() < 0  # the tampered sweep would report a negative error


def test_workers_that_refute_an_optimum_report_it_in_one_line(tmp_path, clean, capsys):
    """In a pool, each worker that reads the forged f* before its replacement is written checks
    it against its own run and says so; the sweep prints the first note about the file only."""
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    (entry,) = (out / "problems").glob("*.json")
    good = entry.read_text()
    entry.write_text(shifted(json.loads(good), -1.0, seal=True))
    for record in (out / "runs").glob("*.json"):
        record.unlink()
    capsys.readouterr()
    results = sweeps.sweep(BASE, out, jobs=2, progress=False)
    pd.testing.assert_frame_equal(sorted_results(results), clean[0], check_exact=True)
    assert entry.read_text() == good
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sweep fuzz: {entry} holds f* = ") and \
        "of this run" in lines[0], lines


def test_the_finished_runs_refute_an_optimum_that_the_new_runs_cannot(tmp_path, computed, capsys):
    """f* − 0.5 lies below the best objective of BASE's 4-iteration runs (f* − 0.36) but above
    every objective of a 1-iteration run (at most f* − 0.70, computed by hand below): only the
    finished runs show it is wrong, and the sweep that adds the short runs checks it against them."""
    mdp = ipmd.gridworld.multitask(10, ipmd.gridworld.HELL_COORD[:2], gamma=0.9)
    short = ipmd.ipmd(mdp, 1, ipmd.steps.theorem(2), order="cyclic")
    assert max(short.objective0, short.objective.max()) < optimum_by_hand() - 0.5  # the new runs cannot tell
    out = tmp_path / "out"
    results = sweeps.sweep(BASE, out, progress=False)
    assert results.objective.max() > optimum_by_hand() - 0.5  # the finished ones can
    (entry,) = (out / "problems").glob("*.json")
    good = entry.read_text()
    entry.write_text(shifted(json.loads(good), -0.5, seal=True))
    grown = {**BASE, "solver": {**BASE["solver"], "iterations": [4, 1]}}
    computed.clear()
    capsys.readouterr()
    results = sweeps.sweep(grown, out, progress=False)
    assert computed == [0.9] and entry.read_text() == good
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "below the objective" in err and "of its finished run" in err, err
    fresh = sweeps.sweep(grown, tmp_path / "fresh", progress=False)
    pd.testing.assert_frame_equal(sorted_results(results), sorted_results(fresh), check_exact=True)
    assert (results.error == optimum_by_hand() - results.objective).all()


def test_an_entry_within_the_tolerance_is_used(tmp_path, computed, capsys):
    """An f* that lies below an objective of its runs by less than OPTIMUM_TOLERANCE · max(1, |f*|)
    is plausible and used (the tolerance is for rounding), one that lies further below is not."""
    out = tmp_path / "out"
    results = sweeps.sweep(BASE, out, progress=False)
    (entry,) = (out / "problems").glob("*.json")
    record = json.loads(entry.read_text())
    highest = float(results.objective.max())
    for below, used in ((0.5e-8, True), (2e-8, False)):  # max(1, |f*|) = 1 here
        assert abs(record["optimum"]) < 1
        value = highest - below
        entry.write_text(json.dumps(sealed_optimum({**record, "optimum": value, "optimum_hex": value.hex()})))
        sorted((out / "runs").glob("*.json"))[0].unlink()
        computed.clear()
        capsys.readouterr()
        sweeps.sweep(BASE, out, progress=False)
        assert (computed == []) is used
        assert ("below the objective" in capsys.readouterr().err) is not used


def test_an_entry_of_another_problem_is_recomputed_with_one_line(tmp_path, computed, capsys):
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    (entry,) = (out / "problems").glob("*.json")
    record = json.loads(entry.read_text())
    entry.write_text(json.dumps(sealed_optimum({**record, "problem": {"tasks": "thesis", "gamma": 0.9}})))
    sorted((out / "runs").glob("*.json"))[0].unlink()
    computed.clear()
    capsys.readouterr()
    sweeps.sweep(BASE, out, progress=False)
    assert computed == [0.9]
    assert "is the f* of another problem; f* is recomputed" in capsys.readouterr().err


def test_an_entry_no_run_reads_is_left_alone(tmp_path, computed, capsys):
    """Every run finished: no f* is read, and a sweep that only assembles neither checks nor
    removes the entry."""
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    (entry,) = (out / "problems").glob("*.json")
    entry.write_text("{")
    computed.clear()
    capsys.readouterr()
    sweeps.sweep(BASE, out, progress=False)
    assert entry.read_text() == "{" and computed == []
    assert capsys.readouterr().err == f"sweep fuzz: all 4 runs already finished in {out}\n"


# -- kept runs (every sweep, and a notebook sweep's cache) --------------------------------------------

def with_fields(**fields):
    return lambda record, table: {**record, **fields}


def above_optimum(record, table):  # a forged run that beats its own f*: digest and error consistent
    objective = record["optimum"] + 1.0
    return sealed_run({**record, "objective": objective, "error": record["optimum"] - objective}, table)


def error_not_optimum_minus_objective(record, table):
    return sealed_run({**record, "error": record["error"] + 1e-3}, table)


def table_changed(record, table):
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = pq.read_table(table)
    data = data.set_column(data.schema.get_field_index("objective"), "objective",
                           pa.array(data.column("objective").to_numpy() - 0.25))
    pq.write_table(data, table)
    return record


RUN_TAMPERING = {  # name → (the record's new content from it and the table's path, the reason given)
    "objective-above-f*-sealed": (above_optimum, "is not plausible"),
    "error-inconsistent-sealed": (error_not_optimum_minus_objective, "is not plausible"),
    "objective-changed": (with_fields(objective=-0.5), "does not match its digest"),
    "wrong-digest": (with_fields(sha256="0" * 64), "does not match its digest"),
    "table-changed": (table_changed, "does not match its digest"),
    "infinity": (with_fields(objective=float("inf")), "holds objective = inf, not a finite number"),
    "nan": (with_fields(optimum=float("nan")), "holds optimum = nan, not a finite number"),
    "not-a-number": (with_fields(error="abc"), "holds error = 'abc', not a finite number"),
    "huge-integer": (with_fields(objective0=10**400), "holds objective0 = 1000"),
    "missing": (lambda record, table: {key: value for key, value in record.items() if key != "optimum"},
                "holds optimum = None, not a finite number"),
    "truncated": (None, "is not JSON"),
    "no-digest": (lambda record, table: {key: value for key, value in record.items() if key != "sha256"},
                  "1 finished run in"),
}


def tamper_with_run(record_path, tamper):
    change, reason = RUN_TAMPERING[tamper]
    if change is None:
        text = record_path.read_text()
        record_path.write_text(text[: len(text) // 2])
    else:
        record_path.write_text(json.dumps(change(json.loads(record_path.read_text()),
                                                 record_path.with_suffix(".parquet"))))
    return reason


@pytest.mark.parametrize("tamper", list(RUN_TAMPERING), ids=list(RUN_TAMPERING))
def test_a_tampered_run_is_recomputed_with_one_line(tmp_path, clean, capsys, tamper):
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    victim = sorted((out / "runs").glob("*.json"))[1]
    others = {path: path.stat().st_mtime_ns for path in (out / "runs").glob("*.json") if path != victim}
    reason = tamper_with_run(victim, tamper)
    capsys.readouterr()
    results = sweeps.sweep(BASE, out, progress=False)
    pd.testing.assert_frame_equal(sorted_results(results), clean[0], check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(out), clean[1], check_exact=True)
    assert {path: path.stat().st_mtime_ns for path in others} == others  # only the victim ran again
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and reason in lines[0], lines
    if tamper == "no-digest":
        assert lines[0] == (f"sweep fuzz: 1 finished run in {out / 'runs'} carries no digest (written by an older "
                            f"ipmd); recomputed")
    else:
        assert lines[0].startswith(f"sweep fuzz: {victim} ") and lines[0].endswith("; the run is recomputed")


def test_runs_without_digests_are_counted_in_one_line(tmp_path, clean, capsys):
    """Runs written before records carried a digest (as this release's predecessor wrote them):
    all recomputed, one line for all."""
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    for record in (out / "runs").glob("*.json"):
        record.write_text(json.dumps({k: v for k, v in json.loads(record.read_text()).items() if k != "sha256"}))
    capsys.readouterr()
    results = sweeps.sweep(BASE, out, progress=False)
    pd.testing.assert_frame_equal(sorted_results(results), clean[0], check_exact=True)
    assert capsys.readouterr().err == (f"sweep fuzz: 4 finished runs in {out / 'runs'} carry no digest (written by "
                                       f"an older ipmd); recomputed\n")
    assert all("sha256" in json.loads(record.read_text()) for record in (out / "runs").glob("*.json"))


def test_the_tables_carry_no_digest(tmp_path):
    out = tmp_path / "out"
    results = sweeps.sweep(BASE, out, progress=False)
    assert "sha256" not in results and "sha256" not in pd.read_parquet(out / "runs.parquet")
    assert all(len(json.loads(record.read_text())["sha256"]) == 64 for record in (out / "runs").glob("*.json"))


@pytest.fixture
def notebook_specs(tmp_path, monkeypatch):
    monkeypatch.setenv("IPMD_FIGURES_DIR", str(tmp_path / "figures"))
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "tiny.toml").write_text(TINY_TOML)
    return specs


NOTEBOOK_TAMPERING = ([("run", name) for name in RUN_TAMPERING]
                      + [("optimum", name) for name in ("minus-1-hex-matching", "minus-1-hex-and-digest-matching",
                                                        "infinity", "nan", "not-a-number", "truncated")])


@pytest.mark.parametrize("entry, tamper", NOTEBOOK_TAMPERING, ids=[f"{e}-{t}" for e, t in NOTEBOOK_TAMPERING])
def test_a_tampered_notebook_sweep_entry_is_recomputed_with_one_line(tmp_path, notebook_specs, clean, capsys,
                                                                      entry, tamper):
    first, first_runs, _ = sweeps.notebook_sweep("tiny", directory=notebook_specs)
    pd.testing.assert_frame_equal(sorted_results(first), clean[0], check_exact=True)  # the same runs as BASE's
    cache = tmp_path / "figures" / ".sweeps" / "tiny"
    victim = sorted((cache / "runs").glob("*.json"))[0]
    if entry == "run":
        reason = tamper_with_run(victim, tamper)
    else:
        (path,) = (cache / "problems").glob("*.json")
        good = path.read_text()
        change, reason = OPTIMUM_TAMPERING[tamper]
        path.write_text(change(json.loads(good), good))
        victim.unlink()
    capsys.readouterr()
    again, runs, _ = sweeps.notebook_sweep("tiny", directory=notebook_specs)
    pd.testing.assert_frame_equal(sorted_results(again), sorted_results(first), check_exact=True)
    pd.testing.assert_frame_equal(runs.drop(columns=["worker", "wall_time", "solver_time"]).sort_values("run")
                                  .reset_index(drop=True),
                                  first_runs.drop(columns=["worker", "wall_time", "solver_time"]).sort_values("run")
                                  .reset_index(drop=True), check_exact=True)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("sweep tiny: ") and reason in lines[0], lines


# -- the notebook sweep's stamp: a killed writer's temporary is removed -------------------------------

KILLED_WHILE_STAMPING = """
import os, signal, sys
from pathlib import Path
from ipmd.experiments import studies
os.fsync = lambda fd: os.kill(os.getpid(), signal.SIGKILL)  # killed after writing, before the rename
studies._forget_if_the_code_changed(Path(sys.argv[1]))
"""


def test_a_stamp_left_half_written_by_a_killed_process_is_removed(tmp_path, notebook_specs):
    sweeps_dir = tmp_path / "figures" / ".sweeps"
    sweeps_dir.mkdir(parents=True)
    process = subprocess.run([sys.executable, "-c", KILLED_WHILE_STAMPING, str(sweeps_dir / "tiny")], cwd=ROOT,
                             capture_output=True, timeout=300)
    assert process.returncode == -signal.SIGKILL, process.stderr.decode()
    (leftover,) = [path for path in sweeps_dir.iterdir() if path.name.startswith(".tiny.sources.sha256.")]
    assert re.fullmatch(r"\.tiny\.sources\.sha256\.[0-9a-f]{12}\.tmp\.sha256", leftover.name)  # atomic_path's name
    assert not (sweeps_dir / "tiny.sources.sha256").exists()
    other = sweeps_dir / f".other.sources.sha256.{'ab' * 6}.tmp.sha256"  # another sweep's: not this one's to remove
    other.write_text("x")
    sweeps.notebook_sweep("tiny", directory=notebook_specs)
    assert not leftover.exists() and other.exists()
    assert (sweeps_dir / "tiny.sources.sha256").is_file()
    assert sorted(path.name for path in sweeps_dir.iterdir()) == [other.name, "tiny", "tiny.sources.sha256"]


# -- spec errors name the key ----------------------------------------------------------------------

def test_a_negative_master_seed_is_one_line_naming_the_key(tmp_path, capsys):
    from ipmd.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(TINY_TOML.replace("master_seed = 3", "master_seed = -1"))
    with pytest.raises(ValueError, match=re.escape("spec master_seed must be an integer >= 0, got -1")):
        sweeps.load_spec(spec)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "master_seed" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_key_zipped_twice_is_refused_by_name(tmp_path):
    spec = {**BASE, "zip": ["order", "order"]}
    with pytest.raises(ValueError, match=re.escape("spec zip names 'order' twice; each key once")):
        sweeps.load_spec(spec)
    path = tmp_path / "spec.toml"
    path.write_text('zip = ["order", "order"]\n' + TINY_TOML)
    with pytest.raises(ValueError, match=re.escape("spec zip names 'order' twice")):
        sweeps.load_spec(path)


# -- progress bars only on a terminal unless asked for -----------------------------------------------

class Terminal(io.StringIO):
    def isatty(self):
        return True


class LogFile(io.StringIO):
    def isatty(self):
        return False


@pytest.mark.parametrize("stream, progress, shown", [
    (LogFile, None, False), (Terminal, None, True), (LogFile, True, True), (Terminal, False, False),
], ids=["log-default", "terminal-default", "log-forced", "terminal-disabled"])
def test_a_sweep_shows_its_bar_only_on_a_terminal_by_default(tmp_path, monkeypatch, stream, progress, shown):
    err = stream()
    monkeypatch.setattr(sys, "stderr", err)
    options = {} if progress is None else {"progress": progress}  # None is the default
    sweeps.sweep(BASE, tmp_path / "out", **options)
    assert ("sweep fuzz" in err.getvalue() and "4/4" in err.getvalue()) is shown
    if not shown:
        assert err.getvalue() == ""  # nothing at all: no bar, no update


@pytest.mark.parametrize("progress", ["yes", 1, 0.0])
def test_progress_is_true_false_or_none(tmp_path, progress):
    with pytest.raises(TypeError, match=re.escape(f"progress must be a bool or None (None: a bar only on a "
                                                  f"terminal), got {progress!r}")):
        sweeps.sweep(BASE, tmp_path / "out", progress=progress)
    assert not (tmp_path / "out").exists()


def test_a_notebook_build_shows_no_bar_on_a_log_file_by_default(tmp_path, monkeypatch):
    from ipmd import notebooks as runner

    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "tiny.py").write_text("# %%\nx = 1\n# %%\ny = 2\n")
    err = LogFile()
    monkeypatch.setattr(sys, "stderr", err)
    assert [path.name for path in runner.build(notebooks, tmp_path / "out", log=lambda _: None)] == ["tiny.py"]
    assert err.getvalue() == ""
    monkeypatch.setattr(sys, "stderr", terminal := Terminal())
    runner.execute_notebook(notebooks / "tiny.py", tmp_path / "out")  # None: a terminal gets the bar
    assert "tiny.py" in terminal.getvalue() and "2/2" in terminal.getvalue()
