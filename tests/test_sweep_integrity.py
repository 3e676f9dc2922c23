"""The sweep surface under bad specs, bad directories, corrupt state, full disks, dead workers
and signals (issue 22): each case is a clear error (ValueError/TypeError naming the key or the
file; one line and exit 2 on the command line) or the correct result, never a traceback, a
duplicated or mis-seeded row, a half-written file or a write after the sweep has stopped.

Expected values come from outside the code under test: seeds from ``SeedSequence`` directly,
runs from ``ipmd.ipmd`` called by hand, counts of settings and workers worked out in the tables."""

import errno
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
import pytest
from test_signals import as_a_terminal_job

import ipmd
from ipmd import steps
from ipmd.experiments import dispatch, store, studies, sweeps

ROOT = Path(__file__).parents[1]
BASE = {"name": "integrity", "seeds": 2, "master_seed": 3,
        "problem": {"tasks": "thesis:n=2", "gamma": 0.9},
        "solver": {"order": ["cyclic", "random"], "step": "theorem", "iterations": 4}}
TOML = ('name = "integrity"\nseeds = 2\nmaster_seed = 3\n[problem]\ntasks = "thesis:n=2"\ngamma = 0.9\n'
        '[solver]\norder = ["cyclic", "random"]\niterations = 4\n')


def spec_with(top=None, problem=None, solver=None, drop=()):
    spec = {**BASE, **(top or {}), "problem": {**BASE["problem"], **(problem or {})},
            "solver": {**BASE["solver"], **(solver or {})}}
    for section, key in drop:
        del (spec if section == "" else spec[section])[key]
    return spec


def sorted_results(out):
    results = pd.read_parquet(Path(out) / "results.parquet")
    return results.sort_values(["run", "k"]).reset_index(drop=True)


def sorted_runs(out):
    runs = pd.read_parquet(Path(out) / "runs.parquet").drop(columns=["worker", "wall_time", "solver_time"])
    return runs.sort_values("run").reset_index(drop=True)


def listing(out):
    """Every file under ``out`` with its size and modification time."""
    return sorted((str(path.relative_to(out)), path.stat().st_size, path.stat().st_mtime_ns)
                  for path in Path(out).rglob("*") if path.is_file())


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """BASE swept once, serially: the tables every recovered sweep must equal."""
    out = tmp_path_factory.mktemp("clean") / "out"
    sweeps.sweep(BASE, out, progress=False)
    return sorted_results(out), sorted_runs(out)


# -- specs: every refusal names the key ------------------------------------------------------------

