"""Aggregated IPMD, the baselines from the literature and the advantage-gap certificate."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ipmd
from ipmd import baselines, generators, sampling, steps, theory
from ipmd import gridworld as gw


def _garnet(seed, n_tasks=3, gamma=0.9, states=12):
    return generators.garnet(states, 3, 3, n_tasks, seed=seed, gamma=gamma)


@pytest.mark.parametrize("layout", ["dense", "sparse"])
@pytest.mark.parametrize("order", ["cyclic", "random"])
def test_with_one_task_it_is_ipmd_step_for_step(layout, order):
    mdp = gw.random_mazes(5, 1, seed=2, gamma=0.9)
    mdp = mdp.dense() if layout == "dense" else mdp
    aggregated = ipmd.aggregated_ipmd(mdp, 60, steps.theorem(1), order=order, seed=3)
    plain = ipmd.ipmd(mdp, 60, steps.theorem(1), order=order, seed=3)
    np.testing.assert_array_equal(aggregated.objective, plain.objective)
    np.testing.assert_array_equal(aggregated.log_policy, plain.log_policy)
    assert aggregated.method == "aggregated_ipmd" and aggregated.q_evaluations.tolist() == list(range(1, 61))


def test_it_steps_on_the_sum_of_the_remembered_qs():
    """Recomputed independently: Q̂ of each task from ipmd.evaluate at the iterate it was drawn."""
    mdp = _garnet(0, n_tasks=3)
    run = ipmd.aggregated_ipmd(mdp, 7, 0.4, order="random", seed=1, keep_policies=True)
    memory = {}
    for k in range(7):
        pi = run.policies[k]
        memory[int(run.tasks[k])] = ipmd.evaluate(mdp, pi)[1][run.tasks[k]]
        expected = ipmd.mirror_step(pi, sum(memory.values()), 0.4)
        np.testing.assert_allclose(run.policies[k + 1], expected, atol=1e-12)


def _normalised(logits):
    """log-softmax per state: the log-policy that the logits stand for (shift-invariant)."""
    top = logits.max(axis=1, keepdims=True)
    return logits - top - np.log(np.exp(logits - top).sum(axis=1, keepdims=True))


def _drawn_qs(mdp, run):
    """Q^{i_t}_{π_t} for t = 0, …, K − 1, evaluated independently at the kept iterates."""
    return np.stack([ipmd.evaluate(mdp, run.policies[t])[1][run.tasks[t]] for t in range(run.iterations)])


def _weighted(theta0, alpha, weights, qs):
    """θ₀ + α Σ_t w_t Q_t, weights (K,), qs (K, S, A)."""
    return theta0 + alpha * np.tensordot(weights, qs, axes=1)


@pytest.mark.parametrize("n_tasks, seed", [(2, 0), (3, 1), (5, 2)])
def test_with_a_cyclic_order_and_a_constant_step_its_logits_are_ramped_ipmd_logits(n_tasks, seed):
    """Cyclic order, constant α: log π_k = θ₀ + α Σ_{t<k} min(N, k − t) Q^{i_t}_{π_t} up to a constant
    per state, the Qs recomputed by ipmd.evaluate at the run's own iterates. That is the sum plain
    IPMD with step Nα forms (weight N on every Q) less the ramp α Σ_{j=1}^{N−1} (N − j) Q_{k−j}:
    the latest N − 1 Qs count less, by a ramp that the check below shows is not negligible."""
    mdp = _garnet(seed, n_tasks=n_tasks)
    alpha, K = 0.4, 8 * n_tasks + 1
    run = ipmd.aggregated_ipmd(mdp, K, alpha, order="cyclic", keep_policies=True)
    qs, theta0 = _drawn_qs(mdp, run), np.log(run.policies[0])
    assert run.tasks.tolist() == [t % n_tasks for t in range(K)]
    for k in range(1, K + 1):
        t = np.arange(k)
        ramped = _weighted(theta0, alpha, np.minimum(n_tasks, k - t), qs[:k])
        np.testing.assert_allclose(np.log(run.policies[k]), _normalised(ramped), rtol=0, atol=1e-9)
        plain = _weighted(theta0, n_tasks * alpha, np.ones(k), qs[:k])  # plain IPMD's sum, step Nα
        latest = t[t > k - n_tasks]  # the latest N − 1 updates (fewer while k < N)
        ramp = _weighted(0.0, alpha, n_tasks - (k - latest), qs[latest])
        np.testing.assert_allclose(np.log(run.policies[k]), _normalised(plain - ramp), rtol=0, atol=1e-9)
        if k >= 2:  # the ramp matters: without it the two sums are different policies
            assert np.abs(_normalised(plain) - np.log(run.policies[k])).max() > 1e-3
    np.testing.assert_allclose(run.log_policy, _normalised(_weighted(theta0, alpha, np.minimum(n_tasks, K - t), qs)),
                               rtol=0, atol=1e-9)


def test_plain_ipmd_with_a_constant_step_sums_its_qs_with_equal_weights():
    """The other side of the identity, on plain IPMD's own run: log π_k = θ₀ + c Σ_{t<k} Q^{i_t}_{π_t}."""
    mdp = _garnet(3, n_tasks=3)
    run = ipmd.ipmd(mdp, 25, 1.2, order="cyclic", keep_policies=True)
    qs, theta0 = _drawn_qs(mdp, run), np.log(run.policies[0])
    for k in range(1, 26):
        np.testing.assert_allclose(np.log(run.policies[k]), _normalised(_weighted(theta0, 1.2, np.ones(k), qs[:k])),
                                   rtol=0, atol=1e-9)


