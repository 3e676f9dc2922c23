"""The sparse layout: validation, equality with the dense layout, and the generated families."""

import numpy as np
import pytest
import scipy.sparse as sps
from conftest import mdps, random_mdp
from hypothesis import given, settings
from hypothesis import strategies as st

import ipmd
from ipmd import bounds, generators, sampling, steps, theory
from ipmd import gridworld as gw


@given(mdps(max_states=6), st.integers(0, 2**31 - 1))
@settings(max_examples=25)
def test_dense_and_sparse_layouts_agree(mdp, seed):
    sparse = mdp.sparse()
    assert sparse.is_sparse and not mdp.is_sparse
    pi = np.random.default_rng(seed).dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)
    for a, b in zip(ipmd.evaluate(mdp, pi), ipmd.evaluate(sparse, pi)):
        np.testing.assert_allclose(a, b, atol=1e-10 * (1 + np.abs(a).max()))
    assert ipmd.objective(sparse, pi) == pytest.approx(ipmd.objective(mdp, pi), abs=1e-10)
    np.testing.assert_array_equal(ipmd.optimal_policy(sparse), ipmd.optimal_policy(mdp))
    order = "shuffled" if mdp.n_tasks > 1 else "cyclic"
    dense_run = ipmd.ipmd(mdp, 40, steps.theorem(mdp.n_tasks), order=order, seed=seed)
    sparse_run = ipmd.ipmd(sparse, 40, steps.theorem(mdp.n_tasks), order=order, seed=seed)
    np.testing.assert_allclose(sparse_run.objective, dense_run.objective, atol=1e-10)
    np.testing.assert_allclose(ipmd.pmd(sparse, 10, 0.5).objective, ipmd.pmd(mdp, 10, 0.5).objective, atol=1e-10)


def test_sampling_theory_and_bounds_agree_across_layouts():
    mdp = random_mdp(4, n_tasks=2, n_states=5, n_actions=3, sparsity=0.7)
    sparse = mdp.sparse()
    pi = ipmd.uniform_policy(mdp)
    for estimator in (sampling.monte_carlo_q, sampling.td_q):
        np.testing.assert_array_equal(estimator(mdp, pi, 1, 3000, seed=2)[0], estimator(sparse, pi, 1, 3000, seed=2)[0])
    a = ipmd.actor_critic(mdp, 200, 0.3, seed=1, epsilon=0.2)
    b = ipmd.actor_critic(sparse, 200, 0.3, seed=1, epsilon=0.2)
    np.testing.assert_allclose(a.objective, b.objective, atol=1e-10)
    np.testing.assert_allclose(bounds.rho_star(sparse).distribution, bounds.rho_star(mdp).distribution, atol=1e-10)
    np.testing.assert_allclose(bounds.problem_terms(sparse), bounds.problem_terms(mdp), atol=1e-10)
    dense_run = ipmd.ipmd(mdp, 50, steps.theorem(2), keep_policies=True)
    sparse_run = ipmd.ipmd(sparse, 50, steps.theorem(2), keep_policies=True)
    slack = [theory.lemma_checks(m, r, 2)["worst slack"].to_numpy()
             for m, r in ((mdp, dense_run), (sparse, sparse_run))]
    np.testing.assert_allclose(slack[0], slack[1], atol=1e-9)
    simulator = sampling.Simulator(sparse, 0, seed=3)
    other = sampling.Simulator(mdp, 0, seed=3)
    assert simulator.reset() == other.reset()
    for action in (0, 1, 2, 1, 0):
        assert simulator.step(action) == other.step(action)


def test_sparse_round_trip_and_read_only():
    mdp = random_mdp(1, sparsity=0.7)
    sparse = mdp.sparse()
    np.testing.assert_array_equal(sparse.dense().P, mdp.P)
    with pytest.raises(ValueError):
        sparse.P.data[0] = 0.5
    assert "sparse" in repr(sparse)


def _flat(mdp):
    return sps.csr_array(mdp.P_flat)


@pytest.mark.parametrize("fault, message", [
    (lambda P: P * 2, "every P[s, a] must sum to 1"),
    (lambda P: -P, "P must be non-negative"),
    (lambda P: P * np.nan, "P must contain only finite values"),
    (lambda P: P[:, :-1], "a sparse P must have shape (n_states·n_actions, n_states)"),
    (lambda P: P[:-1], "a sparse P must have shape"),
    (lambda P: P.astype(np.complex128), "P must hold real numbers"),
])
def test_sparse_validation_faults(fault, message):
    mdp = random_mdp(2, n_states=4, n_actions=2, sparsity=0.5)
    with pytest.raises((ValueError, TypeError), match=__import__("re").escape(message)):
        ipmd.MultiTaskMDP(fault(_flat(mdp)), mdp.R, mdp.gamma, mdp.rho)


def test_dense_only_checks_refuse_above_their_limit(monkeypatch):
    mdp = gw.random_mazes(8, 2, seed=0)
    run = ipmd.ipmd(mdp, 3, 0.5, keep_policies=True)
    monkeypatch.setattr(theory.checks, "DENSE_LIMIT", 10)
    with pytest.raises(ValueError, match="refused above 10 states"):
        theory.lemma_3_3(theory.trajectory(mdp, run))
    with pytest.raises(ValueError, match="needs the dense layout"):
        ipmd.appendix_a.appendix_q(mdp, ipmd.uniform_policy(mdp), mdp.R[0])


