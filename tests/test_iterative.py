"""BiCGSTAB with Jacobi preconditioning and its certified residual (ipmd.evaluation.iterative,
issue 33): the certificate against dense solves, the dominance gap against its closed form and
Varah's bound, warm starts, restarts, the direct fallback, the automatic choice, and the errors."""

import numpy as np
import pytest
import scipy.sparse as sps
from conftest import random_system
from scipy.sparse.linalg import splu

from ipmd import evaluation, generators, linsolve
from ipmd import gridworld as gw
from ipmd.evaluation import iterative


@pytest.fixture(autouse=True)
def no_override(monkeypatch):
    monkeypatch.delenv("IPMD_SPARSE_SOLVER", raising=False)


def system(seed=0, n=200, gamma=0.9):
    rng = np.random.default_rng(seed)
    return random_system(rng, n, 0.03, gamma).tocsr(), rng.normal(size=(n, 3))


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_the_certified_solution_is_within_its_bound_of_a_dense_solve(gamma):
    A, b = system(1, gamma=gamma)
    solution = iterative.bicgstab(A, b)
    exact = np.linalg.solve(A.toarray(), b)
    assert solution.certified.all() and 0 < solution.iterations < iterative.MAX_ITERATIONS
    # The rule, recomputed here: ‖b − Ax‖∞ ≤ ε(1 − γ)‖x‖∞ per column ...
    residual = np.abs(b - A @ solution.x).max(axis=0)
    assert (residual <= iterative.CERTIFIED_RTOL * (1 - gamma) * (1 + 1e-12) * np.abs(solution.x).max(axis=0)).all()
    # ... and what it guarantees: ‖x − x*‖∞ ≤ ε‖x‖∞.
    error = np.abs(solution.x - exact).max(axis=0)
    assert (error <= iterative.CERTIFIED_RTOL * np.abs(solution.x).max(axis=0)).all()


def test_the_gap_is_one_minus_gamma_and_bounds_the_inverse():
    """For I − γP with P row-stochastic, minₛ(|Aₛₛ| − Σ_{t≠s}|Aₛₜ|) = 1 − γ; and Varah's bound
    ‖A⁻¹‖∞ ≤ 1/δ, the inverse computed densely."""
    A, _ = system(2, n=80, gamma=0.8)
    gap = iterative.dominance_gap(A)
    assert gap == pytest.approx(0.2, abs=1e-12)
    assert np.abs(np.linalg.inv(A.toarray())).sum(axis=1).max() <= 1 / gap * (1 + 1e-12)
    assert iterative.dominance_gap(sps.csr_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))) == -1.0


def test_a_matrix_without_a_certificate_is_returned_uncertified():
    A = sps.csr_matrix(np.array([[1.0, 2.0], [3.0, 1.0]]))  # not diagonally dominant: no bound on A⁻¹
    solution = iterative.bicgstab(A, np.ones((2, 1)))
    assert not solution.certified.any() and solution.iterations == 0


def test_a_warm_start_from_the_solution_needs_no_iteration_and_a_bad_one_is_ignored():
    A, b = system(3)
    cold = iterative.bicgstab(A, b)
    exact = np.linalg.solve(A.toarray(), b)
    assert iterative.bicgstab(A, b, guess=exact).iterations == 0
    near = iterative.bicgstab(A, b, guess=exact * (1 + 1e-6))
    assert near.certified.all() and near.iterations < cold.iterations
    bad = iterative.bicgstab(A, b, guess=np.full(b.shape, 1e6))  # worse than 0: started from 0
    assert bad.iterations == cold.iterations
    np.testing.assert_array_equal(bad.x, cold.x)


def test_a_zero_right_hand_side_is_solved_by_zero():
    A, b = system(4)
    b[:, 1] = 0.0
    solution = iterative.bicgstab(A, b)
    assert solution.certified.all()
    np.testing.assert_array_equal(solution.x[:, 1], 0.0)


def test_a_restart_from_the_own_residual_still_certifies(monkeypatch):
    """With the recursive residual trusted far too early (a margin of 10⁶), x's own residual
    fails the rule at the first checks and the iteration restarts from it, until it holds."""
    monkeypatch.setattr(iterative, "_MARGIN", 1e6)
    A, b = system(5, gamma=0.95)
    solution = iterative.bicgstab(A, b)
    assert solution.certified.all()
    np.testing.assert_allclose(solution.x, np.linalg.solve(A.toarray(), b), rtol=0,
                               atol=iterative.CERTIFIED_RTOL * np.abs(solution.x).max())


