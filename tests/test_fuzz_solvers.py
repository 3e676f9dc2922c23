"""Fuzz cases of the solvers' surfaces (issue 29): the actor-critic's default records for any K
against a brute-force count, its record_every and progress arguments, a solver's progress of any
type, Run.load of paths where there is no file, and the Gymnasium ids' seeds and render modes.
Each bad input is a ValueError or TypeError naming the argument (or the file)."""

import importlib
import math

import numpy as np
import pytest
from conftest import random_mdp
from hypothesis import given, settings
from hypothesis import strategies as st

import ipmd

actor_critic_module = importlib.import_module("ipmd.solvers.actor_critic")


def _brute_force_records(K):
    """J = min(200, max(2, ⌈K/5,000⌉)); k_j = the largest k with k^(J−1) ≤ K^j, counted up
    from the floating-point guess's neighbourhood by exact integer comparison, not bisected as
    in test_solvers: the two searches agree only on the right integers."""
    J = min(200, max(2, math.ceil(K / 5000)))
    if K <= J:
        return list(range(1, K + 1))
    out = set()
    for j in range(J):
        k = max(1, int(K ** (j / (J - 1))) - 3)
        while k ** (J - 1) > K**j:
            k -= 1
        while (k + 1) ** (J - 1) <= K**j:
            k += 1
        out.add(k)
    return sorted(out)


@settings(max_examples=200, deadline=None)
@given(K=st.one_of(st.integers(1, 30_000), st.integers(30_000, 10**9)))
def test_the_default_records_for_any_k(K):
    records = actor_critic_module.default_records(K)
    assert records.dtype == np.int64 and records.tolist() == _brute_force_records(K)
    assert records[0] == 1 and records[-1] == K and np.all(np.diff(records) > 0)
    assert records.size <= max(min(200, math.ceil(K / 5000)), min(K, 2))


@settings(max_examples=25, deadline=None)
@given(K=st.integers(1, 400), seed=st.integers(0, 2**32 - 1))
def test_a_short_run_records_the_default_positions_and_the_same_policy_as_any_grid(K, seed):
    mdp = random_mdp(2, n_tasks=2, n_states=3, n_actions=2, gamma=0.7)
    default = ipmd.actor_critic(mdp, K, 0.3, seed=seed, epsilon=0.2)
    every = ipmd.actor_critic(mdp, K, 0.3, seed=seed, epsilon=0.2, record_every=1)
    assert default.recorded.tolist() == _brute_force_records(K)
    np.testing.assert_array_equal(default.objective, every.objective[default.recorded - 1])
    np.testing.assert_array_equal(default.log_policy, every.log_policy)


BAD_INTEGERS = [(0, ValueError, "must be >= 1, got 0"), (-3, ValueError, "must be >= 1, got -3"),
                (1.0, TypeError, "must be an integer, got 1.0"), (True, TypeError, "must be an integer, got True"),
                ("5", TypeError, "must be an integer, got '5'"), (None, TypeError, "must be an integer, got None"),
                (np.float64(2), TypeError, "must be an integer"), ([3], TypeError, "must be an integer, got [3]")]


@pytest.mark.parametrize("value, error, message", [case for case in BAD_INTEGERS if case[0] is not None])
def test_a_bad_record_every_names_it(value, error, message):
    with pytest.raises(error) as raised:
        ipmd.actor_critic(random_mdp(0, n_tasks=1, n_states=2, n_actions=2), 10, 0.5, record_every=value)
    assert f"record_every {message}" in str(raised.value)


@pytest.mark.parametrize("name", ["default_records", "grid_record_every"])
@pytest.mark.parametrize("value, error, message", BAD_INTEGERS)
def test_the_record_helpers_name_iterations(name, value, error, message):
    with pytest.raises(error) as raised:
        getattr(actor_critic_module, name)(value)
    assert f"iterations {message}" in str(raised.value)


@pytest.mark.parametrize("progress", [1, 0, "", "no", 0.5, np.int64(1), [], object()])
def test_a_progress_of_another_type_names_it(progress):
    mdp = random_mdp(0, n_tasks=2, n_states=2, n_actions=2)
    for call in (lambda: ipmd.ipmd(mdp, 3, 0.5, progress=progress),
                 lambda: ipmd.actor_critic(mdp, 3, 0.5, progress=progress)):
        with pytest.raises(TypeError) as raised:
            call()
        assert "progress must be a bool or None (None: a bar only on a terminal), got" in str(raised.value)
    from ipmd._core import validate
    assert [validate.progress_disable(p) for p in (True, False, None, np.bool_(True))] == [False, True, None, False]


@pytest.mark.parametrize("name", ["missing.npz", "missing", "no/such/folder/run.npz", "ü nicode.npz"])
def test_loading_a_run_where_there_is_no_file_is_a_file_not_found_error_naming_it(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(FileNotFoundError) as raised:
        ipmd.Run.load(path)
    assert isinstance(raised.value, ValueError) and repr(str(path)) in str(raised.value)


@pytest.fixture
def gymnasium():
    """Gymnasium with the ids registered (the ``gym`` extra); the tests that need it skip without it."""
    module = pytest.importorskip("gymnasium")
    importlib.import_module("ipmd.gym")
    return module


@pytest.mark.parametrize("seed", [True, False, np.bool_(True), 2.0, "1", b"1", [1], np.float32(3), 1 + 0j])
def test_reset_refuses_any_seed_that_is_not_an_integer(gymnasium, seed):
    env = gymnasium.make("ipmd/ThesisMaze-v0")
    with pytest.raises(TypeError) as raised:
        env.reset(seed=seed)
    assert "seed must be an integer" in str(raised.value)


@pytest.mark.parametrize("seed", [-1, -(2**70)])
def test_reset_refuses_a_negative_seed(gymnasium, seed):
    with pytest.raises(ValueError, match=r"seed must be >= 0"):
        gymnasium.make("ipmd/RandomMaze-v0").reset(seed=seed)


@pytest.mark.parametrize("env_id", ["ipmd/ThesisMaze-v0", "ipmd/RandomMaze-v0", "ipmd/Garnet-v0"])
@pytest.mark.parametrize("mode", ["human", "ANSI", "ansi ", "", "rgb", "depth_array", 0, ["ansi"], b"ansi"])
def test_an_unsupported_render_mode_names_it(gymnasium, env_id, mode):
    with pytest.raises(ValueError) as raised:
        gymnasium.make(env_id, render_mode=mode)
    assert "render_mode must be None or one of" in str(raised.value) and repr(mode) in str(raised.value)
