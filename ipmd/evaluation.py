"""Exact policy evaluation and the exact multi-task optimum.

For a policy π the task values solve the Bellman equation (Eq. 2.2) in matrix form,

    (I − γ P_π) Vⁱ_π = rⁱ_π,    P_π[s, s'] = Σₐ π(a|s) P[s, a, s'],   rⁱ_π[s] = Σₐ π(a|s) ℛⁱ(s, a),
    Qⁱ_π(s, a) = ℛⁱ(s, a) + γ Σ_s' P[s, a, s'] Vⁱ_π(s'),

and all N tasks share the matrix I − γ P_π: one LU factorization, N right-hand sides. In the
sparse layout (``mdp.is_sparse``) I − γ P_π is assembled as a sparse CSC matrix and factorised
with SuperLU (``scipy.sparse.linalg.splu``); the dense layout uses LAPACK.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sps
from scipy.linalg import lapack, lu_factor, lu_solve
from scipy.sparse.linalg import gmres, splu

from ._deprecated import moved
from ._floating import flush_subnormals
from ._validate import integer, multitask_mdp
from .mdp import MultiTaskMDP
from .policy import check_policy

__all__ = ["evaluate", "objective", "optimal_policy", "optimal_objective", "transition_matrix"]

__getattr__ = moved(__name__, {"appendix_q": "ipmd.appendix_a.appendix_q"})


SPARSE_SOLVERS = ("superlu", "pardiso", "gmres")

#: GMRES stops when ‖b − Ax‖₂ ≤ GMRES_RTOL·‖b‖₂. The error in V is then at most that residual
#: times ‖(I − γP_π)⁻¹‖ ≤ 1/(1 − γ) (in ∞-norm, up to √S between the norms).
GMRES_RTOL = 1e-14


def sparse_solve(system, rhs: np.ndarray) -> np.ndarray:
    """Solve a sparse system I − γP_π for one or more right-hand sides.

    SuperLU (``scipy.sparse.linalg.splu``, one factorisation for all right-hand sides) by
    default. ``IPMD_SPARSE_SOLVER=pardiso`` uses Intel MKL PARDISO through the optional
    ``pypardiso`` (``pip install 'ipmd[pardiso]'``): measured 2.5× faster at 10⁶ states on random
    mazes, slower below about 10⁵ (README). ``IPMD_SPARSE_SOLVER=gmres`` uses restarted GMRES per
    right-hand side (relative residual :data:`GMRES_RTOL`): for MDPs with random transitions
    (GARNET), whose LU factors fill in almost completely, it is hundreds of times faster; for
    mazes, whose P_π is nearly a permutation, it converges slowly and SuperLU is the right
    choice. The columns on which GMRES does not converge are solved by SuperLU instead. SuperLU
    runs with subnormal numbers flushed to zero (:mod:`ipmd._floating`)."""
    choice = os.environ.get("IPMD_SPARSE_SOLVER", "superlu").lower()
    if choice not in SPARSE_SOLVERS:
        raise ValueError(f"IPMD_SPARSE_SOLVER must be one of {SPARSE_SOLVERS}, got {choice!r}")
    rhs = np.asarray(rhs)
    if choice == "pardiso":
        try:
            import pypardiso
        except ImportError:
            raise ValueError("IPMD_SPARSE_SOLVER=pardiso needs pypardiso: pip install 'ipmd[pardiso]'") from None
        return np.asarray(pypardiso.spsolve(sps.csr_matrix(system), rhs))
    if choice == "gmres":
        matrix = sps.csr_matrix(system)
        columns = rhs.reshape(rhs.shape[0], -1)
        solution = np.empty(columns.shape)
        missed = []
        for j in range(columns.shape[1]):
            solution[:, j], info = gmres(matrix, columns[:, j], rtol=GMRES_RTOL, atol=0.0, restart=50, maxiter=200)
            if info != 0:
                missed.append(j)
        if missed:  # not converged: the direct solve, slow but exact, one factorisation for all
            solution[:, missed] = _superlu_solve(system, columns[:, missed])
        return solution.reshape(rhs.shape)
    return _superlu_solve(system, rhs)


def _superlu_solve(system, rhs: np.ndarray) -> np.ndarray:
    """One SuperLU factorisation and solve, with subnormal numbers flushed to zero: late in a
    run they would otherwise slow the factorisation down, 2.3× at π₂₀₀ on a 10⁵-state maze (see
    :mod:`ipmd._floating`) and 2.6–2.7× in ``make bench``'s late-run case."""
    with flush_subnormals():
        return splu(sps.csc_matrix(system)).solve(rhs)


