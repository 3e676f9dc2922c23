"""The optimum by Gauss–Seidel value iteration then policy iteration (issue 33): f* against a value
iteration written here, every start giving the same canonical policy, the compiled sweeps against
the interpreted ones and their stopping bound, and optimal_objective equal bit for bit to
objective(optimal_policy)."""

import numpy as np
import pytest

import ipmd
from ipmd import gridworld as gw
from ipmd._core import compiled
from ipmd.evaluation import exact


def random_mdp(seed: int, n_states: int = 30, n_actions: int = 3, gamma: float = 0.9, branching: int = 3,
               sparse: bool = False) -> ipmd.MultiTaskMDP:
    """A random MDP, two tasks, P with ``branching`` next states per (s, a)."""
    rng = np.random.default_rng(seed)
    P = np.zeros((n_states, n_actions, n_states))
    for s in range(n_states):
        for a in range(n_actions):
            support = rng.choice(n_states, size=branching, replace=False)
            P[s, a, support] = rng.dirichlet(np.ones(branching))
    R = rng.normal(size=(2, n_states, n_actions))
    mdp = ipmd.MultiTaskMDP(P, R, gamma=gamma, rho=rng.dirichlet(np.ones(n_states)))
    return mdp.sparse() if sparse else mdp


def value_iteration(mdp: ipmd.MultiTaskMDP) -> np.ndarray:
    """V* of the summed reward by plain (Jacobi) value iteration on the dense P, run until the
    sweep's change is below 1e-15·scale: then ‖V − V*‖∞ ≤ γ/(1−γ)·that change."""
    P = mdp.dense().P if mdp.is_sparse else mdp.P
    r = mdp.R.sum(axis=0)
    v = np.zeros(mdp.n_states)
    scale = 1 + np.abs(r).max() / (1 - mdp.gamma)
    for _ in range(100_000):
        new = (r + mdp.gamma * np.einsum("sat,t->sa", P, v)).max(axis=1)
        change = np.abs(new - v).max()
        v = new
        if change <= 1e-15 * scale:
            break
    return v


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("seed, gamma", [(0, 0.9), (1, 0.99), (2, 0.5)])
def test_the_optimum_is_value_iterations(seed, gamma, sparse):
    mdp = random_mdp(seed, gamma=gamma, sparse=sparse)
    v_star = value_iteration(mdp)
    scale = 1 + np.abs(v_star).max()
    assert abs(ipmd.optimal_objective(mdp) - mdp.rho @ v_star) <= 1e-10 * scale
    V, _ = ipmd.evaluate(mdp, ipmd.optimal_policy(mdp))
    np.testing.assert_allclose(V.sum(axis=0), v_star, rtol=0, atol=1e-10 * scale)


def test_a_sparse_maze_and_its_dense_copy_have_the_optimum_of_value_iteration():
    maze = gw.random_mazes(6, 2, density=0.2, seed=3, slip=0.1, gamma=0.95)
    v_star = value_iteration(maze)
    for mdp in (maze, maze.dense()):
        assert abs(ipmd.optimal_objective(mdp) - maze.rho @ v_star) <= 1e-10 * (1 + np.abs(v_star).max())


def starts(monkeypatch, mdp):
    """The canonical policy from each start of policy iteration: compiled Gauss–Seidel, numpy's
    Jacobi value iteration (no numba), and action 0 everywhere (policy iteration alone)."""
    policies = {}
    monkeypatch.setattr(exact, "_DENSE_STATES", 0)  # every layout starts from value iteration
    policies["gauss-seidel"] = exact.optimal_policy(mdp)
    monkeypatch.setattr(compiled, "COMPILED", False)
    policies["jacobi"] = exact.optimal_policy(mdp)
    monkeypatch.setattr(exact, "_start", lambda mdp, reward, sparse: np.zeros(mdp.n_states, dtype=np.intp))
    policies["zeros"] = exact.optimal_policy(mdp)
    return policies


@pytest.mark.parametrize("make", [
    lambda: random_mdp(4, gamma=0.95),
    lambda: random_mdp(5, gamma=0.95, sparse=True),
    lambda: gw.random_mazes(8, 3, density=0.2, seed=2),
    lambda: gw.thesis_tasks(0.9),
])
def test_every_start_gives_the_same_policy(monkeypatch, make):
    mdp = make()
    policies = starts(monkeypatch, mdp)
    np.testing.assert_array_equal(policies["gauss-seidel"], policies["zeros"])
    np.testing.assert_array_equal(policies["jacobi"], policies["zeros"])


def test_ties_break_towards_action_zero_from_every_start(monkeypatch):
    # Action 2 is a copy of action 0 and action 3 of action 1: every optimal state has a tie, and
    # the canonical policy never takes actions 2 or 3.
    base = random_mdp(6, n_actions=2, gamma=0.9)
    P = np.concatenate([base.P, base.P], axis=1)
    R = np.concatenate([base.R, base.R], axis=2)
    mdp = ipmd.MultiTaskMDP(P, R, gamma=0.9, rho=base.rho)
    for pi in starts(monkeypatch, mdp).values():
        assert pi[:, 2:].sum() == 0
        np.testing.assert_array_equal(pi[:, :2], ipmd.optimal_policy(base))


