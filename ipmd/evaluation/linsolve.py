"""The sparse linear solvers of exact evaluation, chosen per problem, with the analysis done once.

Every exact evaluation in the sparse layout solves (I − γP_π) V = r_π, and within a problem the
sparsity pattern of I − γP_π never changes: it is the union over actions of P's pattern plus the
diagonal, whatever π is (``ipmd.evaluation`` assembles every matrix on that one pattern, with
explicit zeros where π(a|s) = 0). So what depends only on the pattern is done once per problem,
by :class:`PatternSolver`, and each solve does only the numeric work:

``"superlu"`` (SciPy's SuperLU, bundled)
    I − γP_π is strictly diagonally dominant by rows (|1 − γP_ss| − γΣ_{t≠s} P_st ≥ 1 − γ > 0),
    and so is any symmetric permutation of it; Gaussian elimination without pivoting is then
    stable, with growth factor at most 2 (Higham, *Accuracy and Stability of Numerical
    Algorithms*, 2nd ed., Theorem 9.9, applied to the transpose). So SuperLU runs in its
    symmetric mode with no pivoting (``diag_pivot_thresh=0``), and the fill-reducing ordering,
    minimum degree on the pattern of A + Aᵀ, is computed once; every later factorisation takes
    the pre-permuted matrix in its natural order. Against SciPy's default (COLAMD with partial
    pivoting) the factors hold about half the entries on the random mazes (7.5 against 13.0×
    nnz at 10⁴ states, 15.7 against 29.1× at 10⁶), and the pivots no longer move with π.
``"umfpack"`` (UMFPACK through ``kvxopt``, ``pip install 'ipmd[umfpack]'``)
    Symbolic analysis once (``umfpack.symbolic``), numeric factorisation per solve. kvxopt is
    GPL-3.0 and ipmd is MIT, so it is an optional extra (which the lock installs, so the tests
    and figures use it), not a core dependency.
``"pardiso"`` (Intel MKL PARDISO through ``pypardiso``, ``pip install 'ipmd[pardiso]'``)
    Once measured the fastest, not reproduced for issue 33 (on one thread 0.87 of a bare SuperLU
    at 10⁵ states, against 0.64 for the package's SuperLU); MKL is a 229 MB download and 1.2 GB
    on disk, too much for a default. pypardiso analyses at every call. Only by name.
``"bicgstab"`` (BiCGSTAB with Jacobi preconditioning, :mod:`ipmd.evaluation.iterative`)
    Column by column (SciPy's product of a CSR matrix with one vector is faster than two
    products with a vector each as one block of two), each stopped by the certified residual
    ‖b − Ax‖∞ ≤ 10⁻¹⁰ δ ‖x‖∞ (δ = 1 − γ, the matrix's row-dominance gap), checked on x's own
    residual after the iteration: the relative error in V is then at most 10⁻¹⁰ (Varah's bound
    ‖(I − γP_π)⁻¹‖∞ ≤ 1/(1 − γ)). A column not certified within
    :data:`ipmd.evaluation.iterative.MAX_ITERATIONS` iterations is solved by the fastest direct
    solver installed instead (UMFPACK, else SuperLU; analysed on first need).
    :meth:`PatternSolver.solve` takes the previous solution as ``guess=`` (a warm start).
``"gmres"`` (SciPy's restarted GMRES)
    Per right-hand side, to a relative residual of :data:`GMRES_RTOL`; columns on which it does
    not converge are solved by SuperLU instead. For random transitions (GARNET), whose LU
    factors fill in almost completely, it is tens to hundreds of times faster than any LU; for
    mazes, whose P_π is nearly a permutation, it converges slowly.

``solver="auto"`` (the default everywhere) decides once per problem, from the matrix of the
uniform policy (so the choice does not depend on which π is evaluated first):

1. from :data:`GMRES_FROM` non-zeros (below, a direct solve costs less than an iterative
   method's interpreted iterations), BiCGSTAB gets :data:`BICGSTAB_PROBE_ITERATIONS` iterations
   on that system (25 below 25,000 non-zeros, 40 below 200,000, 100 from there: a
   factorisation costs more per non-zero as the problem grows); if it meets its certified
   residual within them, the problem is BiCGSTAB's (issue 33: GARNETs, and mazes at γ = 0.9 from
   25,000 non-zeros and up to γ = 0.97 from 200,000; not mazes at γ = 0.99, on which it needs
   over a hundred). The probe's arithmetic uses no BLAS (its sums are numpy's
   pairwise ones), so its answer is the same in every process;
2. otherwise restarted GMRES gets :data:`PROBE_ITERATIONS` iterations on that
   system; if its relative residual is then at most :data:`PROBE_ACCEPT` (ten times
   :data:`GMRES_RTOL`: a margin above float64's stagnation level, so that rounding does not
   decide), the problem is GMRES's (before issue 33 every GARNET of the tests and benchmarks
   from that size, which BiCGSTAB now takes first; no maze). The choice is a deterministic
   function of the matrix: the same problem gets the same solver in every process, whatever the
   BLAS thread count;
3. otherwise a direct solver: UMFPACK if installed, from :data:`DIRECT_FROM` non-zeros of the
   matrix, else SuperLU. PARDISO is never chosen automatically: on one thread it was measured
   slower than both (issue 33: 0.87 of a bare SuperLU at 10⁵ states, against 0.64 for the
   package's SuperLU and 0.66 for UMFPACK). UMFPACK starts where the probes do (it was 200,000
   non-zeros before issue 33): inside an IPMD iteration it is 2–9% faster than SuperLU on mazes
   from 2,500 to 20,000 states (:data:`DIRECT_FROM`);
4. before the first factorisation the size of the LU factors is estimated (a symbolic Cholesky
   count of A + Aᵀ under an approximate minimum degree ordering, when ``kvxopt`` is installed),
   and a problem whose factors would not fit in memory is refused with the estimate.

``solver=`` on every exact function, ``--solver`` on the command line and ``solver`` in a sweep
spec name one instead; the environment variable ``IPMD_SPARSE_SOLVER`` overrides ``"auto"``
(not an explicit choice). The choice made is ``Run.settings["solver"]``.

The layout (:func:`choose_layout`, issue 30)
    Before any solver is chosen, a problem given in the dense layout whose P has few non-zeros
    is evaluated in the sparse layout: its (S·A, S) CSR copy, made once per problem. With
    m = nnz(P)/(S·A), the mean non-zeros of a row P(·|s, a) (m = S × density), the rule is

    - S ≥ :data:`SPARSE_FROM_STATES` and m ≤ :data:`SPARSE_MAX_ROW_NONZEROS` (near-deterministic
      moves: mazes, Taxi), or
    - S ≥ :data:`SPARSE_FROM_STATES_ANY` and m ≤ :data:`SPARSE_MAX_ROW_NONZEROS_ANY` (any
      structure, random transitions included);

    every other dense problem stays dense (LAPACK), the sparse layout stays sparse. The
    environment variable ``IPMD_LAYOUT`` (``auto``, ``dense``, ``sparse``) overrides ``auto``:
    ``dense`` keeps a dense problem dense, ``sparse`` evaluates every dense one sparse (a
    sparse problem is never densified). The layout and its reason are recorded beside the
    solver (:class:`ipmd.evaluation.exact.Evaluator`'s ``layout`` and ``layout_reason``).
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sps
from scipy.sparse.linalg import gmres, splu

from .._core.floating import flush_subnormals, rescan_blas, single_threaded_blas
from .._core.types import Sparse
from .._core.validate import check_memory, memory_limit
from . import iterative

__all__ = ["SOLVERS", "BICGSTAB_PROBE_ITERATIONS", "GMRES_RTOL", "PROBE_ITERATIONS",
           "PROBE_ACCEPT", "GMRES_FROM", "DIRECT_FROM", "PatternSolver", "installed", "probe_budget",
           "probe_iterations", "probe_residual", "requested_solver", "solve", "LAYOUTS", "SPARSE_FROM_STATES",
           "SPARSE_MAX_ROW_NONZEROS", "SPARSE_FROM_STATES_ANY", "SPARSE_MAX_ROW_NONZEROS_ANY", "Layout",
           "choose_layout", "requested_layout"]

#: The names ``solver=`` accepts.
SOLVERS = ("auto", "superlu", "gmres", "umfpack", "pardiso", "bicgstab")

#: BiCGSTAB iterations the automatic choice allows on the uniform policy's system before it
#: takes the problem for BiCGSTAB (issue 33), by size: (from this many non-zeros, this many
#: iterations), the last row that applies. The budget grows with the size because a
#: factorisation costs more per non-zero as the factors fill in, while an iteration costs about
#: the same per non-zero (two products with A). Each budget stays below where BiCGSTAB breaks
#: even with the faster direct solver inside an exact IPMD iteration (two right-hand sides, one
#: BLAS thread; a missed gain costs less than a loss): mazes at γ = 0.9, which need 36 iterations
#: from x = 0, take 1.35× UMFPACK's time at 12,300 non-zeros (2,500 states), the same at 24,900,
#: 0.96 of SuperLU's at 49,600 and 0.36 at 498,000; at 498,000, γ = 0.95 (56 iterations) takes
#: 0.53 of UMFPACK's and γ = 0.97 (73) 0.66; γ = 0.99 needs 113 (0.83–1.0 of UMFPACK's at 10⁵
#: states in issue 33's measure). GARNETs need 11–14 and take 0.08–0.3 of the direct solvers'.
BICGSTAB_PROBE_ITERATIONS = ((0, 25), (25_000, 40), (200_000, 100))

#: GMRES stops when ‖b − Ax‖₂ ≤ GMRES_RTOL·‖b‖₂. The error in V is then at most that residual
#: times ‖(I − γP_π)⁻¹‖∞ ≤ 1/(1 − γ) (‖r‖∞ ≤ ‖r‖₂). Not smaller: GMRES stagnates at a relative
#: residual of about 10⁻¹⁴ in float64 (1.9·10⁻¹⁴ measured on a 20,000-state GARNET).
GMRES_RTOL = 1e-13

#: Restart length and restart cycles of a GMRES solve; a column not converged after them is
#: solved by SuperLU.
GMRES_RESTART, GMRES_CYCLES = 50, 20

#: GMRES iterations the automatic choice allows on the uniform policy's system (one restart
#: cycle). Measured: 26 on a 2,000-state GARNET (|A| = 4, branching 5, γ = 0.99); hundreds on the
#: random mazes, which do not converge within it.
PROBE_ITERATIONS = 40

#: The automatic choice takes GMRES when the probe's relative residual ‖b − Ax‖₂/‖b‖₂ after
#: :data:`PROBE_ITERATIONS` iterations is at most this: ten times :data:`GMRES_RTOL`, a margin
#: above the level where float64 GMRES stagnates. Without it the rule was decided by rounding:
#: on 1,000-state GARNETs (|A| = 3, branching 4, γ = 0.99) GMRES reaches that level in 33–34
#: iterations and stops there, at 4.1·10⁻¹⁴ to 1.8·10⁻¹³ by seed, so that "converged to
#: GMRES_RTOL" picked SuperLU for 5 seeds in 40 and GMRES for the rest, though every solve of
#: the GMRES backend (restarted, to GMRES_RTOL) converges on all of them (issue 29). A problem
#: whose residual at iteration 40 is near the margin is one on which GMRES needs about 40
#: iterations: the residual falls by a decade every few iterations there, so rounding cannot
#: carry it across, and the probe runs on one BLAS thread, so the answer does not depend on the
#: thread count either.
PROBE_ACCEPT = 10 * GMRES_RTOL

#: Non-zeros of I − γP_π from which "auto" tries BiCGSTAB and GMRES. Below, SuperLU: on a 6×6
#: maze (36 states) GMRES converges within the probe, but each of its solves costs several times a
#: factorisation. Every problem that ``make figures`` runs live is below (4,990 at most: the
#: 32×32 maze of the aggregated study; ``python benchmarks/bench_solvers.py choices``).
GMRES_FROM = 10_000

#: Non-zeros of I − γP_π from which "auto" prefers UMFPACK to SuperLU, when installed: from
#: :data:`GMRES_FROM` on (200,000 before issue 33). Measured for issue 33 on mazes at γ = 0.99, an
#: exact IPMD iteration (10 iterations, medians of 6 runs in turns, one BLAS thread), UMFPACK
#: against SuperLU: 0.95 at 2,500 states (12,400 non-zeros), 0.98 at 5,041, 0.93 at 10⁴ (49,600),
#: 0.91 at 19,881. (A bare factor-and-solve of one matrix, timed alone, favoured SuperLU by 9–31%
#: at those sizes; inside the iteration, which is what a run costs, UMFPACK wins.)
DIRECT_FROM = GMRES_FROM

#: The layouts exact evaluation runs in, and what ``layout=`` / ``IPMD_LAYOUT`` accept.
LAYOUTS = ("auto", "dense", "sparse")

# The crossover of the layout rule, measured with one BLAS thread (OPENBLAS_NUM_THREADS=1) on this
# project's 2-core machine (issue 30): the wall time of one exact IPMD iteration (ipmd.ipmd, best of
# 3 runs of 20–60 iterations) given the same problem dense (LAPACK) against sparse (auto solver),
# as the ratio dense/sparse (> 1: sparse faster).
#   mazes (random_mazes, m = 1 non-zero a row; union over actions ≈ 4–5 a state), SuperLU:
#     S = 36: 0.13, 64: 0.62, 100: 0.46, 144: 1.42, 196: 0.94, 256: 2.57, 324: 1.89, 400: 2.76,
#     576: 6.43, 1024: 25.8; slip = 0.2 (m ≈ 1.9): S = 100: 0.32, 196: 0.93, 400: 2.78;
#     the thesis' 10×10 mazes (S = 100): 0.69;
#   Taxi-v4 (S = 501, A = 6, m = 1.0, 0.2% non-zero): 2.94 (3.3 ms dense, 1.1 ms sparse);
#   GARNETs (random successors: LU fill-in), A = 4: m = 1: S = 200: 0.67, 300: 0.47, 500: 1.65,
#     800: 1.76; m = 2: S = 500: 0.63, 800: 0.68; m = 5–25: S ≤ 500: 0.07–0.65, S = 800: 1.03–2.21;
#     A = 3: S = 1000: m = 1: 2.96, m = 2: 0.92, m = 4: 1.32, m = 8: 1.97;
#     S = 1500: m = 1: 2.72, m = 2: 3.20, m = 4: 1.80, m = 8: 6.54.
# So near-deterministic problems gain from about 250 states, and random transitions, whose factors
# fill in, only from about 1,000–1,500: the rule takes each with a margin (a missed gain costs
# less than a loss). Every problem the committed figures and sweeps give dense has at most 100
# states (the thesis' mazes, notebooks/theory.py's toy MDPs), far below both.

#: From this many states a dense P with at most :data:`SPARSE_MAX_ROW_NONZEROS` non-zeros a row
#: (near-deterministic moves) is evaluated in the sparse layout.
SPARSE_FROM_STATES = 400

#: The mean non-zeros of a row P(·|s, a) (S × density) up to which :data:`SPARSE_FROM_STATES` applies.
SPARSE_MAX_ROW_NONZEROS = 1.5

#: From this many states a dense P with at most :data:`SPARSE_MAX_ROW_NONZEROS_ANY` non-zeros a
#: row, whatever its structure, is evaluated in the sparse layout.
SPARSE_FROM_STATES_ANY = 1500

#: The mean non-zeros of a row P(·|s, a) up to which :data:`SPARSE_FROM_STATES_ANY` applies.
SPARSE_MAX_ROW_NONZEROS_ANY = 8.0

_PACKAGES = {"umfpack": ("kvxopt", "ipmd[umfpack]"), "pardiso": ("pypardiso", "ipmd[pardiso]")}


def installed(name: str) -> bool:
    """Whether the solver ``name`` can run here (SuperLU and GMRES always can)."""
    package = _PACKAGES.get(name)
    return package is None or importlib.util.find_spec(package[0]) is not None


def _requested(argument: str, value: object, allowed: tuple[str, ...], variable: str) -> tuple[str, str]:
    """``value`` checked as one of ``allowed`` (case-insensitive), with ``"auto"`` replaced by the
    environment variable ``variable`` when that is set; (the name, how to call it in a message)."""
    if not isinstance(value, str):
        raise TypeError(f"{argument} must be a str, one of {allowed}, got {type(value).__name__}")
    name = value.lower()
    if name not in allowed:
        raise ValueError(f"{argument} must be one of {allowed}, got {value!r}")
    if name == "auto":
        override = os.environ.get(variable, "").strip().lower()
        if override:
            if override not in allowed:
                raise ValueError(f"{variable} must be one of {allowed}, got {override!r}")
            return override, f"{variable}={override}"
    return name, value


def requested_solver(solver: object) -> str:
    """``solver`` checked: one of :data:`SOLVERS`, and installed; ``"auto"`` is replaced by
    ``IPMD_SPARSE_SOLVER`` when that is set."""
    name, called = _requested("solver", solver, SOLVERS, "IPMD_SPARSE_SOLVER")
    if not installed(name):
        package, extra = _PACKAGES[name]
        raise ValueError(f"{called} needs {package}: pip install '{extra}'")
    return name


def requested_layout(layout: object) -> str:
    """``layout`` checked: one of :data:`LAYOUTS`; ``"auto"`` is replaced by ``IPMD_LAYOUT`` when
    that is set."""
    return _requested("layout", layout, LAYOUTS, "IPMD_LAYOUT")[0]


@dataclass(frozen=True)
class Layout:
    """The layout exact evaluation uses for a problem, and why.

    Attributes
    ----------
    name : {"dense", "sparse"}
    reason : str
        A short human account, e.g. ``"dense P of 0.2% non-zeros at 501 states: evaluated sparse"``.
    """

    name: str
    reason: str


def choose_layout(n_states: int, n_actions: int, nonzeros: int | None, *, sparse_input: bool = False,
                  layout: str = "auto") -> Layout:
    """The layout rule of the module docstring for a problem of ``n_states`` states and
    ``n_actions`` actions whose P has ``nonzeros`` non-zeros (None: not counted, which is allowed
    below :data:`SPARSE_FROM_STATES` and for a sparse or forced layout); ``sparse_input`` when P
    is given sparse (which stays sparse); ``layout`` one of :data:`LAYOUTS`."""
    requested = requested_layout(layout)
    if sparse_input:
        return Layout("sparse", "sparse P: evaluated sparse")
    if requested != "auto":
        source = "requested" if layout.lower() != "auto" else f"IPMD_LAYOUT={requested}"
        return Layout(requested, f"dense P: evaluated {requested} ({source})")
    if n_states < SPARSE_FROM_STATES:
        return Layout("dense", f"dense P at {n_states:,} states (below {SPARSE_FROM_STATES:,}): evaluated dense")
    if nonzeros is None:
        raise ValueError("nonzeros must be counted from SPARSE_FROM_STATES states on")
    per_row = nonzeros / (n_states * n_actions)
    density = f"dense P of {100 * per_row / n_states:.2g}% non-zeros ({per_row:.3g} a row) at {n_states:,} states"
    if per_row <= SPARSE_MAX_ROW_NONZEROS or (n_states >= SPARSE_FROM_STATES_ANY
                                              and per_row <= SPARSE_MAX_ROW_NONZEROS_ANY):
        return Layout("sparse", f"{density}: evaluated sparse")
    return Layout("dense", f"{density}: evaluated dense")


class PatternSolver:
    """Solves (I − γP_π) x = b for every matrix on one CSC pattern, with the analysis done once.

    Parameters
    ----------
    matrix : scipy.sparse CSC matrix, (n, n)
        A matrix on the pattern (canonically I − γP of the uniform policy, every entry of the
        pattern non-zero): it is analysed, and the automatic choice probes it.
    rhs : (n,) array
        A right-hand side for the automatic choice's probe.
    solver : str
        One of :data:`SOLVERS`.

    Attributes
    ----------
    name : str
        The solver used: ``"superlu"``, ``"gmres"``, ``"umfpack"``, ``"pardiso"`` or ``"bicgstab"``.
    reason : str
        Why, in a few words (for ``"auto"``, the rule that decided).
    """

    def __init__(self, matrix: Sparse, rhs: np.ndarray, solver: str = "auto") -> None:
        matrix = sps.csc_matrix(matrix)
        matrix.sort_indices()
        name = requested_solver(solver)
        if name == "auto":
            name, self.reason = _choose(matrix, rhs)
        else:
            self.reason = "requested" if solver.lower() != "auto" else "IPMD_SPARSE_SOLVER"
            if name in ("superlu", "umfpack"):
                check_factor_memory(matrix, name)
        self.name = name
        self._backend = _BACKENDS[name](matrix)

    def solve(self, values: np.ndarray, rhs: np.ndarray, *, guess: np.ndarray | None = None) -> np.ndarray:
        """x with A x = ``rhs`` for the matrix A of ``values`` (in the pattern's CSC order);
        ``rhs`` is (n,) or (n, m). ``guess``, of ``rhs``'s shape, is where BiCGSTAB starts (the
        previous solution, a warm start); the other solvers ignore it."""
        rhs = np.asarray(rhs, dtype=np.float64)
        if guess is not None:
            guess = np.asarray(guess, dtype=np.float64)
            if guess.shape != rhs.shape:
                raise ValueError(f"guess must have the shape of rhs, {rhs.shape}, got {guess.shape}")
        if isinstance(self._backend, _BiCGSTAB):
            return self._backend.solve(values, rhs, guess)
        return self._backend.solve(values, rhs)


def solve(matrix: Sparse, rhs: np.ndarray, solver: str = "auto") -> np.ndarray:
    """One solve of a sparse system I − γP_π with the solver ``solver`` (no analysis kept)."""
    rhs = np.asarray(rhs, dtype=np.float64)
    matrix = sps.csc_matrix(matrix)
    matrix.sort_indices()
    probe = rhs if rhs.ndim == 1 else rhs[:, 0]
    return PatternSolver(matrix, probe, solver).solve(matrix.data, rhs)


def probe_residual(matrix: Sparse, rhs: np.ndarray) -> float:
    """The relative residual ‖b − Ax‖₂/‖b‖₂ of one cycle of :data:`PROBE_ITERATIONS` GMRES
    iterations on A x = b from x = 0 (``matrix`` A, ``rhs`` b), computed on one BLAS thread:
    what the automatic choice compares with :data:`PROBE_ACCEPT`."""
    rhs = np.asarray(rhs, dtype=np.float64)
    norm = float(np.linalg.norm(rhs))
    if norm == 0.0:
        return 0.0
    with single_threaded_blas():
        x, _ = gmres(matrix, rhs, rtol=GMRES_RTOL, atol=0.0, restart=PROBE_ITERATIONS, maxiter=1)
        return float(np.linalg.norm(rhs - matrix @ x)) / norm


def probe_budget(nonzeros: int) -> int:
    """The BiCGSTAB iterations the automatic choice allows a matrix of ``nonzeros`` non-zeros
    (:data:`BICGSTAB_PROBE_ITERATIONS`)."""
    return [budget for start, budget in BICGSTAB_PROBE_ITERATIONS if nonzeros >= start][-1]


def probe_iterations(matrix: Sparse, rhs: np.ndarray, limit: int | None = None) -> int | None:
    """The BiCGSTAB iterations (:func:`ipmd.evaluation.iterative.bicgstab`) that certify the
    solution of A x = b from x = 0 (``matrix`` A, ``rhs`` b; b = 1 if ``rhs`` is 0), or None if
    not within ``limit`` (default: the budget of :data:`BICGSTAB_PROBE_ITERATIONS` for the
    matrix's size): what the automatic choice asks."""
    rhs = np.asarray(rhs, dtype=np.float64)
    if not rhs.any():
        rhs = np.ones(matrix.shape[0])
    limit = probe_budget(matrix.nnz) if limit is None else limit
    with single_threaded_blas():
        solution = iterative.bicgstab(sps.csr_matrix(matrix), rhs[:, None], max_iterations=limit)
    return solution.iterations if bool(solution.certified[0]) else None


def _choose(matrix: Sparse, rhs: np.ndarray) -> tuple[str, str]:
    """The automatic rule of the module docstring, on ``matrix`` and ``rhs``."""
    if matrix.nnz < GMRES_FROM:
        return "superlu", f"below {GMRES_FROM:,} non-zeros"
    budget = probe_budget(matrix.nnz)
    iterations = probe_iterations(matrix, rhs, budget)
    if iterations is not None:
        return "bicgstab", f"BiCGSTAB certified the uniform policy's V in {iterations} ≤ {budget} iterations"
    bicgstab_slow = f"BiCGSTAB not certified within {budget} iterations; "
    residual = probe_residual(matrix, rhs)
    if residual <= PROBE_ACCEPT:
        return "gmres", (f"GMRES reached a relative residual of {residual:.2g} ≤ {PROBE_ACCEPT:.0e} within "
                         f"{PROBE_ITERATIONS} iterations on the uniform policy")
    slow = f"GMRES did not converge within {PROBE_ITERATIONS} iterations (relative residual {residual:.2g})"
    if matrix.nnz >= DIRECT_FROM and installed("umfpack"):
        check_factor_memory(matrix, "umfpack", slow)
        return "umfpack", f"{bicgstab_slow}{slow}; umfpack, the fastest direct solver, from {DIRECT_FROM:,} non-zeros"
    check_factor_memory(matrix, "superlu", slow)
    return "superlu", bicgstab_slow + slow + ("" if matrix.nnz >= DIRECT_FROM else f"; below {DIRECT_FROM:,} non-zeros")


# -- the memory estimate ------------------------------------------------------------------------

#: Bytes per entry of the LU factors: a float64 value and an int32 index.
_BYTES_PER_ENTRY = 12


def factor_entries(matrix: Sparse, budget: int | None = None) -> int | None:
    """Entries of L + U for I − γP_π = LU without pivoting under an approximate minimum degree
    ordering of A + Aᵀ: 2|L| − n, with |L| the symbolic Cholesky count of A + Aᵀ (row
    subtrees of the elimination tree, O(|L|) work). Stops counting above ``budget`` entries of L
    (and returns the count so far, above the budget). None when no ordering is available (the
    approximate minimum degree ordering comes with ``kvxopt``)."""
    if not installed("umfpack"):
        return None
    # kvxopt's stubs do not export spmatrix and give amd.order one parameter (it takes two).
    from kvxopt import amd, spmatrix  # type: ignore[attr-defined]

    from .._core.compiled import cholesky_count, sequence

    pattern = sps.csc_matrix(matrix, dtype=bool)
    symmetric = (pattern + pattern.T).tocsc()
    symmetric.sort_indices()
    n = symmetric.shape[0]
    coo = symmetric.tocoo()
    lower = coo.row >= coo.col
    order = np.array(amd.order(spmatrix(1.0, coo.row[lower].tolist(), coo.col[lower].tolist(), (n, n)), "L"),  # type: ignore[call-arg]
                     dtype=np.int64).ravel()
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = np.arange(n)
    limit = np.iinfo(np.int64).max if budget is None else int(budget)
    count = cholesky_count(sequence(symmetric.indptr, np.int64), sequence(symmetric.indices, np.int64),
                           sequence(order, np.int64), sequence(inverse, np.int64), n, limit,
                           sequence(np.zeros(n), np.int64), sequence(np.zeros(n), np.int64))
    return 2 * int(count) - n


def check_factor_memory(matrix: Sparse, name: str, context: str = "") -> None:
    """Refuse, before factorising, a matrix whose LU factors would not fit in memory."""
    budget = memory_limit() // (2 * _BYTES_PER_ENTRY) + matrix.shape[0]
    entries = factor_entries(matrix, budget)
    if entries is None:
        return
    nbytes = float(_BYTES_PER_ENTRY) * entries
    if nbytes > memory_limit():
        what = (f"the {name} factorisation of I − γP_π ({matrix.shape[0]:,} states, {matrix.nnz:,} non-zeros): "
                f"estimated {entries:,} entries in L + U")
        if context:
            what = f"{context}, and {what}"
        check_memory(what, nbytes)


# -- the solvers --------------------------------------------------------------------------------

class _Backend(Protocol):
    """What a solver of :data:`_BACKENDS` does: x with A x = ``rhs`` for the values of A."""

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray: ...


class _Pattern:
    """A CSC sparsity pattern, and the matrix of given values on it."""

    def __init__(self, matrix: Sparse) -> None:
        self.indices, self.indptr, self.shape = matrix.indices, matrix.indptr, matrix.shape

    def matrix(self, values: np.ndarray) -> sps.csc_matrix:
        return sps.csc_matrix((values, self.indices, self.indptr), shape=self.shape)


class _SuperLU:
    """SuperLU without pivoting, its ordering computed once (minimum degree on A + Aᵀ)."""

    OPTIONS = {"diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}

    def __init__(self, matrix: Sparse) -> None:
        with flush_subnormals():
            first = splu(matrix, permc_spec="MMD_AT_PLUS_A", **self.OPTIONS)
        self.order = np.argsort(first.perm_c)  # new position j holds old index order[j]
        # Where each entry of the permuted matrix comes from in the pattern's CSC data.
        source = _Pattern(matrix).matrix(np.arange(matrix.nnz, dtype=np.float64))[self.order][:, self.order].tocsc()
        source.sort_indices()
        self.gather = source.data.astype(np.int64)
        self.permuted = _Pattern(source)

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        with flush_subnormals():
            lu = splu(self.permuted.matrix(values[self.gather]), permc_spec="NATURAL", **self.OPTIONS)
            y = lu.solve(rhs[self.order])
        x = np.empty_like(y)
        x[self.order] = y
        return x


class _UMFPACK:
    """UMFPACK through kvxopt: symbolic analysis once, numeric factorisation per solve."""

    def __init__(self, matrix: Sparse) -> None:
        # kvxopt's stubs export neither matrix nor spmatrix, and refuse the numpy arrays that matrix()
        # takes (through the buffer protocol): its objects are Any here.
        from kvxopt import matrix as dense  # type: ignore[attr-defined]
        from kvxopt import spmatrix, umfpack  # type: ignore[attr-defined]

        rescan_blas()  # so that the BLAS limit reaches kvxopt's own OpenBLAS too
        self._dense: Any = dense
        self._umfpack = umfpack
        columns = np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))
        self.system = spmatrix(matrix.data.tolist(), matrix.indices.tolist(), columns.tolist(), matrix.shape)
        with flush_subnormals():
            self.symbolic = umfpack.symbolic(self.system)

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        self.system.V = self._dense(np.ascontiguousarray(values, dtype=np.float64))
        b = self._dense(np.asfortranarray(rhs.reshape(rhs.shape[0], -1)))
        with flush_subnormals():
            numeric = self._umfpack.numeric(self.system, self.symbolic)
            self._umfpack.solve(self.system, numeric, b)
        return np.array(b).reshape(rhs.shape)


