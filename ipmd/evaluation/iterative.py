"""Jacobi-preconditioned BiCGSTAB for the policy-evaluation systems (I − γP_π) V = r_π, stopped
by a certified residual (issue 33).

Exact evaluation solves (I − γP_π) V = r_π (Eq. (2.1) of the thesis) once or twice per iteration
of every solver. On mazes at γ = 0.9 and on random transitions (GARNET) a Krylov method reaches
float64-level accuracy in tens of iterations, each one costing two products with the matrix, and
so beats any factorisation, whose fill-in grows faster than the matrix (:mod:`ipmd.linsolve`
decides where, per problem).

The stopping rule is a certificate, not a tolerance on a residual norm: for a matrix A strictly
diagonally dominant by rows, with gap δ = minₛ (|Aₛₛ| − Σ_{t≠s} |Aₛₜ|) > 0, Varah's bound
(J. M. Varah, "A lower bound for the smallest singular value of a matrix", *Linear Algebra
Appl.* 11, 1975) gives ‖A⁻¹‖∞ ≤ 1/δ. For A = I − γP_π, δ = 1 − γ (every row of P_π sums to 1).
So an x whose residual satisfies

    ‖b − Ax‖∞ ≤ ε δ ‖x‖∞,    ε = :data:`CERTIFIED_RTOL`,

is within ‖x − A⁻¹b‖∞ = ‖A⁻¹(b − Ax)‖∞ ≤ ε‖x‖∞ of the exact solution. The residual tested is
b − Ax recomputed from x after the iteration stops (BiCGSTAB's own, updated recursively, drifts
from it), in the ∞-norm the bound needs (SciPy's ``bicgstab`` stops on the 2-norm). δ is computed
from the matrix's entries, so the bound does not rest on how the caller built it.

BiCGSTAB is van der Vorst's ("Bi-CGSTAB: a fast and smoothly converging variant of Bi-CG for the
solution of nonsymmetric linear systems", *SIAM J. Sci. Stat. Comput.* 13, 1992, Algorithm 3.1),
right-preconditioned by the diagonal D of A (Jacobi): it iterates on A D⁻¹ y = b, x = D⁻¹ y, so
its residual is the residual of x. The columns of a right-hand side (n, m) are solved one after
the other: SciPy's product of a CSR matrix with an (n, 2) block took 0.19 ms on a 10⁴-state
maze against 0.046 ms with one vector, and column sums over an (n, 2) C-ordered block 0.2 ms.

Notation: the thesis' V, r_π and I − γP_π are x, b and A here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps

from .._core.validate import integer, positive

__all__ = ["CERTIFIED_RTOL", "MAX_ITERATIONS", "IterativeSolution", "dominance_gap", "certified", "bicgstab"]

#: ε of the certified rule ‖b − Ax‖∞ ≤ ε δ ‖x‖∞: the relative error ‖x − x*‖∞/‖x‖∞ it guarantees.
CERTIFIED_RTOL = 1e-10

#: Iterations after which a column that is not certified is given up (and solved directly by
#: the caller, :mod:`ipmd.linsolve`).
MAX_ITERATIONS = 300

#: The recursive residual is taken to the certified level times this before x's own residual is
#: computed: the two drift apart by rounding, and a check that fails costs a product with A.
_MARGIN = 0.5


@dataclass(frozen=True)
class IterativeSolution:
    """What :func:`bicgstab` returns.

    Attributes
    ----------
    x : (n, m) array
        The iterate of each column (certified where ``certified`` is True).
    certified : (m,) bool array
        Whether the column's residual b − Ax met the certified rule.
    iterations : int
        Iterations run (the largest over the columns).
    """

    x: np.ndarray
    certified: np.ndarray
    iterations: int


def dominance_gap(matrix: sps.csr_matrix) -> float:
    """δ = minₛ (|Aₛₛ| − Σ_{t≠s} |Aₛₜ|) of a square ``matrix``: 1 − γ for A = I − γP_π (up to
    rounding), and ‖A⁻¹‖∞ ≤ 1/δ when δ > 0 (Varah, 1975). A value ≤ 0 means no certificate."""
    absolute = abs(matrix)
    off = np.asarray(absolute.sum(axis=1)).ravel()
    diagonal = np.abs(matrix.diagonal())
    return float((2 * diagonal - off).min()) if diagonal.size else 0.0


def certified(matrix: sps.csr_matrix, x: np.ndarray, rhs: np.ndarray, gap: float,
              rtol: float = CERTIFIED_RTOL) -> np.ndarray:
    """Per column of ``x`` and ``rhs`` (n, m): whether ‖b − Ax‖∞ ≤ rtol · ``gap`` · ‖x‖∞ (the
    rule of the module docstring; always False when ``gap`` ≤ 0)."""
    if gap <= 0:
        return np.zeros(x.shape[1], dtype=bool)
    residual = np.abs(rhs - matrix @ x).max(axis=0, initial=0.0)
    return residual <= rtol * gap * np.abs(x).max(axis=0, initial=0.0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.float64:
    """Σᵢ aᵢ bᵢ by numpy's pairwise summation (no BLAS: the same bits whatever the BLAS and its
    thread count, so that a probe on it decides the same way everywhere); a numpy scalar, so that
    a division by 0 gives inf or nan (a breakdown, caught below) rather than an exception."""
    return np.float64(np.add.reduce(a * b))


def bicgstab(matrix: sps.csr_matrix, rhs: np.ndarray, *, gap: float | None = None, guess: np.ndarray | None = None,
             max_iterations: int = MAX_ITERATIONS, rtol: float = CERTIFIED_RTOL) -> IterativeSolution:
    """Jacobi-preconditioned BiCGSTAB on A x = b, each column stopped by the certified rule.

    Parameters
    ----------
    matrix : scipy.sparse matrix, (n, n)
        A, strictly diagonally dominant by rows (I − γP_π); CSR is fastest.
    rhs : (n, m) array
        b, one system per column.
    gap : float, optional
        δ of the rule (:func:`dominance_gap` of ``matrix`` when not given).
    guess : (n, m) array, optional
        A starting point (the previous solution, for a warm start); a column whose residual
        from it is larger than ‖b‖∞ starts from 0 instead.
    max_iterations : int
        Iterations after which a column still not certified is returned uncertified.
    rtol : float
        ε of the rule.

    Returns
    -------
    IterativeSolution
    """
    matrix = sps.csr_matrix(matrix)
    max_iterations = integer("max_iterations", max_iterations, minimum=0)  # 0: only the start is tested
    rtol = positive("rtol", rtol)
    b = np.array(rhs, dtype=np.float64)
    if b.ndim != 2:
        raise ValueError(f"rhs must be an (n, m) array, one system per column, got shape {b.shape}")
    n, m = b.shape
    if matrix.shape != (n, n):
        raise ValueError(f"rhs must have {matrix.shape[0]} rows, the matrix's, got {n}")
    if guess is not None and np.shape(guess) != (n, m):
        raise ValueError(f"guess must have the shape of rhs, {(n, m)}, got {np.shape(guess)}")
    gap = dominance_gap(matrix) if gap is None else float(gap)
    x = np.zeros((n, m))
    done = np.zeros(m, dtype=bool)
    iterations = 0
    if gap <= 0:
        return IterativeSolution(x, done, iterations)
    inverse = 1.0 / matrix.diagonal()
    for j in range(m):
        start = None if guess is None else np.asarray(guess, dtype=np.float64)[:, j]
        x[:, j], done[j], used = _column(matrix, inverse, np.ascontiguousarray(b[:, j]), start, rtol * gap,
                                         max_iterations)
        iterations = max(iterations, used)
    return IterativeSolution(x, done, iterations)


def _column(matrix: sps.csr_matrix, inverse: np.ndarray, b: np.ndarray, guess: np.ndarray | None, level: float,
            max_iterations: int) -> tuple[np.ndarray, bool, int]:
    """One column of :func:`bicgstab`: (x, certified, iterations), ``level`` = ε δ.

    Van der Vorst's Algorithm 3.1 with K = D (the diagonal, ``inverse`` = D⁻¹) applied on the
    right: p̂ = D⁻¹p, v = Ap̂, α = ρ/(r̂₀ᵀv), s = r − αv, ŝ = D⁻¹s, t = Aŝ, ω = tᵀs/tᵀt,
    x ← x + αp̂ + ωŝ, r ← s − ωt. When the recursive r is small enough, x's own residual b − Ax
    is computed: if it meets the rule x is returned, otherwise the iteration restarts from it
    (also after a breakdown, a zero or non-finite scalar)."""
    x = np.zeros_like(b)
    r = b.copy()
    if guess is not None:
        from_guess = b - matrix @ guess
        if np.abs(from_guess).max(initial=0.0) < np.abs(b).max(initial=0.0):
            x, r = guess.copy(), from_guess
    if np.abs(r).max(initial=0.0) <= level * np.abs(x).max(initial=0.0):
        return x, True, 0
    shadow, p, v = r.copy(), np.zeros_like(b), np.zeros_like(b)
    rho = alpha = omega = np.float64(1.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a breakdown shows as a non-finite scalar
        for iteration in range(1, max_iterations + 1):
            rho_next = _dot(shadow, r)
            beta = (rho_next / rho) * (alpha / omega)
            rho = rho_next
            p = r + beta * (p - omega * v)
            p_hat = inverse * p
            v = matrix @ p_hat
            alpha = rho / _dot(shadow, v)
            s = r - alpha * v
            s_hat = inverse * s
            t = matrix @ s_hat
            tt = _dot(t, t)
            omega = _dot(t, s) / tt if tt > 0 else np.float64(0.0)
            x = x + alpha * p_hat + omega * s_hat
            r = s - omega * t
            broken = not (np.isfinite(alpha) and np.isfinite(omega) and omega != 0.0)
            scale = np.abs(x).max()
            if not (broken or np.abs(r).max() <= _MARGIN * level * scale):
                continue
            own = b - matrix @ x
            if np.abs(own).max() <= level * scale:
                return x, True, iteration
            if not (np.isfinite(x).all() and np.isfinite(own).all()):
                x, own = np.zeros_like(b), b.copy()
            r, shadow = own, own.copy()
            p, v = np.zeros_like(b), np.zeros_like(b)
            rho = alpha = omega = np.float64(1.0)
    return x, False, max_iterations
