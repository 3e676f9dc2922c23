"""The reach certificate C(π) (issue 31): ipmd.theory.certificate, tol= and certify= of the solvers,
Run.certificate and ``ipmd run --tol``.

Every expected value comes from the computations at the top of this file, written with numpy
alone on the dense P: policy evaluation by ``numpy.linalg.solve``, f* by value iteration, and
C(π) by brute force over every deterministic policy μ (|𝒜|^|𝒮| of them) of
ρᵀ(I − γP_μ)⁻¹g, g(s) = maxₐ A_π(s, a) of the summed reward (docs/theory.md, C1–C5). Nothing
here is random at test time: every problem and policy comes from a fixed seed.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

import ipmd
from ipmd.cli import main
from ipmd.evaluation.certificate import certificate_from_values, reach_certificate, summed_values
from ipmd.problems.specs import parse_tasks
from ipmd.solvers.descent import Descent, mirror_descent
from ipmd.theory import advantage_gap, certificate

# --- independent computations ----------------------------------------------------------------


def random_mdp(rng: np.random.Generator, n_states: int, n_actions: int, n_tasks: int, gamma: float,
               absorbing: bool = False) -> ipmd.MultiTaskMDP:
    """Dirichlet transitions (every state absorbing with ``absorbing``), rewards uniform in
    [−1, 1], a Dirichlet ρ."""
    if absorbing:
        P = np.zeros((n_states, n_actions, n_states))
        P[np.arange(n_states), :, np.arange(n_states)] = 1.0
    else:
        P = rng.dirichlet(np.full(n_states, 0.5), size=(n_states, n_actions))
    R = rng.uniform(-1, 1, size=(n_tasks, n_states, n_actions))
    return ipmd.MultiTaskMDP(P, R, gamma, rng.dirichlet(np.ones(n_states)))


def dense(mdp: ipmd.MultiTaskMDP) -> tuple[np.ndarray, np.ndarray]:
    """P (S, A, S) and the summed reward (S, A) as plain numpy arrays."""
    P = mdp.P.toarray().reshape(mdp.n_states, mdp.n_actions, mdp.n_states) if mdp.is_sparse else np.asarray(mdp.P)
    return P, np.asarray(mdp.R).sum(axis=0)


def values(P: np.ndarray, r: np.ndarray, gamma: float, pi: np.ndarray) -> np.ndarray:
    """V_π of reward r (S, A) by one dense solve of (I − γP_π)V = r_π."""
    P_pi = np.einsum("sa,sat->st", pi, P)
    return np.linalg.solve(np.eye(P.shape[0]) - gamma * P_pi, (pi * r).sum(axis=1))


def optimum(mdp: ipmd.MultiTaskMDP) -> tuple[float, np.ndarray]:
    """f* = ρᵀV* and a greedy optimal policy, by value iteration to a residual of 1e-14 (so
    |V − V*| ≤ 1e-14/(1 − γ) by the contraction), then the greedy policy's exact V."""
    P, r = dense(mdp)
    v = np.zeros(mdp.n_states)
    for _ in range(100_000):
        new = (r + mdp.gamma * P @ v).max(axis=1)
        done = np.abs(new - v).max() <= 1e-14
        v = new
        if done:
            break
    pi = np.eye(mdp.n_actions)[np.argmax(r + mdp.gamma * P @ v, axis=1)]
    return float(mdp.rho @ values(P, r, mdp.gamma, pi)), pi


def error(mdp: ipmd.MultiTaskMDP, pi: np.ndarray, f_star: float) -> float:
    P, r = dense(mdp)
    return f_star - float(mdp.rho @ values(P, r, mdp.gamma, pi))


def brute_force(mdp: ipmd.MultiTaskMDP, pi: np.ndarray) -> tuple[float, float]:
    """C(π) = max over every deterministic μ of ρᵀ(I − γP_μ)⁻¹g, and max g/(1 − γ)."""
    P, r = dense(mdp)
    S, A = mdp.n_states, mdp.n_actions
    v = values(P, r, mdp.gamma, pi)
    g = np.maximum((r + mdp.gamma * P @ v - v[:, None]).max(axis=1), 0.0)
    best = max(float(mdp.rho @ values(P, np.repeat(g[:, None], A, axis=1), mdp.gamma, np.eye(A)[list(mu)]))
               for mu in itertools.product(range(A), repeat=S))
    return best, float(g.max() / (1 - mdp.gamma))


