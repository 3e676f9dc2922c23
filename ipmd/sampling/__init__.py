"""Learning from samples: the simulator, Q estimated by Monte Carlo rollouts (Algorithm 2.2) or by
TD(0) (Algorithm 2.3), the exploration and step tables they share, and a Gymnasium view of a task.
It knows problems and policies, never the solvers that use it."""

from . import estimators
from .estimators import (
    ESTIMATORS,
    Simulator,
    StepTable,
    TransitionModel,
    as_gymnasium,
    check_exploration,
    monte_carlo_q,
    monte_carlo_rounds,
    resolve_estimator,
    td_q,
    td_transition,
    truncation_bias_bound,
    visit_schedule,
)

__all__ = ["Simulator", "as_gymnasium", "monte_carlo_q", "monte_carlo_rounds", "td_q", "truncation_bias_bound",
           "ESTIMATORS", "resolve_estimator", "TransitionModel", "td_transition", "StepTable", "check_exploration",
           "visit_schedule", "estimators"]
