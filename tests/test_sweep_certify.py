"""A sweep's ``certify = true`` (issue 31): each run of ``ipmd``, ``pmd`` and ``aggregated_ipmd``
records the reach certificate C(π_k) ≥ f* − f(π_k) at the recorded k, in a column
``certificate``; its objective is that of the run without it, bit for bit; other methods refuse
the key; a spec without the key loads, runs and stores as before; a kept run whose certificates
are damaged is recomputed.

The expected certificates come from a value iteration written here, on the problem's dense P,
for the policies of the run repeated through the API with ``keep_policies=True``.
"""

import hashlib
import json
import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import ipmd
from ipmd.experiments import sweeps
from ipmd.problems.specs import parse_step, parse_tasks

TASKS, GAMMA, K, STEP = "maze:side=3,tasks=2,seed=0", 0.9, 10, "constant:0.5"
SPEC = {"name": "certify", "seeds": 1, "master_seed": 5, "record": "all",
        "problem": {"tasks": TASKS, "gamma": GAMMA},
        "solver": {"method": ["ipmd", "pmd", "aggregated_ipmd"], "step": STEP, "iterations": K, "certify": True}}
PLAIN = {**SPEC, "solver": {key: value for key, value in SPEC["solver"].items() if key != "certify"}}


def certificate_by_hand(mdp, pi):
    """C(π) = max_μ ρᵀ(I − γP_μ)⁻¹ g with g(s) = maxₐ A_π(s, a) of the summed reward: the
    optimal value of reward g by value iteration (to γ^t below 10⁻¹⁴ of max g / (1 − γ))."""
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P.toarray().reshape(S, A, S) if hasattr(mdp.P, "toarray") else np.asarray(mdp.P).reshape(S, A, S)
    R = np.asarray(mdp.R).sum(axis=0)  # (S, A): the summed reward
    P_pi, r_pi = np.einsum("sa,sat->st", pi, P), np.einsum("sa,sa->s", pi, R)
    v = np.linalg.solve(np.eye(S) - mdp.gamma * P_pi, r_pi)
    g = (R + mdp.gamma * P @ v).max(axis=1) - v  # maxₐ Q_π(s, a) − V_π(s)
    w = np.zeros(S)
    for _ in range(int(np.ceil(np.log(1e-14) / np.log(mdp.gamma))) + 1):
        w = (g[:, None] + mdp.gamma * P @ w).max(axis=1)
    return float(np.asarray(mdp.rho) @ w)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """SPEC and PLAIN swept once each: (results, runs) of both."""
    root = tmp_path_factory.mktemp("certify")
    certified = sweeps.sweep(SPEC, root / "certified", progress=False)
    plain = sweeps.sweep(PLAIN, root / "plain", progress=False)
    return (certified, pd.read_parquet(root / "certified" / "runs.parquet"), plain,
            pd.read_parquet(root / "plain" / "runs.parquet"), root)


