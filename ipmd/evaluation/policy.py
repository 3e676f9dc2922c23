"""Tabular stochastic policies π(a | s), stored as (n_states, n_actions) arrays."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..problems.mdp import PROBABILITY_ATOL, MultiTaskMDP, multitask_mdp

__all__ = ["check_policy", "uniform_policy", "bregman_kl"]


def check_policy(pi: npt.ArrayLike, mdp: MultiTaskMDP, name: str = "pi", strictly_positive: bool = False) -> np.ndarray:
    """Validate a policy for ``mdp`` and return it as a float64 array (n_states, n_actions).

    Every row must lie on the simplex: entries non-negative and summing to 1 within
    :data:`~ipmd.mdp.PROBABILITY_ATOL`. With ``strictly_positive`` every entry must be > 0, as
    the KL mirror step requires of its starting point (it can never move mass onto an action
    whose probability is exactly zero).
    """
    multitask_mdp(mdp)
    try:
        pi = np.asarray(pi, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name} must be an array of probabilities ({error})") from None
    expected = (mdp.n_states, mdp.n_actions)
    if pi.shape != expected:
        raise ValueError(f"{name} must have shape (n_states, n_actions) = {expected}, got {pi.shape}")
    if not np.all(np.isfinite(pi)):
        raise ValueError(f"{name} must contain only finite values (found NaN or inf)")
    if np.any(pi < 0):
        s, a = np.argwhere(pi < 0)[0]
        raise ValueError(f"{name} must be non-negative, got {name}[{s}, {a}] = {pi[s, a]}")
    row_error = np.abs(pi.sum(axis=1) - 1.0)
    if np.any(row_error > PROBABILITY_ATOL):
        s = int(np.argmax(row_error))
        raise ValueError(
            f"every row of {name} must sum to 1 (tolerance {PROBABILITY_ATOL:g}); "
            f"{name}[{s}] sums to {pi[s].sum():.12g}"
        )
    if strictly_positive and np.any(pi <= 0):
        s, a = np.argwhere(pi <= 0)[0]
        raise ValueError(
            f"{name} must be strictly positive for the KL mirror step, got {name}[{s}, {a}] = 0"
        )
    return pi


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
