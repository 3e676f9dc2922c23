"""Gymnasium ids (ipmd.gym = ipmd.sampling.gym): registered on import, Gymnasium's env checker
passes on each without a warning (in every render mode too), the pictures show the obstacles
and the agent where they are, episodes follow the thesis' maze semantics (Appendix A's
maze_env.py, re-derived here from the obstacle lists, not from the package's transition table)
and the reward tables of the problems built directly by their generators, and seeds repeat."""

import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import ipmd.gym as gym  # noqa: E402
from ipmd import generators, gridworld  # noqa: E402
from ipmd.sampling import truncation_bias_bound  # noqa: E402

ROOT = Path(__file__).parents[1]
IDS = ("ipmd/ThesisMaze-v0", "ipmd/RandomMaze-v0", "ipmd/Garnet-v0")

# Every registered id, at its defaults and at settings that change the episode's terms.
SETTINGS = [
    ("ipmd/ThesisMaze-v0", {}),
    ("ipmd/ThesisMaze-v0", {"task": 5, "gamma": 0.9, "continuing": True}),
    ("ipmd/RandomMaze-v0", {}),
    ("ipmd/RandomMaze-v0", {"side": 7, "tasks": 3, "task": 2, "seed": 11, "slip": 0.2, "continuing": True}),
    ("ipmd/Garnet-v0", {}),
    ("ipmd/Garnet-v0", {"states": 12, "actions": 3, "branching": 2, "tasks": 2, "task": 1, "seed": 5,
                        "horizon": 7}),
]


def test_the_ids_are_registered_and_are_the_module_s():
    assert tuple(gym.ENV_IDS) == IDS
    for env_id in IDS:
        assert env_id in gymnasium.registry
    import ipmd
    assert ipmd.gym is gym and gym.__name__ == "ipmd.sampling.gym"