def test_the_certificate_bounds_the_error_and_is_the_certificate_of_the_recorded_iterate(swept):
    results, runs, *_ = swept
    assert results.certificate.notna().all() and (results.certify == True).all()  # noqa: E712
    optimum = ipmd.optimal_objective(parse_tasks(TASKS, GAMMA))
    assert np.array_equal(results.error, optimum - results.objective)
    # C(π) ≥ f* − f(π) (docs/theory.md, "The reach certificate"); rounding of the two solves: 1e-12
    assert (results.certificate >= results.error - 1e-12).all() and (results.certificate >= 0).all()
    mdp = parse_tasks(TASKS, GAMMA)
    step = parse_step(STEP, mdp.n_tasks, None)
    for method, seed in runs[["method", "seed"]].itertuples(index=False):
        options = {} if method == "pmd" else {"order": "cyclic", "seed": int(seed)}
        run = getattr(ipmd, method)(mdp, K, step, keep_policies=True, **options)
        rows = results[results.method == method].sort_values("k")
        assert np.array_equal(rows.objective.to_numpy(), run.objective)  # the same run, bit for bit
        for k in (1, K // 2, K):  # row k: after update k, π_k = policies[k]
            recorded = rows.certificate.to_numpy()[k - 1]
            by_hand = certificate_by_hand(mdp, run.policies[k])
            assert recorded == pytest.approx(by_hand, rel=1e-9, abs=1e-12), (method, k)
            assert recorded == pytest.approx(ipmd.theory.certificate(mdp, run.policies[k]), rel=1e-9, abs=1e-12)


def test_certify_leaves_every_other_column_bit_identical_and_a_spec_without_it_records_none(swept):
    certified, certified_runs, plain, plain_runs, root = swept
    assert "certificate" not in plain.columns and "certify" not in plain.columns
    assert "certify" not in plain_runs.columns and "certify" not in sweeps.load_spec(PLAIN)["solver"]
    assert json.loads((root / "plain" / "manifest.json").read_text())["spec"] == json.loads(
        json.dumps(sweeps.load_spec(PLAIN)))  # the spec as given: no certify added
    key = ["method", "k"]
    left = certified.drop(columns=["run", "certify", "certificate"]).sort_values(key).reset_index(drop=True)
    right = plain.drop(columns=["run"]).sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(left, right, check_exact=True)


@pytest.mark.parametrize("method", ["actor_critic", "adaptive_pmd", "federated_npg"])
def test_a_method_that_does_not_certify_refuses_certify(method):
    spec = {**SPEC, "solver": {"method": method, "iterations": K, "certify": True}}
    with pytest.raises(ValueError, match=r"solver\.certify = True does not apply.*" + method):
        sweeps.load_spec(spec)
    spec["solver"]["certify"] = False  # the neutral value rides along, as order = "cyclic" does
    assert sweeps.load_spec(spec)["solver"]["certify"] is False


def test_certify_rides_along_on_the_other_methods_of_a_sweep():
    spec = {**SPEC, "solver": {**SPEC["solver"], "method": ["pmd", "actor_critic"]}}
    assert [setting["certify"] for setting in sweeps.expand(sweeps.load_spec(spec))] == [True, True]


@pytest.mark.parametrize("value, error", [
    (1, TypeError), ("true", TypeError), (0.0, TypeError), ([True, False], ValueError), ([True], ValueError),
])
def test_certify_is_one_bool(value, error):
    with pytest.raises(error, match=r"solver\.certify"):
        sweeps.load_spec({**SPEC, "solver": {**SPEC["solver"], "certify": value}})


def test_a_numpy_bool_is_a_bool():
    assert sweeps.load_spec({**SPEC, "solver": {**SPEC["solver"], "certify": np.True_}})["solver"]["certify"] is True


def sealed(record_path, table_path):
    """Rewrite the record's digest for the table now at ``table_path`` (docs/sweeps.md: the
    SHA-256 of the sorted JSON of the record without it and of the table's bytes' SHA-256)."""
    record = json.loads(record_path.read_text())
    plain = {key: value for key, value in record.items() if key != "sha256"}
    table = hashlib.sha256(table_path.read_bytes()).hexdigest()
    entry = {"record": plain, "table": table}
    plain["sha256"] = hashlib.sha256(json.dumps(entry, sort_keys=True).encode()).hexdigest()
    record_path.write_text(json.dumps(plain))


@pytest.mark.parametrize("damage", ["nan", "negative", "missing"])
def test_a_kept_run_with_a_damaged_certificate_is_recomputed(swept, tmp_path, capsys, damage):
    *_, root = swept
    out = tmp_path / "out"
    shutil.copytree(root / "certified", out)
    clean = pd.read_parquet(out / "results.parquet")
    table_path = sorted((out / "runs").glob("*.parquet"))[0]
    table = pq.read_table(table_path)
    if damage == "missing":
        table = table.drop(["certificate"])
    else:
        values = table.column("certificate").to_numpy().copy()
        values[len(values) // 2] = np.nan if damage == "nan" else -1e-3
        table = table.set_column(table.schema.get_field_index("certificate"), "certificate", pa.array(values))
    pq.write_table(table, table_path)
    sealed(table_path.with_suffix(".json"), table_path)
    capsys.readouterr()
    again = sweeps.sweep(SPEC, out, progress=False)
    err = capsys.readouterr().err
    assert f"{table_path.with_suffix('.json')} " in err and "certificate" in err and "recomputed" in err, err
    pd.testing.assert_frame_equal(again, clean,
                                  check_exact=True)


def test_a_log_record_certifies_exactly_the_recorded_updates(tmp_path):
    """record = "log" thins 400 updates (to 115, ``analysis.log_spaced``): those, and only those, are certified
    (ipmd's ``certify`` given their update numbers), each C(π_k) ≥ the error and equal to the
    value iteration above."""
    spec = {**SPEC, "record": "log", "solver": {"method": "ipmd", "step": STEP, "iterations": 400, "certify": True}}
    results = sweeps.sweep(spec, tmp_path / "log", progress=False)
    assert len(results) == ipmd.analysis.log_spaced(400).size < 400 and results.certificate.notna().all()
    assert (results.certificate >= results.error - 1e-12).all()
    mdp = parse_tasks(TASKS, GAMMA)
    run = ipmd.ipmd(mdp, 400, parse_step(STEP, mdp.n_tasks), keep_policies=True)
    for k in (int(results.k.iloc[1]), int(results.k.iloc[-1])):
        recorded = results.loc[results.k == k, "certificate"].item()
        assert recorded == pytest.approx(certificate_by_hand(mdp, run.policies[k]), rel=1e-9, abs=1e-12), k
