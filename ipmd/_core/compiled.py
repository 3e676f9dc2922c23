"""The per-transition loops of Algorithms 2.2 and 2.3 (and of the Monte Carlo estimator and the
optimum's value iteration), written once and run compiled or not.

Each kernel here is plain Python over flat sequences (``x[i]``, ``len(x)``, ``math``, loops and
scalars only). With numba installed, :func:`kernel` compiles it (``numba.njit``, no fastmath, so
every operation rounds as IEEE 754 says, as in CPython) and the callers pass numpy arrays. With
numba missing, or ``IPMD_NO_NUMBA=1`` in the environment when ipmd is imported, the same source
runs in the interpreter on Python lists (:func:`sequence` converts): the same operations in the
same order, so both paths give the same numbers bit for bit (``tests/test_compiled.py`` holds
them to it), the compiled one 20–60× faster.

What a kernel does is documented where it is called: :func:`ipmd.sampling.td_q` (Algorithm
2.2, one trajectory or interleaved chains on one table), :func:`ipmd.actor_critic`
(Algorithm 2.3), :func:`ipmd.sampling.monte_carlo_q` (:func:`rollouts`; interpreted, that
estimator runs its numpy loop instead, the same numbers) and :func:`ipmd.optimal_policy`
(:func:`gauss_seidel_sweeps`, its start; interpreted, numpy's Jacobi sweeps instead).
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeAlias, TypeVar, cast, overload

import numpy as np
import numpy.typing as npt

__all__ = ["COMPILED", "compile_kernels", "kernel", "sequence", "array", "uniforms", "six_uniforms", "transition",
           "td_chains", "actor_critic_steps", "cholesky_count", "gauss_seidel_sweeps", "uniform", "rollouts"]

#: What a kernel indexes: a contiguous numpy array when compiled, a flat Python list when
#: interpreted (:func:`sequence`).
Flat: TypeAlias = "npt.NDArray[Any] | list[Any]"
#: What a kernel draws from (:func:`uniforms`): the Generator, or its PCG64 state as four uint64.
Stream: TypeAlias = "np.random.Generator | npt.NDArray[np.uint64]"
_Function = TypeVar("_Function", bound=Callable[..., Any])


def _wanted() -> bool:
    """numba is used when it is installed and ``IPMD_NO_NUMBA`` is unset (or 0). It is imported,
    and the kernels compiled (or loaded from numba's cache), on the first call of a kernel, so
    that ``import ipmd`` does not pay for it (about 0.3 s)."""
    if os.environ.get("IPMD_NO_NUMBA", "").strip() not in ("", "0"):
        return False
    return importlib.util.find_spec("numba") is not None


#: True when the kernels are compiled by numba, False when they run in the interpreter.
COMPILED = _wanted()


class _Kernel:
    """A kernel before its first call: calling it compiles every kernel of this module (numba
    resolves the kernels a kernel calls from the module's globals, which then hold the compiled
    dispatchers) and forwards the call. ``py_func`` is the Python function, as numba's."""

    def __init__(self, function: Callable[..., Any], inline: bool) -> None:
        self.py_func = function
        self.inline = inline
        self.compiled: Callable[..., Any] | None = None
        functools.update_wrapper(self, function)

    def __call__(self, *args: Any) -> Any:
        if self.compiled is None:
            compile_kernels()
        assert self.compiled is not None  # compile_kernels() has set it
        return self.compiled(*args)


@overload
def kernel(function: _Function, *, inline: bool = False) -> _Function: ...
@overload
def kernel(function: None = None, *, inline: bool = False) -> Callable[[_Function], _Function]: ...
def kernel(function: _Function | None = None, *,
           inline: bool = False) -> _Function | Callable[[_Function], _Function]:
    """A kernel compiled with ``numba.njit(cache=True)`` on first use when numba is in use (no
    fastmath: every operation rounds as in CPython), else the function itself. ``inline=True``
    (the small helpers the loops call once per transition) has numba inline it into its callers:
    a call between compiled functions is not free."""
    if function is None:
        return cast(Callable[[_Function], _Function], functools.partial(kernel, inline=inline))
    # A _Kernel forwards every call to the compiled function: to its callers it is ``function``.
    return cast(_Function, _Kernel(function, inline)) if COMPILED else function


_READY: list[bool] = []


_LOCK = threading.Lock()


def compile_kernels() -> None:
    """Import numba and turn every kernel of this module into its compiled dispatcher (once;
    thread-safe: a second caller waits until the first has finished)."""
    if _READY or not COMPILED:
        return
    with _LOCK:
        if _READY:
            return
        import numba

        _register_uniforms(numba)
        namespace = globals()
        for name, value in list(namespace.items()):
            if isinstance(value, _Kernel):
                if value.inline:
                    value.compiled = numba.njit(cache=True, nogil=True, inline="always")(value.py_func)
                else:
                    value.compiled = numba.njit(cache=True, nogil=True)(value.py_func)
                namespace[name] = value.compiled
        _READY.append(True)


def sequence(values: npt.ArrayLike, dtype: npt.DTypeLike = np.float64) -> Flat:
    """What a kernel takes: a contiguous numpy array of ``dtype`` when compiled, a flat Python
    list when interpreted (indexing a list is several times faster than indexing an array)."""
    flat = np.ascontiguousarray(values, dtype=dtype).ravel()
    return flat if COMPILED else flat.tolist()


def array(values: Flat, dtype: npt.DTypeLike = np.float64) -> npt.NDArray[Any]:
    """A kernel's sequence back as a numpy array (a copy when interpreted)."""
    return values if isinstance(values, np.ndarray) else np.array(values, dtype=dtype)


# --- uniforms: numpy's PCG64 stream, drawn inside compiled code -------------------------------
#
# Every transition draws its six uniforms with ``six_uniforms(stream)``. Interpreted, the stream is
# the ``numpy.random.Generator`` and that is six calls of its ``random()``. Compiled, a Generator on PCG64
# (what ``numpy.random.default_rng`` makes) is handed over as its 128-bit state and increment in
# four uint64 words and stepped inline, in registers, exactly as numpy's PCG64 does (the state times the
# multiplier plus the increment, mod 2¹²⁸; the XSL-RR output of the new state; the top 53 bits as
# the double): the same numbers as ``rng.random()``, a few times faster than calling it through
# numba's Generator support, which is what other bit generators get. ``uniforms(rng)`` hands the
# state over and writes it back, so the Generator goes on where the kernel stopped.

_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645  # PCG's default 128-bit multiplier, numpy's PCG64
_MASK64 = (1 << 64) - 1


def six_uniforms(stream: Stream) -> tuple[float, float, float, float, float, float]:
    """The next six uniforms on [0, 1) of ``stream`` (a Generator's ``random()``, six times)."""
    # Interpreted, the stream is always the Generator (uniforms() yields it); the compiled
    # overload below takes the uint64 state.
    rng = cast(np.random.Generator, stream)
    return rng.random(), rng.random(), rng.random(), rng.random(), rng.random(), rng.random()


def uniform(stream: Stream) -> float:
    """The next uniform on [0, 1) of ``stream`` (a Generator's ``random()``; compiled, PCG64
    stepped inline as for :func:`six_uniforms`)."""
    return cast(np.random.Generator, stream).random()


@contextmanager
def uniforms(rng: np.random.Generator) -> Iterator[Stream]:
    """The stream the kernels draw from while the block runs: ``rng`` itself, or, compiled and on
    PCG64, its state as a uint64 array, written back to ``rng`` when the block ends."""
    bit_generator = rng.bit_generator
    if not COMPILED or type(bit_generator) is not np.random.PCG64:
        yield rng
        return
    state = bit_generator.state
    words = np.array([state["state"]["state"] >> 64, state["state"]["state"] & _MASK64,
                      state["state"]["inc"] >> 64, state["state"]["inc"] & _MASK64], dtype=np.uint64)
    try:
        yield words
    finally:
        state["state"]["state"] = (int(words[0]) << 64) | int(words[1])
        bit_generator.state = state


def _register_uniforms(numba: Any) -> None:  # the numba module, imported by the caller
    """The compiled ``six_uniforms``: PCG64 stepped inline on a uint64 state array, or the
    Generator's ``random()`` through numba for other bit generators."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload

    M_HI, M_LO = np.uint64(_MULTIPLIER >> 64), np.uint64(_MULTIPLIER & _MASK64)
    S11, S58, S64, U63 = np.uint64(11), np.uint64(58), np.uint64(64), np.uint64(63)
    TWO_M53 = 1.0 / 9007199254740992.0

    @intrinsic
    def high_product(typingctx: Any, a: Any, b: Any) -> Any:  # numba's typing and LLVM objects
        """The high 64 bits of the 128-bit product of two uint64 (one LLVM i128 multiply)."""
        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            wide = ir.IntType(128)
            product = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
            return builder.trunc(builder.lshr(product, ir.Constant(wide, 64)), ir.IntType(64))
        return types.uint64(types.uint64, types.uint64), codegen

    @numba.njit(inline="always")
    def pcg64_step(hi: np.uint64, lo: np.uint64, inc_hi: np.uint64,
                   inc_lo: np.uint64) -> tuple[np.uint64, np.uint64, float]:
        """(hi, lo)·M + inc mod 2¹²⁸, and the double of its XSL-RR output: (hi, lo, u)."""
        low = lo * M_LO
        high = high_product(lo, M_LO) + hi * M_LO + lo * M_HI  # type: ignore[call-arg]  # @intrinsic drops typingctx
        new_lo = low + inc_lo
        new_hi = high + inc_hi + np.uint64(new_lo < low)
        value = new_hi ^ new_lo
        rotation = new_hi >> S58
        value = (value >> rotation) | (value << ((S64 - rotation) & U63))
        return new_hi, new_lo, np.float64(value >> S11) * TWO_M53

    # numba requires the implementations' parameters to match the typing function's, annotations
    # included: every ``stream`` here is ``Any`` (the typing function sees a numba type, the
    # implementations the array or the Generator).
    @overload(six_uniforms, inline="always")
    def six_uniforms_overload(stream: Any) -> Callable[..., Any]:
        if isinstance(stream, types.Array):
            def pcg64(stream: Any) -> tuple[float, float, float, float, float, float]:
                hi, lo, inc_hi, inc_lo = stream[0], stream[1], stream[2], stream[3]
                hi, lo, u0 = pcg64_step(hi, lo, inc_hi, inc_lo)
                hi, lo, u1 = pcg64_step(hi, lo, inc_hi, inc_lo)
                hi, lo, u2 = pcg64_step(hi, lo, inc_hi, inc_lo)
                hi, lo, u3 = pcg64_step(hi, lo, inc_hi, inc_lo)
                hi, lo, u4 = pcg64_step(hi, lo, inc_hi, inc_lo)
                hi, lo, u5 = pcg64_step(hi, lo, inc_hi, inc_lo)
                stream[0], stream[1] = hi, lo
                return u0, u1, u2, u3, u4, u5
            return pcg64

        def generator(stream: Any) -> tuple[float, float, float, float, float, float]:
            return stream.random(), stream.random(), stream.random(), stream.random(), stream.random(), stream.random()
        return generator

    @overload(uniform, inline="always")
    def uniform_overload(stream: Any) -> Callable[..., Any]:
        if isinstance(stream, types.Array):
            def pcg64(stream: Any) -> float:
                hi, lo, u = pcg64_step(stream[0], stream[1], stream[2], stream[3])
                stream[0], stream[1] = hi, lo
                return u
            return pcg64

        def generator(stream: Any) -> float:
            return stream.random()
        return generator


@kernel(inline=True)
def _bisect_right(a: Flat, lo: int, hi: int, x: float) -> int:
    """The number of entries of the sorted a[lo:hi] that are ≤ x (``bisect.bisect_right``), by a
    linear scan: the rows searched here are short (actions, next states) and end in +inf."""
    j = lo
    while j < hi and a[j] <= x:
        j += 1
    return j - lo


@kernel(inline=True)
def _logit_cdf(logits: Flat, state: int, n_actions: int, out: Flat, offset: int) -> None:
    """The CDF of the policy ∝ exp(logits[state·A : state·A + A]) into out[offset : offset + A]:
    weights exp(x − max), cumulated; entries from the first at the total on are +inf (so an action
    whose weight underflowed to 0 after the last positive one is never drawn)."""
    start = state * n_actions
    top = logits[start]
    for a in range(1, n_actions):
        if logits[start + a] > top:
            top = logits[start + a]
    total = 0.0
    for a in range(n_actions):
        total += math.exp(logits[start + a] - top)
        out[offset + a] = total
    last = n_actions - 1
    for a in range(n_actions):
        if out[offset + a] >= total:
            last = a
            break
    for a in range(n_actions):
        out[offset + a] = out[offset + a] / total if a < last else math.inf


@kernel(inline=True)
def transition(cdf: Flat, logits: Flat, from_logits: bool, scratch: Flat, n_actions: int, next_states: Flat,
               next_cdf: Flat, width: int, terminal: Flat, terminal_offset: int, rho_cdf: Flat, n_states: int,
               uniform_restart: bool, epsilon: float, state: int, rng: Stream) -> tuple[int, int, int, bool, int]:
    """One transition of Algorithms 2.2 and 2.3 from six uniforms u_explore, u_action, u_policy,
    u_next, u_target, u_restart, drawn in that order from ``rng`` (a ``numpy.random.Generator``:
    compiled code draws from its stream exactly as ``rng.random()`` does):

    - a = ⌊u_action·|𝒜|⌋ (explore) if u_explore < ε, else a ∼ π(·|s) from u_policy;
    - s′ ∼ P(·|s, a) from u_next; a′ ∼ π(·|s′) from u_target (the TD target's action);
    - if s′ is absorbing for the task (Qⁱ_π(s′, ·) = 0: ``terminal[terminal_offset + s′]``), the
      trajectory continues at the restart state drawn from u_restart (uniform if
      ``uniform_restart``, else s ∼ ρ), otherwise at s′.

    Sampling is by inverse CDF, as ``bisect_right`` counts: π's CDF rows are ``cdf[s·A : s·A + A]``
    or, with ``from_logits``, made from ``logits`` (:func:`_logit_cdf`) into ``scratch``; P's are
    ``next_cdf[(s·A + a)·W : …]`` over ``next_states``. Returns (a, s′, a′, absorbed, next state).
    """
    u_explore, u_action, u_policy, u_next, u_target, u_restart = six_uniforms(rng)
    if u_explore < epsilon:
        action = min(int(u_action * n_actions), n_actions - 1)
    elif from_logits:
        _logit_cdf(logits, state, n_actions, scratch, 0)
        action = _bisect_right(scratch, 0, n_actions, u_policy)
    else:
        action = _bisect_right(cdf, state * n_actions, state * n_actions + n_actions, u_policy)
    row = (state * n_actions + action) * width
    nxt = next_states[row + _bisect_right(next_cdf, row, row + width, u_next)]
    if from_logits:
        _logit_cdf(logits, nxt, n_actions, scratch, 0)
        target = _bisect_right(scratch, 0, n_actions, u_target)
    else:
        target = _bisect_right(cdf, nxt * n_actions, nxt * n_actions + n_actions, u_target)
    if not terminal[terminal_offset + nxt]:
        return action, nxt, target, False, nxt
    if uniform_restart:
        return action, nxt, target, True, min(int(u_restart * n_states), n_states - 1)
    return action, nxt, target, True, _bisect_right(rho_cdf, 0, n_states, u_restart)


@kernel
def td_chains(q: Flat, visits: Flat, steps: Flat, reward: Flat, gamma: float, epsilon: float, cdf: Flat,
              n_actions: int, next_states: Flat, next_cdf: Flat, width: int, terminal: Flat, rho_cdf: Flat,
              n_states: int, uniform_restart: bool, states: Flat, rounds: int, stream: Stream,
              most: int) -> tuple[int, int]:
    """Up to ``rounds`` rounds of Algorithm 2.2 on M chains that share one table q (S·A), in place.

    ``states`` (M) are the chains' states. In every round chain 0, 1, …, M − 1 in turn makes one
    transition (:func:`transition`, six uniforms from ``stream``) and updates the table at once,
    Q(s, a) ← Q(s, a) + α(n)·(r + γ·Q(s′, a′) − Q(s, a)) with n the pair's visit count including
    this visit (Q(s′, a′) = 0 where s′ is absorbing): Algorithm 2.2's update, applied to the
    transitions of M interleaved trajectories. With M = 1 it is the algorithm on one trajectory.

    ``steps[n]`` = α(n) for n < len(steps); ``most`` is the largest visit count so far. The
    kernel stops before a round that could need a step beyond the table and returns (rounds done,
    largest visit count), so that the caller can extend the table and go on.
    """
    chains = len(states)
    limit = len(steps) - 1
    for done in range(rounds):
        if most + chains > limit:
            return done, most
        for c in range(chains):
            state = states[c]
            action, nxt, target, absorbed, after = transition(
                cdf, cdf, False, cdf, n_actions, next_states, next_cdf, width, terminal, 0, rho_cdf, n_states,
                uniform_restart, epsilon, state, stream)
            sa = state * n_actions + action
            future = 0.0 if absorbed else q[nxt * n_actions + target]
            n = visits[sa] + 1
            visits[sa] = n
            most = max(most, n)
            q[sa] = q[sa] + steps[n] * (reward[sa] + gamma * future - q[sa])
            states[c] = after
    return rounds, most


@kernel
def actor_critic_steps(first: int, last: int, tasks: Flat, alphas: Flat, critic: Flat, visits: Flat, betas: Flat,
                       rewards: Flat, gamma: float, epsilon: float, log_pi: Flat, scratch: Flat, n_actions: int,
                       next_states: Flat, next_cdf: Flat, width: int, terminal: Flat, n_states: int, rho_cdf: Flat,
                       uniform_restart: bool, state: int, rng: Stream, rebase: int, log_floor: float) -> int:
    """Updates k = first, …, last − 1 of Algorithm 2.3 (:func:`ipmd.actor_critic`), in place.

    ``critic`` and ``rewards`` (N·S·A) hold task i's table at i·S·A, ``visits`` its visit counts,
    ``terminal`` (N·S) its absorbing states; ``log_pi`` (S·A) is log π_k up to a constant per
    state; each update draws its six uniforms from ``rng``. Update k, with i = tasks[k]: a
    transition from π_k (:func:`transition`, π's rows made from the logits); the critic's TD step
    with β(n) = ``betas[n]``; log π_{k+1} = log π_k + α_k·Qⁱ with Qⁱ the critic before this
    update (Eq. 2.4, every state, as printed); every ``rebase`` updates the log-policy is
    normalised per state and floored at ``log_floor``. Returns the trajectory's state after the
    last update.
    """
    pairs = n_states * n_actions
    for k in range(first, last):
        i = tasks[k]
        action, nxt, target, absorbed, after = transition(
            log_pi, log_pi, True, scratch, n_actions, next_states, next_cdf, width, terminal, i * n_states, rho_cdf,
            n_states, uniform_restart, epsilon, state, rng)
        base = i * pairs
        sa = base + state * n_actions + action
        n = visits[sa] + 1
        visits[sa] = n
        future = 0.0 if absorbed else critic[base + nxt * n_actions + target]
        new = critic[sa] + betas[n] * (rewards[sa] + gamma * future - critic[sa])
        alpha = alphas[k]
        for j in range(pairs):
            log_pi[j] = log_pi[j] + alpha * critic[base + j]
        critic[sa] = new
        if (k + 1) % rebase == 0:
            _normalise(log_pi, n_states, n_actions, log_floor)
        state = after
    return state


@kernel
def _normalise(log_pi: Flat, n_states: int, n_actions: int, log_floor: float) -> None:
    """Each state's row of log_pi shifted so that its logsumexp is 0, floored at ``log_floor``."""
    for s in range(n_states):
        start = s * n_actions
        top = log_pi[start]
        for a in range(1, n_actions):
            if log_pi[start + a] > top:
                top = log_pi[start + a]
        total = 0.0
        for a in range(n_actions):
            total += math.exp(log_pi[start + a] - top)
        log_total = math.log(total)
        for a in range(n_actions):
            log_pi[start + a] = max((log_pi[start + a] - top) - log_total, log_floor)


@kernel
def cholesky_count(indptr: Flat, indices: Flat, order: Flat, inverse: Flat, n: int, budget: int, parent: Flat,
                   mark: Flat) -> int:
    """|L| (diagonal included) of the Cholesky factor of a symmetric pattern (CSC ``indptr``,
    ``indices``) under the ordering ``order`` (new position → old index; ``inverse`` its
    inverse), by row subtrees of the elimination tree: row i of L holds the nodes on the paths
    from each k < i with A[i, k] ≠ 0 up the tree to i, and the tree is built as it is walked (a
    node first reached from row i has parent i). O(|L|) work; stops once the count passes
    ``budget``. ``parent`` and ``mark`` are scratch of length n."""
    count = 0
    for i in range(n):
        parent[i] = -1
        mark[i] = i
        count += 1
        old = order[i]
        for position in range(indptr[old], indptr[old + 1]):
            k = inverse[indices[position]]
            if k >= i:
                continue
            while mark[k] != i:
                mark[k] = i
                count += 1
                if parent[k] == -1:
                    parent[k] = i
                k = parent[k]
        if count > budget:
            return count
    return count


@kernel
def gauss_seidel_sweeps(indptr: Flat, indices: Flat, data: Flat, reward: Flat, n_states: int, n_actions: int,
                        gamma: float, v: Flat, greedy: Flat, threshold: float, patience: int,
                        most: int) -> tuple[int, float]:
    """Gauss–Seidel value iteration on one MDP, in place on ``v`` (S): up to ``most`` sweeps of

        V(s) ← maxₐ [r(s, a) + γ Σ_s' P[s, a, s'] V(s')],   for each state s in turn,

    each backup reading the values already updated in its sweep (Puterman 1994, §6.3.3). The
    sweeps alternate in direction, s = 0, 1, …, S − 1 then S − 1, …, 0 (symmetric Gauss–Seidel):
    a value then travels along a whole path of a maze in one sweep, whichever way the path
    runs. P is CSR over rows s·A + a (``indptr``, ``indices``, ``data``), ``reward`` (S·A) flat
    the same way; ``greedy`` (S) receives each state's maximising action of its last backup (the
    lowest on ties).

    Stops after the first sweep whose largest change maxₛ |V_new(s) − V_old(s)| is at most
    ``threshold``, or that ends ``patience`` sweeps in a row in which no state's maximising
    action changed; returns (sweeps done, the last sweep's change). Every sweep, in either
    order, is a γ-contraction of ‖·‖∞ with fixed point V*; what the result certifies is stated
    by the caller (:func:`ipmd.evaluation.exact.optimal_policy`)."""
    change = math.inf
    stable = 0
    for sweep in range(most):
        change = 0.0
        switched = 0
        for i in range(n_states):
            s = i if sweep % 2 == 0 else n_states - 1 - i
            best = -math.inf
            arg = 0
            for a in range(n_actions):
                row = s * n_actions + a
                total = 0.0
                for k in range(indptr[row], indptr[row + 1]):
                    total += data[k] * v[indices[k]]
                value = reward[row] + gamma * total
                if value > best:
                    best = value
                    arg = a
            difference = abs(best - v[s])
            if difference > change:
                change = difference
            v[s] = best
            if greedy[s] != arg:
                greedy[s] = arg
                switched += 1
        stable = stable + 1 if switched == 0 else 0
        if change <= threshold or stable >= patience:
            return sweep + 1, change
    return most, change


@kernel
def rollouts(returns: Flat, alive: Flat, states: Flat, actions: Flat, lengths: Flat, reward: Flat, gamma: float,
             discounted: bool, next_states: Flat, next_cdf: Flat, width: int, pi_cdf: Flat, n_actions: int,
             stream: Stream) -> None:
    """All Monte Carlo rollouts of :func:`ipmd.sampling.monte_carlo_q` to their ends, in place on
    ``returns``; the same operations in the same order as its numpy loop, so the same numbers.

    Rollout i starts at (``states[i]``, ``actions[i]``) and takes ``lengths[i]`` steps; ``alive``
    holds the indices 0, 1, … of all rollouts. Step t of every live rollout, in the order of
    ``alive``: Gᵢ ← Gᵢ + γᵗ r(s, a) if ``discounted`` else Gᵢ + r(s, a) (``reward`` S·A); then for
    each in turn s′ ∼ P(·|s, a) by inverse CDF from one uniform of ``stream``
    (``next_cdf[(s·A + a)·W : …]`` over ``next_states``), then for each in turn a′ ∼ π(·|s′)
    from one uniform (``pi_cdf[s′·A : s′·A + A]``); the rollouts with lengths[i] > t + 1 go on.
    ``alive``, ``states`` and ``actions`` are scratch afterwards."""
    count = len(alive)
    discount = 1.0
    t = 0
    while count > 0:
        for j in range(count):
            sa = states[j] * n_actions + actions[j]
            i = alive[j]
            returns[i] = returns[i] + (discount * reward[sa] if discounted else reward[sa])
            row = sa * width
            states[j] = next_states[row + _bisect_right(next_cdf, row, row + width, uniform(stream))]
        for j in range(count):
            start = states[j] * n_actions
            actions[j] = _bisect_right(pi_cdf, start, start + n_actions, uniform(stream))
        t += 1
        discount *= gamma
        kept = 0
        for j in range(count):
            i = alive[j]
            if lengths[i] > t:
                alive[kept] = i
                states[kept] = states[j]
                actions[kept] = actions[j]
                kept += 1
        count = kept