def test_with_a_random_order_the_cyclic_identity_fails_and_the_weights_are_the_waits():
    """I.i.d. random order: Q^{i_t}_{π_t} stays in the memory until task i_t is drawn again, so its
    weight at k is min(next_t, k) − t with next_t the next draw of i_t, not min(N, k − t): the
    identity with plain IPMD does not apply (the waits are random, unbounded, and no constant step
    of plain IPMD reproduces them)."""
    mdp = _garnet(4, n_tasks=3)
    alpha, K = 0.4, 30
    run = ipmd.aggregated_ipmd(mdp, K, alpha, order="random", seed=5, keep_policies=True)
    qs, theta0, tasks = _drawn_qs(mdp, run), np.log(run.policies[0]), run.tasks
    following = np.array([next((s for s in range(t + 1, K) if tasks[s] == tasks[t]), K) for t in range(K)])
    assert np.any(following - np.arange(K) != 3), "this seed must draw some task sooner or later than cyclically"
    cyclic_fails = []
    for k in range(1, K + 1):
        t = np.arange(k)
        waits = _weighted(theta0, alpha, np.minimum(following[:k], k) - t, qs[:k])
        np.testing.assert_allclose(np.log(run.policies[k]), _normalised(waits), rtol=0, atol=1e-9)
        cyclic = _weighted(theta0, alpha, np.minimum(3, k - t), qs[:k])
        cyclic_fails.append(np.abs(_normalised(cyclic) - np.log(run.policies[k])).max())
    assert max(cyclic_fails) > 1e-2


def test_the_initial_pass_makes_the_first_update_a_pmd_step():
    mdp = _garnet(1)
    with_pass = ipmd.aggregated_ipmd(mdp, 1, 0.3, initial_pass=True)
    np.testing.assert_allclose(with_pass.policy, ipmd.pmd(mdp, 1, 0.3).policy, atol=1e-12)
    assert with_pass.q_evaluations.tolist() == [mdp.n_tasks + 1]
    with pytest.raises(TypeError, match="initial_pass must be a bool"):
        ipmd.aggregated_ipmd(mdp, 1, 0.3, initial_pass=1)


@given(seed=st.integers(0, 10**6), n_tasks=st.integers(2, 4))
@settings(max_examples=12, deadline=None)
def test_with_a_constant_step_it_converges_and_contracts_each_pass(seed, n_tasks):
    mdp = _garnet(seed, n_tasks=n_tasks)
    f_star = ipmd.optimal_objective(mdp)
    run = ipmd.aggregated_ipmd(mdp, 60 * n_tasks, 0.5)
    passes = (f_star - run.objective_with_start)[::n_tasks]  # the error at the end of each pass
    assert passes[-1] < 0.05 * passes[0]
    factors = passes[1:] / passes[:-1]
    # after the first pass (the sum is then over every task), each pass contracts the error
    assert np.all(factors[1:][passes[2:] > 1e-10] < 1.0)
    # and at equal cost it is at least as far as IPMD with the theorem's step
    plain = ipmd.ipmd(mdp, 60 * n_tasks, steps.theorem(n_tasks))
    assert f_star - run.objective[-1] <= f_star - plain.objective[-1] + 1e-9


