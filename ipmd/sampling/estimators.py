"""Learning from samples: a simulator for every MultiTaskMDP and estimators of Qⁱ_π (Chapter 2).

The simulator and the estimators are driven by the same P and R as the exact model, so exact
and sampled results describe one problem. Every estimator has the signature

    estimator(mdp, pi, task, budget, seed=None, **options) -> (Q, transitions)

where ``budget`` is the number of transitions it may sample and ``transitions`` (≤ budget) the
number it did; Q is (n_states, n_actions). Pass one to ``ipmd.ipmd(..., q_estimator=...)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from functools import cached_property
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias

import numpy as np
import numpy.typing as npt

from .._core.compiled import COMPILED, Flat, rollouts, sequence, td_chains, transition, uniforms
from .._core.compiled import array as as_array
from .._core.types import FloatArray, Seed, Sparse
from .._core.validate import check_memory, integer, is_integer, is_real, random_seed, real
from ..evaluation.policy import check_policy
from ..problems.mdp import MultiTaskMDP, multitask_mdp

__all__ = [
    "Simulator", "as_gymnasium", "monte_carlo_q", "monte_carlo_rounds", "td_q", "truncation_bias_bound", "ESTIMATORS",
    "resolve_estimator", "TransitionModel", "td_transition", "StepTable", "check_exploration", "visit_schedule",
    "MAX_BUDGET", "check_budget", "check_initial_table",
]  # fmt: skip

if TYPE_CHECKING:
    import gymnasium

#: An estimator of Qⁱ_π: ``estimator(mdp, pi, task, budget, seed=None, **options) -> (Q, transitions)``.
Estimator: TypeAlias = Callable[..., tuple[FloatArray, int]]

#: The largest ``budget`` an estimator takes, 2⁶³ − 1: the compiled kernels count transitions,
#: rounds and visits in int64 (a larger Python int fails inside numba), and the Monte Carlo
#: estimator keeps rollout lengths in an int64 array. Both paths, compiled or not, refuse more.
MAX_BUDGET = 2**63 - 1


def check_budget(budget: int) -> int:
    """``budget`` as an int in [1, :data:`MAX_BUDGET`]: TypeError for a non-integer, ValueError
    (naming ``budget``) below 1 or beyond int64."""
    budget = integer("budget", budget, minimum=1)
    if budget > MAX_BUDGET:
        shown = str(budget) if budget < 10**40 else f"a {len(str(budget))}-digit integer"
        raise ValueError(f"budget must be at most 2**63 - 1 = {MAX_BUDGET} (transitions are counted in int64), "
                         f"got {shown}")
    return budget


class VisitSchedule(Protocol):
    """A TD step size α(n) of the visit count n (:func:`visit_schedule`), with ``constant`` the
    step of a constant schedule, else None."""

    constant: float | None

    def __call__(self, n: int) -> float: ...


def _cdf(probabilities: np.ndarray) -> np.ndarray:
    """Row-wise CDFs for inverse-CDF sampling with ``bisect_right``/``searchsorted``: entries from
    the last positive probability of each row on are +inf, so rounding (rows summing to
    1 − 1e-16) can never select an outcome of probability 0. Works on 1-D and 2-D arrays."""
    probabilities = np.atleast_2d(probabilities)
    cdf = np.cumsum(probabilities, axis=1)
    last = probabilities.shape[1] - 1 - np.argmax(probabilities[:, ::-1] > 0, axis=1)
    cdf[np.arange(cdf.shape[1])[None, :] >= last[:, None]] = np.inf
    return cdf


class _Sampler:
    """Vectorised sampling of next states and actions by inverse CDF on padded supports."""

    def __init__(self, mdp: MultiTaskMDP) -> None:
        S, A = mdp.n_states, mdp.n_actions
        if mdp.is_sparse:
            order, probabilities = _padded_rows(mdp.P)
        else:
            flat = mdp.P.reshape(S * A, S)
            width = int((flat > 0).sum(axis=1).max())
            order = np.argsort(-flat, axis=1, kind="stable")[:, :width]  # likeliest next states first
            probabilities = np.take_along_axis(flat, order, axis=1)
        self.next_states = order
        self.cdf = _cdf(probabilities)
        self.width = order.shape[1]

    def next_state(self, sa: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.width == 1:
            return self.next_states[sa, 0]
        column = (self.cdf[sa] <= u[:, None]).sum(axis=1)
        return self.next_states[sa, column]


def _padded_rows(P: Sparse) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a CSR matrix as (rows, width) arrays of column indices and values, each row's
    entries by decreasing value (ties by column, as a stable sort of the dense row gives),
    padded with column 0 and probability 0."""
    n_rows = P.shape[0]
    counts = np.diff(P.indptr)
    width = int(counts.max())
    rows = np.repeat(np.arange(n_rows), counts)
    order = np.lexsort((P.indices, -P.data, rows))  # by row, then decreasing value, then column
    slot = np.arange(P.data.size) - np.repeat(P.indptr[:-1], counts)
    columns = np.zeros((n_rows, width), dtype=np.intp)
    values = np.zeros((n_rows, width))
    columns[rows, slot] = P.indices[order]
    values[rows, slot] = P.data[order]
    return columns, values


