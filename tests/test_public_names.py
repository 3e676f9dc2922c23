"""Every public name imports from where it did before the house was rearranged (issue 32).

``tests/data/public_names.txt`` was written from the package before its sweep runner, bounds and
checks were split into modules by responsibility: one line per public name, the module a user
imports it from and the name. Moving code must leave each of them importable there.
"""

import importlib
from pathlib import Path

import pytest

NAMES = Path(__file__).parent / "data" / "public_names.txt"


def _listed() -> list[tuple[str, str]]:
    rows = [line.split() for line in NAMES.read_text(encoding="utf-8").splitlines() if not line.startswith("#")]
    return [(module, name) for module, name in rows]


def test_the_list_is_the_whole_public_api_of_the_release() -> None:
    listed = _listed()
    assert len(listed) == len(set(listed)) > 600
    modules = {module for module, _ in listed}
    for expected in ("ipmd", "ipmd.bounds", "ipmd.theory.bounds", "ipmd.theory.checks", "ipmd.experiments.sweeps",
                     "ipmd.experiments", "ipmd.theory"):
        assert expected in modules


@pytest.mark.parametrize("module", sorted({module for module, _ in _listed()}))
def test_every_public_name_imports_as_before(module: str) -> None:
    imported = importlib.import_module(module)
    missing = [name for listed_module, name in _listed() if listed_module == module and not hasattr(imported, name)]
    assert not missing, f"{module} lost {missing}"
