"""ipmd: Incremental Policy Mirror Descent for multi-task reinforcement learning.

The reproducible artifact of "Sample Complexity of Incremental Policy Gradient Methods for
Solving Multi-Task Reinforcement Learning": multi-task MDPs, exact and sample-based IPMD
(Algorithm 3.1), centralised PMD (Algorithm 2.1), the thesis' GridWorlds (Chapter 4), and the
bound of Theorem 3.6 as code.

The package is built in layers, one folder each, every layer importing only those below it
(the contracts of ``[tool.importlinter]`` in ``pyproject.toml``, checked by ``make test``)::

    ipmd.cli           the command line
    ipmd.experiments   sweeps, the notebook runner, the notebooks' outputs, analysis of runs
    ipmd.theory        Theorem 3.6 and its repair (bounds), the lemma checks, violation search
    ipmd.solvers       IPMD, PMD, aggregated IPMD, baselines, actor-critic, the descent loop, Run
    ipmd.sampling      the simulator and the Q estimators of Algorithms 2.2 and 2.3
    ipmd.evaluation    exact V, Q and π*, the linear solvers, policies, the mirror steps (Appendix A's too)
    ipmd.problems      MultiTaskMDP and its checks, GridWorlds, GARNETs, Gymnasium's tables, spec strings
    ipmd.schedules     step sizes and task orders
    ipmd._core         argument checks, atomic files, paths, floating point, compiled kernels

The modules keep their short public names: ``ipmd.bounds`` is ``ipmd.theory.bounds``,
``ipmd.gridworld`` is ``ipmd.problems.gridworld`` (the same module object; :data:`MODULES`
lists them), so ``import ipmd.bounds`` and ``from ipmd.gridworld import thesis_tasks`` work.
They are the documented short API and stay, not deprecated: one module under two names, never a
copy, written throughout the README, the notebooks and the docs. The list does not grow with new
modules (docs/contributing/house.md).

``import ipmd`` itself imports nothing heavy: every name below (``ipmd.ipmd``, ``ipmd.evaluate``,
``ipmd.bounds``, …) is imported on first access (PEP 562), so ``ipmd --help`` and a Ctrl-C in
the first millisecond of a command meet the command line, not numpy's import. The solvers load
numpy, scipy and pandas; sympy, matplotlib and nbclient load only with the modules that need
them (``bounds``, ``theory``, ``outputs``, ``notebooks``), and ``bounds`` builds its sympy
expressions only when one is used.
"""

import importlib
import importlib.machinery
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

from ._core.version import __version__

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
    "env_ipmd",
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
    "__version__",
]

#: The short public names of modules whose home is a layer's folder: ``ipmd.<short>`` is the
#: module ``ipmd.<home>``, the same object.
MODULES = {
    "mdp": "problems.mdp", "gridworld": "problems.gridworld", "generators": "problems.generators",
    "specs": "problems.specs",
    "steps": "schedules.steps", "orders": "schedules.orders",
    "policy": "evaluation.policy", "linsolve": "evaluation.linsolve", "mirror": "evaluation.mirror",
    "appendix_a": "evaluation.appendix_a",
    "descent": "solvers.descent", "baselines": "solvers.baselines", "run": "solvers.run",
    "bounds": "theory.bounds", "certificates": "theory.certificates", "gym": "sampling.gym",
    "analysis": "experiments.analysis", "notebooks": "experiments.notebooks", "outputs": "experiments.outputs",
}

#: The functions and classes of the package's top level: name -> the module that defines it.
_ATTRIBUTES = {
    "MultiTaskMDP": "problems.mdp", "PROBABILITY_ATOL": "problems.mdp",
    "evaluate": "evaluation.exact", "objective": "evaluation.exact", "optimal_policy": "evaluation.exact",
    "optimal_objective": "evaluation.exact",
    "bregman_kl": "evaluation.policy", "check_policy": "problems.mdp", "uniform_policy": "evaluation.policy",
    "log_mirror_step": "evaluation.mirror", "mirror_step": "evaluation.mirror",
    "slsqp_mirror_step": "evaluation.appendix_a",
    "ipmd": "solvers.methods", "pmd": "solvers.methods", "aggregated_ipmd": "solvers.methods",
    "actor_critic": "solvers.actor_critic", "Run": "solvers.run",
    "env_ipmd": "solvers.environment",
}

#: The layers (and the command line), imported on first access like the modules above.
_LAYERS = ("cli", "evaluation", "experiments", "problems", "sampling", "schedules", "solvers", "theory")


class _ShortNames:  # a meta path finder and its loader (importlib.abc's protocols)
    """Finds ``ipmd.<short>`` of :data:`MODULES` and hands back the module of its home, imported
    if need be: one module under two names, never two copies."""

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        parent, _, short = fullname.rpartition(".")
        if parent == __name__ and short in MODULES:
            # A loader by protocol (create_module, exec_module), not by importlib.abc.Loader's class.
            return importlib.machinery.ModuleSpec(fullname, self)  # type: ignore[arg-type]
        return None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(f"{__name__}.{MODULES[spec.name.rpartition('.')[2]]}")
        spec.loader_state = module.__spec__  # the import system is about to replace it with ``spec``
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The import system has just set __spec__ to the spec of find_spec: never None here.
        module.__spec__ = module.__spec__.loader_state  # type: ignore[union-attr]  # the module's own spec back


if not any(isinstance(finder, _ShortNames) for finder in sys.meta_path):
    sys.meta_path.append(_ShortNames())


def __getattr__(name: str) -> Any:
    if name in _ATTRIBUTES:
        value = getattr(importlib.import_module(f".{_ATTRIBUTES[name]}", __name__), name)
        globals()[name] = value  # later accesses are plain attribute look-ups
        return value
    if name in MODULES or name in _LAYERS:
        return importlib.import_module(f".{name}", __name__)  # also binds ipmd.<name>
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_ATTRIBUTES) | set(MODULES) | set(_LAYERS))
