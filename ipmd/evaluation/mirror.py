"""The KL mirror step of Eq. (3.1) (and Eq. 2.3), per state s:

    π_{k+1}(·|s) = argmax_{μ ∈ Δ_|𝒜|} { α_k ⟨Q(s, ·), μ⟩ − D_{π_k}^μ(s) },
    D_π^μ(s) = Σₐ μ(a) log(μ(a) / π(a|s)).

With the KL divergence the argmax has the closed form π_{k+1}(a|s) ∝ π_k(a|s)·exp(α_k Q(s, a)).
:func:`log_mirror_step` carries it in log space, log π_{k+1} = log π_k + α_k Q − logsumexp(·), so
no probability is ever rounded to 0, inf or NaN however many steps are taken: the log-policy stays
finite, only ``exp`` of a very negative log-probability underflows when a policy is read out.

:func:`ipmd.appendix_a.slsqp_mirror_step` instead solves each state's argmax numerically, exactly as Appendix A
(``RL_brain.py``, ``ThetaLearningTable.learn``) does: SLSQP from x₀ = π_k(·|s), bounds [0, 1],
the equality constraint Σ x = 1, objective −α⟨Q, x⟩ + ⟨x, log(x/π_k)⟩. It reproduces the
thesis' own numbers and is slow: one scipy minimisation per state per iteration.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .._core.validate import positive
from .policy import bregman_kl

__all__ = ["mirror_step", "log_mirror_step", "mirror_objective", "LOG_FLOOR"]



#: The smallest log-probability kept: entries the step would push lower (an action with
#: α·(Q − max Q) below −10³⁰⁰) are held here, so the log-policy stays finite for any finite step.
#: exp(−10³⁰⁰) is 0 in floating point long before this, so the policy itself is unchanged.
LOG_FLOOR = -1e300


def unchecked_log_step(log_pi: np.ndarray, q: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`log_mirror_step` without its argument checks, for the solvers' inner loop (q and step
    are known finite there)."""
    with np.errstate(over="ignore", invalid="ignore"):
        z = log_pi + step * q
    if not np.all(np.isfinite(z)):
        # α·Q overflowed: shift Q by its row maximum first (the softmax is unchanged), so that
        # α·(Q − max Q) ≤ 0 can only underflow towards −inf, which the floor catches.
        with np.errstate(over="ignore"):
            z = log_pi + step * (q - q.max(axis=1, keepdims=True))  # −inf entries: floored below
    z -= z.max(axis=1, keepdims=True)
    weights = np.exp(z)
    total = weights.sum(axis=1, keepdims=True)  # in [1, n_actions]: never 0 or inf
    weights /= total
    z -= np.log(total)
    np.maximum(z, LOG_FLOOR, out=z)
    return z, weights


def log_mirror_step(log_pi: npt.ArrayLike, q: npt.ArrayLike, step: float) -> tuple[np.ndarray, np.ndarray]:
    """One exact KL mirror step in log space.

    Parameters
    ----------
    log_pi : (n_states, n_actions)
        log π_k; entries may be very negative (down to :data:`LOG_FLOOR`) but not NaN or +inf.
    q : (n_states, n_actions)
        The Q-function of the step (Qⁱ_k for IPMD, Σᵢ Qⁱ_k for centralised PMD), finite.
    step : float
        α_k, finite and > 0. (α = inf, the greedy step, is refused: take a large finite step.)

    Returns
    -------
    log_pi_next, pi_next : (n_states, n_actions)
        log π_{k+1}, normalised so that each row's largest entry is ≤ 0 and logsumexp = 0, finite
        and ≥ :data:`LOG_FLOOR` for every finite step; and π_{k+1} = exp(log π_{k+1}).
    """
    log_pi = np.asarray(log_pi, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if log_pi.ndim != 2 or q.shape != log_pi.shape:
        raise ValueError(f"log_pi and q must be (n_states, n_actions) arrays of one shape, "
                         f"got {log_pi.shape} and {q.shape}")
    if np.any(np.isnan(log_pi)) or np.any(log_pi == np.inf):
        raise ValueError("log_pi must not contain NaN or +inf")
    if not np.all(np.isfinite(q)):
        raise ValueError("q must contain only finite values (found NaN or inf)")
    step = positive("step", step)
    return unchecked_log_step(np.maximum(log_pi, LOG_FLOOR), q, step)


def mirror_step(pi: npt.ArrayLike, q: npt.ArrayLike, step: float) -> np.ndarray:
    """π_{k+1} from π_k by the closed form π_{k+1}(a|s) ∝ π_k(a|s)·exp(α_k Q(s, a)) (Eq. 3.1)."""
    pi = np.asarray(pi, dtype=np.float64)
    if pi.ndim != 2 or np.any(~np.isfinite(pi)) or np.any(pi < 0):
        raise ValueError("pi must be a (n_states, n_actions) array of non-negative finite probabilities")
    with np.errstate(divide="ignore"):
        log_pi = np.log(pi)
    return log_mirror_step(log_pi, q, step)[1]


def mirror_objective(mu: np.ndarray, pi: np.ndarray, q: np.ndarray, step: float) -> np.ndarray:
    """Per-state value of the argmax in Eq. (3.1): α⟨Q(s,·), μ⟩ − D_π^μ(s), with 0·log 0 = 0.

    Shapes: ``mu``, ``pi``, ``q`` (n_states, n_actions) → (n_states,).
    """
    return step * np.einsum("sa,sa->s", q, mu) - bregman_kl(pi, mu)
