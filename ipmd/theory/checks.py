"""Numeric checks of each ingredient of the proof of Theorem 3.6, along real runs.

Every check returns a :class:`Check` with its worst slack (the smallest value, over iterations
and states, of right-hand side minus left-hand side of the inequality, so ≥ 0 means it held) and
where that worst case is. A check passes when slack ≥ −tolerance. The checks need the iterates:
run the solver with ``keep_policies=True``.

Where the thesis prints an inequality that does not hold, or states it the wrong way round, the
check tests what the proof actually uses and the docstring says what is printed.

Where the code lives
--------------------
This module is the face users import (and :mod:`ipmd.theory` exports its names): it defines
:func:`search_violations` (the violation search's entry, imported on first call) and re-exports
every other name from the module that holds it:

- :mod:`ipmd.theory.trajectories`: :class:`Check`, :class:`Trajectory`, :func:`trajectory`;
- :mod:`ipmd.theory.lemmas`: the thesis' proof, :func:`lemma_3_2` … :func:`lemma_3_5`,
  :func:`assumption_1`, :func:`step_size_sums`, :func:`eq_3_5`, :func:`per_task_gaps`,
  :func:`before_summing`, :func:`lemma_checks`, ``DENSE_LIMIT`` (setting it here sets it there,
  where :func:`lemma_3_3` reads it);
- :mod:`ipmd.theory.repaired_chain`: the repaired chain R1–R7 and E0–E6, :func:`reward_interval`
  … :func:`repaired_checks`;
- :mod:`ipmd.theory.iterates`: :func:`iterate_errors`, :func:`against_bound`,
  :func:`fitted_rate`, :func:`pass_contraction`;
- :mod:`ipmd.theory.certificates`: :func:`advantage_gap`.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import pandas as pd

from . import lemmas
from .certificates import advantage_gap
from .iterates import against_bound, fitted_rate, iterate_errors, pass_contraction
from .lemmas import (
    assumption_1,
    before_summing,
    eq_3_5,
    lemma_3_2,
    lemma_3_3,
    lemma_3_4,
    lemma_3_5,
    lemma_checks,
    per_task_gaps,
    step_size_sums,
)
from .repaired_chain import (
    block_inequality,
    block_order,
    descent_step,
    inexact_step_sums,
    q_error_holds,
    repaired_checks,
    repaired_holds,
    repaired_step_sums,
    reward_interval,
    stationary_average,
    step_length,
    summed_blocks,
    value_drift,
    visitation_average,
)
from .trajectories import Check, Trajectory, trajectory

__all__ = [
    "DENSE_LIMIT",  # noqa: F822 - a property of this module's class, below
    "Check", "Trajectory", "trajectory", "lemma_3_2", "lemma_3_3", "lemma_3_4", "lemma_3_5",
    "assumption_1", "step_size_sums", "eq_3_5", "per_task_gaps", "before_summing", "lemma_checks",
    "iterate_errors", "against_bound", "fitted_rate", "reward_interval", "block_order", "step_length",
    "stationary_average", "descent_step", "value_drift", "block_inequality", "summed_blocks",
    "repaired_step_sums", "repaired_holds", "repaired_checks", "search_violations", "advantage_gap",
    "pass_contraction", "q_error_holds", "visitation_average", "inexact_step_sums",
]  # fmt: skip


def search_violations(**options: Any) -> pd.DataFrame:
    """Search small MDPs for runs that break a bound form; see :func:`ipmd.theory.search.search_violations`."""
    from .search import search_violations as search

    return search(**options)


class _Checks(types.ModuleType):
    """This module, whose ``DENSE_LIMIT`` is :mod:`ipmd.theory.lemmas`' own: reading it here reads
    it there and setting it here (``checks.DENSE_LIMIT = 20_000``, or a test's monkeypatch) sets it
    where :func:`lemma_3_3` reads it, as when the check was defined in this module."""

    @property
    def DENSE_LIMIT(self) -> int:  # noqa: N802 - the module attribute's name
        return lemmas.DENSE_LIMIT

    @DENSE_LIMIT.setter
    def DENSE_LIMIT(self, value: int) -> None:  # noqa: N802
        lemmas.DENSE_LIMIT = value


sys.modules[__name__].__class__ = _Checks
