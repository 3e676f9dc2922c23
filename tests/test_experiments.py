"""Sweeps: spec validation, reproducible seeds, engines that agree, resuming, and failures."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ipmd
from ipmd import experiments, steps

ROOT = Path(__file__).parents[1]
TINY = {
    "name": "tiny", "seeds": 2, "master_seed": 3,
    "problem": {"tasks": "maze:side=4,tasks=2,seed=1", "gamma": 0.9},
    "solver": {"order": ["cyclic", "random"], "step": "theorem", "iterations": 40},
}
MOVING = ("worker", "wall_time", "solver_time")  # where and how fast a run went: the only columns engines may change


def runs_table(out):
    return (pd.read_parquet(Path(out) / "runs.parquet").drop(columns=list(MOVING))
            .sort_values("run").reset_index(drop=True))


def results_table(out):
    results = pd.read_parquet(Path(out) / "results.parquet")
    results = results.drop(columns=[column for column in MOVING if column in results])  # solver_time, if recorded
    return results.sort_values(["run", "k"]).reset_index(drop=True)


@pytest.mark.parametrize("change, error, message", [
    ({"colour": "red"}, ValueError, "unknown spec key 'colour'"),
    ({"solver": {"iterations": 10, "speed": 2}}, ValueError, "unknown spec key 'solver.speed'"),
    ({"seeds": "two"}, TypeError, "spec seeds must be int"),
    ({"seeds": [1, 2]}, ValueError, "spec seeds cannot be an list"),
    ({"seeds": 0}, ValueError, "spec seeds must be one integer >= 1"),
    ({"record": "some"}, ValueError, "spec record must be 'log' or 'all'"),
    ({"problem": {"tasks": "thesis", "gamma": "high"}}, TypeError, "spec problem.gamma must be float"),
    ({"problem": {"tasks": 3}}, TypeError, "spec problem.tasks must be str"),
    ({"problem": {"gamma": 0.9}}, ValueError, "spec needs problem.tasks"),
    ({"solver": {"iterations": [10, 2.5]}}, TypeError, "spec solver.iterations must be int"),
    ({"solver": {"iterations": 10, "order": []}}, ValueError, "spec solver.order cannot be an empty list"),
    ({"solver": {"iterations": 10, "method": "sgd"}}, ValueError, "spec solver.method must be one of"),
    ({"solver": {"iterations": 0}}, ValueError, "spec solver.iterations must be >= 1"),
    ({"solver": {"step": "theorem"}}, ValueError, "spec needs solver.iterations"),
])
def test_every_spec_key_is_validated(change, error, message):
    spec = {**TINY, **change}
    with pytest.raises(error, match=__import__("re").escape(message)):
        experiments.load_spec(spec)


def test_spec_from_toml_and_bad_files(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text('name = "t"\nseeds = 1\n[problem]\ntasks = "thesis"\n'
                    '[solver]\niterations = 5\norder = ["cyclic", "shuffled"]\n')
    spec = experiments.load_spec(path)
    assert spec["problem"]["gamma"] == 0.99 and len(experiments.expand(spec)) == 2
    (tmp_path / "bad.toml").write_text("name = ")
    with pytest.raises(ValueError, match="is not valid TOML"):
        experiments.load_spec(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="is not a file"):
        experiments.load_spec(tmp_path / "missing.toml")


def test_each_run_is_reproduced_by_its_seed_through_the_api(tmp_path):
    results = experiments.sweep(TINY, tmp_path / "out", progress=False)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert len(runs) == 4 and (runs.status == "ok").all() and (runs.blas_threads == 1).all()
    mdp = ipmd.gridworld.random_mazes(4, 2, seed=1, gamma=0.9)
    for row in runs.itertuples():
        run = ipmd.ipmd(mdp, 40, steps.theorem(2), order=row.order, seed=int(row.seed))
        mine = results[results.run == row.run]
        np.testing.assert_array_equal(mine.objective.to_numpy(), run.objective[mine.k.to_numpy() - 1])
    # replicate j has the same seed in every setting, from SeedSequence(master_seed) spawned at j
    assert sorted(set(runs.seed)) == sorted(experiments.replicate_seed(3, j) for j in range(2))
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["spec"]["name"] == "tiny" and manifest["engine"] == "serial" and "numpy" in manifest


def test_joblib_processes_give_the_serial_results(tmp_path):
    experiments.sweep(TINY, tmp_path / "serial", progress=False)
    experiments.sweep(TINY, tmp_path / "loky", jobs=2, progress=False)
    pd.testing.assert_frame_equal(results_table(tmp_path / "serial"), results_table(tmp_path / "loky"))
    pd.testing.assert_frame_equal(runs_table(tmp_path / "serial"), runs_table(tmp_path / "loky"))


def test_a_dask_local_cluster_gives_the_serial_results(tmp_path):
    pytest.importorskip("dask.distributed")
    experiments.sweep(TINY, tmp_path / "serial", progress=False)
    experiments.sweep(TINY, tmp_path / "dask", jobs=2, scheduler="local", progress=False)
    pd.testing.assert_frame_equal(results_table(tmp_path / "serial"), results_table(tmp_path / "dask"))
    workers = pd.read_parquet(tmp_path / "dask" / "runs.parquet").worker
    assert workers.str.startswith("tcp://").all()


def test_resume_runs_only_what_is_missing(tmp_path, capsys):
    out = tmp_path / "out"
    experiments.sweep(TINY, out, progress=False)
    clean = results_table(out)
    victim = sorted((out / "runs").glob("*.json"))[0]
    victim.unlink()
    others = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    experiments.sweep(TINY, out, progress=False)
    assert victim.exists()
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json") if p.name in others} == others
    pd.testing.assert_frame_equal(results_table(out), clean)
    capsys.readouterr()
    experiments.sweep(TINY, out, progress=False)
    assert "all 4 runs already finished" in capsys.readouterr().err


def test_a_changed_spec_is_refused_and_more_seeds_run_only_the_new_runs(tmp_path):
    out = tmp_path / "out"
    experiments.sweep(TINY, out, progress=False)
    with pytest.raises(ValueError, match="solver.iterations was 40, now 50"):
        experiments.sweep({**TINY, "solver": {**TINY["solver"], "iterations": 50}}, out, progress=False)
    with pytest.raises(ValueError, match="seeds went from 2 to 1"):
        experiments.sweep({**TINY, "seeds": 1}, out, progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    grown = {**TINY, "seeds": 3, "solver": {**TINY["solver"], "order": ["cyclic", "random", "shuffled"]}}
    results = experiments.sweep(grown, out, progress=False)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert len(after) == 9 and all(after[name] == stamp for name, stamp in before.items())
    assert results.run.nunique() == 9


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    spec = {**TINY, "solver": {**TINY["solver"], "q_estimator": "monte_carlo", "q_budget": [1, 100_000],
                               "order": "cyclic"}}
    with pytest.raises(RuntimeError, match="2 of 4 runs failed.*budget 1 is too small"):
        experiments.sweep(spec, tmp_path / "out", progress=False)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert sorted(runs.status.str[:10]) == ["ValueError", "ValueError", "ok", "ok"]
    results = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert results.run.nunique() == 2 and "transitions" in results


def test_the_command_line_sweeps_and_reports(tmp_path, capsys):
    from ipmd.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text('name = "cli"\nseeds = 1\n[problem]\ntasks = "maze:side=3,tasks=2,seed=0"\ngamma = 0.8\n'
                    '[solver]\niterations = 10\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert "1 runs, 10 rows" in capsys.readouterr().out
    spec.write_text('name = "cli"\nseeds = 1\ncolour = 1\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "other")]) == 2
    assert "unknown spec key 'colour'" in capsys.readouterr().err


def test_a_sweep_killed_part_way_resumes_to_the_clean_result(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "kill"\nseeds = 12\n[problem]\ntasks = "maze:side=6,tasks=3,seed=2"\ngamma = 0.9\n'
                    '[solver]\norder = ["cyclic", "shuffled"]\niterations = 400\n')
    killed = tmp_path / "killed"
    process = subprocess.Popen([sys.executable, "-m", "ipmd", "sweep", str(spec), "--out", str(killed), "--quiet"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((killed / "runs").glob("[!.]*.json"))) < 3:
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    process.communicate(timeout=60)
    finished = len(list((killed / "runs").glob("[!.]*.json")))
    assert 3 <= finished < 24, finished  # it was stopped part way
    experiments.sweep(spec, killed, progress=False)
    experiments.sweep(spec, tmp_path / "clean", progress=False)
    pd.testing.assert_frame_equal(results_table(killed), results_table(tmp_path / "clean"))
    assert len(results_table(killed)) == len(results_table(tmp_path / "clean"))


def test_pmd_and_actor_critic_sweeps_record_every_k(tmp_path):
    spec = {"name": "methods", "seeds": 1, "record": "all",
            "problem": {"tasks": "maze:side=3,tasks=2,seed=0", "gamma": 0.8},
            "solver": {"method": ["pmd", "actor_critic"], "step": "constant:0.2", "iterations": 30, "epsilon": 0.3}}
    results = experiments.sweep(spec, tmp_path / "out", progress=False)
    assert sorted(results.groupby("method").k.max()) == [30, 30]
    assert (results.groupby("method").size() == 30).all()
    critic = results[results.method == "actor_critic"]
    assert critic.transitions.tolist() == list(range(1, 31))  # one transition per iteration
    mdp = ipmd.gridworld.random_mazes(3, 2, seed=0, gamma=0.8)
    np.testing.assert_array_equal(results[results.method == "pmd"].objective, ipmd.pmd(mdp, 30, 0.2).objective)


@pytest.mark.parametrize("section, key", [(section, key) for section, keys in experiments.SPEC_KEYS.items()
                                          for key in keys])
def test_a_wrong_type_is_refused_for_every_key(section, key):
    kind = experiments.SPEC_KEYS[section][key]
    wrong = [1.5] if kind is str else "text"  # a float where a string belongs; a string elsewhere
    wrong = wrong[0] if isinstance(wrong, list) else wrong
    spec = {**TINY, "problem": dict(TINY["problem"]), "solver": dict(TINY["solver"])}
    (spec if section == "" else spec[section])[key] = wrong
    name = f"{section}.{key}" if section else key
    with pytest.raises(TypeError, match=__import__("re").escape(f"spec {name} must be {kind.__name__}")):
        experiments.load_spec(spec)


def test_a_cached_sample_based_run_without_q_error_is_run_again(tmp_path):
    """A finished run written before sample-based runs recorded their estimates' errors (no
    q_error column) is not reused: the sweep runs it again and its table gains the column."""
    import pyarrow.parquet as pq

    spec = {"name": "cache", "seeds": 1, "problem": {"tasks": "thesis:n=2", "gamma": 0.9},
            "solver": {"iterations": 3, "q_estimator": "td", "q_budget": 500}}
    experiments.sweep(spec, tmp_path, jobs=1, progress=False)
    (table,) = (tmp_path / "runs").glob("*.parquet")
    old = pq.read_table(table)
    pq.write_table(old.drop(["q_error", "q_error_max"]), table)  # as an older release wrote it
    experiments.sweep(spec, tmp_path, jobs=1, progress=False)
    assert {"q_error", "q_error_max"} <= set(pq.read_schema(table).names)