def test_random_mazes_have_the_thesis_semantics():
    mdp = gw.random_mazes(10, 6, seed=1)
    rng = np.random.default_rng(1)
    mask = rng.random((6, 100)) < 0.15
    mask[:, [0, 99]] = False
    cells = [[gw.coords_of(s) for s in np.flatnonzero(mask[i])] for i in range(6)]
    reference = gw.multitask(10, cells, goals=[(9, 9)], start=(0, 0))
    np.testing.assert_array_equal(mdp.dense().P, reference.P)
    np.testing.assert_array_equal(mdp.R, reference.R)
    assert mdp.is_sparse and mdp.n_states == 100 and mdp.n_tasks == 6


@pytest.mark.parametrize("side, tasks, slip, continuing", [(5, 1, 0.0, False), (12, 3, 0.3, False), (7, 2, 0.1, True)])
def test_random_mazes_shapes_seeds_and_obstacles(side, tasks, slip, continuing):
    mdp = gw.random_mazes(side, tasks, density=0.3, seed=7, slip=slip, continuing=continuing)
    S = side * side
    assert mdp.P.shape == (S * 4, S) and mdp.R.shape == (tasks, S, 4)
    again = gw.random_mazes(side, tasks, density=0.3, seed=7, slip=slip, continuing=continuing)
    np.testing.assert_array_equal(mdp.R, again.R)
    assert (mdp.P != again.P).nnz == 0
    assert (gw.random_mazes(side, tasks, density=0.3, seed=8).R != mdp.R).any() or tasks == 0
    # entering the start or the goal never costs −1: they are never obstacles
    assert not np.any(mdp.R[:, 1, 3] < -slip - 1e-12) and not np.any(mdp.R[:, side, 0] < -slip - 1e-12)
    np.testing.assert_allclose(np.asarray(mdp.P.sum(axis=1)).ravel(), 1.0)


def test_garnet_shapes_branching_and_seed():
    mdp = generators.garnet(200, 3, 4, 5, seed=3)
    assert mdp.is_sparse and mdp.P.shape == (600, 200) and mdp.R.shape == (5, 200, 3)
    np.testing.assert_array_equal(np.diff(mdp.P.indptr), 4)
    again = generators.garnet(200, 3, 4, 5, seed=3)
    assert (mdp.P != again.P).nnz == 0 and np.array_equal(mdp.R, again.R)
    assert ((mdp.R >= 0) & (mdp.R <= 1)).all()
    with pytest.raises(ValueError, match="branching must be <= 200"):
        generators.garnet(200, 3, 201, 1)


def test_the_sparse_solver_is_chosen_by_the_environment(monkeypatch):
    mdp = gw.random_mazes(6, 2, seed=3)
    pi = ipmd.uniform_policy(mdp)
    reference = ipmd.evaluate(mdp, pi)[0]
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "cholesky")
    with pytest.raises(ValueError, match="IPMD_SPARSE_SOLVER must be one of"):
        ipmd.evaluate(mdp, pi)
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "pardiso")
    try:
        import pypardiso  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="needs pypardiso"):
            ipmd.evaluate(mdp, pi)
    else:
        np.testing.assert_allclose(ipmd.evaluate(mdp, pi)[0], reference, atol=1e-10)
        run = ipmd.ipmd(mdp, 5, 0.5)
        monkeypatch.delenv("IPMD_SPARSE_SOLVER")
        np.testing.assert_allclose(run.objective, ipmd.ipmd(mdp, 5, 0.5).objective, atol=1e-10)


@pytest.mark.parametrize("make", [lambda: generators.garnet(400, 3, 4, 3, seed=2),
                                  lambda: gw.random_mazes(7, 2, seed=1)], ids=["garnet", "maze"])
def test_gmres_agrees_with_superlu(monkeypatch, make):
    """GMRES (IPMD_SPARSE_SOLVER=gmres) gives SuperLU's values, π* and runs to 1e-10; on a maze,
    where it may not converge, the columns it misses are solved directly."""
    mdp = make()
    pi = ipmd.uniform_policy(mdp)
    monkeypatch.delenv("IPMD_SPARSE_SOLVER", raising=False)
    reference = ipmd.evaluate(mdp, pi), ipmd.optimal_policy(mdp), ipmd.ipmd(mdp, 12, steps.theorem(mdp.n_tasks))
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "gmres")
    V, Q = ipmd.evaluate(mdp, pi)
    np.testing.assert_allclose(V, reference[0][0], atol=1e-10)
    np.testing.assert_allclose(Q, reference[0][1], atol=1e-10)
    np.testing.assert_array_equal(ipmd.optimal_policy(mdp), reference[1])
    np.testing.assert_allclose(ipmd.ipmd(mdp, 12, steps.theorem(mdp.n_tasks)).objective, reference[2].objective,
                               atol=1e-10)


def test_gmres_falls_back_to_superlu_where_it_does_not_converge(monkeypatch):
    from ipmd import linsolve

    monkeypatch.setattr(linsolve, "gmres", lambda *args, **kwargs: (np.zeros(args[1].shape), 7))  # never converges
    mdp = generators.garnet(50, 2, 3, 2, seed=0)
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "gmres")
    V = ipmd.evaluate(mdp, ipmd.uniform_policy(mdp))[0]
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "superlu")
    np.testing.assert_allclose(V, ipmd.evaluate(mdp, ipmd.uniform_policy(mdp))[0], atol=1e-12)
