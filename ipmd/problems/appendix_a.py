"""Appendix A's data: the colours of the thesis' figures.

- :data:`THESIS_COLORS`: the colours of ``maze_env.py``'s mazes and ``IPMD.py``'s curves.

The thesis' mazes themselves are in :mod:`ipmd.gridworld`. Appendix A's mirror step and Q
(:func:`~ipmd.evaluation.appendix_a.slsqp_mirror_step`, :func:`~ipmd.evaluation.appendix_a.appendix_q`)
are evaluation, not problems: they live in :mod:`ipmd.evaluation.appendix_a`, which is also the
short name ``ipmd.appendix_a`` and hands :data:`THESIS_COLORS` on, so ``from ipmd.appendix_a import
slsqp_mirror_step, THESIS_COLORS`` is the one import a user needs.

Their old names here, ``ipmd.problems.appendix_a.slsqp_mirror_step`` and ``.appendix_q``, still
work for one release and warn (a :class:`FutureWarning` naming the new home, scikit-learn's habit):
the problem layer cannot import the evaluation layer, so they are looked up only when asked for.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

__all__ = ["THESIS_COLORS"]

#: Appendix A, maze_env.py.
THESIS_COLORS = {
    "goal": "#D8B25C",
    "agent": "#A5AB81",
    "wall": "#F24F5C",
    "grid": "#595959",
    "path": "#90EE90",  # the thesis' figures draw paths light green (maze_env.py: "#4169E1")
    "line": "#94B6D2",  # IPMD.py's line_color
}

#: The names that moved to the evaluation layer (issue 32): old name -> its new module.
_MOVED = {"slsqp_mirror_step": "ipmd.evaluation.appendix_a", "appendix_q": "ipmd.evaluation.appendix_a"}


def __getattr__(name: str) -> Any:
    """The moved names, with a FutureWarning (PEP 562); AttributeError for anything else.

    Deprecated since the split of issue 32; goes in the next release. The module is named as a
    string and imported on use: a deprecation shim, not an import of a higher layer.
    """
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    home = _MOVED[name]
    warnings.warn(f"{__name__}.{name} has moved to {home}.{name} (also ipmd.appendix_a.{name}); "
                  f"the old name goes in the next release", FutureWarning, stacklevel=2)
    return getattr(importlib.import_module(home), name)
