"""Deprecated: the old name of :mod:`ipmd.notebooks` (it executes the notebooks that write the
figures). Importing it warns; it goes in the next release."""

from ._deprecated import warn
from .notebooks import *  # noqa: F403
from .notebooks import __all__  # noqa: F401

warn("ipmd.figures", "ipmd.notebooks")