class _PARDISO(_Pattern):
    """MKL PARDISO through pypardiso (analysis, factorisation and solve at each call; pypardiso
    takes CSC as the transpose's CSR)."""

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        import pypardiso

        with single_threaded_blas():
            return np.asarray(pypardiso.spsolve(self.matrix(values), rhs)).reshape(rhs.shape)


class _GMRES(_Pattern):
    """Restarted GMRES per right-hand side; SuperLU (analysed on first need) where it does not
    converge."""

    def __init__(self, matrix: Sparse) -> None:
        super().__init__(matrix)
        self.fallback: _SuperLU | None = None

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        matrix = self.matrix(values)
        columns = rhs.reshape(rhs.shape[0], -1)
        solution = np.empty(columns.shape)
        missed: list[int] = []
        for j in range(columns.shape[1]):
            solution[:, j], info = gmres(matrix, columns[:, j], rtol=GMRES_RTOL, atol=0.0, restart=GMRES_RESTART,
                                         maxiter=GMRES_CYCLES)
            if info != 0:
                missed.append(j)
        if missed:  # not converged: the direct solve, slow but exact, one factorisation for all
            if self.fallback is None:
                self.fallback = _SuperLU(matrix)
            solution[:, missed] = self.fallback.solve(values, columns[:, missed])
        return solution.reshape(rhs.shape)


