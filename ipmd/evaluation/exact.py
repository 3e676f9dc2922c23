"""Exact policy evaluation and the exact multi-task optimum.

For a policy π the task values solve the Bellman equation (Eq. 2.2) in matrix form,

    (I − γ P_π) Vⁱ_π = rⁱ_π,    P_π[s, s'] = Σₐ π(a|s) P[s, a, s'],   rⁱ_π[s] = Σₐ π(a|s) ℛⁱ(s, a),
    Qⁱ_π(s, a) = ℛⁱ(s, a) + γ Σ_s' P[s, a, s'] Vⁱ_π(s'),

and all N tasks share the matrix I − γ P_π: one LU factorization, N right-hand sides. The dense
layout uses LAPACK. In the sparse layout (``mdp.is_sparse``) I − γ P_π is assembled as a CSC
matrix on a pattern fixed per problem and solved by the solver :mod:`ipmd.linsolve` chooses for
the problem (``solver="auto"``) or the one named by ``solver=``; the choice and the symbolic
analysis are made once per problem (:func:`sparse_system`).

The layout evaluated is chosen too (:func:`evaluation_layout`, by :func:`ipmd.linsolve.choose_layout`'s
measured rule): a problem given dense whose P has few non-zeros a row and enough states (Taxi-v4,
mazes from 400 states) is evaluated on its sparse copy, made once per problem; the values are
those of the dense layout to rounding. Every problem with fewer than
:data:`ipmd.linsolve.SPARSE_FROM_STATES` states given dense stays dense.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sps
from scipy.linalg import lapack, lu_factor, lu_solve

from .._core import compiled
from .._core.types import FloatArray, Sparse
from .._core.validate import integer
from ..problems.mdp import MultiTaskMDP, multitask_mdp
from . import linsolve
from .policy import check_policy

__all__ = ["evaluate", "objective", "optimal_policy", "optimal_objective", "transition_matrix", "solve_values",
           "solver_name", "evaluation_layout", "solver_choice", "SolverChoice", "Evaluator"]


#: The sparse solvers ``solver=`` names (:mod:`ipmd.linsolve`).
SPARSE_SOLVERS = linsolve.SOLVERS
GMRES_RTOL = linsolve.GMRES_RTOL


def sparse_solve(system: Sparse, rhs: np.ndarray, solver: str = "auto") -> np.ndarray:
    """Solve one sparse system I − γP_π for one or more right-hand sides with ``solver``
    (:mod:`ipmd.linsolve`: ``"auto"``, ``"superlu"``, ``"gmres"``, ``"umfpack"``, ``"pardiso"``),
    analysing it afresh. Exact evaluation of a problem goes through :func:`sparse_system`
    instead, which analyses each problem's pattern once."""
    return linsolve.solve(system, rhs, solver)


