import numpy as np
import pytest
from conftest import random_mdp
from hypothesis import given
from hypothesis import strategies as st

import ipmd
from ipmd.mirror import mirror_objective


@st.composite
def step_problems(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    n_states, n_actions = draw(st.integers(1, 6)), draw(st.integers(2, 5))
    rng = np.random.default_rng(seed)
    pi = rng.dirichlet(np.ones(n_actions), size=n_states) + 0.05
    pi /= pi.sum(axis=1, keepdims=True)
    q = rng.random((n_states, n_actions)) * draw(st.floats(0.5, 10.0))
    return pi, q, draw(st.floats(0.01, 3.0))


def test_closed_form_matches_the_textbook_formula():
    rng = np.random.default_rng(0)
    pi = rng.dirichlet(np.ones(4), size=5)
    q = rng.normal(size=(5, 4))
    expected = pi * np.exp(0.7 * q)
    expected /= expected.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(ipmd.mirror_step(pi, q, 0.7), expected, rtol=1e-13, atol=0)


@given(step_problems())
def test_closed_form_is_at_least_as_good_as_slsqp_and_slsqp_is_as_far_as_its_gap_allows(problem):
    """Eq. (3.1) per state: the closed form attains the argmax objective at least as well as
    Appendix A's SLSQP solve. The objective is 1-strongly concave in ‖·‖₁ on the simplex
    (Pinsker, Eq. 2.6), so SLSQP's objective gap g forces ‖x − x*‖₁ ≤ √(2g). How small g is
    depends on where SLSQP stops, which its ftol = 1e-6 does not bound: for one state that
    hypothesis generated (5 actions, α = 3, αQ up to 28) and perturbations of it by 10⁻⁹, g
    ranged from 6.3 × 10⁻⁶ to 0.086 and changed with OpenBLAS's kernel (Haswell, Sandybridge,
    Prescott) and thread count: last-bit differences steer its line search (measured; it is why
    the SLSQP line of Figure 4.2 moves between machines). So no bound on g is asserted."""
    pi, q, step = problem
    exact = ipmd.mirror_step(pi, q, step)
    slsqp = ipmd.slsqp_mirror_step(pi, q, step)
    slsqp_on_simplex = np.clip(slsqp, 0, None) / np.clip(slsqp, 0, None).sum(axis=1, keepdims=True)
    gap = mirror_objective(exact, pi, q, step) - mirror_objective(slsqp_on_simplex, pi, q, step)
    assert np.all(gap >= -1e-12)
    distance = np.abs(exact - slsqp_on_simplex).sum(axis=1)
    assert np.all(distance <= np.sqrt(2 * np.maximum(gap, 0)) + 1e-7)


def test_log_space_step_survives_1e5_large_steps():
    """α = 100 for 10⁵ iterations: log π stays finite (every probability strictly positive in
    log space) although many entries fall far below what exp can represent."""
    mdp = random_mdp(7, n_tasks=3, n_states=5, n_actions=3, gamma=0.9)
    run = ipmd.ipmd(mdp, 100_000, ipmd.steps.constant(100.0), order="random", seed=1)
    assert np.all(np.isfinite(run.log_policy))
    assert run.log_policy.min() < -745  # exp() of this underflows: the log space is needed
    np.testing.assert_allclose(np.logaddexp.reduce(run.log_policy, axis=1), 0.0, atol=1e-12)
    assert np.all(np.isfinite(run.policy)) and np.all(run.policy >= 0)
    np.testing.assert_allclose(run.policy.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(np.isfinite(run.objective))
    f_star = ipmd.optimal_objective(mdp)
    assert abs(f_star - run.objective[-1]) < 1e-9 * max(1, abs(f_star))


def test_mirror_step_with_zero_probability_keeps_it_zero():
    pi = np.array([[0.5, 0.5, 0.0]])
    out = ipmd.mirror_step(pi, np.array([[0.0, 1.0, 100.0]]), 1.0)
    assert out[0, 2] == 0.0 and np.isfinite(out).all() and out.sum() == pytest.approx(1.0)


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 1e6))
def test_log_step_invariants_for_any_step(seed, step):
    rng = np.random.default_rng(seed)
    log_pi = np.log(rng.dirichlet(np.ones(4), size=5))
    q = rng.normal(scale=50, size=(5, 4))
    new_log, new_pi = ipmd.log_mirror_step(log_pi, q, step)
    assert np.all(np.isfinite(new_log)) and np.all(new_log <= 0)
    np.testing.assert_allclose(np.logaddexp.reduce(new_log, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(new_pi.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(new_pi, np.exp(new_log), rtol=1e-12, atol=1e-300)