def random_policy(rng: np.random.Generator, mdp: ipmd.MultiTaskMDP, kind: int) -> np.ndarray:
    """Uniformly spread, near-deterministic, or deterministic rows."""
    shape = (mdp.n_states, mdp.n_actions)
    if kind == 2:
        return np.eye(mdp.n_actions)[rng.integers(mdp.n_actions, size=mdp.n_states)]
    return rng.dirichlet(np.full(mdp.n_actions, 1.0 if kind == 0 else 0.05), size=shape[0])


# --- item 1: ipmd.theory.certificate ---------------------------------------------------------

def test_certificate_is_the_brute_force_maximum_and_bounds_the_error():
    """180 seeded (MDP, policy) pairs, 2-4 states, 2-3 actions, 1-3 tasks, γ in [0.5, 0.99]:
    C(π) equals the brute-force maximum (relative 1e-9), lies above the true error and below
    the advantage gap (the package's and the test's, which agree)."""
    rng = np.random.default_rng(31)
    strict = 0
    for trial in range(60):
        mdp = random_mdp(rng, int(rng.integers(2, 5)), int(rng.integers(2, 4)), int(rng.integers(1, 4)),
                         float(rng.choice([0.5, 0.9, 0.99])))
        f_star, _ = optimum(mdp)
        scale = 1.0 + np.abs(mdp.R).sum(axis=0).max() / (1 - mdp.gamma)
        for kind in range(3):
            pi = random_policy(rng, mdp, kind)
            expected, gap = brute_force(mdp, pi)
            value = certificate(mdp, pi)
            assert value == pytest.approx(expected, rel=1e-9, abs=1e-11 * scale), (trial, kind)
            assert advantage_gap(mdp, pi) == pytest.approx(gap, rel=1e-9, abs=1e-11 * scale)
            truth = error(mdp, pi, f_star)
            assert truth - 1e-10 * scale <= value <= gap + 1e-12 * scale, (trial, kind, truth, value, gap)
            strict += value < gap * (1 - 1e-6)
    assert strict > 90  # C is below the advantage gap on most pairs: the comparison is not empty


@pytest.mark.parametrize("n_states", [1, 4])
def test_certificate_is_the_error_where_every_state_is_a_bandit(n_states):
    """Every state absorbing (a one-state bandit when n_states = 1): (I − γP_μ)⁻¹ = I/(1 − γ) for
    every μ and A_π(s, a) = R(s, a) − π(·|s)·R(s, ·), so C(π) = Σ_s ρ(s)(maxₐ R − π·R)/(1 − γ) =
    f* − f(π) exactly (docs/theory.md, C7): both inequalities C4 and C5 are equalities."""
    rng = np.random.default_rng(7 + n_states)
    for _ in range(10):
        mdp = random_mdp(rng, n_states, 3, 2, 0.9, absorbing=True)
        pi = random_policy(rng, mdp, 0)
        r = mdp.R.sum(axis=0)
        closed_form = float(mdp.rho @ (r.max(axis=1) - (pi * r).sum(axis=1))) / (1 - mdp.gamma)
        assert certificate(mdp, pi) == pytest.approx(closed_form, rel=1e-12, abs=1e-13)
        assert error(mdp, pi, optimum(mdp)[0]) == pytest.approx(closed_form, rel=1e-12, abs=1e-13)


