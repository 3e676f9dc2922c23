"""What exists only to mirror Appendix A, the authors' code, to the last bit: its mirror step and its Q.

The rest of the package computes the same quantities faster and more accurately; this module is
for reproducing the thesis' own numbers (``ipmd(..., mirror="slsqp")``, ``notebooks/
figure_4_2_convergence.py``) and can otherwise be ignored. It lives with the evaluation and the
mirror step it stands in for (:mod:`ipmd.evaluation.exact`, :mod:`ipmd.evaluation.mirror`), and it
is the module of the short name ``ipmd.appendix_a``:

- :func:`slsqp_mirror_step`: Eq. (3.1) solved per state by SLSQP, as ``RL_brain.py`` does;
- :func:`appendix_q`: Q_π in the floating-point order of ``maze_env.py``'s ``compute_Vi`` /
  ``compute_Qi``;
- :data:`~ipmd.problems.appendix_a.THESIS_COLORS`: the colours of the thesis' figures, data of the
  problem layer (:mod:`ipmd.problems.appendix_a`), handed on here so that ``ipmd.appendix_a`` holds
  all of Appendix A's mirrors.

The thesis' mazes themselves are data, in :mod:`ipmd.gridworld`, and its step schedule
α_k = 1/√(⌊k/N⌋ + 1) is :func:`ipmd.steps.thesis_code`.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import Bounds, minimize

from ..problems.appendix_a import THESIS_COLORS
from ..problems.mdp import MultiTaskMDP

__all__ = ["slsqp_mirror_step", "appendix_q", "THESIS_COLORS"]


def _appendix_objective(x: np.ndarray, a: float, b: np.ndarray, c: np.ndarray) -> float:
    # Appendix A, RL_brain.py, ``rosen_with_args``: −a⟨b, x⟩ + ⟨x, log(x / c)⟩.
    return -a * np.inner(b, x) + np.inner(x, np.log(np.divide(x, c)))


def slsqp_mirror_step(pi: np.ndarray, q: np.ndarray, step: float) -> np.ndarray:
    """Eq. (3.1) solved per state by SLSQP, exactly as Appendix A's ``RL_brain.py``.

    Same objective (``rosen_with_args``), same bounds ``Bounds(0, 1)``, same equality constraint
    Σₐ x(a) = 1, same starting point x₀ = π_k(·|s), scipy's default SLSQP tolerances. The result
    is returned as SLSQP leaves it (rows sum to 1 only to the solver's accuracy), as the
    appendix feeds it to the next iteration unchanged.

    Slow: 100 minimisations per iteration on the thesis mazes, ≈ 155 ms against ≈ 90 µs for the
    closed form. And inexact: SLSQP stops at ``ftol = 1e-6``, so over the thesis run
    (600 updates, α_k = 1/√(⌊k/6⌋+1)) it ends at f(π_600) = 3.7337 where the exact step reaches
    3.9508 (f* = 4.2207); the trajectories drift apart by up to 0.217.
    """
    pi = np.asarray(pi, dtype=np.float64)
    n_actions = pi.shape[1]
    constraints = ({"type": "eq", "fun": lambda x: np.sum(x) - 1},)
    bounds = Bounds(np.zeros(n_actions), np.ones(n_actions))
    result = np.empty_like(pi)
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        for s in range(pi.shape[0]):
            solution = minimize(
                _appendix_objective,
                pi[s],
                method="SLSQP",
                args=(step, q[s], pi[s]),
                constraints=constraints,
                bounds=bounds,
            )
            result[s] = solution.x
    return result


def appendix_q(mdp: MultiTaskMDP, pi: np.ndarray, reward: np.ndarray) -> np.ndarray:
    """Q_π for one reward (n_states, n_actions), in the floating-point order of Appendix A.

    ``maze_env.py``'s ``compute_Vi``/``compute_Qi`` accumulate P_π and r_π action by action,
    invert I − γP_π explicitly and multiply by r_π; states absorbing under every action get
    P_π[s, s] = 1 whatever π says. Mathematically this is :func:`ipmd.evaluate`; in floating
    point it agrees to ~1e-15, and SLSQP (which stops at ``ftol=1e-6``) turns such differences
    into ~1e-4 differences in its iterates. ``mirror="slsqp"`` uses this to follow the
    appendix's trajectory to the last bits rather than to ~1e-2.
    """
    if mdp.is_sparse:
        raise ValueError("appendix_q reproduces Appendix A's dense explicit inverse: it needs the dense layout")
    S, A = mdp.n_states, mdp.n_actions
    P_pi = np.zeros((S, S))
    r_pi = np.zeros(S)
    for a in range(A):
        P_pi += pi[:, a, None] * mdp.P[:, a, :]
        r_pi += pi[:, a] * reward[:, a]
    states = np.arange(S)
    absorbing = mdp.absorbing
    P_pi[absorbing] = 0.0
    P_pi[absorbing, states[absorbing]] = 1.0
    v = np.matmul(np.linalg.inv(np.identity(S) - mdp.gamma * P_pi), r_pi[:, None])[:, 0]
    return reward + mdp.gamma * (mdp.P.reshape(S * A, S) @ v).reshape(S, A)
