"""Sweeps at the cost of their runs (issue 20, part 4): f* once per problem and cached on disk,
BLAS scanned once per worker, the problem built once per worker, and tables assembled at once
that equal the run-by-run assembly they replace. No timings here: benchmarks/bench_sweep.py."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ipmd
from ipmd._core.io import sha256
from ipmd.experiments import jobs, store
from ipmd.experiments import sweeps as experiments

TWO_PROBLEMS = {
    "name": "cost", "seeds": 3, "master_seed": 3,
    "problem": {"tasks": ["maze:side=3,tasks=2,seed=0", "maze:side=4,tasks=2,seed=1"], "gamma": 0.9},
    "solver": {"order": ["cyclic", "random"], "step": "theorem", "iterations": 20},
}
PER_SEED = {  # a new random problem for each replicate: one f* per seed, shared by the settings
    "name": "per-seed", "seeds": 3, "master_seed": 2,
    "problem": {"tasks": "maze:side=3,tasks=2,seed={seed}", "gamma": 0.8},
    "solver": {"order": ["cyclic", "shuffled"], "step": "theorem", "iterations": 15},
}
MIXED = {  # tables with different columns (transitions for the actor-critic only), targets, every k
    "name": "mixed", "seeds": 3, "master_seed": 0, "record": "all", "targets": [0.5],
    "problem": {"tasks": "maze:side=3,tasks=2,seed=0", "gamma": 0.8},
    "solver": {"method": ["pmd", "actor_critic", "ipmd"], "step": "constant:0.2", "iterations": 25, "epsilon": 0.3},
}


@pytest.fixture
def optimum_calls(monkeypatch):
    """The problems whose f* the sweep computed (rather than read from its cache), in order."""
    calls = []
    compute = jobs._compute_optimum

    def counted(mdp):
        calls.append((mdp.n_states, mdp.gamma))
        return compute(mdp)

    monkeypatch.setattr(jobs, "_compute_optimum", counted)
    return calls


def sorted_results(out):
    results = pd.read_parquet(Path(out) / "results.parquet").drop(columns=["solver_time"], errors="ignore")
    return results.sort_values(["run", "k"]).reset_index(drop=True)


def sorted_runs(out):
    runs = pd.read_parquet(Path(out) / "runs.parquet").drop(columns=["worker", "wall_time", "solver_time"])
    return runs.sort_values("run").reset_index(drop=True)


def forget_runs(out):
    """Remove every run's record, so that a re-run sweep runs them all again."""
    for record in (Path(out) / "runs").glob("*.json"):
        record.unlink()


def test_the_optimum_is_computed_once_per_problem_across_seeds_and_settings(tmp_path, optimum_calls):
    experiments.sweep(TWO_PROBLEMS, tmp_path / "two", progress=False)
    assert sorted(optimum_calls) == [(9, 0.9), (16, 0.9)]  # 12 runs, 2 problems
    assert len(list((tmp_path / "two" / "problems").glob("*.json"))) == 2
    optimum_calls.clear()
    experiments.sweep(PER_SEED, tmp_path / "seed", progress=False)
    assert len(optimum_calls) == 3  # 6 runs, one problem per seed
    runs = pd.read_parquet(tmp_path / "seed" / "runs.parquet")
    assert runs.groupby("seed").optimum.nunique().eq(1).all() and runs.optimum.nunique() == 3


def test_a_resumed_sweep_reads_every_optimum_from_disk(tmp_path, optimum_calls):
    out = tmp_path / "out"
    experiments.sweep(TWO_PROBLEMS, out, progress=False)
    clean_results, clean_runs = sorted_results(out), sorted_runs(out)
    optimum_calls.clear()
    forget_runs(out)
    jobs._built_problem.cache_clear()  # as a new process would start
    experiments.sweep(TWO_PROBLEMS, out, progress=False)
    assert optimum_calls == []  # all 12 runs again, no optimum recomputed
    pd.testing.assert_frame_equal(sorted_results(out), clean_results, check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(out), clean_runs, check_exact=True)


