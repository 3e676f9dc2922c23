"""Names that moved between layers in issue 32, and the one-release shims of their old homes.

Appendix A's mirror step and Q moved from the problem layer to the evaluation layer
(``ipmd.evaluation.appendix_a``, also ``ipmd.appendix_a``); the check of a policy moved beside
the MDP's own checks (``ipmd.problems.mdp``) and keeps its names in ``ipmd.evaluation.policy``.
"""

import importlib
import subprocess
import sys

import pytest

import ipmd


def test_the_short_name_and_the_top_level_reach_the_new_home():
    home = importlib.import_module("ipmd.evaluation.appendix_a")
    assert importlib.import_module("ipmd.appendix_a") is home
    assert ipmd.slsqp_mirror_step is home.slsqp_mirror_step
    assert home.slsqp_mirror_step.__module__ == home.appendix_q.__module__ == "ipmd.evaluation.appendix_a"
    assert home.THESIS_COLORS is ipmd.problems.appendix_a.THESIS_COLORS  # data of the problems, handed on


@pytest.mark.parametrize("name", ["slsqp_mirror_step", "appendix_q"])
def test_the_old_home_warns_naming_the_new_one_and_gives_the_same_function(name):
    old = importlib.import_module("ipmd.problems.appendix_a")
    with pytest.warns(FutureWarning, match=rf"ipmd\.problems\.appendix_a\.{name} has moved to "
                                           rf"ipmd\.evaluation\.appendix_a\.{name}"):
        found = getattr(old, name)
    assert found is getattr(importlib.import_module("ipmd.evaluation.appendix_a"), name)
    assert name not in old.__all__ and name not in dir(old)  # not part of the old module's API


def test_the_old_home_still_refuses_names_it_never_had():
    old = importlib.import_module("ipmd.problems.appendix_a")
    with pytest.raises(AttributeError, match="has no attribute 'mirror_step'"):
        old.mirror_step  # noqa: B018 - the attribute access is the test


def test_the_problem_layer_does_not_load_the_evaluation_layer():
    """The shim names its target as a string and imports it only when an old name is used."""
    script = ("import sys, ipmd.problems.appendix_a as old; assert old.THESIS_COLORS['line']; "
              "assert 'ipmd.evaluation' not in sys.modules, sorted(m for m in sys.modules if m.startswith('ipmd'))")
    subprocess.run([sys.executable, "-c", script], check=True)


def test_check_policy_is_one_function_under_its_names():
    from ipmd.evaluation.policy import check_policy
    from ipmd.problems.mdp import check_policy as home

    assert check_policy is home is ipmd.check_policy is ipmd.policy.check_policy is ipmd.evaluation.check_policy
    assert home.__module__ == "ipmd.problems.mdp"