def test_it_is_reproducible_from_the_seed_and_works_with_sampled_q():
    mdp = _garnet(2)
    options = dict(order="random", q_estimator="monte_carlo", q_budget=2000)
    a = ipmd.aggregated_ipmd(mdp, 12, 0.3, seed=7, **options)
    b = ipmd.aggregated_ipmd(mdp, 12, 0.3, seed=7, **options)
    c = ipmd.aggregated_ipmd(mdp, 12, 0.3, seed=8, **options)
    np.testing.assert_array_equal(a.objective, b.objective)
    assert not np.array_equal(a.objective, c.objective)
    assert a.samples[-1] <= 12 * 2000 and np.all(np.diff(a.samples) >= 0)
    first = ipmd.aggregated_ipmd(mdp, 3, 0.3, seed=7, initial_pass=True, **options)
    assert first.q_evaluations[0] == mdp.n_tasks + 1 and first.samples[0] > 0


@given(seed=st.integers(0, 10**6), gamma=st.sampled_from([0.5, 0.9, 0.97]))
@settings(max_examples=25, deadline=None)
def test_the_advantage_gap_bounds_the_true_error(seed, gamma):
    mdp = _garnet(seed, gamma=gamma)
    f_star = ipmd.optimal_objective(mdp)
    rng = np.random.default_rng(seed)
    for pi in (ipmd.uniform_policy(mdp), rng.dirichlet(np.ones(3), size=mdp.n_states),
               ipmd.pmd(mdp, 3, 0.2).policy):
        assert theory.advantage_gap(mdp, pi) >= f_star - ipmd.objective(mdp, pi) - 1e-9
    assert theory.advantage_gap(mdp, ipmd.optimal_policy(mdp)) <= 1e-9
    assert theory.advantage_gap(mdp.dense(), ipmd.uniform_policy(mdp)) == pytest.approx(
        theory.advantage_gap(mdp, ipmd.uniform_policy(mdp)), rel=1e-10)


@given(seed=st.integers(0, 10**6), gamma=st.sampled_from([0.6, 0.9]), c0=st.sampled_from([0.1, 1.0]))
@settings(max_examples=15, deadline=None)
def test_adaptive_pmd_meets_the_gamma_rate_of_johnson_et_al(seed, gamma, c0):
    """‖V* − V_{π_k}‖_∞ ≤ γᵏ(‖V* − V_{π₀}‖_∞ + c0·γ/(1 − γ)), Theorem 4.1 of Johnson et al. with
    c_k = c0·γ^{2(k+1)}; V is the value of the summed reward."""
    mdp = _garnet(seed, gamma=gamma)
    run = baselines.adaptive_pmd(mdp, 25, c0=c0, keep_policies=True)
    summed = lambda pi: ipmd.evaluate(mdp, pi)[0].sum(axis=0)  # noqa: E731
    v_star = summed(ipmd.optimal_policy(mdp))
    gaps = np.array([np.abs(v_star - summed(pi)).max() for pi in run.policies])
    k = np.arange(26)
    assert np.all(gaps <= gamma**k * (gaps[0] + c0 * gamma / (1 - gamma)) + 1e-9)
    assert np.all(run.steps > 0)


def test_federated_npg_on_the_complete_graph_is_pmd_and_on_a_ring_converges():
    mdp = _garnet(3, n_tasks=4)
    np.testing.assert_allclose(baselines.federated_npg(mdp, 40, 0.5, "complete").objective,
                               ipmd.pmd(mdp, 40, 0.5).objective, atol=1e-10)
    single = _garnet(3, n_tasks=1)
    np.testing.assert_allclose(baselines.federated_npg(single, 20, 0.5).objective, ipmd.pmd(single, 20, 0.5).objective,
                               atol=1e-10)
    f_star = ipmd.optimal_objective(mdp)
    ring = baselines.federated_npg(mdp, 200, 0.5, "ring")
    assert f_star - ring.objective[-1] < 1e-3 * (f_star - ring.objective0)
    assert ring.q_evaluations[-1] == 4 * 200 and ring.settings["floats_sent_per_round"] == 2 * 12 * 3 * 2 * 4
    W = baselines.mixing_matrix(5, "ring")
    np.testing.assert_allclose(W.sum(axis=0), 1) and np.testing.assert_allclose(W.sum(axis=1), 1)


@pytest.mark.parametrize("call, error, message", [
    (lambda m: baselines.federated_npg(m, 5, 0.5, "star"), ValueError, "graph must be one of"),
    (lambda m: baselines.federated_npg(m, 5, -1.0), ValueError, "step"),
    (lambda m: baselines.adaptive_pmd(m, 5, c0=0.0), ValueError, "c0"),
    (lambda m: baselines.adaptive_pmd(m, 0), ValueError, "iterations must be >= 1"),
    (lambda m: ipmd.aggregated_ipmd(m, 5, 0.5, q_budget=10), ValueError, "need a q_estimator"),
    (lambda m: ipmd.aggregated_ipmd("maze", 5, 0.5), TypeError, "mdp must be a MultiTaskMDP"),
    (lambda m: theory.advantage_gap(m, np.ones((2, 2))), ValueError, "pi"),
])
def test_bad_arguments_are_refused_by_name(call, error, message):
    with pytest.raises(error, match=message):
        call(_garnet(0))