@pytest.mark.parametrize("env_id, kwargs", SETTINGS, ids=[f"{i}-{k}" for i, k in SETTINGS])
def test_gymnasium_s_env_checker_passes_without_a_warning(env_id, kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(env_id, **kwargs)
        check_env(env.unwrapped)
        env.close()
    assert [str(warning.message) for warning in caught] == []


@pytest.mark.parametrize("how", ["import ipmd.gym", ""])
def test_make_works_in_a_fresh_interpreter(how):
    """After ``import ipmd.gym``; or, with nothing imported, through the "module:id" form."""
    env_id = "ipmd/ThesisMaze-v0" if how else "ipmd.gym:ipmd/ThesisMaze-v0"
    script = (f"{how}\nimport gymnasium\nenv = gymnasium.make({env_id!r}, task=3)\n"
              "print(env.reset(seed=0)[0], env.unwrapped.task, env.unwrapped.tasks)")
    done = subprocess.run([sys.executable, "-W", "error", "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["0", "3", "thesis"]


def _maze_step(state, action, obstacles, side, goal, continuing):
    """Appendix A's maze_env.py semantics, written out: [x, y] = [column, row]; actions up, down,
    right, left; a move off the grid stays; entering the goal pays +1, an obstacle −1; the goal
    absorbs (or, continuing, returns to the start (0, 0)) with reward 0."""
    if state == goal:
        return (0 if continuing else goal), 0.0
    x, y = state % side, state // side
    dx, dy = {0: (0, -1), 1: (0, 1), 2: (1, 0), 3: (-1, 0)}[action]
    x, y = min(max(x + dx, 0), side - 1), min(max(y + dy, 0), side - 1)
    nxt = side * y + x
    return nxt, 1.0 if nxt == goal else -1.0 if (x, y) in obstacles else 0.0


@pytest.mark.parametrize("continuing", [False, True])
@pytest.mark.parametrize("task", range(6))
def test_a_thesis_maze_episode_follows_appendix_a(task, continuing):
    env = gymnasium.make("ipmd/ThesisMaze-v0", task=task, continuing=continuing)
    obstacles = {tuple(cell) for cell in gridworld.HELL_COORD[task]}
    rng = np.random.default_rng(task)
    state, info = env.reset(seed=task)
    assert (state, info) == (0, {})  # ρ is the start (0, 0)
    # Mostly down and right, so that some episodes reach the goal (9, 9) within the horizon.
    actions = rng.choice(4, size=env.unwrapped.horizon, p=[0.1, 0.4, 0.4, 0.1])
    rewards = []
    for k, action in enumerate(actions):
        expected_state, expected_reward = _maze_step(state, int(action), obstacles, 10, 99, continuing)
        state, reward, terminated, truncated, info = env.step(action)
        assert (state, reward, info) == (expected_state, expected_reward, {}), k
        rewards.append(reward)
        if terminated or truncated:
            break
    if continuing:  # the goal never ends an episode: the horizon does
        assert not terminated and truncated and k + 1 == gym.default_horizon(0.99)
    elif terminated:  # only on entering the goal, which pays +1
        assert state == 99 and rewards[-1] == 1.0 and not truncated
    else:
        assert truncated and k + 1 == gym.default_horizon(0.99) and 1.0 not in rewards


def test_some_seeded_thesis_episodes_reach_the_goal():
    """The case above that terminates is taken: some of the seeded walks end at the goal."""
    ended = 0
    for task in range(6):
        env = gymnasium.make("ipmd/ThesisMaze-v0", task=task)
        env.reset(seed=task)
        rng = np.random.default_rng(task)
        for action in rng.choice(4, size=env.unwrapped.horizon, p=[0.1, 0.4, 0.4, 0.1]):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                ended += terminated
                break
    assert ended >= 1


@pytest.mark.parametrize("env_id, kwargs, build", [
    ("ipmd/RandomMaze-v0", {"side": 9, "tasks": 3, "task": 1, "seed": 2, "density": 0.2, "slip": 0.3},
     lambda: gridworld.random_mazes(9, 3, density=0.2, seed=2, slip=0.3, gamma=0.99)),
    ("ipmd/Garnet-v0", {"states": 30, "actions": 3, "branching": 4, "tasks": 3, "task": 2, "seed": 8},
     lambda: generators.garnet(30, 3, 4, 3, seed=8, gamma=0.9)),
])
def test_a_generated_episode_pays_the_task_s_reward_table(env_id, kwargs, build):
    """Rewards are ℛ^task(s, a) of the problem the generator builds itself, and every s' has
    P(s'|s, a) > 0 under it; a GARNET never terminates and is truncated at the horizon."""
    mdp, task = build().dense(), kwargs["task"]
    env = gymnasium.make(env_id, **kwargs)
    assert (env.observation_space.n, env.action_space.n) == (mdp.n_states, mdp.n_actions)
    rng = np.random.default_rng(1)
    steps = 0
    for episode in range(3):
        state, _ = env.reset(seed=episode)
        assert mdp.rho[state] > 0
        while True:
            action = int(rng.integers(mdp.n_actions))
            nxt, reward, terminated, truncated, _ = env.step(action)
            assert reward == mdp.R[task, state, action]
            assert mdp.P[state, action, nxt] > 0
            steps += 1
            if terminated or truncated:
                break
            state = nxt
    if env_id == "ipmd/Garnet-v0":
        assert not terminated and steps == 3 * gym.default_horizon(0.9)
    assert steps > 3


def test_reset_with_a_seed_repeats_the_episode_and_seeds_differ():
    def episode(seed):
        env = gymnasium.make("ipmd/Garnet-v0")
        state, _ = env.reset(seed=seed)
        path = [state]
        for action in np.random.default_rng(0).integers(4, size=30):
            state, reward, *_ = env.step(action)
            path += [state, reward]
        return path

    assert episode(7) == episode(7)
    assert len({tuple(episode(seed)) for seed in range(5)}) == 5
    env = gymnasium.make("ipmd/RandomMaze-v0")
    assert env.reset(seed=0, options={"state": 17})[0] == 17


def test_the_default_horizon_is_the_smallest_with_gamma_h_at_most_1_percent():
    for gamma in (0.5, 0.9, 0.95, 0.99, 0.999, 1e-9):
        horizon = next(h for h in range(1, 10**5) if gamma**h <= 0.01)  # by brute force
        assert gym.default_horizon(gamma) == horizon, gamma
        assert truncation_bias_bound(gamma, horizon, r_max=1.0) * (1 - gamma) <= 0.01 + 1e-15
    assert (gym.default_horizon(0.99), gym.default_horizon(0.9)) == (459, 44)
    assert math.ceil(math.log(0.01) / math.log(0.99)) == 459
    # The numbers the module docstring and docs/sampling.md state.
    for text in (gym.__doc__, (ROOT / "docs" / "sampling.md").read_text()):
        assert "H = 459 at γ = 0.99, 44 at γ = 0.9" in " ".join(text.split())


@pytest.mark.parametrize("env_id, kwargs, error, message", [
    ("ipmd/ThesisMaze-v0", {"task": 6}, ValueError, "task must lie in [0, 5], got 6"),
    ("ipmd/ThesisMaze-v0", {"task": 1.5}, TypeError, "task"),
    ("ipmd/ThesisMaze-v0", {"continuing": "yes"}, TypeError, "continuing must be a bool"),
    ("ipmd/ThesisMaze-v0", {"gamma": 1.0}, ValueError, "gamma"),
    ("ipmd/ThesisMaze-v0", {"horizon": 0}, ValueError, "horizon"),
    ("ipmd/ThesisMaze-v0", {"render_mode": "human"}, ValueError, "render_mode must be None or one of"),
    ("ipmd/ThesisMaze-v0", {"render_mode": 3}, ValueError, "render_mode must be None or one of"),
    ("ipmd/RandomMaze-v0", {"render_mode": "rgb_array_list"}, ValueError, "render_mode must be None or one of"),
    ("ipmd/Garnet-v0", {"render_mode": "rgb_array"}, ValueError,
     "render_mode must be None or one of ['ansi'] for tasks 'garnet:"),
    ("ipmd/RandomMaze-v0", {"side": 0}, ValueError, "side"),
    ("ipmd/RandomMaze-v0", {"seed": -1}, ValueError, "seed"),
    ("ipmd/Garnet-v0", {"branching": 0}, ValueError, "branching"),
    ("ipmd/Garnet-v0", {"tasks": 2, "task": 2}, ValueError, "task must lie in [0, 1], got 2"),
])
def test_bad_settings_name_the_argument(env_id, kwargs, error, message):
    with pytest.raises(error) as raised:
        gymnasium.make(env_id, **kwargs)
    assert message in str(raised.value)


def test_an_action_outside_the_space_is_refused():
    env = gymnasium.make("ipmd/ThesisMaze-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must lie in \[0, 3\], got 4"):
        env.step(4)


# --- rendering (Gymnasium's render API) and reset's seed --------------------------------------

def _expected_maze(side, obstacles, state=None):
    """The text picture the module docstring describes, written out from the obstacle cells
    [x, y]: row y = 0 first, S at (0, 0), G at (side − 1, side − 1), # an obstacle, A the agent."""
    rows = [["." for _ in range(side)] for _ in range(side)]
    for x, y in obstacles:
        rows[y][x] = "#"
    rows[0][0], rows[side - 1][side - 1] = "S", "G"
    if state is not None:
        rows[state // side][state % side] = "A"
    return "".join("".join(row) + "\n" for row in rows)


def test_the_render_modes_are_declared():
    for env_id in IDS:
        env = gymnasium.make(env_id)
        expected = ["ansi"] if env_id == "ipmd/Garnet-v0" else ["ansi", "rgb_array"]
        assert env.unwrapped.metadata["render_modes"] == expected
        assert env.unwrapped.metadata["render_fps"] > 0 and env.unwrapped.render_mode is None
    assert gym.TaskEnv.metadata["render_modes"] == ["ansi", "rgb_array"]  # the class's list is not changed


RENDERED = [(env_id, kwargs, mode) for env_id, kwargs in SETTINGS for mode in ("ansi", "rgb_array")
            if not (env_id == "ipmd/Garnet-v0" and mode == "rgb_array")]  # a GARNET has no picture


@pytest.mark.parametrize("env_id, kwargs, mode", RENDERED, ids=[f"{i}-{k}-{m}" for i, k, m in RENDERED])
def test_gymnasium_s_env_checker_passes_in_every_render_mode(env_id, kwargs, mode):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(env_id, render_mode=mode, **kwargs)
        check_env(env.unwrapped)
        env.reset(seed=0)
        frame = env.render()
        env.close()
    assert [str(warning.message) for warning in caught] == []
    assert isinstance(frame, str) if mode == "ansi" else (frame.dtype == np.uint8 and frame.ndim == 3)


@pytest.mark.parametrize("task", range(6))
def test_a_thesis_maze_is_drawn_with_its_obstacles_and_the_agent(task):
    env = gymnasium.make("ipmd/ThesisMaze-v0", task=task, render_mode="ansi")
    assert env.unwrapped.render() == _expected_maze(10, gridworld.HELL_COORD[task])  # before reset: no agent
    state, _ = env.reset(seed=0)
    assert env.render() == _expected_maze(10, gridworld.HELL_COORD[task], state)
    for action in (1, 1, 2, 2, 2):  # down, down, right, right, right from (0, 0)
        state, *_ = env.step(action)
    assert state == gridworld.state_of(3, 2)
    picture = env.render()
    assert picture == _expected_maze(10, gridworld.HELL_COORD[task], state)
    assert picture.splitlines()[2][3] == "A"


@pytest.mark.parametrize("slip", [0.0, 0.3, 0.9])
def test_a_random_maze_is_drawn_with_the_obstacles_its_generator_draws(slip):
    """The obstacles as random_mazes documents drawing them (each cell with probability
    ``density`` from default_rng(seed), never the start or the goal), against the picture the
    environment reads off its reward table, where a slip mixes the cells' rewards."""
    side, tasks, density, seed = 13, 3, 0.3, 4
    drawn = np.random.default_rng(seed).random((tasks, side * side)) < density
    drawn[:, [0, side * side - 1]] = False
    for task in range(tasks):
        env = gymnasium.make("ipmd/RandomMaze-v0", side=side, tasks=tasks, task=task, density=density, seed=seed,
                             slip=slip, render_mode="ansi")
        state, _ = env.reset(seed=task, options={"state": 5 * side + 7})
        obstacles = [(s % side, s // side) for s in np.flatnonzero(drawn[task])]
        assert env.render() == _expected_maze(side, obstacles, state)
        np.testing.assert_array_equal(gym.cell_rewards(env.unwrapped.mdp.R[task], side, slip) < 0,
                                      drawn[task].reshape(side, side))


def test_the_rgb_array_colours_each_cell_as_the_text_picture_names_it():
    env = gymnasium.make("ipmd/ThesisMaze-v0", task=1, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(2)  # right, to (1, 0)
    image = env.render()
    pixels = 256 // 10
    assert image.shape == (10 * pixels, 10 * pixels, 3) and image.dtype == np.uint8
    colour = {"free": (255, 255, 255), "obstacle": (64, 64, 64), "goal": (46, 160, 67), "agent": (214, 39, 40)}
    def at(x, y):  # the centre pixel of cell [x, y]
        return tuple(int(v) for v in image[y * pixels + pixels // 2, x * pixels + pixels // 2])
    assert at(1, 0) == colour["agent"] and at(9, 9) == colour["goal"] and at(5, 5) == colour["free"]
    assert all(at(x, y) == colour["obstacle"] for x, y in gridworld.HELL_COORD[1])
    # every pixel of a cell has the cell's colour
    assert len(np.unique(image[:pixels, pixels:2 * pixels].reshape(-1, 3), axis=0)) == 1


def test_a_garnet_renders_one_line_naming_its_state():
    env = gymnasium.make("ipmd/Garnet-v0", states=12, actions=3, branching=2, tasks=2, task=1, render_mode="ansi")
    assert env.unwrapped.render() == "no state yet (call reset()): 12 states, task 1\n"
    state, _ = env.reset(seed=3)
    assert env.render() == f"state {state} of 12, task 1, step 0\n"
    state, *_ = env.step(0)
    assert env.render() == f"state {state} of 12, task 1, step 1\n"


@pytest.mark.parametrize("env_id", IDS)
def test_render_without_a_render_mode_warns_and_returns_none(env_id):
    """Gymnasium's convention (its toy-text environments): a warning through gymnasium.logger
    naming render_mode, and None."""
    env = gymnasium.make(env_id)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode") as caught:
        assert env.render() is None
    assert env_id in str(caught[0].message)


@pytest.mark.parametrize("seed, error, message", [
    (True, TypeError, "seed must be an integer, got True"),
    (False, TypeError, "seed must be an integer, got False"),
    (1.5, TypeError, "seed must be an integer, got 1.5"),
    ("3", TypeError, "seed must be an integer, got '3'"),
    (-1, ValueError, "seed must be >= 0, got -1"),
])
def test_reset_refuses_a_seed_that_is_not_a_non_negative_integer(seed, error, message):
    env = gymnasium.make("ipmd/Garnet-v0")
    with pytest.raises(error) as raised:
        env.reset(seed=seed)
    assert message in str(raised.value)


def test_reset_takes_a_numpy_integer_seed_as_the_same_integer():
    def first_states(seed):
        env = gymnasium.make("ipmd/Garnet-v0")
        return [env.reset(seed=seed)[0]] + [env.step(0)[0] for _ in range(20)]

    assert first_states(np.int64(5)) == first_states(5)
