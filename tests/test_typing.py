"""The public API is annotated (ipmd ships ``py.typed``): every function, method and property
exported by a public module's ``__all__`` annotates each of its parameters and its return.

``make test`` runs mypy over ipmd/ with ``disallow_untyped_defs`` (pyproject.toml's [tool.mypy]),
which checks every function's annotations against its body; this test holds the exported names to
being annotated at all, from the objects users import, without running mypy. ``ipmd/__init__.py``
is lazy (PEP 562) and re-exports names of the layer modules, so the modules below it are walked.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import types

import pytest

import ipmd

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def public_modules() -> list[types.ModuleType]:
    """Every module and package below ipmd whose dotted name has no part starting with ``_``."""
    names = sorted(info.name for info in pkgutil.walk_packages(ipmd.__path__, "ipmd.")
                   if not any(part.startswith("_") for part in info.name.split(".")))
    return [importlib.import_module(name) for name in names]


def _function(obj: object) -> types.FunctionType | None:
    """The Python function behind ``obj`` (through functools wrappers and numba's dispatchers),
    or None if it is not one."""
    obj = getattr(obj, "py_func", obj)  # a compiled kernel: numba keeps the Python function
    obj = inspect.unwrap(obj) if callable(obj) else obj
    return obj if isinstance(obj, types.FunctionType) else None


def _ours(function: types.FunctionType) -> bool:
    """Written in ipmd's sources (not a library's, and not code a decorator generated, such as a
    dataclass's __init__, whose annotations are its fields')."""
    return function.__module__.startswith("ipmd") and function.__code__.co_filename.endswith(".py")


def missing_annotations(function: types.FunctionType, *, method: bool = False) -> list[str]:
    """The parameters (and ``return``) of ``function`` without an annotation; a method's first
    parameter (self or cls) needs none."""
    annotations = function.__annotations__
    parameters = list(inspect.signature(function).parameters)
    if method and parameters:
        parameters = parameters[1:]
    missing = [name for name in parameters if name not in annotations]
    if "return" not in annotations:
        missing.append("return")
    return missing


def _members(cls: type) -> list[tuple[str, types.FunctionType]]:
    """The public methods and properties a class defines itself (``__init__`` and ``__call__``
    included), as (qualified name, function)."""
    out = []
    for name, value in vars(cls).items():
        if name.startswith("_") and name not in ("__init__", "__call__"):
            continue
        if isinstance(value, property):
            value = value.fget
        elif isinstance(value, (staticmethod, classmethod)):
            value = value.__func__
        function = _function(value)
        if function is not None and _ours(function):
            out.append((f"{cls.__module__}.{cls.__qualname__}.{name}", function))
    return out


def exported_functions() -> dict[str, tuple[types.FunctionType, bool]]:
    """Every function, method and property of the public API: qualified name -> (function, is a
    method). Each object is listed once, under the module that defines it."""
    found: dict[str, tuple[types.FunctionType, bool]] = {}
    for module in public_modules():
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if isinstance(obj, type):
                if obj.__module__.startswith("ipmd"):
                    for qualified, function in _members(obj):
                        found.setdefault(qualified, (function, True))
                continue
            function = _function(obj)
            if function is not None and _ours(function):
                found.setdefault(f"{function.__module__}.{function.__qualname__}", (function, False))
    return found


def test_the_walk_finds_the_api():
    """The collection itself: the package's main entry points are among the functions checked,
    so an empty or partial walk cannot pass the test below."""
    found = exported_functions()
    for name in ("ipmd.solvers.methods.ipmd", "ipmd.evaluation.exact.evaluate", "ipmd.problems.mdp.MultiTaskMDP.dense",
                 "ipmd.solvers.run.Run.save", "ipmd.schedules.steps.StepSize.__call__", "ipmd.theory.bounds.repaired",
                 "ipmd.sampling.estimators.td_q"):
        assert name in found, name
    assert len(found) > 150, len(found)  # every layer's functions, not a few modules'


def test_every_public_function_is_annotated():
    """Each parameter and the return of every exported function, method and property."""
    unannotated = {name: missing for name, (function, method) in sorted(exported_functions().items())
                   if (missing := missing_annotations(function, method=method))}
    assert not unannotated, "\n".join(f"{name}: no annotation for {', '.join(missing)}"
                                      for name, missing in unannotated.items())


def test_the_check_names_what_is_missing():
    """The checker itself, on functions written here: it names each parameter left bare and the
    return, and accepts a fully annotated function and a method's bare self."""
    def bare(x, y: int, *args, **kwargs):
        return x

    def full(x: int, *args: int, **kwargs: str) -> int:
        return x

    class Thing:
        def method(self, x: int) -> int:
            return x

    assert missing_annotations(bare) == ["x", "args", "kwargs", "return"]
    assert missing_annotations(full) == []
    assert missing_annotations(Thing.method, method=True) == []
    assert missing_annotations(Thing.method) == ["self"]
