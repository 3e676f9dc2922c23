"""Old names kept for one release after they moved or were renamed: each use warns."""

from __future__ import annotations

import importlib
import warnings


def warn(old: str, new: str) -> None:
    """A DeprecationWarning that ``old`` is now ``new`` and goes in the next release."""
    warnings.warn(f"{old} is deprecated: use {new} (the old name goes in the next release)", DeprecationWarning,
                  stacklevel=3)


def moved(module: str, names: dict[str, str]):
    """A module ``__getattr__`` (PEP 562) serving ``names`` (old name -> ``"package.module.new"``)
    with a DeprecationWarning, and AttributeError for anything else."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        target, _, attribute = names[name].rpartition(".")
        warn(f"{module}.{name}", names[name])
        return getattr(importlib.import_module(target), attribute)

    return __getattr__
