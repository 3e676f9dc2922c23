"""ipmd: Incremental Policy Mirror Descent for multi-task reinforcement learning.

The reproducible artifact of "Sample Complexity of Incremental Policy Gradient Methods for
Solving Multi-Task Reinforcement Learning": multi-task MDPs, exact and sample-based IPMD
(Algorithm 3.1), centralised PMD (Algorithm 2.1), the thesis' GridWorlds (Chapter 4), and the
bound of Theorem 3.6 as code.

``import ipmd`` loads numpy, scipy and pandas but not sympy, matplotlib or nbclient: the
submodules that need them (``bounds``, ``theory``, ``outputs``, ``notebooks``, …) are imported on
first access, ``ipmd.bounds`` or ``from ipmd import bounds``, and ``bounds`` builds its sympy
expressions only when one is used.
"""

import importlib

from . import gridworld, orders, sampling, steps
from .actor_critic import actor_critic
from .appendix_a import slsqp_mirror_step
from .evaluation import evaluate, objective, optimal_objective, optimal_policy
from .mdp import PROBABILITY_ATOL, MultiTaskMDP
from .mirror import log_mirror_step, mirror_step
from .policy import bregman_kl, check_policy, uniform_policy
from .run import Run
from .solvers import aggregated_ipmd, ipmd, pmd

__all__ = [
    "MultiTaskMDP",
    "actor_critic",
    "analysis",
    "baselines",
    "bounds",
    "sampling",
    "theory",
    "PROBABILITY_ATOL",
    "Run",
    "bregman_kl",
    "check_policy",
    "evaluate",
    "gridworld",
    "ipmd",
    "aggregated_ipmd",
    "log_mirror_step",
    "mirror_step",
    "objective",
    "optimal_objective",
    "optimal_policy",
    "orders",
    "pmd",
    "slsqp_mirror_step",
    "steps",
    "uniform_policy",
]

__version__ = "0.1.0"

#: Submodules imported on first access (module ``__getattr__``, PEP 562).
_LAZY_SUBMODULES = ("analysis", "baselines", "bounds", "cli", "experiments", "generators", "notebooks", "outputs",
                    "theory", "figures", "plotting")  # the last two: deprecated names of notebooks and outputs


def __getattr__(name: str):
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f".{name}", __name__)  # also binds ipmd.<name>
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY_SUBMODULES))