def _sample_actions(pi_cdf: np.ndarray, states: np.ndarray, u: np.ndarray) -> np.ndarray:
    return (pi_cdf[states] <= u[:, None]).sum(axis=1)


def _check_task(mdp: MultiTaskMDP, task: int) -> int:
    multitask_mdp(mdp)
    task = integer("task", task)
    if not 0 <= task < mdp.n_tasks:
        raise ValueError(f"task must lie in [0, {mdp.n_tasks - 1}], got {task}")
    return task


def check_exploration(epsilon: float, restart: str) -> None:
    """Refuse an exploration constant ε outside [0, 1] and a restart rule other than
    ``"uniform"`` or ``"rho"`` (ValueError naming the argument)."""
    if not is_real(epsilon) or not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must lie in [0, 1], got {epsilon!r}")
    if restart not in ("uniform", "rho"):
        raise ValueError(f"restart must be 'uniform' or 'rho', got {restart!r}")


def visit_schedule(name: str, value: float | Callable[[int], float] | None) -> VisitSchedule:
    """A TD step size as a function of the visit count n ≥ 1 of the updated (s, a): ``None``
    for n^(−0.7) (Robbins–Monro), a constant in (0, 1], or a callable n -> step whose every
    value is checked to lie in (0, 1] when it is used. The function returned carries
    ``.constant``: the step for a constant schedule, else None."""
    if value is None:
        def default(n: int) -> float:
            return n ** -0.7

        default.constant = None  # type: ignore[attr-defined]  # a function attribute: VisitSchedule's
        return default  # type: ignore[return-value]  # with .constant set, as VisitSchedule says
    if is_real(value):
        if not 0 < value <= 1:
            raise ValueError(f"{name} must lie in (0, 1], got {value}")
        constant = float(value)

        def fixed(n: int) -> float:
            return constant

        fixed.constant = constant  # type: ignore[attr-defined]  # a function attribute: VisitSchedule's
        return fixed  # type: ignore[return-value]  # with .constant set, as VisitSchedule says
    if not callable(value):
        raise TypeError(f"{name} must be a number in (0, 1] or a callable n -> step, got {type(value).__name__}")

    schedule = value

    def checked(n: int) -> float:
        step = schedule(n)
        if not is_real(step) or not 0 < step <= 1:
            raise ValueError(f"{name}({n}) must be a number in (0, 1], got {step!r}")
        return float(step)

    checked.constant = None  # type: ignore[attr-defined]  # a function attribute: VisitSchedule's
    return checked  # type: ignore[return-value]  # with .constant set, as VisitSchedule says