class _BiCGSTAB:
    """Jacobi-preconditioned BiCGSTAB on the CSR copy of each matrix (its gather from the CSC
    order computed once), certified column by column (:mod:`ipmd.evaluation.iterative`); the
    fastest direct solver installed (analysed on first need) where it is not.

    Attributes
    ----------
    iterations : int
        Iterations of the last solve.
    fallbacks : int
        Columns solved directly so far (not certified within the iteration limit).
    """

    def __init__(self, matrix: Sparse) -> None:
        self.shape = matrix.shape
        order = _Pattern(matrix).matrix(np.arange(matrix.nnz, dtype=np.float64)).tocsr()
        order.sort_indices()
        self.gather = order.data.astype(np.int64)
        self.indices, self.indptr = order.indices, order.indptr
        self.fallback: _Backend | None = None
        self.pattern = matrix
        self.iterations = self.fallbacks = 0

    def solve(self, values: np.ndarray, rhs: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        matrix = sps.csr_matrix((values[self.gather], self.indices, self.indptr), shape=self.shape)
        columns = rhs.reshape(rhs.shape[0], -1)
        start = None if guess is None else guess.reshape(columns.shape)
        solution = iterative.bicgstab(matrix, columns, guess=start, max_iterations=iterative.MAX_ITERATIONS)
        self.iterations = solution.iterations
        x = solution.x
        missed = np.flatnonzero(~solution.certified)
        if missed.size:  # not certified: the direct solve, one factorisation for all of them
            if self.fallback is None:  # refused up front if its factors would not fit, as every factorisation
                direct = "umfpack" if installed("umfpack") else "superlu"
                check_factor_memory(self.pattern, direct, "BiCGSTAB did not certify every column")
                self.fallback = (_UMFPACK if direct == "umfpack" else _SuperLU)(_Pattern(self.pattern).matrix(values))
            x[:, missed] = self.fallback.solve(values, np.ascontiguousarray(columns[:, missed]))
            self.fallbacks += missed.size
        return x.reshape(rhs.shape)


_BACKENDS: dict[str, Callable[[Sparse], _Backend]] = {"superlu": _SuperLU, "umfpack": _UMFPACK, "pardiso": _PARDISO,
                                                      "gmres": _GMRES, "bicgstab": _BiCGSTAB}
