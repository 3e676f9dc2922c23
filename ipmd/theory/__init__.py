"""Theory: Theorem 3.6 and its repaired, proven bound as sympy (:mod:`ipmd.bounds`), the checks of
every lemma on actual iterates (:mod:`ipmd.theory.checks`, whose names this package exports, so
``ipmd.theory.lemma_3_2`` keeps working), the search for violations (:mod:`ipmd.theory.search`)
and the certificates that bound f(π*) − f(π) without f(π*) (:mod:`ipmd.theory.certificates`;
``ipmd.theory.certificate`` is its :func:`~ipmd.theory.certificates.certificate`).

:mod:`ipmd.theory.bounds` and :mod:`ipmd.theory.checks` are the faces users import; the code lives
in one module a topic (issue 32): the sympy forms (:mod:`ipmd.theory.forms`), their numeric
evaluation (:mod:`ipmd.theory.numeric`), the problem's terms ρ*, gap0 and D0
(:mod:`ipmd.theory.terms`), the sampling bounds (:mod:`ipmd.theory.sampling_bounds`), what every
check shares (:mod:`ipmd.theory.trajectories`), the checks of the thesis' lemmas
(:mod:`ipmd.theory.lemmas`) and of the repaired chain (:mod:`ipmd.theory.repaired_chain`), and a
run's errors against the bounds (:mod:`ipmd.theory.iterates`)."""

from . import (
    bounds,
    certificates,
    checks,
    forms,
    iterates,
    lemmas,
    numeric,
    repaired_chain,
    sampling_bounds,
    search,
    selection,
    terms,
    trajectories,
)
from .certificates import SampledCertificate, certificate, sampled_certificate
from .checks import *  # noqa: F403
from .checks import __all__ as _checks
from .selection import select_policy, selected_ipmd

__all__ = [*_checks, "certificate", "sampled_certificate", "SampledCertificate", "select_policy", "selected_ipmd",
           "bounds", "certificates", "checks", "search", "selection", "forms", "numeric", "terms", "sampling_bounds",
           "trajectories", "lemmas", "repaired_chain", "iterates"]