REFUSED = [
    # options that do not apply to the method
    ({"solver": {"horizon": 5}}, ValueError, "solver.horizon = 5 does not apply"),
    ({"solver": {"method": "pmd", "order": "cyclic", "q_estimator": "td", "q_budget": 50}}, ValueError,
     "solver.q_estimator = 'td' does not apply"),
    ({"solver": {"q_budget": 100}}, ValueError, "solver.q_budget = 100 does not apply"),
    ({"solver": {"method": "pmd", "order": "cyclic", "epsilon": 0.2}}, ValueError, "solver.epsilon = 0.2 does not"),
    ({"solver": {"q_estimator": "td", "q_budget": 50, "horizon": 3}}, ValueError, "solver.horizon = 3 does not"),
    ({"solver": {"critic_step": 0.5}}, ValueError, "solver.critic_step = 0.5 does not apply"),
    ({"solver": {"c0": 2.0}}, ValueError, "solver.c0 = 2.0 does not apply"),
    ({"solver": {"method": "pmd", "order": "cyclic", "graph": "complete"}}, ValueError, "solver.graph = 'complete'"),
    ({"solver": {"method": "aggregated_ipmd", "mirror": "slsqp"}}, ValueError, "solver.mirror = 'slsqp' does not"),
    ({"solver": {"step": "thesis", "order": "cyclic", "tau": 4}}, ValueError, "solver.tau = 4 does not apply"),
    ({"solver": {"method": "pmd", "order": "random"}}, ValueError, "solver.order = 'random' does not apply"),
    ({"solver": {"q_estimator": "monte_carlo"}}, ValueError, "needs solver.q_budget"),
    ({"solver": {"q_estimator": "td", "q_budget": 50, "mirror": "slsqp"}}, ValueError, "solver.mirror = 'slsqp'"),
    ({"solver": {"q_estimator": "sgd", "q_budget": 50}}, ValueError, "spec solver.q_estimator must be one of"),
    # duplicate settings
    ({"solver": {"order": ["cyclic", "cyclic"]}}, ValueError, "spec solver.order lists 'cyclic' twice"),
    ({"problem": {"gamma": [0.9, 0.90]}}, ValueError, "spec problem.gamma lists 0.9 twice"),
    ({"solver": {"iterations": [4, 5, 4]}}, ValueError, "spec solver.iterations lists 4 twice"),
    ({"problem": {"tasks": ["maze:side=3,tasks=2", "maze:tasks=2,side=3"]}}, ValueError,
     "spec problem.tasks lists 'maze:tasks=2,side=3' twice (as 'maze:side=3,tasks=2')"),
    ({"zip": ["order", "iterations"], "solver": {"order": ["cyclic", "cyclic"], "iterations": [4, 4]}}, ValueError,
     "the values ['cyclic', 4] appear twice"),
    ({"solver": {"method": ["pmd", "actor_critic"], "order": "cyclic", "step": "constant:0.2",
                 "epsilon": [0.1, 0.3]}}, ValueError, "two settings are the same run (solver.epsilon differ"),
    # size, before anything is written
    ({"seeds": 1_000_000_000_000}, ValueError, "2,000,000,000,000 runs (2 settings × 1,000,000,000,000 seeds)"),
    ({"problem": {"gamma": [0.5 + i / 1000 for i in range(100)]},
      "solver": {"order": "cyclic", "iterations": list(range(1, 101)), "tau": list(range(2, 102)),
                 "step": "theorem", "epsilon": [i / 1000 for i in range(100)], "method": "actor_critic",
                 "critic_step": [0.1 + i / 1000 for i in range(100)]}}, ValueError, "more than a sweep may hold"),
    ({"top": None, "record": "all", "seeds": 100, "solver": {"iterations": 10**9}}, ValueError, "would need"),
    # task strings and values
    ({"problem": {"tasks": "maze:side=5,tasks=2,side=6"}}, ValueError,
     "spec problem.tasks: tasks maze: side is given twice"),
    ({"problem": {"tasks": "cube:n=2"}}, ValueError, "spec problem.tasks: tasks must be one of"),
    ({"problem": {"tasks": "maze:side={seed},tasks=2"}}, ValueError, "side must be int, got '{seed}'"),
    ({"problem": {"tasks": "thesis:n=9"}}, ValueError, "spec problem.tasks: tasks thesis:n=N needs N in 1..6"),
    ({"problem": {"gamma": 1.0}}, ValueError, "spec problem.gamma must lie in (0, 1), got 1.0"),
    ({"problem": {"gamma": float("nan")}}, ValueError, "spec problem.gamma must be finite"),
    ({"problem": {"gamma": 10**400}}, ValueError, "spec problem.gamma must be finite"),
    ({"seeds": True}, TypeError, "spec seeds must be int, got True"),
    # ranges and the zip, by key (issue 29: numpy's "expected non-negative integer" named none)
    ({"master_seed": -1}, ValueError, "spec master_seed must be an integer >= 0, got -1"),
    ({"solver": {"order": "bounded", "tau": 0}}, ValueError, "spec solver.tau must be >= 1, got 0"),
    ({"solver": {"q_estimator": "td", "q_budget": -5}}, ValueError, "spec solver.q_budget must be >= 1, got -5"),
    ({"solver": {"q_estimator": "monte_carlo", "q_budget": 500, "horizon": [3, 0]}}, ValueError,
     "spec solver.horizon must be >= 1, got 0"),
    ({"zip": ["order", "order"]}, ValueError, "spec zip names 'order' twice"),
    ({"zip": ["order", "iterations", "order"], "solver": {"iterations": [4, 5]}}, ValueError,
     "spec zip names 'order' twice"),
    ({"seeds": np.float64(2.0)}, TypeError, "spec seeds must be int, got 2.0"),
]


