"""Deprecated: the old name of :mod:`ipmd.outputs` (it draws nothing; it writes the notebooks'
figures and tables). Importing it warns; it goes in the next release."""

from ._deprecated import warn
from .outputs import *  # noqa: F403
from .outputs import __all__, fast, figures_dir, save_figure, save_table  # noqa: F401

warn("ipmd.plotting", "ipmd.outputs")


def __getattr__(name: str):
    if name == "THESIS_COLORS":
        from .appendix_a import THESIS_COLORS

        return THESIS_COLORS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