@pytest.mark.parametrize("mdp", [gw.random_mazes(12, 4, density=0.1, seed=5), random_mdp(7, sparse=True)])
def test_optimal_objective_is_objective_of_the_optimal_policy_bit_for_bit(mdp):
    assert ipmd.optimal_objective(mdp) == ipmd.objective(mdp, ipmd.optimal_policy(mdp))


def sweep_inputs(mdp):
    P = mdp.P
    r = mdp.reward_sum.ravel()
    return P.indptr.astype(np.int64), P.indices.astype(np.int64), np.array(P.data), np.array(r)


def test_the_sweeps_stop_within_their_bound_of_the_fixed_point():
    mdp = random_mdp(8, n_states=40, gamma=0.9, sparse=True)
    indptr, indices, data, r = sweep_inputs(mdp)
    v_star = value_iteration(mdp)
    threshold = 1e-6
    S, A = mdp.n_states, mdp.n_actions
    v, greedy = np.zeros(S), np.full(S, -1)
    sweeps, change = compiled.gauss_seidel_sweeps(indptr, indices, data, r, S, A, mdp.gamma, v, greedy, threshold,
                                                  10**9, 10_000)
    assert 1 < sweeps < 10_000 and change <= threshold
    # A sweep is a γ-contraction with fixed point V*: ‖V − V*‖∞ ≤ γ/(1−γ)·(the last sweep's change).
    assert np.abs(v - v_star).max() <= mdp.gamma / (1 - mdp.gamma) * change + 1e-12
    q = r.reshape(S, A) + mdp.gamma * np.asarray(mdp.P @ v).reshape(S, A)
    np.testing.assert_array_equal(greedy, q.argmax(axis=1))  # near V*, no near-ties here
    v, greedy = np.zeros(S), np.full(S, -1)
    assert compiled.gauss_seidel_sweeps(indptr, indices, data, r, S, A, mdp.gamma, v, greedy, 0.0, 10**9,
                                        3)[0] == 3  # the cap on sweeps holds
    # Patience: it stops once `patience` sweeps in a row leave every greedy action as it was,
    # and the bound holds at that sweep too.
    v, greedy = np.zeros(S), np.full(S, -1)
    sweeps, change = compiled.gauss_seidel_sweeps(indptr, indices, data, r, S, A, mdp.gamma, v, greedy, 0.0, 2,
                                                  10_000)
    assert sweeps < 10_000 and change > 0
    assert np.abs(v - v_star).max() <= mdp.gamma / (1 - mdp.gamma) * change + 1e-12


@pytest.mark.skipif(not compiled.COMPILED, reason="numba not in use")
def test_the_compiled_sweeps_are_the_interpreted_ones_bit_for_bit():
    mdp = gw.random_mazes(5, 2, density=0.2, seed=1, slip=0.3, gamma=0.9)
    indptr, indices, data, r = sweep_inputs(mdp)
    S, A = mdp.n_states, mdp.n_actions
    v, greedy = np.zeros(S), np.full(S, -1)
    fast = compiled.gauss_seidel_sweeps(indptr, indices, data, r, S, A, mdp.gamma, v, greedy, 1e-9, 5, 1000)
    interpreted, actions = np.zeros(S).tolist(), [-1] * S
    slow = compiled.gauss_seidel_sweeps.py_func(indptr.tolist(), indices.tolist(), data.tolist(), r.tolist(), S, A,
                                                mdp.gamma, interpreted, actions, 1e-9, 5, 1000)
    assert fast == slow
    assert v.tobytes() == np.array(interpreted).tobytes()
    assert greedy.tolist() == actions


@pytest.mark.parametrize("horizon, slip", [(None, 0.0), (None, 0.3), (6, 0.3)])
def test_monte_carlo_q_compiled_is_its_numpy_loop_bit_for_bit(monkeypatch, horizon, slip):
    # The seed contract: the compiled rollouts (issue 33) draw the same uniforms in the same order
    # and add in the same order as the numpy loop, so Q is the same to the last bit.
    from ipmd import sampling
    from ipmd.sampling import estimators

    mdp = gw.random_mazes(4, 2, density=0.2, seed=1, slip=slip, gamma=0.8)
    pi = np.random.default_rng(2).dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)
    fast = sampling.monte_carlo_q(mdp, pi, 1, 20_000, seed=3, horizon=horizon)
    monkeypatch.setattr(estimators, "COMPILED", False)
    slow = sampling.monte_carlo_q(mdp, pi, 1, 20_000, seed=3, horizon=horizon)
    assert fast[1] == slow[1]
    assert fast[0].tobytes() == slow[0].tobytes()
