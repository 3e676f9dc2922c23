"""Schedules: the step sizes α_k (:mod:`ipmd.steps`, Theorem 3.6's and Appendix A's) and the task
orders i_k (:mod:`ipmd.orders`, Assumption 1). They depend on nothing but the foundation."""

from . import orders, steps

__all__ = ["orders", "steps"]
