"""The reach certificate C(π): a computable bound on f(π*) − f(π) that needs no f(π*).

All tasks share P, so Σᵢ Aⁱ_π = A_π, the advantage of the summed reward R = Σᵢ ℛⁱ. With

    g(s) = max_a A_π(s, a) ≥ 0,    A_π(s, a) = Q_π(s, a) − V_π(s)    (Q, V of R, Eq. (2.2)),

the performance-difference lemma (Lemma 3.3) summed over the tasks of Eq. (2.5) gives

    f(π*) − f(π) = ρᵀ (I − γP_{π*})⁻¹ (Σₐ π*(a|·) A_π(·, a)) ≤ ρᵀ (I − γP_{π*})⁻¹ g
                 ≤ max_μ ρᵀ (I − γP_μ)⁻¹ g = C(π) ≤ max_s g(s) / (1 − γ),

the last being the advantage gap (:func:`ipmd.theory.checks.advantage_gap`). C(π) is the optimal
value from ρ of the single-reward MDP with reward g(s) under every action: one optimal-control
solve, done here by Howard's policy iteration on the problem's own P (so the layout, the sparse
solver and its analysis are those of every other exact evaluation of the problem), which a run
warm-starts from the previous iterate's maximiser. The derivation, numbered, is in
``docs/theory.md`` ("The reach certificate").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .._core.types import FloatArray, IntArray
from ..problems.mdp import MultiTaskMDP, multitask_mdp
from . import linsolve
from .exact import expected_next, solve_values
from .policy import check_policy

__all__ = ["Certificate", "reach_certificate", "certificate_from_values", "unchecked_certificate", "summed_values",
           "advantage_maximum", "SWEEPS", "IMPROVEMENT_RTOL"]

#: Policy iteration switches a state's action only where its Q beats the current one by more than
#: this times max(1, max|Q|): above rounding, so the iteration never cycles on ties.
IMPROVEMENT_RTOL = 1e-11

#: Value-iteration sweeps between two solves of policy iteration (modified policy iteration,
#: Puterman 1994, §6.5): the next μ is greedy for T^m v_μ instead of v_μ. On a 10⁴-state maze at
#: γ = 0.99, Howard's one-step improvement needed 20–90 solves per certificate; with 50 sweeps (a
#: sweep is one product with P, ~1/300 of a solve there) 2–4.
SWEEPS = 50

#: Policy iterations allowed. In exact arithmetic each strictly improves a deterministic policy
#: and the iteration ends; in floating point a test against IMPROVEMENT_RTOL can switch back and
#: forth between near-tied actions (seen once, under other BLAS kernels, on a thesis maze). The
#: iteration then stops at the first policy seen twice, or after this many, and returns the
#: smallest of the upper bounds it computed: each v_μ gives one (``Certificate.value``).
MAX_ITERATIONS = 1_000


@dataclass(frozen=True)
class Certificate:
    """The reach certificate of one policy (:func:`~ipmd.evaluation.certificate.certificate_from_values`).

    Attributes
    ----------
    value : float
        C(π) = max_μ ρᵀ(I − γP_μ)⁻¹ g, made an upper bound despite rounding and policy
        iteration's stopping tolerance: ρᵀv_μ + max_s(max_a q_μ(s, a) − v_μ(s))₊/(1 − γ) for the
        final μ (the residual term is at rounding level once policy iteration has converged), an
        upper bound for any v_μ (v* − v ≤ ‖(Tv − v)₊‖∞/(1 − γ)); if rounding made policy
        iteration cycle, the smallest of these over the policies it evaluated.
    advantage_gap : float
        max_s g(s)/(1 − γ) ≥ ``value``, the looser certificate of
        :func:`ipmd.theory.checks.advantage_gap`.
    actions : (n_states,) int
        The maximiser μ, deterministic: μ(s) = ``actions[s]`` (a warm start for the next policy
        of a run).
    values : (n_states,)
        v_μ = (I − γP_μ)⁻¹ g of that μ (zeros when g = 0).
    solves : int
        Linear solves policy iteration spent (0 when g = 0: then C = 0 without one).
    """

    value: float
    advantage_gap: float
    actions: IntArray
    values: FloatArray
    solves: int


def summed_values(mdp: MultiTaskMDP, pi: npt.ArrayLike, solver: str = "auto") -> FloatArray:
    """V_π of the summed reward R = Σᵢ ℛⁱ, (n_states,): one linear solve
    (:func:`ipmd.evaluation.exact.solve_values`); ``pi`` validated by
    :func:`~ipmd.evaluation.policy.check_policy`."""
    pi = check_policy(pi, mdp)
    return solve_values(mdp, pi, mdp.reward_sum[None], solver)[0]


def advantage_maximum(mdp: MultiTaskMDP, v_sum: np.ndarray) -> FloatArray:
    """g(s) = max(maxₐ A_π(s, a), 0), (n_states,), from V_π of the summed reward, ``v_sum``
    (n_states,): A_π = R + γPV_π − V_π. max_a A_π ≥ 0 holds exactly (V_π is a mean of Q_π);
    the clip removes only rounding below 0."""
    q = mdp.reward_sum + mdp.gamma * expected_next(mdp, v_sum)
    return np.maximum((q - v_sum[:, None]).max(axis=1), 0.0)


def certificate_from_values(mdp: MultiTaskMDP, v_sum: npt.ArrayLike, *, start: npt.ArrayLike | None = None,
                            solver: str = "auto") -> Certificate:
    """C(π) from V_π of the summed reward, by policy iteration on the reward g (module docstring).

    Parameters
    ----------
    mdp : MultiTaskMDP
    v_sum : array_like, (n_states,)
        V_π of R = Σᵢ ℛⁱ (:func:`~ipmd.evaluation.certificate.summed_values`; a solver loop has it from its own solve).
    start : array_like of int, (n_states,), optional
        Actions of a deterministic μ to start policy iteration from (a run passes the previous
        iterate's maximiser, ``Certificate.actions``: on the thesis mazes the first solve then
        confirms it three times in four). None: the greedy μ of
        :data:`~ipmd.evaluation.certificate.SWEEPS` value-iteration sweeps from 0.
    solver : str
        The sparse layout's linear solver, as in :func:`ipmd.evaluation.exact.evaluate`.

    Returns
    -------
    Certificate
    """
    return unchecked_certificate(multitask_mdp(mdp), v_sum, start=start, solver=solver)


def unchecked_certificate(mdp: MultiTaskMDP, v_sum: npt.ArrayLike, *, start: npt.ArrayLike | None = None,
                          solver: str = "auto") -> Certificate:
    """:func:`certificate_from_values` for an ``mdp`` already checked: the solver loop's, which
    checked it once before the first update (the other arguments are checked here)."""
    linsolve.requested_solver(solver)
    S, A, gamma = mdp.n_states, mdp.n_actions, mdp.gamma
    v_sum = np.asarray(v_sum, dtype=np.float64)
    if v_sum.shape != (S,) or not np.all(np.isfinite(v_sum)):
        raise ValueError(f"v_sum must be {S} finite values (V of the summed reward), got shape {v_sum.shape}")
    g = advantage_maximum(mdp, v_sum)
    gap = float(g.max() / (1.0 - gamma))
    states = np.arange(S)
    if start is None:
        actions = np.argmax(expected_next(mdp, _sweeps(mdp, g, np.zeros(S))), axis=1).astype(np.intp)
    else:
        actions = np.asarray(start)
        if actions.shape != (S,) or actions.dtype.kind not in "iu" or np.any(actions < 0) or np.any(actions >= A):
            raise ValueError(f"start must be {S} action indices in [0, {A}), got shape {actions.shape}")
        actions = actions.astype(np.intp)
    if gap == 0.0:  # g = 0: no policy reaches any advantage, C = 0
        return Certificate(0.0, 0.0, actions, np.zeros(S), 0)
    reward = np.broadcast_to(g[:, None], (S, A))[None]  # (1, S, A): g(s) under every action
    pi = np.zeros((S, A))
    solves = 0
    seen: set[bytes] = set()  # the policies evaluated: one seen twice means rounding made a cycle
    smallest = None  # (bound, actions, v_μ) of the smallest bound so far, kept for a cycle
    while True:
        solves += 1
        pi[:] = 0.0
        pi[states, actions] = 1.0
        v = solve_values(mdp, pi, reward, solver)[0]  # v_μ = (I − γP_μ)⁻¹ g
        q = g[:, None] + gamma * expected_next(mdp, v)
        best = q.max(axis=1)
        threshold = IMPROVEMENT_RTOL * max(1.0, float(np.abs(q).max()))
        improvable = best > q[states, actions] + threshold
        if not improvable.any():  # Howard's test on the exact v_μ: μ is optimal (to the threshold)
            break
        bound = float(mdp.rho @ v) + max(float((best - v).max()), 0.0) / (1.0 - gamma)
        if smallest is None or bound < smallest[0]:
            smallest = (bound, actions, v)
        seen.add(actions.tobytes())
        # The greedy μ' of w = T^m v_μ ≥ v_μ has v_μ' ≥ w, strictly above v_μ where μ is improvable,
        # so no μ comes back; where ties leave μ unchanged, Howard's step on v_μ instead.
        lookahead = g[:, None] + gamma * expected_next(mdp, _sweeps(mdp, g, v))
        better = lookahead.max(axis=1) > lookahead[states, actions] + threshold
        switched = np.where(better, lookahead.argmax(axis=1), actions)
        actions = switched if np.any(switched != actions) else np.where(improvable, q.argmax(axis=1), actions)
        if actions.tobytes() in seen or solves >= MAX_ITERATIONS:  # a cycle (rounding), or the cap
            value, actions, v = smallest
            return Certificate(min(max(value, 0.0), gap), gap, actions, v, solves)
    # v* − v_μ ≤ max_s(T v_μ − v_μ)₊ / (1 − γ) componentwise (T the Bellman optimality operator of g).
    residual = max(float((best - v).max()), 0.0)
    value = float(mdp.rho @ v) + residual / (1.0 - gamma)
    return Certificate(min(max(value, 0.0), gap), gap, actions, v, solves)


def _sweeps(mdp: MultiTaskMDP, g: np.ndarray, v: np.ndarray) -> np.ndarray:
    """T^m v for the reward g (every action), m = :data:`~ipmd.evaluation.certificate.SWEEPS`:
    T v(s) = g(s) + γ maxₐ Σ_s' P[s, a, s'] v(s')."""
    for _ in range(SWEEPS):
        v = g + mdp.gamma * _row_max(expected_next(mdp, v))
    return v


def _row_max(x: np.ndarray) -> np.ndarray:
    """maxₐ x[s, a], (S,), column by column: numpy's ``max(axis=1)`` over a few actions is ~5×
    slower on 10⁴ states (a reduction along the short, contiguous axis)."""
    out = x[:, 0].copy()
    for a in range(1, x.shape[1]):
        np.maximum(out, x[:, a], out=out)
    return out


def reach_certificate(mdp: MultiTaskMDP, pi: npt.ArrayLike, *, solver: str = "auto") -> float:
    """The reach certificate C(π) ≥ f(π*) − f(π) (module docstring; ``docs/theory.md``).

    C(π) = max_μ ρᵀ(I − γP_μ)⁻¹ g with g(s) = maxₐ A_π(s, a) the largest advantage of the summed
    reward: by Lemma 3.3 it bounds the error of π in the objective f of Eq. (2.5) from ρ =
    ``mdp.rho`` without knowing f(π*), and C(π) ≤ max g/(1 − γ), the advantage gap. It is 0
    when π is optimal from every state, and equals the error for one-state (bandit) problems.
    Cost: one solve for V_π, then policy iteration on g (one solve per iteration).

    Parameters
    ----------
    mdp : MultiTaskMDP
    pi : array_like, (n_states, n_actions)
        A policy; rows on the simplex (:func:`~ipmd.evaluation.policy.check_policy`).
    solver : str
        The sparse layout's linear solver, as in :func:`ipmd.evaluation.exact.evaluate`.

    Returns
    -------
    float
        C(π) ≥ 0.

    Examples
    --------
    A one-state bandit: the error of π is (max r − π·r)/(1 − γ) and so is C(π).

    >>> import numpy as np, ipmd
    >>> mdp = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[1.0, 0.0]], [[0.0, 0.5]]], gamma=0.5, rho=[1.0])
    >>> ipmd.theory.certificate(mdp, [[0.5, 0.5]]), ipmd.optimal_objective(mdp) - ipmd.objective(mdp, [[0.5, 0.5]])
    (0.5, 0.5)
    """
    v_sum = summed_values(mdp, pi, solver)
    return certificate_from_values(mdp, v_sum, solver=solver).value
