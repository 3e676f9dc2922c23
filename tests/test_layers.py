"""The package's layers (issue 21): one folder each, the import-linter contracts that hold them,
and the public names that survived the move (every one the README and the docs use)."""

import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ipmd

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")

#: The names the issue fixes, besides every one the README and docs/ name.
FIXED = ["ipmd.ipmd", "ipmd.bounds", "ipmd.theory", "ipmd.gridworld", "ipmd.sampling", "ipmd.experiments",
         "ipmd.generators"]


def _resolve(dotted: str):
    """The object a dotted name names: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attribute in parts[i:]:
            obj = getattr(obj, attribute)
        return obj
    raise ImportError(dotted)


def _documented_names() -> set[str]:
    """Every ``ipmd.x.y`` and ``from ipmd.x import y`` in the README and the docs' Markdown pages."""
    names = set()
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        text = page.read_text()
        names.update(re.findall(r"(?<![\w/.-])ipmd(?:\.[A-Za-z_]\w*)+", text))
        for module, imported in re.findall(r"from (ipmd[\w.]*) import ([\w, ]+)", text):
            names.update(f"{module}.{name.split(' as ')[0].strip()}" for name in imported.split(",") if name.strip())
    return names


def test_every_documented_and_fixed_public_name_imports():
    names = sorted(_documented_names() | set(FIXED))
    assert len(names) > 40  # the scan finds the README's and the docs' names
    broken = []
    for name in names:
        try:
            _resolve(name)
        except (ImportError, AttributeError) as error:
            broken.append(f"{name}: {error}")
    assert broken == []
    assert callable(ipmd.ipmd) and callable(ipmd.theory.lemma_3_2) and callable(ipmd.experiments.sweep)


def test_the_name_scan_catches_a_name_that_went_away():
    with pytest.raises(AttributeError):
        _resolve("ipmd.gridworld.thesis_taskz")
    with pytest.raises(AttributeError):
        _resolve("ipmd.figures")  # retired with its release


@pytest.mark.parametrize("short, home", sorted(ipmd.MODULES.items()))
def test_a_short_module_name_is_its_home_module(short, home):
    module = importlib.import_module(f"ipmd.{short}")
    assert module is importlib.import_module(f"ipmd.{home}")
    assert module.__name__ == module.__spec__.name == f"ipmd.{home}"  # one module, its own spec
    assert getattr(ipmd, short) is module


def test_short_names_import_in_a_fresh_interpreter_without_loading_sympy():
    script = ("import sys; import ipmd.gridworld, ipmd.steps; from ipmd.orders import task_sequence; "
              "assert 'sympy' not in sys.modules and 'matplotlib' not in sys.modules; "
              "from ipmd.bounds import theorem_3_6; import ipmd.theory.bounds as b; "
              "assert b.theorem_3_6 is theorem_3_6; "
              "import importlib; importlib.reload(ipmd.bounds); print('ok')")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT)
    assert done.stdout.strip() == "ok", done.stderr


def test_each_layer_is_one_folder():
    layers = [line.strip().strip('",') for line in (ROOT / "pyproject.toml").read_text().split("layers = [")[1]
              .split("]")[0].splitlines() if line.strip()]
    assert layers[0] == "ipmd.cli" and layers[-1] == "ipmd._core"
    for layer in layers[1:]:
        assert (ROOT / layer.replace(".", "/") / "__init__.py").is_file(), layer
    top = {path.name for path in (ROOT / "ipmd").glob("*.py")}
    assert top == {"__init__.py", "__main__.py", "cli.py"}  # every other module lives in its layer's folder


def _lint(package_root: Path, **options) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], capture_output=True, text=True, cwd=package_root,
                          **options)


def test_the_contracts_hold():
    done = _lint(ROOT)
    assert done.returncode == 0, done.stdout[-3000:]
    assert re.search(r"Contracts: (\d+) kept, 0 broken", done.stdout)


@pytest.mark.parametrize("module, line, contract", [
    ("ipmd/problems/mdp.py", "from ..solvers.run import Run", "Layers: each imports only the layers below it"),
    ("ipmd/sampling/estimators.py", "from ..evaluation.exact import evaluate", "sampling never sees exact values"),
    ("ipmd/_core/io.py", "import ipmd", "No module imports the package root"),
    ("ipmd/evaluation/policy.py", "from .mirror import LOG_FLOOR", "No cycles"),
])
def test_an_import_that_breaks_a_contract_fails_with_the_import_named(tmp_path, module, line, contract):
    copy = tmp_path / "repo"
    copy.mkdir()
    shutil.copy(ROOT / "pyproject.toml", copy)
    shutil.copytree(ROOT / "ipmd", copy / "ipmd", ignore=shutil.ignore_patterns("__pycache__"))
    source = copy / module
    source.write_text(source.read_text() + f"\n{line}  # the import under test\n")
    done = _lint(copy, env={"PYTHONPATH": str(copy), "PATH": "/usr/bin:/bin"})  # the copy, not the installed package
    assert done.returncode == 1, done.stdout[-3000:]
    broken = done.stdout.split("Broken contracts")[1]
    assert contract in broken
    name = module.removesuffix(".py").replace("/", ".")
    assert name in broken or f"- .{name.rpartition('.')[2]} -> " in broken  # the offending module is named


def test_every_source_file_the_readme_and_docs_name_exists():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    named = {path for page in pages for path in re.findall(r"(?<![\w/.])(ipmd/[\w/]+\.py)", page.read_text())}
    assert "ipmd/problems/specs.py" in named  # the scan finds the paths
    assert sorted(path for path in named if not (ROOT / path).is_file()) == []