def test_certificate_is_zero_at_the_optimum():
    """At π* (the greedy policy of the test's value iteration) no action improves anywhere: g = 0
    to rounding, C(π*) ≤ 1e-12; one step away from π* at a state ρ weights, C > 0."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        mdp = random_mdp(rng, 4, 3, 2, 0.9)
        _, pi_star = optimum(mdp)
        assert 0.0 <= certificate(mdp, pi_star) <= 1e-12
        s = int(np.argmax(mdp.rho))
        worse = pi_star.copy()
        worse[s] = np.roll(worse[s], 1)  # another action where ρ weighs most: rewards are continuous, no ties
        truth = error(mdp, worse, optimum(mdp)[0])
        assert truth > 1e-6 and certificate(mdp, worse) >= truth - 1e-12
    mdp = ipmd.gridworld.thesis_tasks(0.9)
    _, pi_star = optimum(mdp)
    assert 0.0 <= certificate(mdp, pi_star) <= 1e-12


def test_sparse_and_dense_layouts_agree():
    """The same certificate from the dense and the sparse P, on random MDPs and the thesis mazes
    (whose 100 states stay dense; their sparse copy runs the sparse solver)."""
    rng = np.random.default_rng(5)
    problems = [random_mdp(rng, 4, 3, 2, 0.9) for _ in range(5)] + [ipmd.gridworld.thesis_tasks(0.9)]
    for mdp in problems:
        pi = random_policy(rng, mdp, 0)
        assert certificate(mdp.sparse(), pi) == pytest.approx(certificate(mdp, pi), rel=1e-9, abs=1e-12)
    assert reach_certificate(mdp, pi) == certificate(mdp, pi)


def test_the_thesis_mazes_certificate_bounds_the_error_from_the_start_state():
    """On the six thesis mazes at γ = 0.9 (ρ the start state) C lies between the error and the
    advantage gap for the uniform policy and a run's iterate."""
    mdp = ipmd.gridworld.thesis_tasks(0.9)
    f_star, _ = optimum(mdp)
    for pi in (ipmd.uniform_policy(mdp), ipmd.ipmd(mdp, 30, 1.0).policy):
        truth, value, gap = error(mdp, pi, f_star), certificate(mdp, pi), brute_gap(mdp, pi)
        assert truth - 1e-10 <= value <= gap + 1e-10


def brute_gap(mdp: ipmd.MultiTaskMDP, pi: np.ndarray) -> float:
    P, r = dense(mdp)
    v = values(P, r, mdp.gamma, pi)
    return float(np.maximum((r + mdp.gamma * P @ v - v[:, None]).max(axis=1), 0.0).max() / (1 - mdp.gamma))


def test_a_warm_start_changes_the_work_not_the_value():
    rng = np.random.default_rng(11)
    mdp = random_mdp(rng, 4, 3, 2, 0.9)
    pi = random_policy(rng, mdp, 0)
    v_sum = summed_values(mdp, pi)
    cold = certificate_from_values(mdp, v_sum)
    for start in (cold.actions, np.zeros(4, dtype=int), np.full(4, 2)):
        warm = certificate_from_values(mdp, v_sum, start=start)
        assert warm.value == pytest.approx(cold.value, rel=1e-12, abs=1e-14)
    assert certificate_from_values(mdp, v_sum, start=cold.actions).solves == 1


