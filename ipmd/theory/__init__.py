"""Theory: Theorem 3.6 and its repaired, proven bound as sympy (:mod:`ipmd.bounds`), the checks of
every lemma on actual iterates (:mod:`ipmd.theory.checks`, whose names this package exports, so
``ipmd.theory.lemma_3_2`` keeps working) and the search for violations (:mod:`ipmd.theory.search`)."""

from . import bounds, checks, search
from .checks import *  # noqa: F403
from .checks import __all__ as _checks

__all__ = [*_checks, "bounds", "checks", "search"]
