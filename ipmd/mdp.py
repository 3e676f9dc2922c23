"""Multi-task MDPs: N tasks sharing states, actions and transitions (thesis §2.3).

A multi-task MDP is the collection ℳⁱ = (𝒮, 𝒜, 𝒫, ℛⁱ, γ), i = 1..N, of discounted MDPs that
differ only in their reward ℛⁱ. Axis order throughout the package:

    P   : (n_states, n_actions, n_states)     P[s, a, s'] = 𝒫(s' | s, a)
    R   : (n_tasks, n_states, n_actions)      R[i, s, a]  = ℛⁱ(s, a)
    rho : (n_states,)                          initial-state distribution ρ
    pi  : (n_states, n_actions)                pi[s, a]    = π(a | s)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["MultiTaskMDP", "PROBABILITY_ATOL"]

#: Absolute tolerance on ``|Σ_s' P[s, a, s'] − 1|`` and ``|Σ_s ρ(s) − 1|`` (and on policy rows).
PROBABILITY_ATOL = 1e-9


def _as_float_array(name: str, value, ndim: int) -> np.ndarray:
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name} must be an array of real numbers ({error})") from None
    if raw.dtype.kind not in "iuf":  # not complex, bool, strings or objects
        if raw.dtype.kind == "O":
            try:
                raw = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise TypeError(f"{name} must be an array of real numbers ({error})") from None
        else:
            kind = {"c": "complex numbers", "b": "booleans", "U": "strings", "S": "bytes"}.get(raw.dtype.kind, raw.dtype)
            raise TypeError(f"{name} must be an array of real numbers, got {kind}")
    array = np.array(raw, dtype=np.float64)  # a private copy
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must contain only finite values (found NaN or inf)")
    return array


@dataclass(frozen=True, eq=False, repr=False)
class MultiTaskMDP:
    """N discounted tasks that share transitions and differ in reward.

    Parameters
    ----------
    P : array_like, (n_states, n_actions, n_states)
        Shared transition kernel; every ``P[s, a]`` must be a distribution over next states
        (non-negative, summing to 1 within :data:`PROBABILITY_ATOL`).
    R : array_like, (n_tasks, n_states, n_actions)
        Per-task rewards ℛⁱ(s, a), finite.
    gamma : float
        Discount factor, 0 < γ < 1.
    rho : array_like, (n_states,)
        Initial-state distribution ρ of the objective f(π) = Σᵢ ρᵀVⁱ_π (Eq. 2.5).

    The arrays are copied and made read-only: a ``MultiTaskMDP`` never changes after
    construction, so solvers may cache anything derived from it.
    """

    P: np.ndarray
    R: np.ndarray
    gamma: float
    rho: np.ndarray

    def __post_init__(self) -> None:
        P = _as_float_array("P", self.P, 3)
        R = _as_float_array("R", self.R, 3)
        rho = _as_float_array("rho", self.rho, 1)
        n_states, n_actions, n_next = P.shape
        if n_next != n_states:
            raise ValueError(
                f"P must have shape (n_states, n_actions, n_states), got {P.shape}: "
                f"its first and last axes differ"
            )
        if R.shape[1:] != (n_states, n_actions):
            raise ValueError(
                f"R must have shape (n_tasks, {n_states}, {n_actions}) to match P {P.shape}, "
                f"got {R.shape}"
            )
        if rho.shape != (n_states,):
            raise ValueError(f"rho must have shape ({n_states},) to match P, got {rho.shape}")
        if np.any(P < 0):
            s, a, t = np.argwhere(P < 0)[0]
            raise ValueError(f"P must be non-negative, got P[{s}, {a}, {t}] = {P[s, a, t]}")
        row_error = np.abs(P.sum(axis=2) - 1.0)
        if np.any(row_error > PROBABILITY_ATOL):
            s, a = np.unravel_index(np.argmax(row_error), row_error.shape)
            raise ValueError(
                f"every P[s, a] must sum to 1 (tolerance {PROBABILITY_ATOL:g}); "
                f"P[{s}, {a}] sums to {P[s, a].sum():.12g}"
            )
        if np.any(rho < 0) or abs(rho.sum() - 1.0) > PROBABILITY_ATOL:
            raise ValueError(
                f"rho must be a probability distribution (non-negative, summing to 1 within "
                f"{PROBABILITY_ATOL:g}); got min {rho.min():.3g}, sum {rho.sum():.12g}"
            )
        if isinstance(self.gamma, bool) or not isinstance(self.gamma, (int, float, np.floating, np.integer)):
            raise TypeError(f"gamma must be a real number, got {type(self.gamma).__name__}")
        gamma = float(self.gamma)
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"gamma must lie in the open interval (0, 1), got {gamma}")
        with np.errstate(over="ignore"):
            scale = R.shape[0] * float(np.abs(R).max()) / (1.0 - gamma)
        if not np.isfinite(scale) or scale > 1e300:
            raise ValueError(
                f"R is too large for gamma = {gamma}: values reach N·max|R|/(1−γ) = {scale:.3g}, which overflows "
                f"float64 arithmetic (keep it below 1e300; rescale the rewards)"
            )
        for array in (P, R, rho):
            array.setflags(write=False)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "rho", rho)
        object.__setattr__(self, "gamma", gamma)

    @property
    def n_tasks(self) -> int:
        """N, the number of tasks."""
        return self.R.shape[0]

    @property
    def n_states(self) -> int:
        """|𝒮|."""
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        """|𝒜|."""
        return self.P.shape[1]

    @cached_property
    def reward_sum(self) -> np.ndarray:
        """Σᵢ ℛⁱ, (n_states, n_actions): the reward of the summed objective (read-only)."""
        total = self.R.sum(axis=0)
        total.setflags(write=False)
        return total

    def with_rewards(self, R) -> "MultiTaskMDP":
        """The same dynamics, discount and ρ with other task rewards ``R``."""
        return MultiTaskMDP(self.P, R, self.gamma, self.rho)

    def with_rho(self, rho) -> "MultiTaskMDP":
        """The same problem with another initial distribution ``rho``."""
        return MultiTaskMDP(self.P, self.R, self.gamma, rho)

    def __repr__(self) -> str:
        return (
            f"MultiTaskMDP(n_tasks={self.n_tasks}, n_states={self.n_states}, "
            f"n_actions={self.n_actions}, gamma={self.gamma})"
        )
