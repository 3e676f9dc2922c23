"""The notebooks are tests: each is executed in its fast setting (every cell, every assertion)."""

import json
from pathlib import Path

import pandas as pd
import pytest

from ipmd import notebooks as runner

NOTEBOOKS = Path(__file__).parents[1] / "notebooks"
EXPECTED = {
    "figure_4_1_gridworlds": ["figure_4_1.pdf", "figure_4_1.png", "figure_4_1.csv", "figure_4_1_certificates.csv"],
    "figure_4_2_convergence": ["figure_4_2.pdf", "figure_4_2.png", "figure_4_2.csv", "figure_4_2_certificates.csv"],
    "theory": ["theory_iterates.png", "theory_iterates.csv", "theory_rates.csv", "theory_checks.csv",
               "theory_claims.csv", "theory_search.csv", "theory_certificates.csv"],
    "beyond_the_thesis": ["beyond_the_thesis.png", "beyond_pmd_vs_ipmd.csv", "beyond_orders.csv", "beyond_sweep.csv"],
    "sample_complexity": ["sample_complexity.png", "sample_complexity.csv", "sample_complexity_runs.csv",
                          "sample_complexity_certificates.csv"],
    "aggregated": ["aggregated.png", "aggregated_methods.csv", "aggregated_rates.csv", "aggregated_checks.csv",
                   "aggregated_sampled.csv", "aggregated_tuning.csv", "aggregated_random.csv",
                   "aggregated_certificates.csv"],
    "scaling": ["scaling.png", "scaling.csv", "scaling_exponents.csv", "scaling_curves.csv"],
    "sample_scaling": ["sample_scaling.png", "sample_scaling.csv", "sample_scaling_slopes.csv",
                       "sample_scaling_bound.csv"],
    "certificates": ["certificates.png", "certificates_run.csv", "certificates_bound.csv", "certificates_stops.csv",
                     "certificates_local_rate.csv", "certificates_local_rate_mazes.csv"],
    "environments": ["environments.png", "environments_problems.csv", "environments_methods.csv",
                     "environments_checks.csv", "environments_scale.csv", "environments_advantages.csv",
                     "environments_steps.csv", "environments_live.csv", "environments_model_free.csv",
                     "environments_certificates.csv"],
}


def test_every_notebook_is_listed():
    assert {p.stem for p in runner.notebook_paths(NOTEBOOKS)} == set(EXPECTED)


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """``executed(name)``: the directory into which the notebook ``name`` was executed in the fast
    setting, once per module (per xdist worker), on first request; read only. The determinism
    test compares a second run with the first that test_notebook_executes made."""
    directories: dict[str, Path] = {}

    def execute(name: str) -> Path:
        if name not in directories:
            out = tmp_path_factory.mktemp(name)
            runner.execute_notebook(NOTEBOOKS / f"{name}.py", out, fast=True)
            directories[name] = out  # only once it ran through: a failure fails every test asking again
        return directories[name]

    return execute


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_executes(name, executed):
    out = executed(name)
    for output in EXPECTED[name]:
        assert (out / output).stat().st_size > 0, output


def test_figures_are_deterministic(tmp_path, executed):
    first = executed("figure_4_1_gridworlds")  # test_notebook_executes' run, or one made here
    runner.execute_notebook(NOTEBOOKS / "figure_4_1_gridworlds.py", tmp_path / "b", fast=True)
    for output in EXPECTED["figure_4_1_gridworlds"]:
        assert (first / output).read_bytes() == (tmp_path / "b" / output).read_bytes(), output


@pytest.fixture
def environment_once(monkeypatch):
    """``runner.environment()`` measured once for the test, each build getting a copy: its probe
    starts an interpreter (about 0.3 s a build), and consecutive builds on one machine see the same
    environment anyway. test_provenance_is_written_by_a_build keeps the real probe at every build
    (and that an unchanged environment re-executes nothing), test_a_changed_environment_… a changed one."""
    import copy

    measured = runner.environment()
    monkeypatch.setattr(runner, "environment", lambda: copy.deepcopy(measured))


