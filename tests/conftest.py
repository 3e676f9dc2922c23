import numpy as np
import pytest
import scipy.sparse as sps
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

import ipmd

# Property tests are derandomized so that CI is reproducible; `--hypothesis-profile=explore`
# searches afresh.
settings.register_profile(
    "default", derandomize=True, deadline=None, max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("explore", deadline=None, max_examples=500)
settings.load_profile("default")


def random_mdp(seed: int, n_tasks=3, n_states=6, n_actions=3, gamma=0.9, sparsity=0.0) -> ipmd.MultiTaskMDP:
    """A random multi-task MDP with rewards in [0, 1] (as §2.3 assumes)."""
    rng = np.random.default_rng(seed)
    P = rng.random((n_states, n_actions, n_states)) ** 3
    if sparsity:
        P[rng.random(P.shape) < sparsity] = 0.0
        P[np.arange(n_states)[:, None], np.arange(n_actions)[None, :],
          rng.integers(n_states, size=(n_states, n_actions))] += 1.0
    P /= P.sum(axis=2, keepdims=True)
    R = rng.random((n_tasks, n_states, n_actions))
    rho = rng.dirichlet(np.ones(n_states))
    return ipmd.MultiTaskMDP(P, R, gamma, rho)


@st.composite
def mdps(draw, max_tasks=4, max_states=7, max_actions=4):
    seed = draw(st.integers(0, 2**32 - 1))
    return random_mdp(
        seed,
        n_tasks=draw(st.integers(1, max_tasks)),
        n_states=draw(st.integers(1, max_states)),
        n_actions=draw(st.integers(1, max_actions)),
        gamma=draw(st.floats(0.05, 0.99)),
        sparsity=draw(st.sampled_from([0.0, 0.7])),
    )


def random_system(rng, n: int, density: float, gamma: float) -> sps.csc_matrix:
    """I − γP for a random row-stochastic sparse P (with a small diagonal, so no row is empty):
    strictly diagonally dominant by rows, as every I − γP_π of an MDP."""
    P = sps.random(n, n, density=density, random_state=rng, format="csr") + sps.identity(n) * 1e-3
    P = sps.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P
    return (sps.identity(n) - gamma * P).tocsc()


def random_policy(mdp, seed, floor=0.0):
    rng = np.random.default_rng(seed)
    pi = rng.dirichlet(np.ones(mdp.n_actions), size=mdp.n_states) + floor
    return pi / pi.sum(axis=1, keepdims=True)


@pytest.fixture(scope="session")
def thesis():
    return ipmd.gridworld.thesis_tasks()


@pytest.fixture(autouse=True)
def _random_problems_have_seeds(request, monkeypatch):
    """Every random problem a test builds names its seed (issue 29: unseeded GARNETs drew another
    problem in each xdist worker, and a rule on its edge failed one run in eight). The generators'
    ``seed=None`` (fresh entropy) fails the test, unless it is marked ``unseeded``."""
    if request.node.get_closest_marker("unseeded") is not None:
        return
    from ipmd.problems import generators, gridworld

    for module in (generators, gridworld):
        checked = module.random_seed

        def refuse_none(name, value, _checked=checked, _module=module.__name__):
            if value is None:
                raise AssertionError(f"a random problem built in a test needs a seed ({_module}, {name}=None)")
            return _checked(name, value)

        monkeypatch.setattr(module, "random_seed", refuse_none)
