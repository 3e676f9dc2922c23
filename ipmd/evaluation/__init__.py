"""Exact evaluation and the mirror step: policies (:mod:`ipmd.policy`), V and Q by linear solves
(:mod:`ipmd.evaluation.exact`, Eqs. (2.1)–(2.2)) with the solver chosen per problem
(:mod:`ipmd.linsolve`), π* by policy iteration, and the mirror step of Algorithm 3.1, KL or
Tsallis (:mod:`ipmd.mirror`), Appendix A's own mirror step and Q, which only reproducing the
thesis' numbers needs (:mod:`ipmd.evaluation.appendix_a`, also ``ipmd.appendix_a``), and the reach
certificate C(π) ≥ f(π*) − f(π) (:mod:`ipmd.evaluation.certificate`)."""

from . import appendix_a, certificate, exact, linsolve, mirror, policy
from .certificate import reach_certificate
from .exact import (
    evaluate,
    evaluation_layout,
    objective,
    optimal_objective,
    optimal_policy,
    solve_values,
    solver_choice,
    solver_name,
    transition_matrix,
)
from .mirror import log_mirror_step, mirror_step, tsallis_mirror_step
from .policy import bregman_kl, check_policy, uniform_policy

__all__ = ["evaluate", "objective", "optimal_policy", "optimal_objective", "transition_matrix", "solve_values",
           "solver_name", "solver_choice", "evaluation_layout", "mirror_step", "tsallis_mirror_step",
           "log_mirror_step", "check_policy", "uniform_policy", "bregman_kl", "reach_certificate", "exact", "linsolve",
           "mirror", "policy", "certificate", "appendix_a"]