def test_build_reruns_only_what_changed(tmp_path, environment_once):
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    source = ("# %%\nfrom ipmd.outputs import save_table\nimport pandas as pd\n"
              "save_table(pd.DataFrame({'a': [1]}), 'tiny')\n")
    (notebooks / "tiny.py").write_text(source)
    out = tmp_path / "out"
    assert [p.name for p in runner.build(notebooks, out, log=lambda _: None)] == ["tiny.py"]
    assert runner.build(notebooks, out, log=lambda _: None) == []
    (notebooks / "tiny.py").write_text(source + "\n# changed\n")
    assert [p.name for p in runner.build(notebooks, out, log=lambda _: None)] == ["tiny.py"]
    assert pd.read_csv(out / "tiny.csv").a.tolist() == [1]
    assert runner.build(notebooks, out, log=lambda _: None) == []
    (out / "tiny.csv").unlink()  # a missing output makes the notebook stale
    assert [p.name for p in runner.build(notebooks, out, log=lambda _: None)] == ["tiny.py"]
    (out / "tiny.csv").write_text("a\n")  # so does a truncated or altered one
    assert [p.name for p in runner.build(notebooks, out, log=lambda _: None)] == ["tiny.py"]
    assert pd.read_csv(out / "tiny.csv").a.tolist() == [1]


def test_a_failing_assertion_fails_the_build(tmp_path):
    from nbclient.exceptions import CellExecutionError

    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "bad.py").write_text("# %%\nassert 1 == 2, 'the figure is wrong'\n")
    with pytest.raises(CellExecutionError, match="the figure is wrong"):
        runner.build(notebooks, tmp_path / "out", log=lambda _: None)
    assert not (tmp_path / "out" / ".stamps" / "bad.json").exists()


FIGURES = Path(__file__).parents[1] / "paper_figures"


def test_committed_figure_4_2_numbers_match_a_fresh_run():
    """Regression on the numbers behind the committed Figure 4.2, not its pixels."""
    import numpy as np

    import ipmd
    from ipmd import steps

    table = pd.read_csv(FIGURES / "figure_4_2.csv")
    mdp = ipmd.gridworld.thesis_tasks()
    for line, schedule in (("exact step, Appendix A's α_k", steps.thesis_code(6)),
                           ("exact step, Theorem 3.6's α_k", steps.theorem(6))):
        committed = table[table.line == line]
        assert len(committed) == 600
        np.testing.assert_allclose(committed.objective, ipmd.ipmd(mdp, 600, schedule).objective, rtol=1e-10)
    assert (table.error <= table.theorem_3_6).all() and (table.error <= table.trivial).all()


def test_every_committed_table_has_its_settings_beside_it():
    tables = sorted(FIGURES.glob("*.csv"))
    assert tables
    for table in tables:
        record = json.loads(table.with_suffix(".settings.json").read_text())
        assert record["table"] == table.name and record["setting"] == "full", table.name
        assert set(record) - {"table", "setting"}, f"{table.name}: no settings recorded"


def test_committed_figure_4_1_paths_match():
    import ipmd
    from ipmd import gridworld as gw

    table = pd.read_csv(FIGURES / "figure_4_1.csv")
    mdp = gw.thesis_tasks()
    union = table[table.panel == "union"].sort_values("step")
    assert union.state.tolist() == gw.greedy_path(mdp, ipmd.optimal_policy(mdp))


# --- how notebooks are executed: kernel transport, progress, provenance -----------------------

ROOT = Path(__file__).parents[1]

TINY = """# %%
from ipykernel.kernelapp import IPKernelApp
assert IPKernelApp.instance().transport == "ipc", IPKernelApp.instance().transport
# %%
from ipmd.outputs import save_table
import pandas as pd
save_table(pd.DataFrame({'a': [1]}), 'tiny')
"""


def _tiny(tmp_path, source=TINY):
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir(exist_ok=True)
    (notebooks / "tiny.py").write_text(source)
    return notebooks


def test_the_kernel_runs_over_ipc_without_the_tcp_warning(tmp_path):
    notebooks = _tiny(tmp_path)
    log = tmp_path / "kernel.log"
    runner.execute_notebook(notebooks / "tiny.py", tmp_path / "out", kernel_log=log)  # the cell asserts ipc
    assert "without encryption" not in log.read_text()
    assert (tmp_path / "out" / "tiny.csv").is_file()