@pytest.mark.parametrize("change, error, message", REFUSED, ids=[f"refused-{i}" for i in range(len(REFUSED))])
def test_a_bad_spec_is_refused_by_name(change, error, message, tmp_path):
    top = {key: value for key, value in change.items() if key not in ("problem", "solver", "top")}
    spec = spec_with(top, change.get("problem"), change.get("solver"))
    with pytest.raises(error, match=re.escape(message)):
        sweeps.load_spec(spec)
    with pytest.raises(error, match=re.escape(message)):
        sweeps.sweep(spec, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()  # refused before anything was written


ACCEPTED = [  # change, settings it expands to (counted by hand)
    ({"seeds": np.int64(2), "master_seed": np.uint32(3)}, 2),
    ({"problem": {"gamma": np.float64(0.9)}, "solver": {"iterations": [np.int64(4), 5]}}, 4),
    ({"solver": {"method": ["pmd", "actor_critic"], "order": "cyclic", "step": "constant:0.2", "epsilon": 0.3}}, 2),
    ({"zip": ["method", "graph"], "solver": {"method": ["ipmd", "federated_npg", "federated_npg"],
                                             "graph": ["ring", "ring", "complete"], "order": "cyclic",
                                             "step": "constant:1"}}, 3),
    ({"zip": ["method", "step"], "solver": {"method": ["ipmd", "adaptive_pmd"], "step": ["theorem", "adaptive"],
                                            "order": "cyclic"}}, 2),
    ({"solver": {"order": ["bounded", "cyclic"], "tau": 3}}, 2),
    ({"solver": {"q_estimator": ["td", "monte_carlo"], "q_budget": 500, "horizon": 4, "order": "cyclic"}}, 2),
]


@pytest.mark.parametrize("change, settings", ACCEPTED, ids=[f"accepted-{i}" for i in range(len(ACCEPTED))])
def test_a_good_spec_loads_to_plain_data(change, settings):
    top = {key: value for key, value in change.items() if key not in ("problem", "solver")}
    spec = sweeps.load_spec(spec_with(top, change.get("problem"), change.get("solver")))
    assert len(sweeps.expand(spec)) == settings
    assert json.loads(json.dumps(spec)) == spec  # no numpy scalar left: the manifest and run ids are JSON


def test_the_horizon_goes_only_to_the_estimator_it_applies_to(tmp_path):
    spec = spec_with(solver={"q_estimator": ["td", "monte_carlo"], "q_budget": 2400, "horizon": 3,
                             "order": "cyclic", "iterations": 2}, top={"seeds": 1})
    sweeps.sweep(spec, tmp_path, progress=False)
    runs = pd.read_parquet(tmp_path / "runs.parquet")
    assert (runs.status == "ok").all(), runs.status.tolist()  # TD was not handed a horizon


@pytest.mark.parametrize("content, message", [
    (b"name = \"x\"\n\xff\xfe = 1\n", "is not UTF-8 text"),
    (b"name = ", "is not valid TOML"),
], ids=["not-utf8", "not-toml"])
def test_a_bad_spec_file_is_named(tmp_path, capsys, content, message):
    from ipmd.cli import main

    path = tmp_path / "spec.toml"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=re.escape(f"spec {str(path)!r} {message}")):
        sweeps.load_spec(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and message in err


# -- the directory: only a sweep of this spec, and corrupt state named or recomputed ----------------

def foreign_results(out):
    out.mkdir()
    pd.DataFrame({"x": [1]}).to_parquet(out / "results.parquet")


def foreign_next_to_a_sweep(name):
    def make(out):
        sweeps.sweep(BASE, out, progress=False)
        target = out / name
        target.parent.mkdir(exist_ok=True)
        target.write_text("mine")
    return make


@pytest.mark.parametrize("make, named", [
    (foreign_results, "holds 'results.parquet' but no manifest.json"),
    (lambda out: (out.mkdir(), (out / "notes.txt").write_text("mine")), "holds 'notes.txt'"),
    (foreign_next_to_a_sweep("notes.txt"), "holds 'notes.txt', which a sweep does not write"),
    (foreign_next_to_a_sweep("runs/notes.txt"), "holds runs/notes.txt, which a sweep does not write"),
    (foreign_next_to_a_sweep("runs/0123456789abcdef.json"), "holds runs/0123456789abcdef.json, which is no run"),
    (foreign_next_to_a_sweep("problems/x.json"), "holds problems/x.json"),
], ids=["results-no-manifest", "foreign-file", "foreign-beside-sweep", "foreign-in-runs", "foreign-run",
        "foreign-problem"])
def test_an_out_directory_with_foreign_files_is_refused_and_left_alone(tmp_path, make, named):
    out = tmp_path / "out"
    make(out)
    before = listing(out)
    with pytest.raises(ValueError, match=re.escape(named)):
        sweeps.sweep(BASE, out, progress=False)
    assert listing(out) == before  # nothing replaced, nothing added


@pytest.mark.parametrize("corrupt, message", [
    ("{}", "is not a sweep manifest (it holds no spec)"),
    ("[1, 2]", "is not a sweep manifest (it holds no spec)"),
    ('{"spec": ', "is not a sweep manifest (JSONDecodeError"),
    ("\xff garbage", "is not a sweep manifest"),
    ('{"spec": {"name": 3}}', "holds a spec that is not valid"),
], ids=["empty-object", "list", "truncated", "garbage", "invalid-spec"])
def test_a_corrupt_manifest_is_named_in_one_line(tmp_path, capsys, corrupt, message):
    from ipmd.cli import main

    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    (out / "manifest.json").write_text(corrupt)
    with pytest.raises(ValueError, match=re.escape(f"{out / 'manifest.json'} {message}")):
        sweeps.sweep(BASE, out, progress=False)
    spec = tmp_path / "spec.toml"
    spec.write_text(TOML)
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "manifest.json" in err and "Traceback" not in err


@pytest.mark.parametrize("suffix, corrupt", [
    (".json", lambda data: data[: len(data) // 2]),  # truncated
    (".json", lambda data: b"{}"),
    (".json", lambda data: b"[1, 2]"),
    (".json", lambda data: b""),
    (".parquet", lambda data: data[: len(data) // 2]),  # truncated: no footer
    (".parquet", lambda data: b"PAR1 garbage"),
    (".parquet", lambda data: b""),
], ids=["record-truncated", "record-empty-object", "record-list", "record-empty", "table-truncated",
        "table-garbage", "table-empty"])
def test_a_corrupt_run_file_is_a_run_not_finished_and_recomputed(tmp_path, clean, suffix, corrupt):
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    victim = sorted((out / "runs").glob(f"*{suffix}"))[0]
    victim.write_bytes(corrupt(victim.read_bytes()))
    others = {path.name: path.stat().st_mtime_ns for path in (out / "runs").glob("*.json") if path.stem != victim.stem}
    sweeps.sweep(BASE, out, progress=False)
    assert {name: (out / "runs" / name).stat().st_mtime_ns for name in others} == others  # only the victim re-ran
    pd.testing.assert_frame_equal(sorted_results(out), clean[0], check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(out), clean[1], check_exact=True)


def test_a_run_table_corrupt_past_its_footer_is_named(tmp_path):
    """A table that cannot be read when the tables are assembled (its pages zeroed) is named in
    one line that says how to recover, not a raw pyarrow error."""
    out = tmp_path / "out"
    sweeps.sweep(BASE, out, progress=False)
    first = sorted((out / "runs").glob("*.parquet"))[0]
    data = first.read_bytes()
    first.write_bytes(data[:4] + b"\x00" * (len(data) - 4 - 200) + data[-200:])
    with pytest.raises(ValueError, match=re.escape(f"{first} is corrupt")) as caught:
        store._results_table(out / "runs", [json.loads(first.with_suffix(".json").read_text())])
    assert "delete it and run the sweep again" in str(caught.value) and "\n" not in str(caught.value)


# -- disk full: atomic writes leave no half file, and a resume completes ---------------------------

def fail_on_call(monkeypatch, owner, name, on_call):
    """Make ``owner.name`` write half a file and raise ENOSPC from its ``on_call``-th call."""
    original, calls = getattr(owner, name), []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) >= on_call:
            target = next(arg for arg in args if isinstance(arg, (str, Path)))
            Path(target).write_bytes(b"PAR1 half")
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, failing)


@pytest.mark.parametrize("which", ["run-table", "run-record", "results"])
def test_a_full_disk_leaves_no_half_file_and_a_resume_completes(tmp_path, monkeypatch, clean, which):
    import pyarrow.parquet as pq

    out = tmp_path / "out"
    if which == "results":
        sweeps.sweep(BASE, out, progress=False)
        before = (out / "results.parquet").read_bytes()
        (out / "runs" / sorted(p.name for p in (out / "runs").glob("*.json"))[0]).unlink()
    with monkeypatch.context() as patch:
        if which == "run-table":
            fail_on_call(patch, pq, "write_table", 2)
        elif which == "run-record":
            original, calls = Path.write_text, []

            def failing(self, text, *args, **kwargs):
                if self.name.startswith(".") and ".json." in self.name and len(calls) >= 1:
                    self.write_bytes(b'{"run": ')
                    raise OSError(errno.ENOSPC, "No space left on device")
                calls.append(1) if ".json." in self.name and "manifest" not in self.name else None
                return original(self, text, *args, **kwargs)

            patch.setattr(Path, "write_text", failing)
        else:
            fail_on_call(patch, pd.DataFrame, "to_parquet", 1)
        with pytest.raises(OSError, match="No space left"):
            sweeps.sweep(BASE, out, progress=False)
    leftovers = [path.name for path in out.rglob(".*")]
    assert leftovers == []  # no temporary file left behind
    if which == "results":
        assert (out / "results.parquet").read_bytes() == before  # the previous table, whole
    for table in (out / "runs").glob("*.parquet"):
        pq.read_table(table)  # every table there is whole
    sweeps.sweep(BASE, out, progress=False)
    pd.testing.assert_frame_equal(sorted_results(out), clean[0], check_exact=True)


# -- seeds: exact integers that reproduce each run ----------------------------------------------

def test_the_seeds_of_both_tables_reproduce_every_run_bit_for_bit(tmp_path):
    spec = spec_with(top={"seeds": 4}, solver={"order": "random", "iterations": 5})
    results = sweeps.sweep(spec, tmp_path, progress=False)
    runs = pd.read_parquet(tmp_path / "runs.parquet")
    stored = pd.read_parquet(tmp_path / "results.parquet")
    expected = [int(np.random.SeedSequence(3, spawn_key=(j,)).generate_state(1, np.uint64)[0]) for j in range(4)]
    assert sorted(int(seed) for seed in runs.seed) == sorted(expected)
    assert any(seed >= 2**63 for seed in expected) and any(seed < 2**63 for seed in expected)  # both sides
    assert runs.seed.dtype == stored.seed.dtype == results.seed.dtype == np.uint64
    mdp = ipmd.gridworld.multitask(10, ipmd.gridworld.HELL_COORD[:2], gamma=0.9)
    finals = set()
    for table, column in ((stored, "seed"), (runs, "seed")):
        for run, seed in table.groupby("run")[column].first().items():
            again = ipmd.ipmd(mdp, 5, steps.theorem(2), order="random", seed=int(seed))
            mine = stored[stored.run == run]
            np.testing.assert_array_equal(mine.objective.to_numpy(), again.objective[mine.k.to_numpy() - 1])
            finals.add(again.objective[-1])
    assert len(finals) > 1  # the seed matters: the random orders differ


def test_committed_tables_with_float_seeds_are_read_with_exact_seeds():
    """The committed sweeps were written before seeds had one dtype: results.parquet holds them
    as float64 (rounded); committed_sweep takes each run's seed from runs.parquet by run id."""
    directory = ROOT / "notebooks" / "sweeps"
    raw = pd.read_parquet(directory / "scaling_tau" / "results.parquet")
    assert raw.seed.dtype == np.float64  # as committed
    results, runs, _ = sweeps.committed_sweep("scaling_tau", directory=directory)
    assert results.seed.dtype == runs.seed.dtype == np.uint64
    exact = pd.read_parquet(directory / "scaling_tau" / "runs.parquet").set_index("run").seed
    assert [int(seed) for seed in results.seed] == [int(exact[run]) for run in results.run]
    assert (results.seed.astype(np.float64).to_numpy() == raw.seed.to_numpy()).all()


def test_committed_tables_whose_seeds_disagree_are_refused(tmp_path):
    results = pd.DataFrame({"run": ["a", "b"], "seed": [1.0, 5.0]})
    runs = pd.DataFrame({"run": ["a", "b"], "seed": np.array([1, 2], np.uint64)})
    with pytest.raises(ValueError, match="disagree on the seeds"):
        studies._committed_seeds(results, runs, tmp_path)


# -- workers ----------------------------------------------------------------------------------

@pytest.mark.parametrize("jobs, runs, cores, expected", [
    (12, 2, 2, 2), (-1, 10, 4, 4), (3, 10, 8, 3), (1, 5, 4, 1), (8, 1, 4, 1), (-1, 3, 16, 3), (16, 100, 4, 4),
])
def test_workers_are_at_most_jobs_runs_and_cores(monkeypatch, jobs, runs, cores, expected):
    monkeypatch.setattr(dispatch, "_cores", lambda: cores)
    assert dispatch.n_workers(jobs, runs) == expected


def loky_workers():
    return [child for child in psutil.Process().children(recursive=True)
            if "popen_loky" in " ".join(child.cmdline())]


def test_jobs_12_for_two_runs_starts_two_workers(tmp_path):
    spec = spec_with(top={"seeds": 1})
    before = {child.pid for child in loky_workers()}
    sweeps.sweep(spec, tmp_path, jobs=12, progress=False)
    expected = min(2, len(os.sched_getaffinity(0)))  # runs, cores
    engine = json.loads((tmp_path / "manifest.json").read_text())["engine"]
    if expected == 1:  # one core: the two runs in this process
        assert engine == "serial" and {child.pid for child in loky_workers()} <= before
    else:  # the reusable pool stays up after the sweep, with its workers
        assert engine == "joblib loky, 2 jobs" and 1 <= len(loky_workers()) <= 2


def test_a_scheduler_without_dask_is_one_line_with_the_hint(tmp_path, monkeypatch, capsys):
    from ipmd.cli import main

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import dask.distributed fails
    with pytest.raises(ModuleNotFoundError, match=re.escape("pip install ipmd[dask]")):
        sweeps.sweep(BASE, tmp_path / "api", scheduler="local", progress=False)
    spec = tmp_path / "spec.toml"
    spec.write_text(TOML)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "cli"), "--scheduler", "local", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install ipmd[dask]" in err


# -- signals and dead workers: the whole pool stops, nothing is written afterwards ------------------

SLOW = ('name = "signals"\nseeds = 10\nmaster_seed = 3\n[problem]\ntasks = "thesis:n=2"\ngamma = 0.9\n'
        '[solver]\norder = ["cyclic", "random"]\niterations = 60\n')


def start_sweep(tmp_path, *extra):
    spec = tmp_path / "spec.toml"
    spec.write_text(SLOW)
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "ipmd", "sweep", str(spec), "--out", str(out), "--quiet",
                                "--jobs", "2", *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               start_new_session=True, preexec_fn=as_a_terminal_job)  # a terminal's job
    deadline = time.time() + 60
    while time.time() < deadline and not list((out / "runs").glob("[!.]*.json")):
        time.sleep(0.01)
    children = psutil.Process(process.pid).children(recursive=True)
    return spec, out, process, children


def alive(processes):
    return [p.pid for p in processes if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.parametrize("signum, status, line", [
    (signal.SIGINT, 130, "ipmd: interrupted"),
    (signal.SIGTERM, 143, "ipmd: terminated"),
], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_whole_sweep_and_a_resume_gives_the_clean_tables(tmp_path, signum, status, line):
    spec, out, process, children = start_sweep(tmp_path)
    assert children or len(os.sched_getaffinity(0)) == 1, "the pool had not started"  # one core: serial
    os.killpg(process.pid, signum)  # the whole group, as Ctrl-C at a terminal or a batch scheduler does
    _, err = process.communicate(timeout=60)
    assert process.returncode == status
    assert err.decode() == line + "\n"  # one line: no loky, tracker or traceback lines
    after = listing(out)
    time.sleep(2)
    assert alive(children) == []  # workers and resource trackers gone
    assert listing(out) == after  # and nothing written since the exit
    finished = len(list((out / "runs").glob("*.json")))
    assert 1 <= finished < 20, finished  # stopped part way
    sweeps.sweep(spec, out, progress=False)
    sweeps.sweep(spec, tmp_path / "clean", progress=False)
    pd.testing.assert_frame_equal(sorted_results(out), sorted_results(tmp_path / "clean"), check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(out), sorted_runs(tmp_path / "clean"), check_exact=True)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="one core: --jobs 2 runs serially, with no worker")
def test_a_killed_worker_is_one_line_and_the_pool_stops(tmp_path):
    spec, out, process, children = start_sweep(tmp_path)
    workers = [child for child in children if "popen_loky" in " ".join(child.cmdline())]
    workers[0].kill()
    _, err = process.communicate(timeout=60)
    assert process.returncode == 1
    lines = err.decode().splitlines()
    assert len(lines) == 1 and "a worker process died" in lines[0] and "running the sweep again resumes" in lines[0], \
        lines
    time.sleep(0.5)
    assert alive(children) == []


@pytest.mark.parametrize("scheduler", [None, "local"], ids=["loky", "dask"])
def test_an_interrupt_in_the_caller_stops_the_pool_before_it_propagates(tmp_path, monkeypatch, scheduler):
    if scheduler:
        pytest.importorskip("dask.distributed")
    store_run, stored = dispatch.store_run, []

    def interrupted(out, result):
        stored.append(store_run(out, result))
        raise KeyboardInterrupt

    monkeypatch.setattr(dispatch, "store_run", interrupted)
    before = set(psutil.Process().children(recursive=True))
    with pytest.raises(KeyboardInterrupt):
        sweeps.sweep(spec_with(top={"seeds": 4}, solver={"iterations": 30}), tmp_path, jobs=2, scheduler=scheduler,
                     progress=False)
    after = listing(tmp_path)
    time.sleep(1)
    started = [child for child in psutil.Process().children(recursive=True) if child not in before]
    assert alive([child for child in started if "resource_tracker" not in " ".join(child.cmdline())]) == []
    assert len(stored) == 1 and listing(tmp_path) == after


def _other_sources(monkeypatch):
    import ipmd._core.paths as paths

    monkeypatch.setattr(paths, "source_digest", lambda: "0" * 64)  # the package changed


def _other_kernels(monkeypatch):
    import threadpoolctl

    real = threadpoolctl.threadpool_info
    monkeypatch.setattr(threadpoolctl, "threadpool_info",  # OpenBLAS picked another CPU kernel
                        lambda: [{**library, "architecture": "SkylakeX"} for library in real()])


@pytest.mark.parametrize("change", [_other_sources, _other_kernels], ids=["sources", "kernels"])
def test_a_notebook_sweep_forgets_runs_made_by_other_code_or_kernels(tmp_path, monkeypatch, change):
    monkeypatch.setenv("IPMD_FIGURES_DIR", str(tmp_path / "figures"))
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "tiny.toml").write_text('name = "tiny"\nseeds = 1\n[problem]\ntasks = "thesis:n=2"\ngamma = 0.9\n'
                                     '[solver]\niterations = 3\n')
    first, first_runs, _ = sweeps.notebook_sweep("tiny", directory=specs)
    cache = tmp_path / "figures" / ".sweeps" / "tiny"
    record = next((cache / "runs").glob("*.json"))
    kept = json.loads(record.read_text())
    # a result the current code would not give, but a valid entry: plausible, with its digest
    kept.update(objective=kept["objective"] - 0.5, error=kept["optimum"] - (kept["objective"] - 0.5))
    del kept["sha256"]
    table = hashlib.sha256(record.with_suffix(".parquet").read_bytes()).hexdigest()
    kept["sha256"] = hashlib.sha256(json.dumps({"record": kept, "table": table}, sort_keys=True).encode()).hexdigest()
    record.write_text(json.dumps(kept))
    again, runs, _ = sweeps.notebook_sweep("tiny", directory=specs)  # same code: the kept run is resumed
    assert runs.objective.iloc[0] == kept["objective"]
    change(monkeypatch)
    fresh, runs, _ = sweeps.notebook_sweep("tiny", directory=specs)
    assert runs.objective.iloc[0] == first_runs.objective.iloc[0] != kept["objective"]
    pd.testing.assert_frame_equal(fresh, first)