def test_columns_not_certified_are_solved_directly(monkeypatch):
    monkeypatch.setattr(iterative, "MAX_ITERATIONS", 1)
    A, b = system(6, gamma=0.99)
    matrix = A.tocsc()
    matrix.sort_indices()
    solver = linsolve.PatternSolver(matrix, b[:, 0], "bicgstab")
    values = solver.solve(matrix.data, b)
    assert solver._backend.fallbacks == 3
    np.testing.assert_allclose(values, splu(matrix).solve(b), rtol=0, atol=1e-12)


def test_the_backend_takes_a_guess_of_the_right_shape_only():
    A, b = system(7)
    matrix = A.tocsc()
    matrix.sort_indices()
    solver = linsolve.PatternSolver(matrix, b[:, 0], "bicgstab")
    exact = splu(matrix).solve(b)
    np.testing.assert_allclose(solver.solve(matrix.data, b, guess=exact), exact, rtol=0, atol=1e-12)
    assert solver._backend.iterations == 0
    with pytest.raises(ValueError, match="guess must have the shape of rhs"):
        solver.solve(matrix.data, b, guess=exact[:, 0])
    with pytest.raises(ValueError, match="guess must have the shape of rhs"):
        iterative.bicgstab(A, b, guess=exact[:5])
    with pytest.raises(ValueError, match="rhs must have 200 rows"):
        iterative.bicgstab(A, b[:5])


def test_auto_takes_bicgstab_where_it_is_certified_within_the_budget_and_a_direct_solver_elsewhere():
    """A 5,184-state maze (25,700 non-zeros, budget 40): certified in 36 iterations at γ = 0.9;
    at γ = 0.99 not within the budget (over a hundred are needed there); a 2,500-state maze
    (12,300 non-zeros, budget 25) at γ = 0.9 is a direct solver's, where it is faster."""
    fast, slow = (gw.random_mazes(72, 1, seed=3, gamma=gamma) for gamma in (0.9, 0.99))
    assert evaluation.solver_name(fast) == "bicgstab"
    assert evaluation.solver_name(slow) in ("superlu", "umfpack")
    assert evaluation.solver_name(gw.random_mazes(50, 1, seed=3, gamma=0.9)) in ("superlu", "umfpack")
    S = slow.n_states
    uniform = np.full((S, slow.n_actions), 1.0 / slow.n_actions)
    matrix = evaluation.exact.SparseSystem(slow).matrix(uniform)
    budget = linsolve.probe_budget(matrix.nnz)
    assert budget == 40
    assert linsolve.probe_iterations(matrix, np.ones(S), budget) is None
    assert linsolve.probe_iterations(matrix, np.ones(S), 10 * budget) > budget


def test_the_probe_budget_grows_with_the_size():
    (_, smallest), *rest = linsolve.BICGSTAB_PROBE_ITERATIONS
    assert linsolve.probe_budget(linsolve.GMRES_FROM) == smallest
    for (start, budget), (_, before) in zip(rest, linsolve.BICGSTAB_PROBE_ITERATIONS):
        assert linsolve.probe_budget(start - 1) == before < budget == linsolve.probe_budget(start)


def test_a_garnet_is_certified_as_fast_as_the_dense_solve_says():
    mdp = generators.garnet(300, 3, 4, 2, seed=1, gamma=0.99)
    pi = np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)
    V = evaluation.solve_values(mdp, pi, mdp.R, "bicgstab")
    dense = evaluation.solve_values(mdp.dense(), pi, mdp.R)  # LAPACK
    np.testing.assert_allclose(V, dense, rtol=0, atol=iterative.CERTIFIED_RTOL * np.abs(dense).max())


def test_bicgstab_refuses_bad_options_by_name() -> None:
    """Review of issue 33: a negative or fractional iteration limit, a non-positive tolerance and a 1-D right-hand side,
    are errors naming the argument, not a silent uncertified result."""
    A = sps.csr_matrix(np.eye(3) - 0.5 * np.full((3, 3), 1 / 3))
    for options, match in (({"max_iterations": -1}, "max_iterations"), ({"max_iterations": 2.5}, "max_iterations"),
                           ({"rtol": 0.0}, "rtol"), ({"rtol": float("nan")}, "rtol")):
        with pytest.raises((TypeError, ValueError), match=match):
            iterative.bicgstab(A, np.ones((3, 1)), **options)
    with pytest.raises(ValueError, match=r"rhs must be an \(n, m\) array"):
        iterative.bicgstab(A, np.ones(3))