def _policy_weights(pi: np.ndarray) -> sps.csr_array:
    """W (S, S·A) with W[s, s·A + a] = π(a|s), so that P_π = W @ P_flat."""
    S, A = pi.shape
    return sps.csr_array((np.ascontiguousarray(pi).ravel(), np.arange(S * A), np.arange(0, S * A + 1, A)),
                         shape=(S, S * A))


def transition_matrix(mdp: MultiTaskMDP, pi: np.ndarray):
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


def solve_values(mdp: MultiTaskMDP, pi: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """V solving (I − γP_π)V = r_π for each reward in ``rewards`` (M, S, A) → (M, S), with one
    factorisation (LAPACK for dense P, SuperLU for sparse); ``pi`` is not validated."""
    r_pi = np.einsum("sa,msa->sm", pi, rewards)  # (S, M)
    if mdp.is_sparse:
        system = sps.identity(mdp.n_states, format="csc") - mdp.gamma * transition_matrix(mdp, pi).tocsc()
        return np.atleast_2d(sparse_solve(system, r_pi).reshape(r_pi.shape).T)
    system = np.eye(mdp.n_states) - mdp.gamma * transition_matrix(mdp, pi)
    return lu_solve(lu_factor(system, check_finite=False), r_pi, check_finite=False).T


def evaluate(mdp: MultiTaskMDP, pi) -> tuple[np.ndarray, np.ndarray]:
    """Exact Vⁱ_π and Qⁱ_π of every task (Eq. 2.2).

    Parameters
    ----------
    mdp : MultiTaskMDP
    pi : array_like, (n_states, n_actions)
        A policy; rows on the simplex.

    Returns
    -------
    V : (n_tasks, n_states)
    Q : (n_tasks, n_states, n_actions)
    """
    pi = check_policy(pi, mdp)
    V = solve_values(mdp, pi, mdp.R)
    Q = mdp.R + mdp.gamma * expected_next(mdp, V)
    return V, Q


def objective(mdp: MultiTaskMDP, pi) -> float:
    """f(π) = Σᵢ ρᵀ Vⁱ_π, the multi-task objective of Eq. (2.5) with ρ = ``mdp.rho``.

    P is shared, so Σᵢ Vⁱ_π is the value of the summed reward Σᵢ ℛⁱ: one solve, whatever N is.
    The thesis writes f with ρ* (the stationary distribution of π*) in Eq. (2.5) but its
    experiment, Appendix A, evaluates V(s₀) with s₀ the start state; ``mdp.rho`` is whichever
    distribution the problem was built with.
    """
    pi = check_policy(pi, mdp)
    V = solve_values(mdp, pi, mdp.reward_sum[None])[0]
    return float(mdp.rho @ V)


def optimal_policy(mdp: MultiTaskMDP, max_iterations: int = 10_000) -> np.ndarray:
    """The exact optimal deterministic policy of the multi-task objective, (n_states, n_actions).

    P is shared, so Σᵢ Vⁱ_π is the value of π for the summed reward Σᵢ ℛⁱ and π* is the optimal
    policy of that single MDP, optimal from every state at once. Found by Howard's policy
    iteration (in the sparse layout with SuperLU, warm-started by value iteration: each sweep is
    one sparse product, so the few factorisations left dominate); the result is canonical: at
    convergence each state takes the lowest-numbered action whose Q* is within
    ``1e-10·max(1, |Q*|)`` of the best (so ties break towards action 0, whatever the path taken).
    """
    multitask_mdp(mdp)
    max_iterations = integer("max_iterations", max_iterations, minimum=1)
    reward = mdp.reward_sum
    n_states = mdp.n_states
    states = np.arange(n_states)
    actions = _value_iteration_start(mdp, reward) if mdp.is_sparse else np.zeros(n_states, dtype=np.intp)
    identity = sps.identity(n_states, format="csc") if mdp.is_sparse else np.eye(n_states)
    for _ in range(max_iterations):
        if mdp.is_sparse:
            P_pi = mdp.P[states * mdp.n_actions + actions]  # rows of the chosen actions, (S, S)
            v = sparse_solve(identity - mdp.gamma * sps.csc_matrix(P_pi), reward[states, actions])
        else:
            P_pi = mdp.P[states, actions]  # (S, S)
            v = np.linalg.solve(identity - mdp.gamma * P_pi, reward[states, actions])
        q = reward + mdp.gamma * expected_next(mdp, v)
        tolerance = 1e-10 * max(1.0, float(np.abs(q).max()))
        current = q[states, actions]
        improvable = q.max(axis=1) > current + tolerance
        if not improvable.any():
            break
        actions = np.where(improvable, q.argmax(axis=1), actions)
    else:  # pragma: no cover - policy iteration terminates in finitely many steps
        raise RuntimeError(f"policy iteration did not converge in {max_iterations} iterations")
    canonical = np.argmax(q >= q.max(axis=1, keepdims=True) - tolerance, axis=1)
    pi = np.zeros((n_states, mdp.n_actions))
    pi[states, canonical] = 1.0
    return pi


def _value_iteration_start(mdp: MultiTaskMDP, reward: np.ndarray, tolerance: float = 1e-10) -> np.ndarray:
    """Greedy actions of value iteration stopped by the certified rule
    ‖V_{n+1} − V_n‖∞ ≤ ε(1−γ)/(2γ), which makes the greedy policy ε-optimal (Puterman 1994,
    Theorem 6.3.1), with ε = ``tolerance``·(1 + max|r|/(1−γ)). A warm start for policy iteration
    in the sparse layout: each sweep is one sparse product, and policy iteration from an
    ε-optimal policy needs few of its SuperLU factorisations (one to confirm it, usually)."""
    gamma = mdp.gamma
    scale = 1.0 + float(np.abs(reward).max()) / (1 - gamma)
    threshold = tolerance * scale * (1 - gamma) / (2 * gamma)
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


def optimal_objective(mdp: MultiTaskMDP) -> float:
    """f(π*) = max_π f(π), the optimal value of Eq. (2.5) with ρ = ``mdp.rho``."""
    return objective(mdp, optimal_policy(mdp))


class Evaluator:
    """The solvers' per-iteration linear algebra, with everything constant hoisted out.

    One call to :meth:`solve` builds I − γP_π, factorizes it once and solves for two right-hand
    sides: the summed reward (giving f(π) = ρᵀ Σᵢ Vⁱ_π) and the reward of the task whose Q the
    *next* iteration needs. So the factorization that evaluates f(π_{k+1}) also yields Q_{k+1}:
    one factorization per iteration.

    Dense layout: LAPACK ``dgesv``; P_π is assembled from the non-zeros of P when few (the
    GridWorlds have one next state per (s, a)), by a dense product otherwise (``sparse`` forces
    either). Sparse layout: I − γP_π is a CSC matrix with a sparsity pattern fixed once (the
    union over actions of P's pattern, and the diagonal); each iteration only refills its values
    and factorises it with SuperLU.
    """

    def __init__(self, mdp: MultiTaskMDP, rewards: np.ndarray, sparse: bool | None = None):
        S, A = mdp.n_states, mdp.n_actions
        self.n_states, self.n_actions, self.gamma = S, A, mdp.gamma
        self.rho = mdp.rho
        self.reward_sum = np.ascontiguousarray(mdp.reward_sum)
        self.rewards = np.ascontiguousarray(rewards)  # (M, S, A): the rewards whose V and Q are asked for
        self.layout_sparse = mdp.is_sparse
        if self.layout_sparse:
            self._init_sparse(mdp)
            return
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

    def _init_sparse(self, mdp: MultiTaskMDP) -> None:
        S, A = self.n_states, self.n_actions
        P = mdp.P
        self.P_flat = P
        self.sparse = False  # the dense layout's non-zero assembly; here P_flat @ v does it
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
        self.rhs = np.empty((S, 2), order="F")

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
        weights = self.nz_p * pi.ravel()[self.nz_sa]
        values = np.bincount(self.nz_position, weights=weights, minlength=self.pattern_size)
        values *= -self.gamma
        values[self.diagonal_position] += 1.0
        S = self.n_states
        return sps.csc_matrix((values, self.csc_indices, self.csc_indptr), shape=(S, S))

    def solve(self, pi: np.ndarray, reward_index: int) -> tuple[float, np.ndarray]:
        """f(π) and V_π for the reward ``rewards[reward_index]``, from one factorization."""
        rhs = self.rhs
        rhs[:, 0] = np.einsum("sa,sa->s", pi, self.reward_sum)
        rhs[:, 1] = np.einsum("sa,sa->s", pi, self.rewards[reward_index])
        if self.layout_sparse:
            values = sparse_solve(self.system_matrix(pi), rhs)
            return float(self.rho @ values[:, 0]), values[:, 1].copy()
        system = self.transition_matrix(pi)
        system *= -self.gamma
        system.ravel()[self.diagonal] += 1.0
        _, _, values, info = self._dgesv(system, rhs, overwrite_a=True, overwrite_b=False)
        if info != 0:  # pragma: no cover - I − γP_π is an M-matrix, never singular
            raise np.linalg.LinAlgError(f"dgesv failed with info={info}")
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
