"""Tabular stochastic policies π(a | s), stored as (n_states, n_actions) arrays.

:func:`check_policy` is defined beside the problem a policy is checked against, with the MDP's
own checks (:func:`ipmd.problems.mdp.check_policy`), and handed on here under its usual name, the
same function: ``ipmd.policy.check_policy`` and ``ipmd.check_policy`` keep working.
"""

from __future__ import annotations

import numpy as np

from ..problems.mdp import MultiTaskMDP, check_policy

__all__ = ["check_policy", "uniform_policy", "bregman_kl"]


def uniform_policy(mdp: MultiTaskMDP) -> np.ndarray:
    """π(a | s) = 1/|𝒜| for every state: the π₀ of Appendix A (``0.25 * np.ones``)."""
    return np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)


def bregman_kl(pi: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """D_π^μ(s) = Σₐ μ(a|s) log(μ(a|s) / π(a|s)) per state, with 0·log 0 = 0 (§2.3).

    The Bregman distance of the negative entropy ω(p) = Σ p log p. Shapes: ``pi``, ``mu``
    (n_states, n_actions) → (n_states,). Infinite where μ puts mass on an action π excludes.
    """
    pi = np.asarray(pi, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(mu > 0, mu * (np.log(mu) - np.log(pi)), 0.0)
    return terms.sum(axis=-1)