class Simulator:
    """One task of a MultiTaskMDP as an environment, in Gymnasium's conventions.

    ``reset()`` draws s₀ ∼ ρ and returns ``(observation, info)``; ``step(action)`` returns
    ``(observation, reward, terminated, truncated, info)`` with s' ∼ P(·|s, a) and reward
    ℛ^task(s, a). ``terminated`` is True on entering a state that is absorbing under every action
    with reward 0 (the GridWorld goal): the return from there on is 0. ``truncated`` is True after
    ``max_steps`` steps, if given.
    """

    def __init__(self, mdp: MultiTaskMDP, task: int = 0, seed: Seed = None, max_steps: int | None = None) -> None:
        self.mdp = mdp
        self.task = _check_task(mdp, task)
        self.rng = np.random.default_rng(random_seed("seed", seed))
        self.max_steps = None if max_steps is None else integer("max_steps", max_steps, minimum=1)
        self._sampler = _Sampler(mdp)
        self._rho_cdf = _cdf(mdp.rho)[0]
        self._terminal = mdp.terminal(self.task)
        self.state: int | None = None
        self.steps = 0
        self._ended = False

    def reset(self, seed: Seed = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Start an episode: s₀ ∼ ρ (or ``options={"state": s}``). Returns (s₀, info)."""
        if seed is not None:
            self.rng = np.random.default_rng(random_seed("seed", seed))
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        unknown = set(options or {}) - {"state"}
        if unknown:
            raise ValueError(f"options may only hold 'state', got {sorted(map(str, unknown))}")
        if options and "state" in options:
            state = integer("options['state']", options["state"], 0, self.mdp.n_states - 1)
        else:
            state = int(np.searchsorted(self._rho_cdf, self.rng.random(), side="right"))
        self.state, self.steps, self._ended = state, 0, False
        return state, {}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """One transition: (s', reward, terminated, truncated, info). After an episode has
        terminated or been truncated, ``step`` raises until ``reset()`` (Gymnasium's contract)."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset() before step()")
        action = integer("action", action)
        if not 0 <= action < self.mdp.n_actions:
            raise ValueError(f"action must lie in [0, {self.mdp.n_actions - 1}], got {action}")
        s = self.state
        reward = float(self.mdp.R[self.task, s, action])
        sa = np.array([s * self.mdp.n_actions + int(action)])
        nxt = int(self._sampler.next_state(sa, self.rng.random(1))[0])
        self.state = nxt
        self.steps += 1
        terminated = bool(self._terminal[nxt])
        truncated = self.max_steps is not None and self.steps >= self.max_steps
        self._ended = terminated or truncated
        return nxt, reward, terminated, truncated, {}


def as_gymnasium(simulator: Simulator) -> gymnasium.Env[int, int]:
    """A ``gymnasium.Env`` wrapping ``simulator`` (needs the optional ``gymnasium`` extra)."""
    try:
        import gymnasium
        from gymnasium import spaces
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("as_gymnasium needs gymnasium: pip install 'ipmd[gym]'") from error

    class MultiTaskMDPEnv(gymnasium.Env[int, int]):
        metadata: dict[str, Any] = {"render_modes": []}

        def __init__(self) -> None:
            # Discrete's elements are numpy int64s; the simulator's Python ints are in it too.
            self.observation_space = spaces.Discrete(simulator.mdp.n_states)  # type: ignore[assignment]
            self.action_space = spaces.Discrete(simulator.mdp.n_actions)  # type: ignore[assignment]

        def reset(self, *, seed: int | None = None,
                  options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
            super().reset(seed=seed)
            return simulator.reset(seed=seed, options=options)

        def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
            return simulator.step(int(action))

    return MultiTaskMDPEnv()


def _geometric_sum_tail(n: int, p: float, budget: int) -> float:
    """Chernoff bound on P(L₁ + … + L_n > budget) for i.i.d. L ∼ Geometric(p) on {1, 2, …}:
    min over θ of exp(−θ(budget + 1))·E[e^{θL}]ⁿ, E[e^{θL}] = p·e^θ/(1 − (1−p)e^θ). At p = 1
    (γ below 1.1·10⁻¹⁶, where 1 − γ rounds to 1) every L is 1: the probability is 0 or 1. For
    p < 0.005 (γ > 0.995) the denominator 1 − (1−p)e^θ, a difference of two numbers near 1, is
    computed as −expm1(θ + log1p(−p)): directly it lost digits, and at γ = 1 − 10⁻¹² the bound
    came out 10⁻⁹ where it is 1.08·10⁻⁹ (issue 29). For p ≥ 0.005 the direct form is kept, bit
    for bit, so the rounds of every γ ≤ 0.995 are as before."""
    if p >= 1.0:
        return 0.0 if n <= budget else 1.0
    theta = np.linspace(0.0, -np.log1p(-p), 402)[1:-1]
    if p < 0.005:  # 1 − (1−p)e^θ cancels: as −expm1(θ + ln(1−p)), which does not (below)
        log_mgf = np.log(p) + theta - np.log(-np.expm1(theta + np.log1p(-p)))
    else:
        log_mgf = np.log(p) + theta - np.log1p(-(1 - p) * np.exp(theta))
    return float(np.exp(min(np.min(-theta * (budget + 1) + n * log_mgf), 700.0)))  # ≥ 1 above e⁷⁰⁰: no overflow


def truncation_bias_bound(gamma: float, horizon: int, r_max: float = 1.0) -> float:
    """|E[truncated return] − Q| ≤ γᴴ·r_max/(1 − γ) for rollouts cut after H steps
    (``r_max`` bounds |ℛ|).

    +inf where the bound exceeds the largest float64. Where γᴴ or r_max is below the smallest
    normal float64 (the product would lose digits or underflow to 0 while γᴴ·r_max/(1 − γ) need
    not: r_max = 1e300) it is computed as exp(H ln γ + ln r_max − ln(1 − γ)); otherwise as the
    product, bit for bit as before issue 29. Any integer H ≥ 0 is taken (10⁴⁰⁰ raised
    OverflowError before).
    """
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    horizon = integer("horizon", horizon, minimum=0)
    r_max = real("r_max", r_max, 0.0)
    try:
        power = gamma**horizon
    except OverflowError:  # an exponent beyond float64
        power = 0.0
    tiny = np.finfo(np.float64).tiny
    if r_max > 0 and (power < tiny or r_max < tiny):
        exponent = -math.inf if horizon > 2**1000 else horizon * math.log(gamma)
        return math.exp(exponent + math.log(r_max) - math.log1p(-gamma))
    return power * r_max / (1 - gamma)


def monte_carlo_rounds(budget: int, gamma: float, n_pairs: int, horizon: int | None = None) -> int:
    """m, the number of rounds (one rollout from every one of the ``n_pairs`` state-action pairs
    each) that :func:`monte_carlo_q` draws for ``budget`` transitions: ⌊budget/(n_pairs·H)⌋ for
    rollouts truncated at H steps; for geometric lengths (``horizon=None``) the largest m whose
    expected total length m·n_pairs/(1 − γ) is within the budget and whose total length exceeds
    the budget with probability at most 10⁻⁹ by a Chernoff bound, fixed
    from the budget alone, before any length is drawn (keeping the rounds that happen to fit
    would favour short rollouts and bias Q down). Raises ValueError when not even one round fits,
    and for a budget beyond :data:`MAX_BUDGET`, as :func:`monte_carlo_q` does.
    ``bounds.monte_carlo_error`` uses the same m."""
    budget = check_budget(budget)
    gamma = real("gamma", gamma, 0.0, 1.0, open_minimum=True, open_maximum=True)
    n_pairs = integer("n_pairs", n_pairs, minimum=1)
    if horizon is not None:
        if not is_integer(horizon) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
        rounds = budget // (n_pairs * int(horizon))
        if rounds < 1:
            raise ValueError(f"budget {budget} is smaller than one rollout of horizon {horizon} per (s, a) "
                             f"({n_pairs * horizon} transitions)")
        return rounds
    # The tail bound grows with the number of rollouts: bisect for the largest safe m.
    low, high = 0, 0 if n_pairs > budget else int(budget * (1 - gamma) // n_pairs)
    while low < high:
        middle = (low + high + 1) // 2
        safe = _geometric_sum_tail(middle * n_pairs, 1 - gamma, budget) <= 1e-9
        low, high = (middle, high) if safe else (low, middle - 1)
    if low < 1:
        expected = n_pairs / (1 - gamma) if n_pairs <= MAX_BUDGET else float("inf")
        raise ValueError(f"budget {budget} is too small for one rollout per (s, a) without risking "
                         f"the budget (expected length {expected:.0f} transitions)")
    return low


#: Bytes per rollout the Monte Carlo estimator holds at once (lengths, start pairs, returns and
#: the live states, actions and indices, with numpy's temporaries).
_BYTES_PER_ROLLOUT = 96


def _check_rollout_memory(rollouts: int, budget: int) -> None:
    check_memory(f"monte_carlo_q with budget = {budget} ({rollouts} rollouts at once)", rollouts * _BYTES_PER_ROLLOUT)


def monte_carlo_q(mdp: MultiTaskMDP, pi: npt.ArrayLike, task: int, budget: int, seed: Seed = None,
                  horizon: int | None = None) -> tuple[FloatArray, int]:
    """Monte Carlo Qⁱ_π from a generative model: m rollouts from every (s, a).

    Each rollout starts at (s, a), then follows π. With ``horizon=None`` its length L is
    geometric, P(L ≥ t + 1) = γᵗ, and the undiscounted sum of its L rewards is an unbiased
    estimate of Q(s, a) (E Σ_{t<L} r_t = Σ_t γᵗ E r_t). With ``horizon=H`` every rollout takes
    H steps and sums γᵗ r_t: biased by at most :func:`truncation_bias_bound` (γᴴ r_max/(1−γ)).
    m, the number of rounds (one rollout per (s, a) each), is fixed from ``budget`` before any
    length is drawn: the largest m whose total length exceeds the budget with probability
    below 1e-9 (a Chernoff bound; in that event whole rounds are dropped). With truncation
    m = ⌊budget/(|𝒮||𝒜|H)⌋. All rollouts advance together, one step of every live rollout at a
    time (its next states, then its next actions, each from one uniform in rollout order); with
    numba the loop is compiled (:func:`ipmd._core.compiled.rollouts`, the same numbers bit for
    bit, about 3× faster: ``benchmarks/bench_monte_carlo.py``), else it runs on numpy arrays.
    ``budget`` is at most :data:`MAX_BUDGET` = 2⁶³ − 1 (and the rollouts held at once must fit in memory).

    Returns (Q, transitions): Q (n_states, n_actions) and the transitions sampled (≤ budget).

    Examples
    --------
    One state, one action paying 1: Q = 1/(1 − γ) = 2, estimated without bias.

    >>> import numpy as np, ipmd
    >>> mdp = ipmd.MultiTaskMDP(np.ones((1, 1, 1)), [[[1.0]]], gamma=0.5, rho=[1.0])
    >>> q, used = ipmd.sampling.monte_carlo_q(mdp, [[1.0]], task=0, budget=100_000, seed=0)
    >>> q.shape, used <= 100_000, bool(abs(q[0, 0] - 2.0) < 0.05)
    ((1, 1), True, True)
    """
    task = _check_task(mdp, task)
    pi = check_policy(pi, mdp)
    budget = check_budget(budget)
    rng = np.random.default_rng(random_seed("seed", seed))
    S, A, gamma = mdp.n_states, mdp.n_actions, mdp.gamma
    pairs = S * A
    rounds = monte_carlo_rounds(budget, gamma, pairs, horizon)
    _check_rollout_memory(rounds * pairs, budget)
    if horizon is not None:
        lengths = np.full(rounds * pairs, horizon)
    else:
        lengths = rng.geometric(1 - gamma, size=rounds * pairs)
        while lengths.sum() > budget:  # probability < 1e-9: drop whole rounds
            rounds -= 1
            if rounds < 1:
                raise ValueError(f"budget {budget} was exceeded by a single round of rollouts")
            lengths = lengths[: rounds * pairs]
    sampler = _Sampler(mdp)
    pi_cdf = _cdf(pi)
    reward = mdp.R[task]
    start_sa = np.tile(np.arange(pairs), rounds)
    states, actions = start_sa // A, start_sa % A
    returns = np.zeros(start_sa.size)
    alive = np.arange(start_sa.size)
    if COMPILED:  # the loop below, compiled: the same draws and operations in the same order
        with uniforms(rng) as stream:
            rollouts(returns, alive.astype(np.int64), states.astype(np.int64), actions.astype(np.int64),
                     lengths.astype(np.int64), np.ascontiguousarray(reward, dtype=np.float64).ravel(), float(gamma),
                     horizon is not None, sampler.next_states.astype(np.int64).ravel(), sampler.cdf.ravel(),
                     int(sampler.width), pi_cdf.ravel(), int(A), stream)
        alive = alive[:0]
    discount = 1.0
    t = 0
    while alive.size:
        r = reward[states, actions]
        returns[alive] += (discount * r) if horizon is not None else r
        states = sampler.next_state(states * A + actions, rng.random(alive.size))
        actions = _sample_actions(pi_cdf, states, rng.random(alive.size))
        t += 1
        discount *= gamma
        keep = lengths[alive] > t
        alive, states, actions = alive[keep], states[keep], actions[keep]
    q = np.bincount(start_sa, weights=returns, minlength=pairs) / rounds
    return q.reshape(S, A), int(lengths.sum())


class TransitionModel:
    """What one transition of Algorithms 2.2 and 2.3 needs of a task: next-state supports and
    their CDFs, the states where the task's trajectory is absorbed, and where it restarts.

    Built once per (mdp, task, restart) and not changed afterwards. The absorbing states are
    those absorbing under every action with reward 0 for the task (the GridWorld goal):
    Qⁱ_π = 0 there, so TD does not bootstrap from them, and the trajectory continues at a
    uniformly random state (``restart="uniform"``) or at s ∼ ρ (``"rho"``). :attr:`flat` gives
    the same tables as the flat sequences the kernels of :mod:`ipmd._core.compiled` take (numpy arrays
    when compiled, lists when not).
    """

    def __init__(self, mdp: MultiTaskMDP, task: int, restart: str = "uniform", *,
                 _sampler: _Sampler | None = None) -> None:
        task = _check_task(mdp, task)
        check_exploration(0.0, restart)
        self.n_states, self.n_actions = mdp.n_states, mdp.n_actions
        self.restart = restart
        self._mdp = mdp
        self._sampler = _Sampler(mdp) if _sampler is None else _sampler
        #: (S·A, width) next states of row s·A + a, likeliest first, and their CDFs (+inf padded).
        self.next_state_array = self._sampler.next_states
        self.next_cdf_array = self._sampler.cdf
        self.width = self.next_state_array.shape[1]
        #: (n_states,) bool: where the task's trajectory is absorbed with value 0.
        self.terminal_array = mdp.terminal(task)
        #: (n_states,) the CDF of ρ (+inf from its last positive entry on).
        self.rho_cdf_array = _cdf(mdp.rho)[0]

    def for_task(self, task: int) -> TransitionModel:
        """The model of another task of the same MDP (shares the next-state tables)."""
        return TransitionModel(self._mdp, task, self.restart, _sampler=self._sampler)

    @cached_property
    def flat(self) -> tuple[Flat, Flat, Flat, Flat]:
        """(next_states, next_cdf, terminal, rho_cdf) as the kernels take them."""
        return (sequence(self.next_state_array, np.intp), sequence(self.next_cdf_array),
                sequence(self.terminal_array, np.bool_), sequence(self.rho_cdf_array))


def td_transition(model: TransitionModel, pi_cdf: np.ndarray, epsilon: float, state: int,
                  draws: Iterable[float]) -> tuple[int, int, int, bool, int]:
    """One transition of Algorithm 2.2 (and of Algorithm 2.3, which samples the same way).

    ``pi_cdf`` (n_states, n_actions) holds the CDF of every π(·|s), +inf from the last action
    of positive probability on (so that rounding never selects an action of probability 0);
    ``draws`` = (u_explore, u_action, u_policy, u_next, u_target, u_restart), six uniforms on
    [0, 1). Then, by inverse CDF (the number of CDF entries ≤ u, as ``bisect_right`` counts):

    - a = ⌊u_action·|𝒜|⌋ (explore) if u_explore < ε, else a ∼ π(·|s) from u_policy;
    - s′ ∼ P(·|s, a) from u_next; a′ ∼ π(·|s′) from u_target (the TD target's action);
    - if s′ is absorbing for the task (Qⁱ_π(s′, ·) = 0), the trajectory continues at the restart
      state drawn from u_restart (uniform or ρ, as the model says), else at s′.

    Returns (a, s′, a′, absorbed, next state of the trajectory). This is the function the
    kernels of :func:`td_q` and :func:`ipmd.actor_critic` call for every transition
    (:func:`ipmd._core.compiled.transition`), here for one transition from Python.
    """
    next_states, next_cdf, terminal, rho_cdf = model.flat
    cdf = sequence(pi_cdf)
    one: Callable[..., tuple[int, int, int, bool, int]] = getattr(transition, "py_func", transition)  # from Python
    action, nxt, target, absorbed, after = one(
        cdf, cdf, False, cdf, model.n_actions, next_states, next_cdf, model.width, terminal, 0, rho_cdf,
        model.n_states, model.restart == "uniform", float(epsilon), int(state), _Uniforms(draws))
    return int(action), int(nxt), int(target), bool(absorbed), int(after)


class _Uniforms:
    """Given uniforms in the interface of the one ``numpy.random.Generator`` method the kernels
    call, ``random()``."""

    def __init__(self, values: Iterable[float]) -> None:
        self._values = iter([float(u) for u in values])

    def random(self) -> float:
        return next(self._values)


def _check_chains(chains: int, budget: int) -> int:
    if not is_integer(chains):
        raise TypeError(f"chains must be a positive integer, got {chains!r}")
    if chains < 1:
        raise ValueError(f"chains must be a positive integer, got {chains}")
    chains = int(chains)
    if chains > budget:
        raise ValueError(f"chains = {chains} exceeds budget = {budget}: every chain needs at least one transition")
    return chains


class StepTable:
    """α(n) for n = 0, 1, …, grown on demand: the visit-count schedule of :func:`visit_schedule`
    as the sequence a kernel indexes (entry 0 unused). Values come from the schedule itself, one
    call per n, so a compiled run takes exactly the steps an interpreted one does."""

    def __init__(self, schedule: Callable[[int], float]) -> None:
        self.schedule = schedule
        self.size = 1  # α(0), …, α(size − 1) are filled in
        self.table: FloatArray | list[float] = np.zeros(1 << 12) if COMPILED else [0.0]

    def cover(self, n: int) -> Flat:
        """The table (array or list, as the kernels take it) with α(m) for every m ≤ n."""
        if n < self.size:
            return self.table if isinstance(self.table, list) else self.table[:self.size]
        new = [self.schedule(m) for m in range(self.size, n + 1)]
        if isinstance(self.table, list):
            self.table.extend(new)
        else:
            if n >= self.table.size:  # capacity doubles: amortised O(1) per entry
                grown = np.zeros(max(2 * self.table.size, n + 1))
                grown[:self.size] = self.table[:self.size]
                self.table = grown
            self.table[self.size:n + 1] = new
        self.size = n + 1
        return self.table if isinstance(self.table, list) else self.table[:self.size]


def td_q(mdp: MultiTaskMDP, pi: npt.ArrayLike, task: int, budget: int, seed: Seed = None, epsilon: float = 0.1,
         step_size: float | Callable[[int], float] | None = None, q0: npt.ArrayLike | None = None,
         restart: str = "uniform", *, chains: int = 1) -> tuple[FloatArray, int]:
    """Algorithm 2.2 (the thesis' "Q-learning"), as printed: TD evaluation of Qⁱ_π on one
    trajectory of ``budget`` transitions, or on ``chains`` trajectories that update one table.

    For k = 0, …, budget − 1: draw ε_k ∈ (0, 1); a_k is a uniformly random action if ε_k < ε,
    else a_k ∼ π(·|s_k); observe r_k, s_{k+1}; draw a′ ∼ π(·|s_{k+1}) and update

        Q(s_k, a_k) ← Q(s_k, a_k) + α (r_k + γ Q(s_{k+1}, a′) − Q(s_k, a_k)).

    The target follows π whatever the behaviour did, so the fixed point is Q_π. The prose
    after Algorithm 2.2 says the agent exploits "with probability of ε" and explores with
    1 − ε; this follows the algorithm's cases (explore with probability ε) instead.

    Parameters beyond the common signature: ``epsilon`` ∈ [0, 1]; ``step_size`` α, a number or
    a callable n -> α of the number n ≥ 1 of updates made so far to that (s, a) (default
    n^(−0.7), which satisfies Robbins–Monro; a callable is evaluated for every n up to the
    largest count a chunk of transitions could reach, before the chunk runs); ``q0`` the
    initial table (default 0); ``restart``: where a trajectory continues after entering a state
    absorbing with reward 0 (the GridWorld goal), ``"uniform"`` (a uniformly random state, so
    every state keeps being visited) or ``"rho"`` (the start distribution). Algorithm 2.2 is
    silent on episodes.

    ``chains`` = M ≥ 1 runs M trajectories, each from its own s₀ ∼ ρ, for L = ⌊budget/M⌋
    rounds on **one** shared table: in every round chain 0, 1, …, M − 1 in turn makes a
    transition and applies Algorithm 2.2's update at once, with the visit counts of the shared
    table (:func:`ipmd._core.compiled.td_chains`). Every update is the algorithm's, on the freshest
    table, so at a fixed budget M chains are as accurate as one trajectory (measured in
    ``tests/test_fast_sampling.py``), and the result is deterministic: it depends on nothing but
    the seed. With M = 1 it is Algorithm 2.2 on one trajectory, bit for bit as before ``chains``
    existed (``tests/legacy_td.py``). Chains help where one trajectory mixes slowly, since each
    starts from ρ; compiled, they are no faster and no slower than one trajectory. (Before
    issue 19 ``chains`` averaged M independent tables, whose bias toward ``q0`` did not shrink
    with the budget: on the thesis tasks at γ = 0.8 it was 1.27 off after 4 × 10⁶ transitions.)

    The loop over transitions is compiled with numba (:mod:`ipmd._core.compiled`; ``IPMD_NO_NUMBA=1``
    runs the same code in the interpreter with the same numbers). Randomness: the first M
    uniforms of the stream draw the chains' s₀ ∼ ρ, then every transition draws six in a row
    (u_explore, u_action, u_policy, u_next, u_target, u_restart of :func:`td_transition`), chain
    after chain within a round. Memory: 16·|𝒮|·|𝒜| + 8·M bytes, and the step table: a callable
    ``step_size`` is evaluated for every count up to about twice the largest reached so far.

    ``budget`` is at most :data:`MAX_BUDGET` = 2⁶³ − 1: the kernel counts in int64, and a larger
    budget is refused with a ValueError before it is reached, compiled or not.

    Returns (Q, transitions): Q (n_states, n_actions) and M·⌊budget/M⌋.
    """
    task = _check_task(mdp, task)
    pi = check_policy(pi, mdp)
    budget = check_budget(budget)
    chains = _check_chains(chains, budget)
    check_exploration(epsilon, restart)
    schedule = visit_schedule("step_size", step_size)
    seed = random_seed("seed", seed)
    S, A, gamma = mdp.n_states, mdp.n_actions, mdp.gamma
    q = np.zeros((S, A)) if q0 is None else check_initial_table(q0, (S, A))
    check_memory(f"td_q with chains = {chains}", 16.0 * S * A + 8.0 * chains)
    rng = np.random.default_rng(seed)
    model = TransitionModel(mdp, task, restart)
    length = budget // chains
    return _td(model, _cdf(pi), mdp.R[task], gamma, epsilon, StepTable(schedule), q, rng, chains, length), \
        chains * length


def check_initial_table(q0: npt.ArrayLike, shape: tuple[int, int]) -> FloatArray:
    """``q0`` as a private float64 (S, A) table: real numbers only (not bools, strings or
    complex: TypeError), finite and at most 10³⁰⁰ in magnitude (ValueError), so that the TD
    error r + γQ(s′, a′) − Q(s, a) cannot overflow (|ℛ| is below 10³⁰⁰ too)."""
    try:
        raw = np.asarray(q0)
        if raw.dtype.kind == "O":  # Python numbers of mixed types: as float64, or refused below
            raw = np.asarray(q0, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"q0 must be an array of real numbers ({error})") from None
    if raw.dtype.kind not in "iuf":
        raise TypeError(f"q0 must be an array of real numbers, got dtype {raw.dtype}")
    q = np.array(raw, dtype=np.float64)
    if q.shape != shape:
        raise ValueError(f"q0 must have shape {shape}, got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q0 must be finite (found NaN or inf)")
    if np.abs(q).max() > 1e300:
        raise ValueError(f"q0 must be at most 1e300 in magnitude, got {np.abs(q).max():.3g}")
    return q


def _td(model: TransitionModel, pi_cdf: np.ndarray, reward: np.ndarray, gamma: float, epsilon: float,
        steps: StepTable, q0: np.ndarray, rng: np.random.Generator, chains: int, length: int) -> FloatArray:
    """The driver of :func:`ipmd._core.compiled.td_chains`: it runs until the visit counts reach the end
    of the step table, which then doubles, so α(n) is evaluated only for counts about to be
    reached."""
    S, A = model.n_states, model.n_actions
    next_states, next_cdf, terminal, rho_cdf = model.flat
    q = sequence(q0)
    visits = sequence(np.zeros(S * A, dtype=np.int64), np.int64)
    states = sequence(np.searchsorted(model.rho_cdf_array, rng.random(chains), side="right"), np.int64)
    cdf, rewards = sequence(pi_cdf), sequence(reward)
    rounds, most = length, 0
    while rounds:
        table = steps.cover(2 * (most + chains) + 1024)  # ahead of the counts: the table doubles
        with uniforms(rng) as stream:
            done, most = td_chains(q, visits, table, rewards, gamma, epsilon, cdf, A, next_states, next_cdf,
                                             model.width, terminal, rho_cdf, S, model.restart == "uniform", states,
                                             rounds, stream, most)
        rounds -= done
    return as_array(q).reshape(S, A)


ESTIMATORS: dict[str, Estimator] = {"monte_carlo": monte_carlo_q, "td": td_q}


def resolve_estimator(estimator: str | Estimator) -> Estimator:
    """An estimator from its name (``"monte_carlo"``, ``"td"``) or a callable, else an error."""
    if isinstance(estimator, str):
        if estimator not in ESTIMATORS:
            raise ValueError(f"q_estimator must be one of {tuple(ESTIMATORS)} or a callable, got {estimator!r}")
        return ESTIMATORS[estimator]
    if not callable(estimator):
        raise TypeError(f"q_estimator must be a name or a callable, got {type(estimator).__name__}")
    return estimator
