"""Benchmark of ``ipmd.sampling.monte_carlo_q`` (issue 33) against a minimal compiled rollout
written here, in this process. Run with ``make bench``.

The reference does what the estimator does, as plainly as numba allows: the same lengths
(geometric, drawn by numpy first), the same inverse-CDF tables of P and π, one rollout after
the other with its state in registers and numba's own generator for the uniforms. ipmd's
estimator keeps numpy's stream and its order of draws (every live rollout's next state, then
every one's next action, step by step), so that a seed gives the same Q with numba or without;
its numpy loop (the path without numba, and the only one before issue 33) is timed beside it.
Target (issue 33): ipmd at least 1/1.2 of the reference's transitions per second.

Thesis task 0 (γ = 0.99, S = 100, A = 4), 4 × 10⁶ transitions, the uniform policy and a random
(Dirichlet) one; medians of ``REPEAT`` rounds, the columns in turn within a round.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import statistics
import time

import numba
import numpy as np

import ipmd
from ipmd import gridworld, sampling
from ipmd.sampling import estimators

REPEAT = 7
BUDGET = 4_000_000


@numba.njit(cache=True)
def reference_rollouts(lengths, reward, next_states, next_cdf, width, pi_cdf, n_pairs, n_actions, seed):
    """Q by rollouts of the given lengths from every (s, a) in turn: undiscounted sums of rewards,
    next states and actions by inverse CDF (linear scans) from numba's generator."""
    np.random.seed(seed)
    totals = np.zeros(n_pairs)
    for i in range(lengths.size):
        sa = i % n_pairs
        state, action = sa // n_actions, sa % n_actions
        total = 0.0
        for _ in range(lengths[i]):
            row = state * n_actions + action
            total += reward[row]
            u = np.random.random()
            j = row * width
            while next_cdf[j] <= u:
                j += 1
            state = next_states[j]
            u = np.random.random()
            k = state * n_actions
            while pi_cdf[k] <= u:
                k += 1
            action = k - state * n_actions
        totals[sa] += total
    return totals


def reference(mdp: ipmd.MultiTaskMDP, pi: np.ndarray, seed: int) -> int:
    """The reference estimate at ``BUDGET`` (the same number of rollouts as ipmd's): transitions."""
    pairs = mdp.n_states * mdp.n_actions
    rounds = sampling.monte_carlo_rounds(BUDGET, mdp.gamma, pairs)
    lengths = np.random.default_rng(seed).geometric(1 - mdp.gamma, size=rounds * pairs)
    sampler = estimators._Sampler(mdp)
    totals = reference_rollouts(lengths, np.ascontiguousarray(mdp.R[0]).ravel(),
                                sampler.next_states.astype(np.int64).ravel(), sampler.cdf.ravel(), sampler.width,
                                estimators._cdf(pi).ravel(), pairs, mdp.n_actions, seed)
    assert totals.shape == (pairs,)
    return int(lengths.sum())


def ipmd_estimate(mdp: ipmd.MultiTaskMDP, pi: np.ndarray, seed: int, compiled: bool,
                  budget: int = BUDGET) -> tuple[np.ndarray, int]:
    """``monte_carlo_q`` with its compiled loop or its numpy loop: (Q, transitions)."""
    estimators.COMPILED = compiled  # the estimator's switch between its two loops
    try:
        return sampling.monte_carlo_q(mdp, pi, 0, budget, seed=seed)
    finally:
        estimators.COMPILED = ipmd._core.compiled.COMPILED


def main() -> None:
    if not ipmd._core.compiled.COMPILED:
        print("monte_carlo_q benchmark: numba not in use (IPMD_NO_NUMBA), skipped")
        return
    mdp = gridworld.thesis_tasks()
    policies = {"uniform π": ipmd.uniform_policy(mdp),
                "Dirichlet π": np.random.default_rng(0).dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)}
    for pi in policies.values():  # compile (or load from numba's cache) before the clock starts
        reference(mdp, pi, 0)
        ipmd_estimate(mdp, pi, 0, True)
    same = all(np.array_equal(ipmd_estimate(mdp, pi, 5, True, 400_000)[0], ipmd_estimate(mdp, pi, 5, False, 400_000)[0])
               for pi in policies.values())
    print(f"monte_carlo_q against a minimal compiled rollout (thesis task 0, γ = 0.99, {BUDGET:,} transitions; "
          f"M transitions/s, medians of {REPEAT} in turns); compiled and numpy loops bit-identical: {same}")
    for label, pi in policies.items():
        rates: dict[str, list[float]] = {"compiled": [], "numpy loop": [], "reference": []}
        for seed in range(REPEAT):
            for name in rates:
                started = time.perf_counter()
                if name == "reference":
                    transitions = reference(mdp, pi, seed)
                else:
                    transitions = ipmd_estimate(mdp, pi, seed, name == "compiled")[1]
                rates[name].append(transitions / (time.perf_counter() - started) / 1e6)
        median = {name: statistics.median(values) for name, values in rates.items()}
        ratio = {name: median[name] / median["reference"] for name in ("compiled", "numpy loop")}
        print(f"  {label:<12}: ipmd compiled {median['compiled']:6.2f}, ipmd numpy loop {median['numpy loop']:6.2f}, "
              f"reference {median['reference']:6.2f}; compiled/reference {ratio['compiled']:5.2f} "
              f"(target ≥ {1 / 1.2:.2f}), numpy loop/reference {ratio['numpy loop']:5.2f}")


if __name__ == "__main__":
    main()