@pytest.mark.parametrize("corrupt", [
    lambda text: "",  # empty
    lambda text: text[: len(text) // 2],  # truncated
    lambda text: "\x00\xff not json",  # garbage
    lambda text: "[1, 2]",  # JSON, not a record
    lambda text: text.replace('"optimum_hex": "', '"optimum_hex": "zz'),  # not a hexadecimal float
    lambda text: json.dumps({**json.loads(text), "optimum": json.loads(text)["optimum"] + 1.0}),  # inconsistent
    lambda text: json.dumps({**json.loads(text), "problem": {"tasks": "thesis", "gamma": 0.9}}),  # another problem
], ids=["empty", "truncated", "garbage", "list", "bad-hex", "inconsistent", "other-problem"])
def test_a_corrupt_cache_file_is_recomputed(tmp_path, optimum_calls, corrupt):
    spec = {**TWO_PROBLEMS, "seeds": 1, "problem": {**TWO_PROBLEMS["problem"], "tasks": "maze:side=3,tasks=2,seed=0"}}
    out = tmp_path / "out"
    experiments.sweep(spec, out, progress=False)
    clean = sorted_results(out)
    (cache,) = (out / "problems").glob("*.json")
    good = cache.read_text()
    cache.write_text(corrupt(good))
    optimum_calls.clear()
    forget_runs(out)
    experiments.sweep(spec, out, progress=False)
    assert optimum_calls == [(9, 0.9)]  # recomputed once, for the two runs
    assert cache.read_text() == good  # and rewritten
    pd.testing.assert_frame_equal(sorted_results(out), clean, check_exact=True)


def test_results_are_the_same_with_and_without_the_cache(tmp_path, monkeypatch):
    experiments.sweep(PER_SEED, tmp_path / "cached", progress=False)
    with monkeypatch.context() as patch:  # every run computes its own f*, as before the cache
        patch.setattr(jobs, "_cached_optimum", lambda path, problem: None)
        patch.setattr(jobs, "_built_problem", jobs._problem)
        experiments.sweep(PER_SEED, tmp_path / "uncached", progress=False)
    pd.testing.assert_frame_equal(sorted_results(tmp_path / "cached"), sorted_results(tmp_path / "uncached"),
                                  check_exact=True)
    pd.testing.assert_frame_equal(sorted_runs(tmp_path / "cached"), sorted_runs(tmp_path / "uncached"),
                                  check_exact=True)
    # and each cached f* is, bit for bit, what ipmd.optimal_objective gives the problem built afresh
    runs = pd.read_parquet(tmp_path / "cached" / "runs.parquet")
    for seed, optimum in runs.groupby("seed").optimum.first().items():
        mdp = ipmd.gridworld.random_mazes(3, 2, seed=int(seed), gamma=0.8)
        assert optimum == ipmd.optimal_objective(mdp)


def test_the_problem_is_built_once_per_worker_across_seeds_and_settings(tmp_path, monkeypatch):
    built = []
    problem = jobs._problem
    monkeypatch.setattr(jobs, "_problem", lambda tasks, gamma: built.append(tasks) or problem(tasks, gamma))
    jobs._built_problem.cache_clear()
    try:
        experiments.sweep({**TWO_PROBLEMS, "problem": {**TWO_PROBLEMS["problem"], "tasks": "thesis:n=2"}},
                          tmp_path / "out", progress=False)
    finally:
        jobs._built_problem.cache_clear()
    assert built == ["thesis:n=2"]  # 6 runs


def test_blas_is_scanned_once_per_worker_and_restored_after_a_serial_sweep(tmp_path, monkeypatch):
    import threadpoolctl

    scans = []

    class Counted(threadpoolctl.ThreadpoolController):
        def __init__(self):
            scans.append(1)
            super().__init__()

    before = [lib["num_threads"] for lib in threadpoolctl.threadpool_info()]
    monkeypatch.setattr(threadpoolctl, "ThreadpoolController", Counted)
    monkeypatch.setattr(jobs, "_BLAS", jobs._OneBlasThread())  # a new worker
    spec = {**TWO_PROBLEMS, "seeds": 4}
    experiments.sweep(spec, tmp_path / "out", progress=False)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert len(runs) == 16 and (runs.blas_threads == 1).all()
    # once, and again only after new modules were imported (the first runs of a fresh process
    # import a few): not two scans a run, 32 here, as threadpool_limits and threadpool_info made
    assert 1 <= len(scans) < 8, scans
    assert [lib["num_threads"] for lib in threadpoolctl.threadpool_info()] == before


# The assembly that _results_table replaced: each run's table read by pandas, its setting
# assigned as columns, and every run's frame concatenated (0.4–1 s for 40 runs).
def run_by_run_results(out: Path) -> pd.DataFrame:
    runs = pd.read_parquet(out / "runs.parquet")
    frames = []
    for run in runs.run:
        row = json.loads((out / "runs" / f"{run}.json").read_text())
        if row["status"] != "ok":
            continue
        frame = pd.read_parquet(out / "runs" / f"{run}.parquet")
        settings = {key: value for key, value in row.items()
                    if key not in store._OUTCOMES and not key.startswith("k_to_")}
        settings["seed"] = np.uint64(settings["seed"])  # one exact integer dtype in every run (issue 22)
        frames.append(frame.assign(**settings)[["run", *settings, *[c for c in frame.columns if c != "run"]]])
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


@pytest.mark.parametrize("spec", [TWO_PROBLEMS, PER_SEED, MIXED], ids=["two-problems", "per-seed", "mixed"])
def test_the_tables_are_those_of_the_run_by_run_assembly(tmp_path, spec):
    out = tmp_path / "out"
    results = experiments.sweep(spec, out, progress=False)
    expected = run_by_run_results(out)
    pd.testing.assert_frame_equal(results, expected, check_exact=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), expected, check_exact=True)
    assert list(results.columns) == list(expected.columns)
    assert results.dtypes.to_dict() == expected.dtypes.to_dict()
    runs = pd.read_parquet(out / "runs.parquet")
    assert runs.seed.ge(2**63).any() and runs.seed.lt(2**63).any()  # seeds on both sides of 2**63
    assert results.seed.dtype == runs.seed.dtype == np.uint64
    if spec is MIXED:
        assert results.transitions.isna().any() and results.transitions.notna().any()
        assert "best_k_to_0.5" in results and "transitions_to_0.5" in results