def test_sampled_estimators_are_accepted_by_name_and_callable():
    mdp = _garnet(4, n_tasks=2)
    run = ipmd.aggregated_ipmd(mdp, 4, 0.3, q_estimator=sampling.monte_carlo_q, q_budget=3000, seed=1)
    assert run.samples.shape == (4,)


def test_linear_rate_recovers_a_geometric_decay_and_refuses_bad_windows():
    from ipmd import analysis

    x = np.arange(200.0)
    error = 3.0 * np.exp(-0.07 * x) + np.where(x > 150, 1e-300, 0.0)
    assert analysis.linear_rate(x, error, 1e-4, 1e-1) == pytest.approx(0.07, rel=1e-9)
    assert np.isnan(analysis.linear_rate(x, error, 1e-40, 1e-39))  # never in the window
    with pytest.raises(ValueError, match="need 0 < low < high"):
        analysis.linear_rate(x, error, 1e-2, 1e-3)


def test_pass_contraction_passes_on_a_run_and_fails_on_a_corrupted_one():
    mdp = _garnet(5, n_tasks=3)
    f_star = ipmd.optimal_objective(mdp)
    run = ipmd.aggregated_ipmd(mdp, 600, 1.0)
    errors = (f_star - run.objective_with_start) / (f_star - run.objective0)
    from ipmd import analysis

    rate = analysis.linear_rate(np.arange(errors.size), errors, 1e-10, 1e-2)
    contracts, matches = theory.pass_contraction(errors, 3, rate, 1e-10, 1e-2, tolerance=0.25)
    assert contracts.passed and matches.passed
    _, wrong = theory.pass_contraction(errors, 3, 3 * rate, 1e-10, 1e-2, tolerance=0.25)
    assert not wrong.passed  # a rate the passes do not bear out
    bumped = errors.copy()
    inside = np.flatnonzero((errors[::3] > 1e-9) & (errors[::3] < 1e-4))[2] * 3
    bumped[inside] *= 50  # one pass that loses ground
    assert not theory.pass_contraction(bumped, 3, rate, 1e-10, 1e-2)[0].passed


def test_sweeps_run_the_new_methods_with_zipped_settings(tmp_path):
    from ipmd import experiments

    spec = {"name": "z", "seeds": 1, "zip": ["method", "step", "iterations"],
            "problem": {"tasks": "maze:side=4,tasks=2,seed=1", "gamma": 0.8},
            "solver": {"method": ["aggregated_ipmd", "adaptive_pmd", "federated_npg", "pmd"],
                       "step": ["constant:1", "adaptive", "constant:0.5", "thesis:1"], "iterations": [40, 10, 10, 10],
                       "graph": "ring"}}
    results = experiments.sweep(spec, tmp_path / "z", progress=False)
    assert sorted(results.groupby("method").k.max().to_dict().items()) == [
        ("adaptive_pmd", 10), ("aggregated_ipmd", 40), ("federated_npg", 10), ("pmd", 10)]
    mdp = gw.random_mazes(4, 2, seed=1, gamma=0.8)
    expected = {"aggregated_ipmd": ipmd.aggregated_ipmd(mdp, 40, 1.0).objective[-1],
                "adaptive_pmd": baselines.adaptive_pmd(mdp, 10).objective[-1],
                "federated_npg": baselines.federated_npg(mdp, 10, 0.5).objective[-1],
                "pmd": ipmd.pmd(mdp, 10, steps.thesis_code(1)).objective[-1]}
    last = results.sort_values("k").groupby("method").objective.last()
    for method, value in expected.items():
        assert last[method] == value, method
    with pytest.raises(ValueError, match="zipped lists .* must have equal lengths"):
        experiments.load_spec({**spec, "solver": {**spec["solver"], "iterations": [1, 2]}})
    with pytest.raises(ValueError, match="spec zip names 'colour'"):
        experiments.load_spec({**spec, "zip": ["colour"]})
    with pytest.raises(ValueError, match="must be a list to be zipped"):
        experiments.load_spec({**spec, "solver": {**spec["solver"], "graph": "ring"}, "zip": ["graph"]})
    bad = {**spec, "zip": ["method", "step"], "solver": {"method": ["federated_npg"], "step": ["theorem"],
                                                         "iterations": 3}}
    with pytest.raises(RuntimeError, match="federated_npg takes a constant step"):
        experiments.sweep(bad, tmp_path / "bad", progress=False)
