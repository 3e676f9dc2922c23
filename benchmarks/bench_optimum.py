"""Benchmark of the exact optimum (issue 33): ``optimal_objective`` against a minimal numba
Gauss–Seidel value iteration written here, in this process, on one BLAS thread. Run with
``make bench``.

``optimal_objective`` finds π* by compiled Gauss–Seidel sweeps and confirms it by policy
iteration's exact evaluation (:func:`ipmd.evaluation.exact.optimal_policy`), so its cost is the
sweeps plus one or two sparse solves; the reference does the sweeps only, to a tolerance that
makes its f agree with the exact f* to 1e-8 (its ‖V − V*‖∞ ≤ γΔ/(1−γ) ≤ 1e-9). Two references:
the textbook sweep in state order (``forward``) and the alternating one ipmd uses
(``symmetric``). Target (issue 33): ``optimal_objective`` on the 10⁵-state maze within 3× of the
reference, agreeing to 1e-8.

Timings are medians over ``REPEAT`` rounds, every column measured in turn within a round (so a
slow spell of the shared machine hits all alike). ``cold`` is a first call on a freshly built
problem, the solver's choice and symbolic analysis included (what a sweep pays once per
problem); ``warm`` a second call on the same problem. ``IPMD_BENCH_LARGE=1`` adds the 10⁶-state
maze.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import statistics
import time
from collections.abc import Callable

import numba
import numpy as np

import ipmd
from ipmd import generators, gridworld
from ipmd.evaluation import exact

REPEAT = 5


@numba.njit(cache=True)
def reference_value_iteration(indptr, indices, data, reward, n_states, n_actions, gamma, threshold, symmetric):
    """Minimal Gauss–Seidel value iteration from V = 0 until a sweep changes V by at most
    ``threshold``: V and the number of sweeps."""
    v = np.zeros(n_states)
    sweeps = 0
    while True:
        change = 0.0
        for i in range(n_states):
            s = n_states - 1 - i if symmetric and sweeps % 2 == 1 else i
            best = -np.inf
            for a in range(n_actions):
                row = s * n_actions + a
                total = reward[row]
                expected = 0.0
                for k in range(indptr[row], indptr[row + 1]):
                    expected += data[k] * v[indices[k]]
                total += gamma * expected
                if total > best:
                    best = total
            change = max(change, abs(best - v[s]))
            v[s] = best
        sweeps += 1
        if change <= threshold:
            return v, sweeps


def reference(mdp: ipmd.MultiTaskMDP, symmetric: bool) -> tuple[float, int]:
    """f from the reference value iteration (its V within 1e-9 of V*) and its sweeps."""
    P = mdp.P
    gamma = mdp.gamma
    threshold = 1e-9 * (1 - gamma) / gamma
    v, sweeps = reference_value_iteration(P.indptr.astype(np.int64), P.indices.astype(np.int64), P.data,
                                          np.ascontiguousarray(mdp.reward_sum).ravel(), mdp.n_states, mdp.n_actions,
                                          gamma, threshold, symmetric)
    return float(mdp.rho @ v), sweeps


def timed(function: Callable[[], object]) -> tuple[float, object]:
    started = time.perf_counter()
    out = function()
    return time.perf_counter() - started, out


def problems(large: bool) -> list[tuple[str, Callable[[], ipmd.MultiTaskMDP]]]:
    cases: list[tuple[str, Callable[[], ipmd.MultiTaskMDP]]] = []
    sides = (100, 316, 1000) if large else (100, 316)
    for side in sides:
        for gamma in (0.99, 0.9):
            cases.append((f"maze {side}×{side} (S = {side * side:,}), γ = {gamma}",
                          lambda side=side, gamma=gamma: gridworld.random_mazes(side, 6, density=0.05, seed=1,
                                                                               gamma=gamma, rho="uniform")))
    cases.append(("GARNET S = 10,000, branching 5, γ = 0.99",
                  lambda: generators.garnet(10_000, 4, 5, 6, seed=0, gamma=0.99)))
    return cases


def main() -> None:
    large = bool(os.environ.get("IPMD_BENCH_LARGE"))
    tiny = gridworld.random_mazes(4, 1, seed=0)
    reference(tiny, False)  # compile the reference (or load it from numba's cache)
    exact.optimal_objective(tiny)  # and ipmd's kernels
    print(f"optimal_objective against a minimal numba Gauss–Seidel value iteration (6 tasks, ρ uniform; "
          f"medians of {REPEAT}, in turns; one BLAS thread)")
    for name, build in problems(large):
        columns: dict[str, list[float]] = {"cold": [], "warm": [], "forward": [], "symmetric": []}
        repeat = REPEAT if "1000" not in name else 2
        agreement = 0.0
        for _ in range(repeat):
            mdp = build()  # a fresh P: no solver chosen or analysis kept for it yet
            seconds, f_star = timed(lambda mdp=mdp: exact.optimal_objective(mdp))
            columns["cold"].append(seconds)
            columns["warm"].append(timed(lambda mdp=mdp: exact.optimal_objective(mdp))[0])
            sweeps = {}
            for label in ("forward", "symmetric"):
                symmetric = label == "symmetric"
                seconds, (f_ref, sweeps[label]) = timed(lambda mdp=mdp, symmetric=symmetric: reference(mdp, symmetric))
                columns[label].append(seconds)
                agreement = max(agreement, abs(f_ref - f_star))
        median = {key: statistics.median(values) for key, values in columns.items()}
        ratio = {label: median["warm"] / median[label] for label in ("forward", "symmetric")}
        target = "   (target ≤ 3)" if "S = 99,856" in name else ""
        print(f"  {name} (solver {exact.solver_name(mdp)}):\n"
              f"    optimal_objective cold {median['cold'] * 1e3:8.1f} ms, warm {median['warm'] * 1e3:8.1f} ms; "
              f"reference forward {median['forward'] * 1e3:8.1f} ms ({sweeps['forward']} sweeps), symmetric "
              f"{median['symmetric'] * 1e3:8.1f} ms ({sweeps['symmetric']} sweeps)\n"
              f"    warm against forward {ratio['forward']:5.2f}{target}, against symmetric {ratio['symmetric']:5.2f}; "
              f"|f* − f_ref| ≤ {agreement:.1e} (target ≤ 1e-8)")

if __name__ == "__main__":
    main()
