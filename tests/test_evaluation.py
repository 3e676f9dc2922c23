import itertools
from collections import deque

import numpy as np
import pytest
from conftest import mdps, random_mdp, random_policy
from hypothesis import given
from hypothesis import strategies as st

import ipmd
from ipmd import gridworld as gw


@given(mdps(), st.integers(0, 2**32 - 1))
def test_bellman_equation(mdp, seed):
    """V and Q satisfy Eq. (2.2), Q = R + γPV, and V = Σₐ π Q, to 1e-10."""
    pi = random_policy(mdp, seed)
    V, Q = ipmd.evaluate(mdp, pi)
    assert V.shape == (mdp.n_tasks, mdp.n_states)
    assert Q.shape == (mdp.n_tasks, mdp.n_states, mdp.n_actions)
    for i in range(mdp.n_tasks):
        for s in range(mdp.n_states):
            for a in range(mdp.n_actions):
                backup = mdp.R[i, s, a] + mdp.gamma * sum(
                    mdp.P[s, a, t] * V[i, t] for t in range(mdp.n_states)
                )
                assert abs(Q[i, s, a] - backup) <= 1e-10
            assert abs(V[i, s] - sum(pi[s, a] * Q[i, s, a] for a in range(mdp.n_actions))) <= 1e-10


@given(mdps(), st.integers(0, 2**32 - 1))
def test_objective_is_rho_weighted_sum(mdp, seed):
    pi = random_policy(mdp, seed)
    # Independent: the value of the summed reward by fixed-point iteration of the Bellman operator.
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    r_pi = (pi * mdp.R.sum(axis=0)).sum(axis=1)
    v = np.zeros(mdp.n_states)
    for _ in range(int(np.ceil(np.log(1e-14) / np.log(mdp.gamma))) + 50):
        v = r_pi + mdp.gamma * P_pi @ v
    assert ipmd.objective(mdp, pi) == pytest.approx(mdp.rho @ v, rel=1e-9, abs=1e-9)


@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(1, 3), st.floats(0.1, 0.95))
def test_optimal_policy_beats_every_deterministic_policy(seed, n_states, n_actions, gamma):
    mdp = random_mdp(seed, n_tasks=2, n_states=n_states, n_actions=n_actions, gamma=gamma)
    pi_star = ipmd.optimal_policy(mdp)
    assert set(np.unique(pi_star)) <= {0.0, 1.0} and np.all(pi_star.sum(axis=1) == 1)
    V_star = ipmd.evaluate(mdp, pi_star)[0].sum(axis=0)
    best = -np.inf
    for actions in itertools.product(range(n_actions), repeat=n_states):  # brute force
        idx = np.arange(n_states), np.array(actions)
        v = np.linalg.solve(np.eye(n_states) - gamma * mdp.P[idx], mdp.R.sum(axis=0)[idx])
        assert np.all(V_star >= v - 1e-9)  # optimal from every state at once
        best = max(best, mdp.rho @ v)
    assert ipmd.objective(mdp, pi_star) == pytest.approx(best, rel=1e-10, abs=1e-10)


def test_optimal_policy_is_deterministic_in_ties():
    # Two identical actions everywhere: ties must break towards action 0.
    P = np.zeros((2, 2, 2))
    P[:, :, 1] = 1.0
    mdp = ipmd.MultiTaskMDP(P, np.ones((1, 2, 2)), 0.5, [1.0, 0.0])
    np.testing.assert_array_equal(ipmd.optimal_policy(mdp), [[1, 0], [1, 0]])


def shortest_path_length(size, obstacles, start, goal):
    """Breadth-first search on the grid, avoiding obstacles: number of moves."""
    blocked = set(map(tuple, obstacles))
    frontier, seen = deque([(tuple(start), 0)]), {tuple(start)}
    while frontier:
        (x, y), d = frontier.popleft()
        if (x, y) == tuple(goal):
            return d
        for dx, dy in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            nxt = (x + dx, y + dy)
            if 0 <= nxt[0] < size and 0 <= nxt[1] < size and nxt not in blocked and nxt not in seen:
                seen.add(nxt)
                frontier.append((nxt, d + 1))
    raise AssertionError("goal unreachable")


@pytest.mark.parametrize("gamma", [0.99, 0.97])
def test_thesis_optimum_is_the_union_maze_shortest_path(gamma):
    """f* = N·γ^(L−1): every task collects +1 on the L-th move of the shortest obstacle-free
    path through the union maze, and nothing else."""
    union = set().union(*map(set, gw.HELL_COORD))
    assert union == set(gw.HELL_COORD_TOTAL)
    L = shortest_path_length(10, union, (0, 0), (9, 9))
    assert L == 36
    mdp = gw.thesis_tasks(gamma)
    f_star = ipmd.objective(mdp, ipmd.optimal_policy(mdp))
    assert f_star == pytest.approx(6 * gamma ** (L - 1), rel=1e-12)
    # The greedy path of π* touches no obstacle of any task and ends at the goal.
    path = gw.greedy_path(mdp, ipmd.optimal_policy(mdp))
    cells = [gw.coords_of(s) for s in path]
    assert cells[-1] == (9, 9) and len(path) == L + 1
    assert not set(cells) & union


