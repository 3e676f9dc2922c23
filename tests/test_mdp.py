import dataclasses

import numpy as np
import pytest
from conftest import random_mdp

import ipmd


def parts(seed=0, n_tasks=2, n_states=4, n_actions=3):
    mdp = random_mdp(seed, n_tasks, n_states, n_actions)
    return dict(P=np.array(mdp.P), R=np.array(mdp.R), gamma=mdp.gamma, rho=np.array(mdp.rho))


def test_properties():
    mdp = ipmd.MultiTaskMDP(**parts(n_tasks=2, n_states=4, n_actions=3))
    assert (mdp.n_tasks, mdp.n_states, mdp.n_actions) == (2, 4, 3)
    np.testing.assert_allclose(mdp.reward_sum, mdp.R[0] + mdp.R[1], rtol=0, atol=0)


def test_immutable_and_copied():
    given = parts()
    mdp = ipmd.MultiTaskMDP(**given)
    with pytest.raises(ValueError, match="read-only"):
        mdp.P[0, 0, 0] = 0.5
    with pytest.raises(ValueError, match="read-only"):
        mdp.R[0, 0, 0] = 0.5
    with pytest.raises(ValueError, match="read-only"):
        mdp.rho[0] = 0.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        mdp.gamma = 0.5
    given["P"][0, 0, 0] = 123.0  # changing the caller's array does not change the MDP
    assert mdp.P[0, 0, 0] != 123.0


@pytest.mark.parametrize(
    "change, error, message",
    [
        (dict(P=np.ones((4, 3))), ValueError, "P must have 3 dimensions"),
        (dict(P=np.full((4, 3, 5), 0.2)), ValueError, "first and last axes differ"),
        (dict(R=np.zeros((2, 4, 2))), ValueError, r"R must have shape \(n_tasks, 4, 3\)"),
        (dict(R=np.zeros((4, 3))), ValueError, "R must have 3 dimensions"),
        (dict(rho=np.full(3, 1 / 3)), ValueError, r"rho must have shape \(4,\)"),
        (dict(R=np.full((2, 4, 3), np.nan)), ValueError, "R must contain only finite values"),
        (dict(rho=np.array([np.inf, 0, 0, 0])), ValueError, "rho must contain only finite"),
        (dict(P=np.zeros((0, 3, 0))), ValueError, "P must not be empty"),
        (dict(P="abc"), TypeError, "P must be an array of real numbers"),
        (dict(rho=np.array([0.5, 0.6, -0.1, 0.0])), ValueError, "rho must be a probability distribution"),
        (dict(rho=np.array([0.5, 0.6, 0.1, 0.0])), ValueError, "rho must be a probability distribution"),
        (dict(gamma=1.0), ValueError, r"gamma must lie in the open interval \(0, 1\)"),
        (dict(gamma=0.0), ValueError, "gamma must lie in the open interval"),
        (dict(gamma=-0.3), ValueError, "gamma must lie in the open interval"),
        (dict(gamma=np.nan), ValueError, "gamma must lie in the open interval"),
        (dict(gamma="0.9"), TypeError, "gamma must be a real number"),
        (dict(gamma=True), TypeError, "gamma must be a real number"),
    ],
)
def test_bad_input(change, error, message):
    given = parts()
    given.update(change)
    with pytest.raises(error, match=message):
        ipmd.MultiTaskMDP(**given)


def test_negative_transition_named():
    given = parts()
    given["P"][1, 2, 0] -= 0.5
    given["P"][1, 2, 1] += 0.5
    with pytest.raises(ValueError, match=r"P must be non-negative, got P\[1, 2, 0\]"):
        ipmd.MultiTaskMDP(**given)


def test_rows_must_sum_to_one_with_stated_tolerance():
    given = parts()
    given["P"][2, 1] *= 1 + 1e-6
    with pytest.raises(ValueError, match=r"every P\[s, a\] must sum to 1 \(tolerance 1e-09\); P\[2, 1\]"):
        ipmd.MultiTaskMDP(**given)
    given = parts()
    given["P"][2, 1, 0] += 1e-11  # within tolerance
    ipmd.MultiTaskMDP(**given)
