"""Problems: the multi-task MDP (thesis §2.3) and the check of a policy against it
(:mod:`ipmd.problems.mdp`), the thesis' GridWorlds and random mazes (:mod:`ipmd.gridworld`,
Chapter 4), GARNETs (:mod:`ipmd.generators`), the colours of Appendix A's figures
(:mod:`ipmd.problems.appendix_a`; its mirror step and Q are evaluation, :mod:`ipmd.appendix_a`),
Gymnasium environments' P tables and their multi-task families (:mod:`ipmd.problems.gymnasium`,
:func:`from_gymnasium`), and the one parser of problem and step strings (:mod:`ipmd.problems.specs`)."""

from . import appendix_a, generators, gridworld, gymnasium, mdp, specs
from .gymnasium import cliffwalking_penalties, from_gymnasium, frozenlake_goals, taxi_destinations
from .mdp import PROBABILITY_ATOL, MultiTaskMDP
from .specs import SpecError, TaskSpec, parse_step, parse_task_spec, parse_tasks

__all__ = ["MultiTaskMDP", "PROBABILITY_ATOL", "SpecError", "TaskSpec", "parse_task_spec", "parse_tasks",
           "parse_step", "from_gymnasium", "frozenlake_goals", "taxi_destinations", "cliffwalking_penalties",
           "appendix_a", "generators", "gridworld", "gymnasium", "mdp", "specs"]