class SparseSystem:
    """I − γP_π of one sparse-layout problem on its fixed pattern, and the solver for it.

    The pattern is the union over actions of P's pattern plus the diagonal, the same for every
    π (entries where π(a|s) = 0 are explicit zeros), so one :class:`~ipmd.linsolve.PatternSolver`
    serves every π: built once per problem, from I − γP of the uniform policy.
    """

    def __init__(self, mdp: MultiTaskMDP, solver: str = "auto") -> None:
        S, A = mdp.n_states, mdp.n_actions
        P = mdp.P
        self.n_states, self.n_actions, self.gamma = S, A, mdp.gamma
        rows = np.repeat(np.arange(S * A), np.diff(P.indptr))  # s·A + a of each non-zero
        self.nz_sa = rows
        self.nz_p = P.data
        # Column-major keys t·S + s of P_π's entries, and of the diagonal.
        keys = np.concatenate((P.indices.astype(np.int64) * S + rows // A, np.arange(S, dtype=np.int64) * (S + 1)))
        pattern, position = np.unique(keys, return_inverse=True)
        self.nz_position = position[: rows.size]
        self.diagonal_position = position[rows.size:]
        self.pattern_size = pattern.size
        self.csc_indices = (pattern % S).astype(np.int32)
        self.csc_indptr = np.concatenate(([0], np.cumsum(np.bincount(pattern // S, minlength=S)))).astype(np.int32)
        uniform = np.full((S, A), 1.0 / A)
        rhs = np.einsum("sa,sa->s", uniform, mdp.reward_sum)
        self.solver = linsolve.PatternSolver(self.matrix(uniform), rhs, solver)

    @property
    def solver_name(self) -> str:
        """The solver chosen for this problem (:attr:`ipmd.linsolve.PatternSolver.name`)."""
        return self.solver.name

    def values(self, pi: np.ndarray) -> np.ndarray:
        """The entries of I − γP_π on the pattern, in CSC order."""
        weights = self.nz_p * pi.ravel()[self.nz_sa]
        # With weights, bincount counts in float64.
        values = cast(FloatArray, np.bincount(self.nz_position, weights=weights, minlength=self.pattern_size))
        values *= -self.gamma
        values[self.diagonal_position] += 1.0
        return values

    def matrix(self, pi: np.ndarray) -> sps.csc_matrix:
        """I − γP_π as CSC on the fixed pattern."""
        S = self.n_states
        return sps.csc_matrix((self.values(pi), self.csc_indices, self.csc_indptr), shape=(S, S))

    def solve(self, pi: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """V with (I − γP_π) V = ``rhs``, (S,) or (S, M)."""
        return self.solver.solve(self.values(pi), rhs)


_SYSTEMS: dict[tuple[int, float, str], SparseSystem] = {}
_SYSTEMS_LOCK = threading.Lock()


def sparse_system(mdp: MultiTaskMDP, solver: str = "auto") -> SparseSystem:
    """The :class:`SparseSystem` of a sparse-layout ``mdp`` for ``solver``, built on first use
    and kept while ``mdp.P`` lives: problems that share P and γ (``with_rho``,
    ``with_rewards``) share it, so every exact evaluation of a problem after the first skips
    the choice and the analysis."""
    requested = linsolve.requested_solver(solver)
    key = (id(mdp.P), mdp.gamma, requested)
    with _SYSTEMS_LOCK:
        system = _SYSTEMS.get(key)
        if system is None:
            system = SparseSystem(mdp, requested)
            _SYSTEMS[key] = system
            weakref.finalize(mdp.P, _SYSTEMS.pop, key, None)
    return system


def evaluation_layout(mdp: MultiTaskMDP, layout: str = "auto") -> tuple[linsolve.Layout, MultiTaskMDP]:
    """The layout exact evaluation uses on ``mdp`` (:func:`ipmd.linsolve.choose_layout`; ``layout``
    one of :data:`ipmd.linsolve.LAYOUTS`) and the problem whose P and γ it evaluates: ``mdp``
    itself, or for a dense ``mdp`` evaluated sparse its sparse copy (made once while ``mdp.P``
    lives; use its P and γ only, its R and ρ are those of the first problem seen with this P)."""
    multitask_mdp(mdp)
    requested = linsolve.requested_layout(layout)
    counted = not mdp.is_sparse and requested == "auto" and mdp.n_states >= linsolve.SPARSE_FROM_STATES
    chosen = linsolve.choose_layout(mdp.n_states, mdp.n_actions, _nonzeros(mdp) if counted else None,
                                    sparse_input=mdp.is_sparse, layout=layout)
    if chosen.name == "sparse" and not mdp.is_sparse:
        return chosen, _sparse_copy(mdp)
    return chosen, mdp


def solver_name(mdp: MultiTaskMDP, solver: str = "auto") -> str:
    """The linear solver exact evaluation uses on ``mdp``: ``"lapack"`` in the dense layout,
    else the choice of :mod:`ipmd.linsolve` for this problem (made now if not made yet); the
    layout is :func:`evaluation_layout`'s."""
    return solver_choice(mdp, solver).solver


@dataclass(frozen=True)
class SolverChoice:
    """How exact evaluation solves a problem's systems, and why (:func:`solver_choice`).

    Attributes
    ----------
    solver : str
        ``"lapack"`` (dense layout), ``"superlu"``, ``"gmres"``, ``"umfpack"`` or ``"pardiso"``.
    solver_reason : str
        Why that solver (the ``reason`` of :class:`ipmd.evaluation.linsolve.PatternSolver`;
        ``"dense layout"`` for LAPACK).
    layout : {"dense", "sparse"}
        The layout evaluated.
    layout_reason : str
        Why that layout (:attr:`ipmd.linsolve.Layout.reason`).
    """

    solver: str
    solver_reason: str
    layout: str
    layout_reason: str


def solver_choice(mdp: MultiTaskMDP, solver: str = "auto", layout: str = "auto") -> SolverChoice:
    """The layout and the linear solver exact evaluation uses on ``mdp``, with their reasons
    (the solver chosen now if not chosen yet for this problem)."""
    chosen, evaluated = evaluation_layout(mdp, layout)
    if chosen.name == "dense":
        linsolve.requested_solver(solver)
        return SolverChoice("lapack", "dense layout", chosen.name, chosen.reason)
    system = sparse_system(evaluated, solver)
    return SolverChoice(system.solver_name, system.solver.reason, chosen.name, chosen.reason)


def _policy_weights(pi: np.ndarray) -> sps.csr_array:
    """W (S, S·A) with W[s, s·A + a] = π(a|s), so that P_π = W @ P_flat."""
    S, A = pi.shape
    return sps.csr_array((np.ascontiguousarray(pi).ravel(), np.arange(S * A), np.arange(0, S * A + 1, A)),
                         shape=(S, S * A))


def transition_matrix(mdp: MultiTaskMDP, pi: np.ndarray) -> FloatArray | Sparse:
    """P_π[s, s'] = Σₐ π(a|s) P[s, a, s'], (n_states, n_states): dense for a dense MDP, CSR for a
    sparse one; ``pi`` is not validated."""
    if mdp.is_sparse:
        return (_policy_weights(pi) @ mdp.P).tocsr()
    return np.einsum("sa,sat->st", pi, mdp.P)


def expected_next(mdp: MultiTaskMDP, V: np.ndarray) -> np.ndarray:
    """Σ_s' P[s, a, s'] V(s') for V of shape (S,) → (S, A), or (N, S) → (N, S, A)."""
    S, A = mdp.n_states, mdp.n_actions
    V = np.asarray(V, dtype=np.float64)
    if V.ndim == 1:
        return np.asarray(mdp.P_flat @ V).reshape(S, A)
    return np.asarray(mdp.P_flat @ V.T).T.reshape(V.shape[0], S, A)


def solve_values(mdp: MultiTaskMDP, pi: np.ndarray, rewards: np.ndarray, solver: str = "auto") -> np.ndarray:
    """V solving (I − γP_π)V = r_π for each reward in ``rewards`` (M, S, A) → (M, S), with one
    factorisation (LAPACK in the dense layout; in the sparse layout the problem's solver,
    :func:`sparse_system`; the layout :func:`evaluation_layout`'s); ``pi`` is not validated."""
    r_pi = np.einsum("sa,msa->sm", pi, rewards)  # (S, M)
    chosen, evaluated = evaluation_layout(mdp)
    if chosen.name == "sparse":
        return np.atleast_2d(sparse_system(evaluated, solver).solve(pi, r_pi).reshape(r_pi.shape).T)
    linsolve.requested_solver(solver)
    system = np.eye(mdp.n_states) - mdp.gamma * transition_matrix(mdp, pi)
    return lu_solve(lu_factor(system, check_finite=False), r_pi, check_finite=False).T


def evaluate(mdp: MultiTaskMDP, pi: npt.ArrayLike, solver: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Exact Vⁱ_π and Qⁱ_π of every task (Eq. 2.2).

    Parameters
    ----------
    mdp : MultiTaskMDP
    pi : array_like, (n_states, n_actions)
        A policy; rows on the simplex.
    solver : str
        The sparse layout's linear solver, ``"auto"`` (chosen per problem) or one of
        :data:`ipmd.linsolve.SOLVERS`; the dense layout always uses LAPACK.

    Returns
    -------
    V : (n_tasks, n_states)
    Q : (n_tasks, n_states, n_actions)
    """
    pi = check_policy(pi, mdp)
    V = solve_values(mdp, pi, mdp.R, solver)
    Q = mdp.R + mdp.gamma * expected_next(mdp, V)
    return V, Q


def objective(mdp: MultiTaskMDP, pi: npt.ArrayLike, solver: str = "auto") -> float:
    """f(π) = Σᵢ ρᵀ Vⁱ_π, the multi-task objective of Eq. (2.5) with ρ = ``mdp.rho``.

    P is shared, so Σᵢ Vⁱ_π is the value of the summed reward Σᵢ ℛⁱ: one solve, whatever N is.
    The thesis writes f with ρ* (the stationary distribution of π*) in Eq. (2.5) but its
    experiment, Appendix A, evaluates V(s₀) with s₀ the start state; ``mdp.rho`` is whichever
    distribution the problem was built with. ``solver`` as in :func:`evaluate`.
    """
    pi = check_policy(pi, mdp)
    V = solve_values(mdp, pi, mdp.reward_sum[None], solver)[0]
    return float(mdp.rho @ V)


#: Below this many states a problem evaluated in the dense layout goes straight to policy
#: iteration from action 0 everywhere (a 100-state solve costs microseconds); from it on, and in
#: the sparse layout, policy iteration starts from value iteration (:func:`optimal_policy`).
_DENSE_STATES = 500

#: The most Gauss–Seidel sweeps of the compiled start (far more than any problem here needs: a
#: 10⁵-state maze at γ = 0.99 takes about 60); past it policy iteration goes on from the greedy
#: policy reached, so the result stays exact.
_MOST_SWEEPS = 100_000

#: The compiled start also stops once this many sweeps in a row have changed no state's greedy
#: action (:func:`optimal_policy`, stage 1): on a GARNET the values converge long after the
#: policy has (2,600 sweeps at 10⁴ states, γ = 0.99), and policy iteration's few extra
#: evaluations from there cost less than the sweeps it saves.
_PATIENCE = 50

#: The relative accuracy ε/(1 + max|r|/(1−γ)) of the compiled start (:func:`optimal_policy`),
#: a hundred times below policy iteration's tolerance, so that the start's Q errs by less than
#: the gaps policy iteration would act on and its first evaluation usually confirms it.
_START_TOLERANCE = 1e-12


@dataclass(frozen=True)
class _Optimum:
    """What :func:`optimal_policy` finds: the canonical π* (S, A) and, when π* is the policy
    whose value the last evaluation computed, that value V_{π*} of the summed reward (S,), as
    :func:`solve_values` gives it (the very solve :func:`objective` makes), else None."""

    pi: np.ndarray
    values: np.ndarray | None


def optimal_policy(mdp: MultiTaskMDP, max_iterations: int = 10_000, solver: str = "auto") -> np.ndarray:
    """The exact optimal deterministic policy of the multi-task objective, (n_states, n_actions).

    P is shared, so Σᵢ Vⁱ_π is the value of π for the summed reward r = Σᵢ ℛⁱ and π* is the
    optimal policy of that single MDP, optimal from every state at once. Found in two stages:

    1. **A start π₀ from value iteration** on r, in the sparse layout and in the dense one from
       500 states (below that, action 0 everywhere): compiled symmetric Gauss–Seidel sweeps from
       V = 0 (:func:`ipmd._core.compiled.gauss_seidel_sweeps`; with numba not in use, Jacobi
       sweeps in numpy, :func:`_value_iteration_start`), stopped at the first sweep whose largest
       change Δ = ‖V_{n+1} − V_n‖∞ is at most ε(1−γ)/(2γ), with ε = 10⁻¹²·c, c = 1 + max|r|/(1−γ)
       (a bound on |V*|; ε is raised to 32·(machine epsilon)·c·γ/(1−γ) if smaller, where rounding
       could keep Δ from shrinking; 10⁻¹⁰·c for the Jacobi sweeps), or earlier, once 50 sweeps in
       a row have changed no state's maximising action (modified policy iteration's trade: on a
       GARNET the values settle long after the policy, and a few more exact evaluations cost
       less than the sweeps; the bound below then holds with the last sweep's Δ as ε(1−γ)/(2γ)).

       *Bound.* Each sweep G, in either order, is a γ-contraction of ‖·‖∞ with fixed point V*
       (Puterman 1994, §6.3.3), so V = V_{n+1} = G V_n has ‖V − V*‖∞ ≤ γ(Δ + ‖V − V*‖∞), i.e.
       ‖V − V*‖∞ ≤ γΔ/(1−γ) ≤ ε/2. π₀(s) = argmaxₐ Q(s, a), Q = r + γPV (the exact argmax, ties
       to the lowest action), has T_{π₀}V = TV with T the Bellman optimality operator, so
       ‖V_{π₀} − V‖∞ ≤ ‖TV − V‖∞/(1−γ) ≤ (1+γ)‖V − V*‖∞/(1−γ) and ‖V_{π₀} − V*‖∞ ≤ ε/(1−γ); and
       as |Q − Q*| ≤ γ‖V − V*‖∞ ≤ γε/2, π₀ is optimal in every state where the best action's Q*
       beats every other by more than γε. π₀ need not be optimal: stage 2 decides; the start
       only sets how many evaluations that takes (one, usually).
    2. **Howard's policy iteration from π₀,** each policy evaluated exactly (:func:`solve_values`,
       the layout and solver :func:`objective` uses), Q_π = r + γPV_π, and a state switched to
       argmaxₐ Q_π(s, a) where that beats its action by more than ``1e-10·max(1, max|Q_π|)``. It
       stops when no state can switch: π is greedy with respect to its own exact value, so V_π
       solves the optimality equation V = TV and π is optimal (Puterman 1994, Theorem 6.4.2), to
       the rounding of the solve and the tolerance.

    The result is canonical: each state takes the lowest-numbered action whose Q_π (of the last,
    optimal π) is within ``1e-10·max(1, max|Q_π|)`` of the best, so ties break towards action 0,
    whatever the path taken. Where values fall below the tolerance (γ = 0.9 on a large maze) the
    canonical policy is not the one last evaluated, and :func:`optimal_objective` evaluates it
    once more. ``solver`` as in :func:`evaluate`.
    """
    return _optimum(mdp, max_iterations, solver).pi


def _optimum(mdp: MultiTaskMDP, max_iterations: int, solver: str) -> _Optimum:
    """:func:`optimal_policy`, with V_{π*} of the last evaluation when it is π*'s."""
    multitask_mdp(mdp)
    max_iterations = integer("max_iterations", max_iterations, minimum=1)
    linsolve.requested_solver(solver)
    reward = mdp.reward_sum
    rewards = reward[None]
    chosen, evaluated = evaluation_layout(mdp)  # the layout objective() evaluates in
    n_states, n_actions = mdp.n_states, mdp.n_actions
    states = np.arange(n_states)
    actions = _start(evaluated, reward, chosen.name == "sparse")
    for _ in range(max_iterations):
        pi = np.zeros((n_states, n_actions))
        pi[states, actions] = 1.0
        v = solve_values(mdp, pi, rewards, solver)[0]
        q = reward + mdp.gamma * expected_next(evaluated, v)
        tolerance = 1e-10 * max(1.0, float(np.abs(q).max()))
        current = q[states, actions]
        improvable = q.max(axis=1) > current + tolerance
        if not improvable.any():
            break
        actions = np.where(improvable, q.argmax(axis=1), actions)
    else:  # pragma: no cover - policy iteration terminates in finitely many steps
        raise RuntimeError(f"policy iteration did not converge in {max_iterations} iterations")
    canonical = np.argmax(q >= q.max(axis=1, keepdims=True) - tolerance, axis=1)
    same = bool(np.array_equal(canonical, actions))
    pi = np.zeros((n_states, n_actions))
    pi[states, canonical] = 1.0
    return _Optimum(pi, v if same else None)


def _start(mdp: MultiTaskMDP, reward: np.ndarray, sparse: bool) -> np.ndarray:
    """Stage 1 of :func:`optimal_policy` on ``mdp`` (the problem evaluated, sparse or dense):
    the greedy actions (S,) of value iteration on ``reward`` (S, A), or action 0 everywhere for a
    dense problem below :data:`_DENSE_STATES` states."""
    if not sparse and mdp.n_states < _DENSE_STATES:
        return np.zeros(mdp.n_states, dtype=np.intp)
    if compiled.COMPILED:
        return _gauss_seidel_start(mdp, reward)
    return _value_iteration_start(mdp, reward)


def _stopping_threshold(gamma: float, reward: np.ndarray, tolerance: float) -> float:
    """ε(1−γ)/(2γ) with ε = ``tolerance``·(1 + max|r|/(1−γ)): the largest change of a sweep at which
    value iteration stops (:func:`optimal_policy`, stage 1)."""
    scale = 1.0 + float(np.abs(reward).max()) / (1 - gamma)
    return tolerance * scale * (1 - gamma) / (2 * gamma)


def _gauss_seidel_start(mdp: MultiTaskMDP, reward: np.ndarray, tolerance: float = _START_TOLERANCE) -> np.ndarray:
    """Greedy actions (S,) of compiled Gauss–Seidel value iteration from V = 0 on ``reward``
    (S, A), stopped by :func:`_stopping_threshold` (:func:`optimal_policy`, stage 1); exact
    ties to the lowest action, as ``np.argmax``."""
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P if mdp.is_sparse else sps.csr_matrix(mdp.P.reshape(S * A, S))
    scale = 1.0 + float(np.abs(reward).max()) / (1 - mdp.gamma)
    threshold = max(_stopping_threshold(mdp.gamma, reward, tolerance), 16 * float(np.finfo(np.float64).eps) * scale)
    # (ε raised to 32·eps·c·γ/(1−γ) makes the threshold ε(1−γ)/(2γ) = 16·eps·c.)
    v = np.zeros(S)
    greedy = np.full(S, -1, dtype=np.int64)
    # Fresh writeable copies, so that the kernel is compiled for one signature only.
    compiled.gauss_seidel_sweeps(P.indptr.astype(np.int64), P.indices.astype(np.int64),
                                 np.array(P.data, dtype=np.float64), np.array(reward, dtype=np.float64).ravel(),
                                 int(S), int(A), float(mdp.gamma), v, greedy, threshold, int(_PATIENCE),
                                 int(_MOST_SWEEPS))
    q = reward + mdp.gamma * expected_next(mdp, v)
    return np.argmax(q, axis=1).astype(np.intp)


_TWINS: dict[tuple[int, float], tuple[weakref.ref[np.ndarray], MultiTaskMDP]] = {}
_NONZEROS: dict[int, tuple[weakref.ref[np.ndarray], int]] = {}


def _nonzeros(mdp: MultiTaskMDP) -> int:
    """The non-zeros of a dense ``mdp.P``, counted once while it lives."""
    key = id(mdp.P)
    with _SYSTEMS_LOCK:
        known = _NONZEROS.get(key)
        if known is None or known[0]() is not mdp.P:
            known = (weakref.ref(mdp.P), int(np.count_nonzero(mdp.P)))
            _NONZEROS[key] = known
            weakref.finalize(mdp.P, _NONZEROS.pop, key, None)
    return known[1]


def _sparse_copy(mdp: MultiTaskMDP) -> MultiTaskMDP:
    """``mdp.sparse()`` of a dense ``mdp``, kept while ``mdp.P`` lives (and with it the copy's
    solver and analysis). Its R and ρ are those of the first problem seen with this P and γ:
    use its P and γ only."""
    key = (id(mdp.P), mdp.gamma)
    with _SYSTEMS_LOCK:
        twin = _TWINS.get(key)
        if twin is None or twin[0]() is not mdp.P:
            twin = (weakref.ref(mdp.P), mdp.sparse())
            _TWINS[key] = twin
            weakref.finalize(mdp.P, _TWINS.pop, key, None)
    return twin[1]


def _value_iteration_start(mdp: MultiTaskMDP, reward: np.ndarray, tolerance: float = 1e-10) -> np.ndarray:
    """Greedy actions of value iteration stopped by the certified rule
    ‖V_{n+1} − V_n‖∞ ≤ ε(1−γ)/(2γ), which makes the greedy policy ε-optimal (Puterman 1994,
    Theorem 6.3.1), with ε = ``tolerance``·(1 + max|r|/(1−γ)): the start of
    :func:`optimal_policy` when numba is not in use (each sweep is one product with P); policy
    iteration from an ε-optimal policy needs few exact solves (one to confirm it, usually)."""
    gamma = mdp.gamma
    threshold = _stopping_threshold(gamma, reward, tolerance)
    v = np.zeros(mdp.n_states)
    q = reward
    for _ in range(1_000_000):
        q = reward + gamma * expected_next(mdp, v)
        new = q.max(axis=1)
        done = np.max(np.abs(new - v)) <= threshold
        v = new
        if done:
            break
    return np.argmax(q, axis=1).astype(np.intp)


def optimal_objective(mdp: MultiTaskMDP, solver: str = "auto") -> float:
    """f(π*) = max_π f(π), the optimal value of Eq. (2.5) with ρ = ``mdp.rho``; ``solver`` as
    in :func:`evaluate`. It is ``objective(mdp, optimal_policy(mdp))``, bit for bit: f is read
    from the exact evaluation of π* that ended policy iteration (the same solve, by
    :func:`solve_values`, that :func:`objective` makes), evaluated anew only when the canonical
    π* differs from the policy last evaluated (a tie broken differently)."""
    optimum = _optimum(mdp, 10_000, solver)
    if optimum.values is None:
        return objective(mdp, optimum.pi, solver)
    return float(mdp.rho @ optimum.values)


class Evaluator:
    """The solvers' per-iteration linear algebra, with everything constant hoisted out.

    One call to :meth:`solve` builds I − γP_π, factorizes it once and solves for two right-hand
    sides: the summed reward (giving f(π) = ρᵀ Σᵢ Vⁱ_π) and the reward of the task whose Q the
    *next* iteration needs. So the factorization that evaluates f(π_{k+1}) also yields Q_{k+1}:
    one factorization per iteration.

    The layout is :func:`evaluation_layout`'s (``layout=``: ``"auto"``, ``"dense"`` or
    ``"sparse"``): a dense problem of few non-zeros a row and enough states runs on its sparse
    copy. Dense layout: LAPACK ``dgesv``; P_π is assembled from the non-zeros of P when few (the
    GridWorlds have one next state per (s, a)), by a dense product otherwise (``sparse`` forces
    either). Sparse layout: I − γP_π on the problem's fixed pattern (:class:`SparseSystem`),
    whose solver was chosen and whose pattern was analysed once (:mod:`ipmd.linsolve`); each
    iteration refills the values and factorises (or iterates) numerically only.

    Attributes
    ----------
    solver_name, solver_reason : str
        The solver used (``"lapack"`` in the dense layout) and why.
    layout, layout_reason : str
        The layout evaluated, ``"dense"`` or ``"sparse"``, and why, e.g. ``"dense P of 0.2%
        non-zeros (1 a row) at 501 states: evaluated sparse"``.
    summed_values : (n_states,) or None
        V_π of the summed reward Σᵢ ℛⁱ from the last :meth:`solve` (its first right-hand side,
        which gives f(π)); None before the first. The reach certificate of the solvers'
        ``tol``/``certify`` reads it instead of solving again.
    layout_converted : bool
        Whether that layout is not the one ``mdp`` is given in (a dense P evaluated sparse). False
        for every problem the committed figures and sweeps run, so a record that keeps the layout
        only when converted (``Run.settings``) stays as it was for them.
    """

    def __init__(self, mdp: MultiTaskMDP, rewards: np.ndarray, sparse: bool | None = None, solver: str = "auto",
                 layout: str = "auto") -> None:
        chosen, evaluated = evaluation_layout(mdp, layout)  # which checks mdp first
        S, A = mdp.n_states, mdp.n_actions
        self.n_states, self.n_actions, self.gamma = S, A, mdp.gamma
        self.rho = mdp.rho
        self.reward_sum = np.ascontiguousarray(mdp.reward_sum)
        self.rewards = np.ascontiguousarray(rewards)  # (M, S, A): the rewards whose V and Q are asked for
        self.layout, self.layout_reason = chosen.name, chosen.reason
        self.layout_converted = chosen.name != ("sparse" if mdp.is_sparse else "dense")
        self.layout_sparse = chosen.name == "sparse"
        self.summed_values: np.ndarray | None = None
        if self.layout_sparse:
            self.system = sparse_system(evaluated, solver)
            self.solver_name, self.solver_reason = self.system.solver_name, self.system.solver.reason
            self.P_flat = evaluated.P
            self.sparse = False  # the dense layout's non-zero assembly; here P_flat @ v does it
            self.rhs = np.empty((S, 2), order="F")
            return
        linsolve.requested_solver(solver)
        self.solver_name, self.solver_reason = "lapack", "dense layout"
        flat = mdp.P.reshape(S * A, S)
        self.P_flat = np.ascontiguousarray(flat)
        s, a, t = np.nonzero(mdp.P)
        self.sparse = s.size <= 0.25 * mdp.P.size if sparse is None else bool(sparse)
        if self.sparse:
            self.nz_sa = s * A + a  # index into pi.ravel() and into Q.ravel()
            self.nz_st = s * S + t  # index into P_π.ravel()
            self.nz_next = t
            self.nz_p = mdp.P[s, a, t]
        self.diagonal = np.arange(S) * (S + 1)
        self.rhs = np.empty((S, 2), order="F")
        self._dgesv = lapack.dgesv

    #: Probabilities below this are read as 0 when P_π is assembled. Their effect on V is below
    #: 1e-140 relative (far under float64's 1e-16), but left in they fill the LU factors with
    #: subnormal numbers late in long runs, which slows ``dgesv`` by ~25%.
    FLUSH = 1e-150

    def transition_matrix(self, pi: np.ndarray) -> np.ndarray:
        S = self.n_states
        if self.sparse:
            weights = self.nz_p * pi.ravel()[self.nz_sa]
            weights[weights < self.FLUSH] = 0.0
            return np.bincount(self.nz_st, weights=weights, minlength=S * S).reshape(S, S)
        pi = np.where(pi < self.FLUSH, 0.0, pi)
        return np.matmul(pi[:, None, :], self.P_flat.reshape(S, self.n_actions, S))[:, 0, :]

    def system_matrix(self, pi: np.ndarray) -> sps.csc_matrix:
        """I − γP_π as CSC on the fixed pattern (sparse layout)."""
        return self.system.matrix(pi)

    def solve(self, pi: np.ndarray, reward_index: int) -> tuple[float, np.ndarray]:
        """f(π) and V_π for the reward ``rewards[reward_index]``, from one factorization."""
        rhs = self.rhs
        rhs[:, 0] = np.einsum("sa,sa->s", pi, self.reward_sum)
        rhs[:, 1] = np.einsum("sa,sa->s", pi, self.rewards[reward_index])
        if self.layout_sparse:
            values = self.system.solve(pi, rhs)
            self.summed_values = values[:, 0]
            return float(self.rho @ values[:, 0]), values[:, 1].copy()
        system = self.transition_matrix(pi)
        system *= -self.gamma
        system.ravel()[self.diagonal] += 1.0
        _, _, values, info = self._dgesv(system, rhs, overwrite_a=True, overwrite_b=False)
        if info != 0:  # pragma: no cover - I − γP_π is an M-matrix, never singular
            raise np.linalg.LinAlgError(f"dgesv failed with info={info}")
        self.summed_values = values[:, 0]
        return float(self.rho @ values[:, 0]), values[:, 1]

    def q(self, reward_index: int, v: np.ndarray) -> np.ndarray:
        """Q(s, a) = r(s, a) + γ Σ_s' P[s, a, s'] V(s') for r = ``rewards[reward_index]`` and its
        V from :meth:`solve`, (n_states, n_actions)."""
        S, A = self.n_states, self.n_actions
        if self.sparse:
            expected = np.bincount(self.nz_sa, weights=self.nz_p * v[self.nz_next], minlength=S * A)
        else:
            expected = self.P_flat @ v
        return self.rewards[reward_index] + self.gamma * expected.reshape(S, A)
