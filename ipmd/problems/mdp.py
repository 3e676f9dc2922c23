"""Multi-task MDPs: N tasks sharing states, actions and transitions (thesis §2.3).

A multi-task MDP is the collection ℳⁱ = (𝒮, 𝒜, 𝒫, ℛⁱ, γ), i = 1..N, of discounted MDPs that
differ only in their reward ℛⁱ. Axis order throughout the package:

    P   : (n_states, n_actions, n_states)     P[s, a, s'] = 𝒫(s' | s, a)    (dense layout)
          or a scipy.sparse (n_states·n_actions, n_states) matrix, row s·A + a = 𝒫(·|s, a)
                                                                      (sparse layout)
    R   : (n_tasks, n_states, n_actions)      R[i, s, a]  = ℛⁱ(s, a)
    rho : (n_states,)                          initial-state distribution ρ
    pi  : (n_states, n_actions)                pi[s, a]    = π(a | s)

A policy is checked against its problem here too (:func:`check_policy`), beside the problem's own
checks: its shape is the MDP's and its rows are held to the same :data:`PROBABILITY_ATOL`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps

from .._core.types import BoolArray, FloatArray
from .._core.validate import is_real

__all__ = ["MultiTaskMDP", "PROBABILITY_ATOL", "multitask_mdp", "check_policy"]

#: Absolute tolerance on ``|Σ_s' P[s, a, s'] − 1|`` and ``|Σ_s ρ(s) − 1|`` (and on policy rows).
PROBABILITY_ATOL = 1e-9


def _as_float_array(name: str, value: npt.ArrayLike, ndim: int) -> FloatArray:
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
            kinds = {"c": "complex numbers", "b": "booleans", "U": "strings", "S": "bytes"}
            kind = kinds.get(raw.dtype.kind, raw.dtype)
            raise TypeError(f"{name} must be an array of real numbers, got {kind}")
    array = np.array(raw, dtype=np.float64)  # a private copy
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must contain only finite values (found NaN or inf)")
    return array


#: The read-only CSR matrices :func:`_as_sparse_transitions` returned, by id: a problem built from
#: another's P (``with_rho``, ``with_rewards``) keeps the same object, so exact evaluation's
#: per-problem solver and analysis (:func:`ipmd.evaluation.sparse_system`) are shared.
_VALIDATED: dict[int, weakref.ref[Any]] = {}


def _as_sparse_transitions(P: Any, n_states: int, n_actions: int) -> Any:  # a scipy.sparse matrix -> csr_array
    """Validate a sparse (S·A, S) transition matrix without densifying it; a read-only CSR copy
    (or ``P`` itself, if it is such a copy already)."""
    known = _VALIDATED.get(id(P))
    if known is not None and P.shape == (n_states * n_actions, n_states) and known() is P:
        return P
    if P.dtype.kind not in "iuf":
        raise TypeError(f"P must hold real numbers, got dtype {P.dtype}")
    expected = (n_states * n_actions, n_states)
    if P.shape != expected:
        raise ValueError(f"a sparse P must have shape (n_states·n_actions, n_states) = {expected} to match R, "
                         f"got {P.shape}")
    flat = sps.csr_array(P, dtype=np.float64, copy=True)
    flat.sum_duplicates()
    if not np.all(np.isfinite(flat.data)):
        raise ValueError("P must contain only finite values (found NaN or inf)")
    if np.any(flat.data < 0):
        row = int(np.searchsorted(flat.indptr, int(np.argmax(flat.data < 0)), side="right") - 1)
        raise ValueError(f"P must be non-negative, found a negative entry in row {row} (s = {row // n_actions}, "
                         f"a = {row % n_actions})")
    sums = np.asarray(flat.sum(axis=1)).ravel()
    row_error = np.abs(sums - 1.0)
    if np.any(row_error > PROBABILITY_ATOL):
        row = int(np.argmax(row_error))
        raise ValueError(
            f"every P[s, a] must sum to 1 (tolerance {PROBABILITY_ATOL:g}); row {row} (s = {row // n_actions}, "
            f"a = {row % n_actions}) sums to {sums[row]:.12g}"
        )
    flat.eliminate_zeros()
    for array in (flat.data, flat.indices, flat.indptr):
        array.setflags(write=False)
    key = id(flat)
    _VALIDATED[key] = weakref.ref(flat, lambda _, key=key: _VALIDATED.pop(key, None))  # type: ignore[misc]  # the key bound by default
    return flat


@dataclass(frozen=True, eq=False, repr=False)
class MultiTaskMDP:
    """N discounted tasks that share transitions and differ in reward.

    Parameters
    ----------
    P : array_like (n_states, n_actions, n_states), or a scipy.sparse matrix or array
        (n_states·n_actions, n_states)
        Shared transition kernel; every ``P[s, a]`` (in the sparse layout, row s·A + a: the
        reshape of the dense layout) must be a distribution over next states (non-negative,
        summing to 1 within :data:`PROBABILITY_ATOL`). The layout alone decides how the MDP is
        treated: a sparse P is stored as CSR and every solver uses sparse factorisations.
    R : array_like, (n_tasks, n_states, n_actions)
        Per-task rewards ℛⁱ(s, a), finite. Dense in both layouts: 8·N·S·A bytes (192 MB for six
        tasks on a 1000×1000 maze with 4 actions).
    gamma : float
        Discount factor, 0 < γ < 1.
    rho : array_like, (n_states,)
        Initial-state distribution ρ of the objective f(π) = Σᵢ ρᵀVⁱ_π (Eq. 2.5).

    The arrays are copied and made read-only: a ``MultiTaskMDP`` never changes after
    construction, so solvers may cache anything derived from it.

    Examples
    --------
    One state, one action, two tasks paying 1 and 2 per step: Vⁱ = rⁱ/(1 − γ).

    >>> import numpy as np, ipmd
    >>> mdp = ipmd.MultiTaskMDP(np.ones((1, 1, 1)), [[[1.0]], [[2.0]]], gamma=0.5, rho=[1.0])
    >>> mdp.n_tasks, mdp.n_states, mdp.n_actions
    (2, 1, 1)
    >>> ipmd.objective(mdp, [[1.0]])  # (1 + 2)/(1 − 0.5)
    6.0
    """

    # After construction: P a read-only float64 array (S, A, S), or a read-only scipy.sparse
    # csr_array (S·A, S) (Any: scipy has no annotations in the lock); R (N, S, A) and rho (S,)
    # read-only float64 arrays; gamma a float.
    P: Any
    R: FloatArray
    gamma: float
    rho: FloatArray

    if TYPE_CHECKING:  # what the constructor takes (any array-like; __post_init__ converts)
        def __init__(self, P: npt.ArrayLike | Any, R: npt.ArrayLike, gamma: float, rho: npt.ArrayLike) -> None: ...

    def __post_init__(self) -> None:
        R = _as_float_array("R", self.R, 3)
        rho = _as_float_array("rho", self.rho, 1)
        if sps.issparse(self.P):
            n_states, n_actions = R.shape[1:]
            P = _as_sparse_transitions(self.P, n_states, n_actions)
            self._finish(P, R, rho, n_states, n_actions)
            return
        P = _as_float_array("P", self.P, 3)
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
        self._finish(P, R, rho, n_states, n_actions)

    def _finish(self, P: Any, R: FloatArray, rho: FloatArray, n_states: int, n_actions: int) -> None:
        if rho.shape != (n_states,):
            raise ValueError(f"rho must have shape ({n_states},) to match P, got {rho.shape}")
        if np.any(rho < 0) or abs(rho.sum() - 1.0) > PROBABILITY_ATOL:
            raise ValueError(
                f"rho must be a probability distribution (non-negative, summing to 1 within "
                f"{PROBABILITY_ATOL:g}); got min {rho.min():.3g}, sum {rho.sum():.12g}"
            )
        if not is_real(self.gamma):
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
        for array in (R, rho) if sps.issparse(P) else (P, R, rho):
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
        return self.R.shape[1]

    @property
    def n_actions(self) -> int:
        """|𝒜|."""
        return self.R.shape[2]

    @property
    def is_sparse(self) -> bool:
        """True when P is stored sparse, (S·A, S) CSR; False for the dense (S, A, S) layout."""
        return sps.issparse(self.P)

    @cached_property
    def P_flat(self) -> Any:  # FloatArray (S·A, S), or the csr_array
        """P as (S·A, S): row s·A + a is 𝒫(·|s, a). CSR in the sparse layout, a read-only dense
        view otherwise."""
        if self.is_sparse:
            return self.P
        return self.P.reshape(self.n_states * self.n_actions, self.n_states)

    @cached_property
    def absorbing(self) -> BoolArray:
        """(S,) bool: states that every action leaves with probability 0 (P(s|s, a) = 1 ∀a)."""
        S, A = self.n_states, self.n_actions
        if self.is_sparse:
            rows = np.arange(S * A)
            stay = np.asarray(self.P[rows, np.repeat(np.arange(S), A)]).ravel()
            flags = (stay == 1.0).reshape(S, A).all(axis=1)
        else:
            states = np.arange(S)
            flags = np.all(self.P[states, :, states] == 1.0, axis=1)
        flags.setflags(write=False)
        return flags

    def terminal(self, task: int | None = None) -> BoolArray:
        """(S,) bool: where an episode ends, the states :attr:`absorbing` with reward 0 under
        every action, for task ``task`` or (None) in every task (the GridWorld goal)."""
        rewards = self.R if task is None else self.R[task][None]
        return self.absorbing & np.all(rewards == 0.0, axis=(0, 2))

    def dense(self) -> MultiTaskMDP:
        """The same MDP in the dense layout (S, A, S): S²·A·8 bytes."""
        if not self.is_sparse:
            return self
        S, A = self.n_states, self.n_actions
        return MultiTaskMDP(self.P.toarray().reshape(S, A, S), self.R, self.gamma, self.rho)

    def sparse(self) -> MultiTaskMDP:
        """The same MDP in the sparse layout, (S·A, S) CSR."""
        if self.is_sparse:
            return self
        return MultiTaskMDP(sps.csr_array(self.P_flat), self.R, self.gamma, self.rho)

    @cached_property
    def reward_sum(self) -> FloatArray:
        """Σᵢ ℛⁱ, (n_states, n_actions): the reward of the summed objective (read-only)."""
        total = self.R.sum(axis=0)
        total.setflags(write=False)
        return total

    def with_rewards(self, R: npt.ArrayLike) -> MultiTaskMDP:
        """The same dynamics, discount and ρ with other task rewards ``R``."""
        return MultiTaskMDP(self.P, R, self.gamma, self.rho)

    def with_rho(self, rho: npt.ArrayLike) -> MultiTaskMDP:
        """The same problem with another initial distribution ``rho``."""
        return MultiTaskMDP(self.P, self.R, self.gamma, rho)

    def __repr__(self) -> str:
        layout = ", sparse" if self.is_sparse else ""
        return (
            f"MultiTaskMDP(n_tasks={self.n_tasks}, n_states={self.n_states}, "
            f"n_actions={self.n_actions}, gamma={self.gamma}{layout})"
        )


def multitask_mdp(value: object, name: str = "mdp") -> MultiTaskMDP:
    """``value`` if it is a :class:`MultiTaskMDP`, else a TypeError naming ``name``."""
    if not isinstance(value, MultiTaskMDP):
        raise TypeError(f"{name} must be a MultiTaskMDP, got {type(value).__name__}")
    return value


def check_policy(pi: npt.ArrayLike, mdp: MultiTaskMDP, name: str = "pi", strictly_positive: bool = False) -> np.ndarray:
    """Validate a policy for ``mdp`` and return it as a float64 array (n_states, n_actions).

    Every row must lie on the simplex: entries non-negative and summing to 1 within
    :data:`PROBABILITY_ATOL`. With ``strictly_positive`` every entry must be > 0, as
    the KL mirror step requires of its starting point (it can never move mass onto an action
    whose probability is exactly zero). Also :func:`ipmd.evaluation.policy.check_policy` (and
    ``ipmd.check_policy``), the same function.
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