def test_a_build_shows_a_bar_over_the_cells(tmp_path, capsys):
    runner.build(_tiny(tmp_path), tmp_path / "out", log=lambda _: None, progress=True)
    err = capsys.readouterr().err
    assert "tiny.py" in err and "2/2" in err and "cell" in err


def test_provenance_is_written_by_a_build(tmp_path):
    import platform
    import subprocess

    import numpy as np

    from ipmd._core.io import sha256

    notebooks = _tiny(tmp_path)
    (notebooks / "bad.py").write_text("# %%\nassert False, 'broken'\n")
    out = tmp_path / "out"
    from nbclient.exceptions import CellExecutionError

    with pytest.raises(CellExecutionError):
        runner.build(notebooks, out, log=lambda _: None)
    record = json.loads((out / runner.PROVENANCE).read_text())  # written after a failed build too
    assert set(record["notebooks"]) == set()  # bad.py failed before tiny.py ran (sorted order)
    (notebooks / "bad.py").unlink()
    runner.build(notebooks, out, log=lambda _: None)
    first = (out / runner.PROVENANCE).read_bytes()
    record = json.loads(first)
    assert record["setting"] == "full"
    assert record["python"]["version"] == platform.python_version()
    assert record["packages"]["numpy"] == np.__version__
    for name in ("scipy", "pandas", "matplotlib", "sympy", "jupytext", "nbclient", "ipykernel"):
        assert record["packages"][name], name
    assert record["blas"] and all(library["internal_api"] for library in record["blas"])
    tiny = record["notebooks"]["tiny.py"]
    assert tiny["outputs"] == {name: sha256(out / name) for name in ("tiny.csv", "tiny.settings.json")}
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode == 0:  # a clone: the revision the notebook ran at
        assert tiny["git"]["revision"] == head.stdout.strip()
    lock = ROOT / "requirements.lock"
    assert record["lock"]["sha256"] == (sha256(lock) if lock.is_file() else None)
    assert runner.build(notebooks, out, log=lambda _: None) == []
    assert (out / runner.PROVENANCE).read_bytes() == first  # nothing ran: the same record


def test_a_changed_environment_makes_every_notebook_stale(tmp_path, monkeypatch):
    notebooks = _tiny(tmp_path)
    out = tmp_path / "out"
    assert len(runner.build(notebooks, out, log=lambda _: None)) == 1
    real = runner.environment()
    changed = {**real, "packages": {**real["packages"], "numpy": "0.0"}}
    monkeypatch.setattr(runner, "environment", lambda: changed)
    assert len(runner.build(notebooks, out, log=lambda _: None)) == 1
    assert runner.build(notebooks, out, log=lambda _: None) == []


def test_an_empty_or_missing_notebooks_directory_creates_nothing(tmp_path):
    (tmp_path / "empty").mkdir()
    for notebooks in (tmp_path / "empty", tmp_path / "missing"):
        with pytest.raises(ValueError, match="notebooks directory"):
            runner.build(notebooks, tmp_path / "out", log=lambda _: None)
    assert not (tmp_path / "out").exists()


def test_default_paths_come_from_the_repository_root(tmp_path, monkeypatch):
    from ipmd import outputs

    monkeypatch.chdir(tmp_path)
    assert runner.default_output(False) == ROOT / "paper_figures"
    assert runner.default_output(True) == ROOT / "build" / "figures-fast"
    monkeypatch.delenv("IPMD_FIGURES_DIR", raising=False)
    monkeypatch.delenv("IPMD_FAST", raising=False)
    assert outputs.figures_dir() == ROOT / "build" / "figures"  # a notebook run by hand
    monkeypatch.setenv("IPMD_FAST", "1")
    assert outputs.figures_dir() == ROOT / "build" / "figures-fast"
    monkeypatch.setenv("IPMD_FIGURES_DIR", str(tmp_path / "here"))
    assert outputs.figures_dir() == tmp_path / "here"
    assert not (tmp_path / "paper_figures").exists() and not (tmp_path.parent / "paper_figures").exists()