def test_certificate_refuses_bad_arguments_by_name():
    mdp = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[1.0, 0.0]]], gamma=0.5, rho=[1.0])
    with pytest.raises(TypeError, match="mdp must be a MultiTaskMDP"):
        certificate("maze", [[0.5, 0.5]])
    with pytest.raises(ValueError, match=r"pi must have shape \(n_states, n_actions\)"):
        certificate(mdp, [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="every row of pi must sum to 1"):
        certificate(mdp, [[0.7, 0.7]])
    with pytest.raises(ValueError, match="pi must be non-negative"):
        certificate(mdp, [[1.5, -0.5]])
    with pytest.raises(TypeError, match="pi must be an array of probabilities"):
        certificate(mdp, [["a", "b"]])
    with pytest.raises(ValueError, match="solver must be"):
        certificate(mdp, [[0.5, 0.5]], solver="lapack-ish")
    with pytest.raises(ValueError, match="v_sum must be 1 finite values"):
        certificate_from_values(mdp, [1.0, 2.0])
    with pytest.raises(ValueError, match="v_sum must be 1 finite values"):
        certificate_from_values(mdp, [np.nan])
    with pytest.raises(ValueError, match=r"start must be 1 action indices in \[0, 2\)"):
        certificate_from_values(mdp, [1.0], start=[2])
    with pytest.raises(ValueError, match="start must be 1 action indices"):
        certificate_from_values(mdp, [1.0], start=[0.5])


# --- item 2: certificates in runs ------------------------------------------------------------

def problems() -> dict[str, ipmd.MultiTaskMDP]:
    rng = np.random.default_rng(17)
    return {"random": random_mdp(rng, 5, 3, 3, 0.9), "thesis": ipmd.gridworld.thesis_tasks(0.9),
            "garnet": parse_tasks("garnet:states=30,actions=3,branching=3,tasks=3,seed=2", 0.9)}


SOLVERS = {"ipmd": lambda mdp, K, **kw: ipmd.ipmd(mdp, K, 1.0, **kw),
           "aggregated_ipmd": lambda mdp, K, **kw: ipmd.aggregated_ipmd(mdp, K, 1.0, **kw),
           "pmd": lambda mdp, K, **kw: ipmd.pmd(mdp, K, 1.0, **kw)}

#: Per problem: the tol and the most iterations the runs may need to reach it.
TOLERANCES = {"random": (0.05, 110), "thesis": (1.0, 80), "garnet": (0.1, 70)}


@pytest.fixture(scope="module")
def runs():
    """Per problem and solver, a run with certify=True (no stop) and one with tol."""
    out = {}
    for name, mdp in problems().items():
        tol, K = TOLERANCES[name]
        f_star, _ = optimum(mdp)
        for method, solve in SOLVERS.items():
            out[name, method] = (mdp, f_star, tol, K, solve(mdp, K, certify=True), solve(mdp, K, tol=tol))
    return out


@pytest.mark.parametrize("method", list(SOLVERS))
@pytest.mark.parametrize("name", list(TOLERANCES))
def test_tol_stops_early_with_a_true_error_below_tol(runs, name, method):
    mdp, f_star, tol, K, certified, stopped = runs[name, method]
    assert stopped.iterations < K and stopped.certificate[-1] <= tol
    assert 0 <= error(mdp, stopped.policy, f_star) <= tol
    assert stopped.settings["tol"] == tol and stopped.settings["max_iterations"] == K
    assert stopped.certificate.shape == stopped.objective.shape == stopped.tasks.shape == (stopped.iterations,)
    assert stopped.q_evaluations.shape == stopped.steps.shape == (stopped.iterations,)


@pytest.mark.parametrize("method", list(SOLVERS))
@pytest.mark.parametrize("name", list(TOLERANCES))
def test_tol_stops_at_the_first_iterate_certified(runs, name, method):
    """The stop is the first k with certificate ≤ tol in the run that records every certificate,
    and both runs agree up to it; every recorded certificate bounds its iterate's true error
    (errors from the test's own evaluation of the kept policies)."""
    mdp, f_star, tol, K, certified, stopped = runs[name, method]
    first = int(np.flatnonzero(certified.certificate <= tol)[0])
    assert stopped.iterations == first + 1
    np.testing.assert_array_equal(stopped.certificate, certified.certificate[: first + 1])
    np.testing.assert_array_equal(stopped.objective, certified.objective[: first + 1])
    np.testing.assert_array_equal(stopped.tasks, certified.tasks[: first + 1])
    truth = f_star - certified.objective
    assert np.all(certified.certificate >= truth - 1e-9)


@pytest.mark.parametrize("method", list(SOLVERS))
def test_runs_without_tol_or_certify_are_unchanged(method):
    """The plain run, the run with the new keywords at their defaults, and a certified run share
    every iterate bit for bit, and the plain run equals the loop called the old way (no
    certificate keywords)."""
    mdp = problems()["random"]
    plain = SOLVERS[method](mdp, 40)
    defaults = SOLVERS[method](mdp, 40, tol=None, certify=False)
    certified = SOLVERS[method](mdp, 40, certify=True, keep_policies=True)
    assert plain.certificate is None and defaults.certificate is None
    for run in (defaults, certified):
        np.testing.assert_array_equal(run.objective, plain.objective)
        np.testing.assert_array_equal(run.policy, plain.policy)
        np.testing.assert_array_equal(run.tasks, plain.tasks)
        assert run.objective0 == plain.objective0
    assert "tol" not in plain.settings and "certify" not in plain.settings
    assert defaults.settings == plain.settings and certified.settings == {**plain.settings, "certify": True}
    old = {"pmd": Descent(mdp.reward_sum[None], np.zeros(40, dtype=np.intp), np.ones(40), ipmd.uniform_policy(mdp)),
           "ipmd": Descent(mdp.R, plain.tasks, np.ones(40), ipmd.uniform_policy(mdp))}.get(method)
    if old is not None:  # aggregated IPMD's direction is a closure of its own
        trajectory = mirror_descent(mdp, old)
        np.testing.assert_array_equal(trajectory.objective, plain.objective)
        assert trajectory.certificate is None
    for k in (0, 19, 39):  # certificates of the kept iterates, computed afresh
        assert certified.certificate[k] == pytest.approx(certificate(mdp, certified.policies[k + 1]),
                                                         rel=1e-9, abs=1e-12)


def test_certificates_round_trip_through_save_and_load(tmp_path):
    mdp = problems()["random"]
    run = ipmd.ipmd(mdp, 200, 1.0, tol=0.05, keep_policies=True)
    assert run.iterations < 200 and run.policies.shape[0] == run.iterations + 1
    np.testing.assert_array_equal(run.policies[-1], run.policy)
    loaded = ipmd.Run.load(run.save(tmp_path / "run"))
    np.testing.assert_array_equal(loaded.certificate, run.certificate)
    np.testing.assert_array_equal(loaded.policies, run.policies)
    assert loaded.iterations == run.iterations and loaded.settings["tol"] == 0.05
    assert ipmd.Run.load(ipmd.ipmd(mdp, 5, 1.0).save(tmp_path / "old")).certificate is None  # as files before
    frame = run.to_frame()
    np.testing.assert_array_equal(frame["certificate"].to_numpy(), run.certificate)
    assert "certificate" not in ipmd.ipmd(mdp, 5, 1.0).to_frame()


def test_a_saved_certificate_is_checked_on_load(tmp_path):
    mdp = problems()["random"]
    run = ipmd.ipmd(mdp, 5, 1.0, certify=True)
    for bad, message in ((-run.certificate, "field 'certificate' must hold certificates >= 0"),
                         (run.certificate[:3], "field 'certificate' has shape")):
        path = ipmd.Run(**{**vars(run), "certificate": bad}).save(tmp_path / "bad")
        with pytest.raises(ValueError, match=message):
            ipmd.Run.load(path)


@pytest.mark.parametrize("method", list(SOLVERS))
def test_tol_and_certify_are_refused_by_name(method):
    mdp = problems()["random"]
    for tol in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tol must be finite and > 0"):
            SOLVERS[method](mdp, 5, tol=tol)
    for tol in (True, "0.1", [0.1]):
        with pytest.raises(TypeError, match="tol must be a real number"):
            SOLVERS[method](mdp, 5, tol=tol)
    for certify in (1, None, "yes"):
        with pytest.raises(TypeError, match="certify must be a bool"):
            SOLVERS[method](mdp, 5, certify=certify)


def test_cli_tol_stops_early_and_says_where(tmp_path, capsys):
    out = tmp_path / "run.csv"
    args = ["run", "--tasks", "thesis", "--gamma", "0.9", "--step", "constant:1", "--iterations", "600"]
    assert main([*args, "--tol", "0.5", "--out", str(out)]) == 0
    line = capsys.readouterr().out
    table = pd.read_csv(out)
    k = len(table)
    assert k < 600 and table["certificate"].iloc[-1] <= 0.5 < table["certificate"].iloc[:-1].min()
    assert f"f(π_{k})" in line and f"certificate C(π_{k}) = " in line
    assert f"<= --tol 0.5: stopped at k = {k} of 600" in line
    assert table["error"].iloc[-1] <= 0.5
    assert main([*args[:-1], "3", "--tol", "0.001"]) == 0
    assert "> --tol 0.001: not reached in 3 iterations" in capsys.readouterr().out
    for value in ("0", "-1", "nan"):
        assert main([*args, "--tol", value]) == 2
        assert "--tol must be finite and > 0" in capsys.readouterr().err


def test_cli_help_shows_the_tol_default(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--help"])
    assert exit_.value.code == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--tol TOL" in help_text and "(default: none, run all --iterations)" in help_text


def test_certify_at_update_numbers_records_those_only() -> None:
    """``certify`` given update numbers: C(π_k) there (as certify=True gives it), NaN elsewhere,
    the run itself unchanged bit for bit; bad numbers refused naming ``certify``."""
    import ipmd

    mdp = ipmd.generators.garnet(6, 3, 2, 2, seed=4, gamma=0.8)
    every = ipmd.ipmd(mdp, 40, 1.0, certify=True)
    some = ipmd.ipmd(mdp, 40, 1.0, certify=[1, 7, 40])
    assert np.array_equal(every.objective, some.objective)
    at = np.array([0, 6, 39])
    np.testing.assert_allclose(some.certificate[at], every.certificate[at], rtol=1e-12, atol=1e-12)
    assert np.isnan(np.delete(some.certificate, at)).all()
    assert some.settings["certified_updates"] == 3 and "certify" not in some.settings
    pmd = ipmd.pmd(mdp, 10, 1.0, certify=np.array([10]))
    assert np.isnan(pmd.certificate[:9]).all() and pmd.certificate[9] >= ipmd.optimal_objective(mdp) - pmd.objective[9]
    for bad, kind, match in (([0, 3], ValueError, "certify's update numbers"),
                             ([3, 3], ValueError, "increase strictly"), ([41], ValueError, r"within \[1, 40\]"),
                             ([], TypeError, "certify must be"),
                             ([1.5], TypeError, "certify must be"), ("yes", TypeError, "certify must be a bool")):
        with pytest.raises(kind, match=match):
            ipmd.ipmd(mdp, 40, 1.0, certify=bad)


def test_a_policy_iteration_that_cycles_still_returns_an_upper_bound(monkeypatch) -> None:
    """Rounding can make the improvement test switch back and forth between near-tied actions
    (once, under other BLAS kernels). Forced here with a negative threshold, under which every
    tied action looks improvable: the iteration stops at the first policy seen twice and returns
    the smallest of its bounds, still ≥ the true error, ≤ the advantage gap, and ≥ the brute-force
    C(π) (each v_μ gives an upper bound on the optimum of g)."""
    from ipmd.evaluation import certificate as module

    rng = np.random.default_rng(12)
    mdp = random_mdp(rng, 4, 2, 2, 0.9)
    # duplicate every action: ties everywhere, so a negative threshold cycles between the copies
    P = np.repeat(np.asarray(mdp.P).reshape(4, 2, 4), 2, axis=1)
    R = np.repeat(np.asarray(mdp.R), 2, axis=2)
    tied = ipmd.MultiTaskMDP(P, R, 0.9, mdp.rho)
    pi = random_policy(rng, tied, 0)
    expected, gap = brute_force(tied, pi)
    f_star, _ = optimum(tied)
    monkeypatch.setattr(module, "IMPROVEMENT_RTOL", -1e-6)
    found = module.certificate_from_values(tied, module.summed_values(tied, pi))
    assert found.solves < module.MAX_ITERATIONS  # stopped by the cycle, not by the cap
    assert expected - 1e-9 <= found.value <= gap + 1e-12
    assert found.value >= error(tied, pi, f_star) - 1e-9


def test_a_run_certified_at_update_numbers_round_trips_through_save_and_load(tmp_path) -> None:
    """NaN after the updates not certified is what the run holds, and what a saved file may hold;
    a negative certificate is still refused (review of issue 31's certify= update numbers)."""
    import ipmd

    mdp = ipmd.generators.garnet(5, 2, 2, 2, seed=8, gamma=0.7)
    run = ipmd.ipmd(mdp, 6, 0.5, certify=[1, 4])
    loaded = ipmd.Run.load(run.save(tmp_path / "run"))
    np.testing.assert_array_equal(loaded.certificate, run.certificate)
    assert np.isnan(loaded.certificate[[1, 2, 4, 5]]).all() and np.isfinite(loaded.certificate[[0, 3]]).all()
    stopped = ipmd.ipmd(mdp, 6, 0.5, certify=[1, 4], tol=1e-300)  # tol certifies every update
    assert np.isfinite(stopped.certificate).all() and "certified_updates" not in stopped.settings
