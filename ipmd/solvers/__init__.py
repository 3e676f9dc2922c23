"""Solvers: IPMD (Algorithm 3.1), centralised PMD (Algorithm 2.1) and aggregated IPMD
(:mod:`ipmd.solvers.methods`), the literature's baselines (:mod:`ipmd.baselines`), the sampled
actor-critic (:mod:`ipmd.solvers.actor_critic`), the descent loop they share
(:mod:`ipmd.descent`) and the :class:`Run` they return (:mod:`ipmd.run`)."""

from . import baselines, descent, methods, run
from .actor_critic import actor_critic
from .baselines import adaptive_pmd, federated_npg
from .methods import aggregated_ipmd, ipmd, pmd
from .run import Run

__all__ = ["ipmd", "pmd", "aggregated_ipmd", "actor_critic", "adaptive_pmd", "federated_npg", "Run", "baselines",
           "descent", "methods", "run"]