def test_at_small_gamma_the_common_path_is_not_optimal():
    """At γ = 0.9 the 36-move detour costs more than hitting a few obstacles on an 18-move
    path: the multi-task optimum is no longer the union maze's path (Figure 4.1 holds for γ
    near 1 only)."""
    mdp = gw.thesis_tasks(0.9)
    pi_star = ipmd.optimal_policy(mdp)
    detour = 6 * 0.9**35
    assert ipmd.objective(mdp, pi_star) > detour + 0.2
    cells = [gw.coords_of(s) for s in gw.greedy_path(mdp, pi_star)]
    assert cells[-1] == (9, 9) and set(cells) & set(gw.HELL_COORD_TOTAL)


def test_thesis_gridworld_semantics(thesis):
    s = gw.state_of
    assert thesis.n_tasks == 6 and thesis.n_states == 100 and thesis.n_actions == 4
    assert thesis.rho[s(0, 0)] == 1.0
    # off-grid moves stay put: up and left from the start
    assert thesis.P[s(0, 0), 0, s(0, 0)] == 1.0 and thesis.P[s(0, 0), 3, s(0, 0)] == 1.0
    assert thesis.P[s(0, 0), 1, s(0, 1)] == 1.0 and thesis.P[s(0, 0), 2, s(1, 0)] == 1.0
    # entering an obstacle of task 0 ([2, 0]) costs 1 there, not in task 2 where (2, 0) is free
    assert thesis.R[0, s(1, 0), 2] == -1.0 and thesis.R[2, s(1, 0), 2] == 0.0
    # obstacles are not absorbing; a blocked move inside one re-enters it
    assert thesis.P[s(2, 0), 1, s(2, 1)] == 1.0 and thesis.R[0, s(2, 0), 0] == -1.0
    # entering the goal pays +1; the goal is absorbing with reward 0
    assert np.all(thesis.R[:, s(9, 8), 1] == 1.0) and np.all(thesis.R[:, s(8, 9), 2] == 1.0)
    assert np.all(thesis.P[s(9, 9), :, s(9, 9)] == 1.0) and np.all(thesis.R[:, s(9, 9)] == 0.0)
    continuing = gw.thesis_tasks(continuing=True)
    assert np.all(continuing.P[s(9, 9), :, s(0, 0)] == 1.0)


def test_gridworld_builder_errors():
    with pytest.raises(ValueError, match="outside the 3×3 grid"):
        gw.multitask(3, [[(3, 0)]], goals=[(2, 2)])
    with pytest.raises(ValueError, match="overlaps a goal"):
        gw.multitask(3, [[(2, 2)]], goals=[(2, 2)])
    with pytest.raises(ValueError, match="must not be a goal"):
        gw.multitask(3, [[]], goals=[(0, 0)], start=(0, 0))
    with pytest.raises(ValueError, match="one collection of cells per task"):
        gw.multitask(3, [], goals=[(2, 2)])
    with pytest.raises(TypeError, match=r"\[x, y\] pairs"):
        gw.multitask(3, [[(1,)]], goals=[(2, 2)])


@pytest.mark.parametrize(
    "pi, error, message",
    [
        (np.full((5, 3), 1 / 3), ValueError, r"pi must have shape \(n_states, n_actions\) = \(6, 3\)"),
        (np.full((6, 3), 0.5), ValueError, r"every row of pi must sum to 1 \(tolerance 1e-09\)"),
        (np.tile([1.5, -0.5, 0.0], (6, 1)), ValueError, r"pi must be non-negative, got pi\[0, 1\]"),
        (np.full((6, 3), np.nan), ValueError, "pi must contain only finite values"),
        ("policy", TypeError, "pi must be an array of probabilities"),
    ],
)
def test_bad_policies(pi, error, message):
    mdp = random_mdp(1)
    for function in (ipmd.evaluate, ipmd.objective):
        with pytest.raises(error, match=message):
            function(mdp, pi)


def test_mdp_argument_type():
    with pytest.raises(TypeError, match="mdp must be a MultiTaskMDP"):
        ipmd.evaluate("mdp", np.ones((1, 1)))
    with pytest.raises(TypeError, match="mdp must be a MultiTaskMDP"):
        ipmd.optimal_policy(None)


@given(mdps(), st.integers(0, 2**32 - 1))
def test_solver_fast_path_matches_evaluate(mdp, seed):
    """The solvers' one-factorization evaluator (dense and sparse assembly of P_π) agrees with
    evaluate() on f(π), Vⁱ and Qⁱ."""
    from ipmd.evaluation.exact import Evaluator

    pi = random_policy(mdp, seed)
    V, Q = ipmd.evaluate(mdp, pi)
    for sparse in (False, True):
        evaluator = Evaluator(mdp, mdp.R, sparse=sparse)
        for task in range(mdp.n_tasks):
            f, v = evaluator.solve(pi, task)
            assert f == pytest.approx(mdp.rho @ V.sum(axis=0), rel=1e-10, abs=1e-10)
            np.testing.assert_allclose(v, V[task], rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(evaluator.q(task, v), Q[task], rtol=1e-10, atol=1e-10)


def test_the_evaluator_refuses_what_is_not_an_mdp_by_name():
    """The solvers' Evaluator is public (the environments notebook builds one): a wrong problem is
    a TypeError naming ``mdp`` (review of issue 32's walk changes)."""
    import pytest

    from ipmd.evaluation.exact import Evaluator

    with pytest.raises(TypeError, match="mdp must be a MultiTaskMDP, got str"):
        Evaluator("thesis", np.zeros((1, 2, 2)))