def test_tables_written_by_pandas_assemble_to_the_same_results(tmp_path, capsys):
    """Run tables that an older release wrote with pandas (large strings, pandas metadata) mix
    with those written with pyarrow into the same results."""
    out = tmp_path / "out"
    results = experiments.sweep(MIXED, out, progress=False)
    for table in sorted((out / "runs").glob("*.parquet"))[::2]:
        pd.read_parquet(table).to_parquet(table, index=False)  # every run is finished: the sweep only assembles
        # Sealed again, as the release that wrote it would have: the digest covers the table's bytes.
        record = table.with_suffix(".json")
        row = json.loads(record.read_text())
        row.pop("sha256")
        # A run's digest (docs/sweeps.md: its record and its table), computed here: SHA-256 of the sorted JSON.
        sealed = json.dumps({"record": row, "table": sha256(table)}, sort_keys=True).encode()
        row["sha256"] = hashlib.sha256(sealed).hexdigest()
        record.write_text(json.dumps(row))
    capsys.readouterr()
    again = experiments.sweep(MIXED, out, progress=False)
    assert "recomputed" not in capsys.readouterr().err  # assembled, not run again
    pd.testing.assert_frame_equal(again, results, check_exact=True)
    pd.testing.assert_frame_equal(again, run_by_run_results(out), check_exact=True)


def test_a_sweep_with_no_finished_run_writes_empty_results(tmp_path):
    spec = {**TWO_PROBLEMS, "seeds": 1, "problem": {"tasks": "maze:side=3,tasks=2,seed=0,slip=2.0", "gamma": 0.9},
            "solver": {**TWO_PROBLEMS["solver"], "order": "cyclic"}}
    with pytest.raises(RuntimeError, match="1 of 1 runs failed"):
        experiments.sweep(spec, tmp_path / "out", progress=False)
    assert pd.read_parquet(tmp_path / "out" / "results.parquet").empty
    assert not list((tmp_path / "out" / "problems").glob("*.json"))  # nothing cached for a failed problem


def test_workers_in_parallel_share_the_cache_and_give_the_serial_results(tmp_path, optimum_calls):
    """Two loky workers start on runs of the same problem: each may compute its f* and write
    the cache file, atomically and with the same bytes; the tables are the serial sweep's."""
    experiments.sweep(TWO_PROBLEMS, tmp_path / "serial", progress=False)
    experiments.sweep(TWO_PROBLEMS, tmp_path / "loky", jobs=2, progress=False)
    cached = {path.name: path.read_bytes() for path in (tmp_path / "serial" / "problems").glob("*.json")}
    assert len(cached) == 2
    assert {path.name: path.read_bytes() for path in (tmp_path / "loky" / "problems").glob("*")} == cached
    pd.testing.assert_frame_equal(sorted_results(tmp_path / "loky"), sorted_results(tmp_path / "serial"),
                                  check_exact=True)
    assert (pd.read_parquet(tmp_path / "loky" / "runs.parquet").blas_threads == 1).all()
