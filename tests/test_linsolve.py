"""The sparse linear solvers (ipmd.linsolve): the automatic choice, the analysis done once, the
agreement of every solver with SciPy's default SuperLU, and the up-front memory refusal."""

import numpy as np
import pytest
import scipy.sparse as sps
from conftest import random_system
from scipy.sparse.linalg import splu

import ipmd
from ipmd import baselines, evaluation, generators, linsolve, steps
from ipmd import gridworld as gw
from ipmd.cli import LINEAR_SOLVERS

DIRECT = [name for name in ("superlu", "umfpack", "pardiso") if linsolve.installed(name)]


@pytest.fixture(autouse=True)
def no_override(monkeypatch):
    monkeypatch.delenv("IPMD_SPARSE_SOLVER", raising=False)


def problems():
    return {"maze": gw.random_mazes(12, 3, density=0.05, seed=4),
            "garnet": generators.garnet(1000, 3, 4, 3, seed=2),  # above linsolve.GMRES_FROM non-zeros
            "thesis": gw.thesis_tasks().sparse()}


def reference_values(mdp, pi):
    """V of the summed reward by SciPy's default SuperLU (COLAMD, partial pivoting) on a matrix
    assembled here, not by the package."""
    S = mdp.n_states
    P_pi = sps.csr_matrix(sps.csr_matrix(mdp.P).multiply(pi.reshape(-1, 1)))
    P_pi = sps.csr_matrix((P_pi.data, P_pi.indices, P_pi.indptr), shape=(S * mdp.n_actions, S))
    rows = sps.csr_matrix((np.ones(S * mdp.n_actions), (np.repeat(np.arange(S), mdp.n_actions),
                                                        np.arange(S * mdp.n_actions))), shape=(S, S * mdp.n_actions))
    system = (sps.identity(S) - mdp.gamma * (rows @ P_pi)).tocsc()
    return splu(system).solve(np.einsum("sa,sa->s", pi, mdp.reward_sum))


def test_the_cli_offers_the_same_solvers():
    assert LINEAR_SOLVERS == linsolve.SOLVERS


@pytest.mark.parametrize("name", ["maze", "garnet", "thesis"])
def test_auto_picks_bicgstab_for_random_transitions_and_a_direct_solver_for_small_mazes(name):
    mdp = problems()[name]
    chosen = evaluation.solver_name(mdp)
    if name == "garnet":
        assert chosen == "bicgstab"  # certified within the probe (issue 33), where GMRES was chosen before
    else:
        assert chosen in DIRECT
    assert evaluation.solver_name(gw.thesis_tasks()) == "lapack"  # the dense layout


@pytest.fixture(scope="module")
def dense_layout():
    """``dense_layout(name)``: π* and the 15-update IPMD run of problem ``name`` in the dense layout
    (LAPACK), which every sparse solver is compared with: computed once per problem, not once per
    solver (0.4 s for the garnet); read only."""
    computed = {}

    def reference(name):
        if name not in computed:
            mdp = problems()[name].dense()
            pi_star = ipmd.optimal_policy(mdp)
            run = ipmd.ipmd(mdp, 15, steps.theorem(mdp.n_tasks))
            pi_star.flags.writeable = run.objective.flags.writeable = False
            computed[name] = pi_star, run
        return computed[name]

    return reference


@pytest.mark.parametrize("name", ["maze", "garnet", "thesis"])
@pytest.mark.parametrize("solver", ["auto", "gmres", "bicgstab", *DIRECT])
def test_every_solver_agrees_with_scipys_superlu(name, solver, dense_layout):
    """To 1e-10; BiCGSTAB to 1e-10 relative to ‖V‖∞, what its certified residual guarantees
    (ipmd.evaluation.iterative)."""
    mdp = problems()[name]
    relative = (solver if solver != "auto" else evaluation.solver_name(mdp)) == "bicgstab"
    rng = np.random.default_rng(7)
    for pi in (ipmd.uniform_policy(mdp), rng.dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)):
        V = evaluation.solve_values(mdp, pi, mdp.reward_sum[None], solver)[0]
        reference = reference_values(mdp, pi)
        np.testing.assert_allclose(V, reference, rtol=0, atol=1e-10 * (np.abs(reference).max() if relative else 1))
    dense_pi_star, dense = dense_layout(name)
    pi_star = ipmd.optimal_policy(mdp, solver=solver)
    np.testing.assert_array_equal(pi_star, dense_pi_star)  # the dense layout, LAPACK
    run = ipmd.ipmd(mdp, 15, steps.theorem(mdp.n_tasks), solver=solver)
    scale = np.abs(dense.objective).max() if relative else 1
    np.testing.assert_allclose(run.objective, dense.objective, rtol=0, atol=1e-10 * scale)
    assert run.settings["solver"] == (evaluation.solver_name(mdp) if solver == "auto" else solver)
    assert dense.settings["solver"] == "lapack"


