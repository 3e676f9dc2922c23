"""Gymnasium environment ids for one task of the thesis' mazes and of the generated families.

Importing this module (also under its short name, ``import ipmd.gym``) registers::

    ipmd/ThesisMaze-v0   one of the six 10×10 mazes of Chapter 4 (Appendix A):
                         task=0..5, gamma=0.99, continuing=False
    ipmd/RandomMaze-v0   one task of gridworld.random_mazes: side=10, tasks=6, task=0,
                         density=0.15, seed=0, slip=0.0, continuing=False, gamma=0.99
    ipmd/Garnet-v0       one task of generators.garnet: states=50, actions=4, branching=5,
                         tasks=4, task=0, seed=0, gamma=0.9

so that ``gymnasium.make("ipmd/ThesisMaze-v0", task=2)`` works after ``import ipmd.gym``, and
``gymnasium.make("ipmd.gym:ipmd/ThesisMaze-v0", task=2)`` works without it (Gymnasium imports
the module named before the colon). Gymnasium 1.x has no plugin entry points (its 0.x
``gymnasium.envs`` entry-point group was removed in 1.0), so there is nothing to declare in
``pyproject.toml``: the import is the registration.

Each environment is :class:`TaskEnv`: the problem is built from its spec string
(:mod:`ipmd.problems.specs`: ``thesis``, ``maze:side=…``, ``garnet:states=…``) and one task
of it is simulated by :class:`ipmd.sampling.Simulator`.

- Observation: the state index, ``Discrete(S)``; action: ``Discrete(A)`` (for the mazes
  0 up, 1 down, 2 right, 3 left); reward: ℛ^task(s, a), the task's reward table.
- ``reset(seed=…)`` seeds ``np_random`` (Gymnasium's generator), which then draws s₀ ∼ ρ and
  every transition s' ∼ P(·|s, a); ``reset()`` without a seed continues the same generator,
  and the first one without any seed draws it from fresh entropy, as Gymnasium does.
  ``reset(options={"state": s})`` starts in s.
- ``terminated``: on entering a state that is absorbing with reward 0 under every action (the
  goal of the absorbing mazes); the continuing mazes and the GARNETs never terminate.
- ``truncated``: after ``horizon`` steps, by default the smallest H with γᴴ ≤ 0.01, so that a
  truncated discounted return is off by at most 1% of r_max/(1 − γ)
  (:func:`ipmd.sampling.truncation_bias_bound`): H = 459 at γ = 0.99, 44 at γ = 0.9.
  ``gymnasium.make(…, max_episode_steps=T)`` adds Gymnasium's own time limit on top.
- ``render_mode`` (Gymnasium's render API, given to ``make`` or the constructor): ``"ansi"``
  returns a text picture, for the mazes one character a cell, row y = 0 (the top, where
  "up" leads) first: ``A`` the agent, ``S`` the start, ``G`` the goal, ``#`` a cell that pays
  −1 to enter in this task (an obstacle), ``.`` the rest; for a GARNET one line naming the
  state. ``"rgb_array"`` (mazes only) returns the same picture as a small (H, W, 3) uint8
  image. With no ``render_mode``, ``render()`` warns through ``gymnasium.logger`` and returns
  None, as Gymnasium's own environments do; a mode the environment lacks is refused when it
  is built.

Needs the ``gym`` extra (``pip install 'ipmd[gym]'``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as error:  # pragma: no cover - depends on the environment
    raise ImportError("ipmd.gym needs gymnasium: pip install 'ipmd[gym]'") from error

from .._core.validate import integer, real
from ..problems.mdp import MultiTaskMDP
from ..problems.specs import parse_task_spec
from .estimators import Simulator

__all__ = ["TaskEnv", "ENV_IDS", "default_horizon", "cell_rewards", "thesis_maze", "random_maze", "garnet"]

#: The share of r_max/(1 − γ) that truncating at the default horizon may cost a discounted return.
TRUNCATION_SHARE = 0.01

#: The problem families laid out on a side×side grid (start (0, 0), goal (side − 1, side − 1)).
_GRIDS = ("thesis", "thesis-continuing", "union", "maze")
#: The render modes of a maze and of a problem without a grid (a GARNET).
_GRID_MODES, _PLAIN_MODES = ["ansi", "rgb_array"], ["ansi"]
#: The colours of ``render_mode="rgb_array"``: a free cell, an obstacle, the start, the goal, the agent.
_COLOURS = {".": (255, 255, 255), "#": (64, 64, 64), "S": (173, 216, 230), "G": (46, 160, 67), "A": (214, 39, 40)}
#: The side of the ``rgb_array`` image is about this many pixels (at least one pixel a cell).
_IMAGE_SIDE = 256


def default_horizon(gamma: float) -> int:
    """The smallest H ≥ 1 with γᴴ ≤ 0.01: truncating a discounted return after H steps moves it
    by at most γᴴ·r_max/(1 − γ) (:func:`ipmd.sampling.truncation_bias_bound`), 1% of its range."""
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    horizon = max(1, math.ceil(math.log(TRUNCATION_SHARE) / math.log(gamma)))
    while gamma**horizon > TRUNCATION_SHARE:  # the logarithms' rounding, either way
        horizon += 1
    while horizon > 1 and gamma ** (horizon - 1) <= TRUNCATION_SHARE:
        horizon -= 1
    return horizon


class TaskEnv(gymnasium.Env):
    """Task ``task`` of the problem that the spec string ``tasks`` names, as a Gymnasium
    environment (the module docstring gives the episode's terms).

    Parameters
    ----------
    tasks : str
        A problem string of :mod:`ipmd.problems.specs` (``"thesis"``, ``"maze:side=12,tasks=3"``,
        ``"garnet:states=50,actions=4,branching=5,tasks=2"``, …).
    task : int
        Which task's rewards, 0 … N − 1 (the thesis numbers them 1 … N).
    gamma : float
        The discount the problem is built with; it sets the default ``horizon``.
    horizon : int, optional
        Steps after which an episode is truncated; :func:`default_horizon` of ``gamma`` by default.
    render_mode : {None, "ansi", "rgb_array"}, optional
        What :meth:`render` returns: None (no rendering), ``"ansi"`` (a text picture) or, for
        the mazes, ``"rgb_array"`` (an image); ``metadata["render_modes"]`` lists the modes of
        this environment. Any other value is a ValueError.

    Attributes
    ----------
    mdp : MultiTaskMDP
        The problem, all its tasks (``mdp.R[task]`` is this environment's reward table).
    tasks, task, horizon
        As given (``horizon`` resolved).
    """

    #: The modes of the mazes; an environment without a grid (a GARNET) has ``["ansi"]`` only.
    metadata: dict[str, Any] = {"render_modes": _GRID_MODES, "render_fps": 4}

    def __init__(self, tasks: str, task: int = 0, gamma: float = 0.99, horizon: int | None = None,
                 render_mode: str | None = None) -> None:
        spec = parse_task_spec(tasks)
        grid = spec.family in _GRIDS
        modes = _GRID_MODES if grid else _PLAIN_MODES
        if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in modes):
            raise ValueError(f"render_mode must be None or one of {modes} for tasks {str(spec)!r}, "
                             f"got {render_mode!r}")
        self.tasks = str(spec)
        self.mdp: MultiTaskMDP = spec.build(gamma)
        self.horizon = default_horizon(self.mdp.gamma) if horizon is None else integer("horizon", horizon, minimum=1)
        self._simulator = Simulator(self.mdp, task, seed=0, max_steps=self.horizon)
        self.task = self._simulator.task
        self.metadata = {**self.metadata, "render_modes": list(modes)}
        self.render_mode = render_mode
        self._slip = float(spec.parameters.get("slip", 0.0)) if grid else None  # None: no grid
        self._picture: np.ndarray | None = None  # the maze's cells, (side, side) characters, made on first use
        self.observation_space = spaces.Discrete(self.mdp.n_states)
        self.action_space = spaces.Discrete(self.mdp.n_actions)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Start an episode: s₀ ∼ ρ drawn with ``np_random`` (seeded by ``seed``, a non-negative
        integer: a bool or a float is a TypeError), or ``options={"state": s}``. Returns (s₀, {})."""
        if seed is not None:
            seed = integer("seed", seed, minimum=0)  # Gymnasium takes True for 1
        super().reset(seed=seed)
        self._simulator.rng = self.np_random  # one generator: Gymnasium's, which reset(seed=…) seeds
        return self._simulator.reset(options=options)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """One transition: (s', ℛ^task(s, a), terminated, truncated, {}), s' ∼ P(·|s, a)."""
        if isinstance(action, (np.ndarray, np.integer)) and np.ndim(action) == 0:
            action = int(action)
        return self._simulator.step(action)

    def render(self) -> str | np.ndarray | None:
        """The current state as ``render_mode`` asks: a text picture (``"ansi"``), an (H, W, 3)
        uint8 image (``"rgb_array"``), or, with no ``render_mode``, a warning through
        ``gymnasium.logger`` and None (Gymnasium's convention). Before the first ``reset()``
        the picture has no agent."""
        if self.render_mode is None:
            name = self.spec.id if self.spec is not None else "ipmd/ThesisMaze-v0"
            gymnasium.logger.warn(
                "You are calling render method without specifying any render mode. You can specify the "
                f'render_mode at initialization, e.g. gymnasium.make("{name}", render_mode="ansi")')
            return None
        state = self._simulator.state
        if self._slip is None:  # no grid: one line
            if state is None:
                return f"no state yet (call reset()): {self.mdp.n_states} states, task {self.task}\n"
            return f"state {state} of {self.mdp.n_states}, task {self.task}, step {self._simulator.steps}\n"
        cells = self._cells().copy()
        if state is not None:
            cells.flat[state] = "A"
        if self.render_mode == "ansi":
            return "".join("".join(row) + "\n" for row in cells)
        colours = np.array([_COLOURS[c] for c in cells.ravel()], dtype=np.uint8).reshape(*cells.shape, 3)
        pixels = max(1, _IMAGE_SIDE // cells.shape[0])
        return np.repeat(np.repeat(colours, pixels, axis=0), pixels, axis=1)

    def _cells(self) -> np.ndarray:
        """The maze of this task, (side, side) characters (row y, column x): ``S``, ``G``, ``#``
        where entering pays −1, ``.`` elsewhere, read off the task's reward table (so the picture
        shows what the agent is paid, whatever built the maze); see :func:`cell_rewards`."""
        if self._picture is None:
            assert self._slip is not None  # only the mazes have cells
            side = math.isqrt(self.mdp.n_states)
            reward = cell_rewards(self.mdp.R[self.task], side, self._slip)
            cells = np.where(reward < 0, "#", ".")
            cells[reward > 0] = "G"
            cells[0, 0] = "S"
            self._picture = cells
        return self._picture


def cell_rewards(R: np.ndarray, side: int, slip: float = 0.0) -> np.ndarray:
    """The reward r(c) ∈ {−1, 0, +1} of entering each cell of a side×side maze, (side, side)
    indexed [y, x], recovered from its reward table ``R`` (S, A) with S = side², state y·side + x.

    The mazes pay ℛ(s, a) = (1 − slip)·r(next(s, a)) + slip·r(s)
    (:func:`ipmd.gridworld.random_mazes`; slip = 0 for the thesis' mazes). A move left from
    column 0 stays in place, so there ℛ(s, left) = r(s); column x then follows from column
    x − 1 through the move right: r(x, y) = (ℛ((x − 1, y), right) − slip·r(x − 1, y))/(1 − slip),
    each value rounded to −1, 0 or +1 so that rounding errors do not grow across the columns.
    """
    right, left = 2, 3  # gridworld.ACTIONS: up, down, right, left
    table = np.asarray(R, dtype=np.float64).reshape(side, side, -1)  # [y, x, a]
    reward = np.empty((side, side))
    reward[:, 0] = np.clip(np.rint(table[:, 0, left]), -1.0, 1.0)
    for x in range(1, side):
        entered = (table[:, x - 1, right] - slip * reward[:, x - 1]) / (1.0 - slip)
        reward[:, x] = np.clip(np.rint(entered), -1.0, 1.0)
    return reward


def thesis_maze(task: int = 0, gamma: float = 0.99, continuing: bool = False, horizon: int | None = None,
                render_mode: str | None = None) -> TaskEnv:
    """``ipmd/ThesisMaze-v0``: maze ``task`` (0 … 5) of the six of Chapter 4 (``thesis``, or
    ``thesis-continuing`` with ``continuing=True``): start (0, 0), goal (9, 9) paying +1,
    obstacles −1 (:mod:`ipmd.problems.gridworld`)."""
    if not isinstance(continuing, (bool, np.bool_)):
        raise TypeError(f"continuing must be a bool, got {type(continuing).__name__}")
    return TaskEnv("thesis-continuing" if continuing else "thesis", task, gamma, horizon, render_mode)


def random_maze(side: int = 10, tasks: int = 6, task: int = 0, density: float = 0.15, seed: int = 0,
                slip: float = 0.0, continuing: bool = False, gamma: float = 0.99, horizon: int | None = None,
                render_mode: str | None = None) -> TaskEnv:
    """``ipmd/RandomMaze-v0``: task ``task`` of ``gridworld.random_mazes(side, tasks, density,
    seed, slip, continuing)``, the string ``maze:side=…,tasks=…,…``. ``seed`` draws the
    obstacles (the problem); ``reset(seed=…)`` seeds the episodes."""
    if not isinstance(continuing, (bool, np.bool_)):
        raise TypeError(f"continuing must be a bool, got {type(continuing).__name__}")
    spec = (f"maze:side={side},tasks={tasks},density={density!r},seed={seed},slip={slip!r},"
            f"continuing={int(continuing)}")
    return TaskEnv(spec, task, gamma, horizon, render_mode)


def garnet(states: int = 50, actions: int = 4, branching: int = 5, tasks: int = 4, task: int = 0, seed: int = 0,
           gamma: float = 0.9, horizon: int | None = None, render_mode: str | None = None) -> TaskEnv:
    """``ipmd/Garnet-v0``: task ``task`` of ``generators.garnet(states, actions, branching,
    tasks, seed)``, the string ``garnet:states=…,actions=…,branching=…,tasks=…,seed=…``;
    rewards uniform in [0, 1], ρ uniform, no terminal state (every episode is truncated)."""
    spec = f"garnet:states={states},actions={actions},branching={branching},tasks={tasks},seed={seed}"
    return TaskEnv(spec, task, gamma, horizon, render_mode)


#: The registered ids and the callable each makes its environment with.
ENV_IDS = {
    "ipmd/ThesisMaze-v0": f"{__name__}:thesis_maze",
    "ipmd/RandomMaze-v0": f"{__name__}:random_maze",
    "ipmd/Garnet-v0": f"{__name__}:garnet",
}

for _id, _entry_point in ENV_IDS.items():
    if _id not in gymnasium.registry:  # importlib.reload must not register twice (Gymnasium warns)
        gymnasium.register(id=_id, entry_point=_entry_point)