def test_small_problems_go_to_superlu_without_a_probe():
    assert evaluation.solver_name(generators.garnet(300, 3, 4, 3, seed=2)) == "superlu"
    assert evaluation.solver_name(gw.random_mazes(6, 3, seed=2)) == "superlu"


def test_the_choice_is_recorded_by_every_method():
    mdp = problems()["garnet"]
    runs = [ipmd.ipmd(mdp, 3, 0.5), ipmd.pmd(mdp, 3, 0.5, solver="superlu"),
            ipmd.aggregated_ipmd(mdp, 3, 0.5), baselines.adaptive_pmd(mdp, 3, solver="superlu"),
            baselines.federated_npg(mdp, 3, 0.5), ipmd.actor_critic(mdp, 50, 0.1, seed=0)]
    assert [run.settings["solver"] for run in runs] == ["bicgstab", "superlu", "bicgstab", "superlu", "bicgstab",
                                                        "bicgstab"]


def test_the_environment_overrides_auto_but_not_an_explicit_choice(monkeypatch):
    mdp = problems()["garnet"]
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "superlu")
    assert evaluation.solver_name(mdp) == "superlu"
    assert evaluation.solver_name(mdp, "gmres") == "gmres"
    monkeypatch.setenv("IPMD_SPARSE_SOLVER", "cholesky")
    with pytest.raises(ValueError, match="IPMD_SPARSE_SOLVER must be one of"):
        ipmd.evaluate(mdp, ipmd.uniform_policy(mdp))


@pytest.mark.parametrize("bad, error, match", [("lu", ValueError, "solver must be one of"),
                                               (3, TypeError, "solver must be a str")])
def test_a_bad_solver_is_refused_by_name(bad, error, match):
    for mdp in (problems()["maze"], gw.thesis_tasks()):
        with pytest.raises(error, match=match):
            ipmd.ipmd(mdp, 2, 0.5, solver=bad)
        with pytest.raises(error, match=match):
            ipmd.evaluate(mdp, ipmd.uniform_policy(mdp), solver=bad)


def test_a_missing_library_is_named(monkeypatch):
    monkeypatch.setattr(linsolve, "installed", lambda name: name in ("superlu", "gmres"))
    with pytest.raises(ValueError, match=r"umfpack needs kvxopt: pip install 'ipmd\[umfpack\]'"):
        linsolve.requested_solver("umfpack")
    with pytest.raises(ValueError, match="needs pypardiso"):
        linsolve.requested_solver("pardiso")


def test_the_ordering_is_computed_once_per_problem(monkeypatch):
    """One minimum-degree ordering for a whole run, and none for the next evaluations of the
    same problem; every factorisation after it takes the pre-permuted matrix as it is."""
    calls = []

    def recording(matrix, **options):
        calls.append(options["permc_spec"])
        return splu(matrix, **options)

    monkeypatch.setattr(linsolve, "splu", recording)
    mdp = gw.random_mazes(10, 2, seed=9)
    run = ipmd.ipmd(mdp, 12, steps.theorem(2), solver="superlu")
    ipmd.objective(mdp, run.policy, solver="superlu")
    ipmd.optimal_objective(mdp.with_rho(np.full(mdp.n_states, 1.0 / mdp.n_states)), solver="superlu")  # same P, γ
    assert calls.count("MMD_AT_PLUS_A") == 1
    assert calls.count("NATURAL") >= 13


@pytest.mark.skipif(not linsolve.installed("umfpack"), reason="kvxopt not installed")
def test_umfpack_analyses_once(monkeypatch):
    from kvxopt import umfpack

    calls = []
    original = umfpack.symbolic

    def counting(*args):
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(umfpack, "symbolic", counting)
    mdp = gw.random_mazes(10, 2, seed=10)
    ipmd.ipmd(mdp, 8, steps.theorem(2), solver="umfpack")
    assert len(calls) == 1


def test_superlu_without_pivoting_matches_partial_pivoting():
    """Row diagonal dominance makes pivoting unnecessary; on a random I − γP the no-pivot,
    ordered-once solve gives SciPy's default answer."""
    rng = np.random.default_rng(3)
    system = random_system(rng, 300, 0.02, 0.95)
    rhs = rng.normal(size=(300, 3))
    ours = linsolve.solve(system, rhs, "superlu")
    np.testing.assert_allclose(ours, splu(system).solve(rhs), rtol=0, atol=1e-12)
    np.testing.assert_allclose(system @ ours, rhs, rtol=0, atol=1e-12)


@pytest.mark.skipif(not linsolve.installed("umfpack"), reason="the estimate needs kvxopt's AMD ordering")
def test_the_factor_estimate_counts_the_cholesky_pattern():
    """The symbolic count against a numeric Cholesky factor of a matrix with the pattern of
    A + Aᵀ and random values, under the same ordering (no cancellation with random values)."""
    from kvxopt import amd, spmatrix

    rng = np.random.default_rng(5)
    n = 60
    A = sps.random(n, n, density=0.06, random_state=rng, format="csc") + sps.identity(n, format="csc")
    pattern = (abs(A) + abs(A.T)).tocoo()
    lower = pattern.row >= pattern.col
    order = np.array(amd.order(spmatrix(1.0, pattern.row[lower].tolist(), pattern.col[lower].tolist(), (n, n)), "L"),
                     dtype=int).ravel()
    values = sps.csr_matrix((rng.uniform(0.1, 1.0, pattern.nnz), (pattern.row, pattern.col)), shape=(n, n))
    spd = (values + values.T).toarray() + 2 * n * np.eye(n)
    L = np.linalg.cholesky(spd[np.ix_(order, order)])
    expected = 2 * int(np.count_nonzero(np.abs(L) > 0)) - n
    assert linsolve.factor_entries(A) == expected


def test_a_problem_too_large_for_memory_is_refused_up_front(monkeypatch):
    if not linsolve.installed("umfpack"):
        pytest.skip("the estimate needs kvxopt's AMD ordering")
    mdp = gw.random_mazes(50, 2, seed=11)  # above GMRES_FROM; GMRES does not converge on a maze: a direct solver
    monkeypatch.setenv("IPMD_MEMORY_LIMIT", str(200_000))  # 200 kB, once the maze (2 MiB to build) is built
    with pytest.raises(ValueError, match=r"GMRES did not converge .* estimated [\d,]+ entries in L \+ U .* more "
                                         r"than this machine's"):
        ipmd.ipmd(mdp, 2, 0.5)
    with pytest.raises(ValueError, match="superlu factorisation"):
        ipmd.evaluate(mdp, ipmd.uniform_policy(mdp), solver="superlu")
    ipmd.evaluate(mdp, ipmd.uniform_policy(mdp), solver="gmres")  # GMRES needs no factors


def test_gmres_columns_that_do_not_converge_are_solved_directly(monkeypatch):
    monkeypatch.setattr(linsolve, "gmres", lambda *args, **kwargs: (np.zeros(args[1].shape), 7))  # never converges
    mdp = generators.garnet(50, 2, 3, 2, seed=0)
    assert evaluation.solver_name(mdp) in DIRECT  # the probe failed
    V = ipmd.evaluate(mdp, ipmd.uniform_policy(mdp), solver="gmres")[0]
    np.testing.assert_allclose(V, ipmd.evaluate(mdp.dense(), ipmd.uniform_policy(mdp))[0], rtol=0, atol=1e-12)


def test_the_cli_takes_and_reports_the_solver(capsys):
    from ipmd.cli import main

    assert main(["run", "--tasks", "garnet:states=1000,actions=3,branching=4,tasks=2,seed=0", "--iterations", "3"]) == 0
    assert "solver bicgstab" in capsys.readouterr().out
    assert main(["run", "--tasks", "garnet:states=1000,actions=3,branching=4,tasks=2,seed=0", "--iterations", "3",
                 "--solver", "superlu"]) == 0
    assert "solver superlu" in capsys.readouterr().out
    assert main(["run", "--tasks", "thesis:n=2", "--iterations", "2"]) == 0
    assert "solver lapack" in capsys.readouterr().out
    assert main(["run", "--solver", "lu"]) == 2
    assert "invalid choice: 'lu'" in capsys.readouterr().err


def test_a_sweep_takes_the_solver_and_records_the_choice(tmp_path):
    import json

    import pandas as pd

    from ipmd import experiments

    spec = {"name": "solvers", "seeds": 1,
            "problem": {"tasks": "garnet:states=1000,actions=3,branching=4,tasks=2,seed=0"},
            "solver": {"iterations": 4, "solver": ["auto", "superlu"]}}
    results = experiments.sweep(spec, tmp_path / "out", progress=False)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert dict(zip(runs.solver, runs.solver_used)) == {"auto": "bicgstab", "superlu": "superlu"}
    assert "solver_used" not in results and sorted(results.solver.unique()) == ["auto", "superlu"]
    final = results.groupby("solver").objective.last()
    assert abs(final["auto"] - final["superlu"]) < 1e-10
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert list(manifest["solvers"].values()) == [["bicgstab", "superlu"]]
    with pytest.raises(ValueError, match="spec solver.solver must be one of"):
        experiments.load_spec({**spec, "solver": {"iterations": 4, "solver": "lu"}})


# -- the automatic choice near its edge (issue 29) ----------------------------------------------

# Seed 11's probe stagnates at GMRES_RTOL itself (1.0036·10⁻¹³ from the spec string's assembly,
# 0.998·10⁻¹³ from this file's): the old rule, "converged to GMRES_RTOL within the probe", gave it
# SuperLU or GMRES by rounding.
EDGE_SEEDS = range(12)


def _uniform_system(mdp):
    """I − γP_π and r_π of the uniform policy, assembled here from P (S·A, S) and R."""
    S, A = mdp.n_states, mdp.n_actions
    weights = sps.csr_matrix((np.full(S * A, 1.0 / A), (np.repeat(np.arange(S), A), np.arange(S * A))),
                             shape=(S, S * A))  # W[s, s·A + a] = π(a|s): P_π = W P
    matrix = (sps.identity(S) - mdp.gamma * (weights @ sps.csr_matrix(mdp.P_flat))).tocsc()
    return matrix, mdp.R.sum(axis=0).mean(axis=1)


def test_gmres_at_its_stagnation_level_is_still_chosen_for_every_seed(monkeypatch):
    """The GMRES rule, with BiCGSTAB's probe (which comes first since issue 33) given no iterations."""
    monkeypatch.setattr(linsolve, "BICGSTAB_PROBE_ITERATIONS", ((0, 0),))
    residuals = []
    for seed in EDGE_SEEDS:
        mdp = generators.garnet(1000, 3, 4, 2, seed=seed, gamma=0.99)
        matrix, rhs = _uniform_system(mdp)
        residuals.append(linsolve.probe_residual(matrix, rhs))
        assert evaluation.solver_name(mdp) == "gmres", seed
        # The GMRES backend converges on each: the same V as a direct solve, independently assembled.
        V = ipmd.evaluate(mdp, ipmd.uniform_policy(mdp), solver="gmres")[0].sum(axis=0)  # (N, S) summed
        np.testing.assert_allclose(V, splu(matrix).solve(rhs), rtol=0, atol=1e-9)
    # Each probe stops within a margin of the acceptance level, wherever rounding put it relative
    # to GMRES_RTOL (1.8·10⁻¹³ at most over seeds 0–39, measured for issue 29).
    assert max(residuals) < linsolve.PROBE_ACCEPT / 2


def test_the_probe_measures_the_residual_it_reports():
    mdp = generators.garnet(1000, 3, 4, 2, seed=3, gamma=0.99)
    matrix, rhs = _uniform_system(mdp)
    # One cycle of 40 iterations from 0 is the minimal-residual vector of the Krylov space K₄₀:
    # its residual is at most that of the Neumann partial sum Σ_{j<40} (I − A)ʲ b ∈ K₄₀.
    x, term = np.zeros_like(rhs), rhs.copy()
    for _ in range(linsolve.PROBE_ITERATIONS):
        x += term
        term = term - matrix @ term
    neumann = np.linalg.norm(rhs - matrix @ x) / np.linalg.norm(rhs)
    assert 0 < linsolve.probe_residual(matrix, rhs) <= neumann * (1 + 1e-6) + 1e-15
    assert linsolve.probe_residual(matrix, np.zeros_like(rhs)) == 0.0


def test_a_maze_stays_with_a_direct_solver_however_near_the_margin_it_is_measured():
    mdp = gw.random_mazes(50, 2, seed=11)
    matrix, rhs = _uniform_system(mdp)
    assert linsolve.probe_residual(matrix, rhs) > 100 * linsolve.PROBE_ACCEPT  # far from the edge
    assert evaluation.solver_name(mdp) in DIRECT
