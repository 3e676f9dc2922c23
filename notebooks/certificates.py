# %% [markdown]
# # Certificates: what a run can prove about itself without f*
#
# 1. **The bound, the certificate and the truth together**, along one run: the error
#    f(π*) − f(π_k), the reach certificate C(π_k) (`ipmd.theory.certificate`: one optimal-control
#    solve on the advantages of π_k, derived in docs/theory.md, C1–C8), the looser advantage gap
#    max A/(1 − γ) (`theory.advantage_gap`) and the repaired bound of Theorem 3.6
#    (`bounds.repaired_from_steps`), which knows only the problem's constants. Asserted at every
#    iterate: 0 ≤ error ≤ certificate ≤ advantage gap.
# 2. **The stopping rule**: `tol=ε` stops at the first iterate whose certificate is ≤ ε; the
#    true error there is ≤ ε, asserted.
# 3. **The local linear rate** (docs/theorem_3_6.md §9, `ipmd.bounds.local_rate`): on GARNETs
#    with unique optimal actions, the error at every block end from the entry block b₀ on is at
#    most the proven tail, and the measured exponent against the proven (1 − κ)mΔ.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import bounds, steps, theory
from ipmd import gridworld as gw
from ipmd.outputs import PALETTE, check_certificates, fast, record_settings, save_figure, save_table, series_styles

thesis = gw.thesis_tasks(0.99)
N = thesis.n_tasks
K = 120 if fast() else 600
record_settings(tasks="thesis", gamma=0.99, iterations=K, step="theorem", order="cyclic")

# %% [markdown]
# ## 1. The bound, the certificate and the truth

# %%
run = ipmd.ipmd(thesis, K, steps.theorem(N), keep_policies=True, certify=True)
f_star = ipmd.optimal_objective(thesis)
error = f_star - run.objective
certificate = run.certificate
gap = np.array([theory.advantage_gap(thesis, pi) for pi in run.policies[1:]])
r_min, r_max = theory.reward_interval(thesis)
D0 = bounds.problem_terms(thesis, weighting="start")[1]
repaired = bounds.repaired_from_steps(N, N, 0.99, run.steps, D0, r_min=r_min, r_max=r_max)
check_certificates("thesis mazes, Theorem 3.6's step", error, certificate, optimum=f_star)  # 0 ≤ error ≤ C (C1–C8)
assert np.all(certificate <= gap * (1 + 1e-12) + 1e-12)  # and never above the advantage gap
ends = np.arange(1, repaired.size + 1) * N  # the block ends τ, 2τ, … (τ = N, cyclic)
best = np.minimum.accumulate(error[ends - 1])
assert np.all(best <= repaired)
along = pd.DataFrame({"k": run.q_evaluations, "error": error, "certificate": certificate, "advantage gap": gap})
along["certificate / error"] = certificate / error
along["advantage gap / certificate"] = gap / certificate
bound_rows = pd.DataFrame({"k": ends, "repaired bound": repaired, "best error at block ends": best})
ratios = along[["certificate / error", "advantage gap / certificate"]].describe(percentiles=[0.5]).T
print(ratios[["min", "50%", "max"]].to_string())
print(f"repaired bound at k = {ends[-1]}: {repaired[-1]:.3g}, against an error of {error[ends[-1] - 1]:.3g}")

# %% [markdown]
# ## 2. Stopping when the certificate says so
#
# With the constant step α = 1 (the theorem's step is still far from small errors at these
# budgets) and `tol` = 1, 0.1, 0.01: where each run stopped, what it certified and its true
# error.

# %%
TOLS = (1.0,) if fast() else (1.0, 0.1, 0.01)
MAX_ITERATIONS = 600 if fast() else 4000
record_settings(stops={"step": 1.0, "tols": list(TOLS), "max_iterations": MAX_ITERATIONS})
stop_rows = []
for tol in TOLS:
    stopped = ipmd.ipmd(thesis, MAX_ITERATIONS, 1.0, tol=tol)
    true_error = f_star - stopped.objective[-1]
    stop_rows.append({"tol": tol, "stopped at k": stopped.iterations, "certificate": stopped.certificate[-1],
                      "true error": true_error})
    assert stopped.iterations < MAX_ITERATIONS and stopped.certificate[-1] <= tol  # it stopped on the rule
    assert true_error <= tol  # and the rule is proven: the true error is within tol
stops = pd.DataFrame(stop_rows)
print(stops.to_string(index=False))

# %% [markdown]
# ## 3. The local linear rate
#
# GARNETs with 4 states, 3 actions, 2 successors and 2 tasks at γ = 0.7 (unique optimal
# actions, a gap Δ > 0 in the summed Q*), cyclic order (blocks of τ = N = 2), constant α = 1,
# κ = 0.5. A GARNET whose gap Δ is small enters the regime late or not within the run (seed 2,
# Δ = 0.005: nothing is guaranteed there, and the table says so). The measured exponent is the
# slope of −ln e_{bτ} against Σα over the guaranteed blocks where e is above 10⁻¹¹ (below that
# f* − f is rounding).

# %%
SEEDS = (0, 1, 2, 3)
RATE_K = 600
record_settings(local_rate={"garnet": [4, 3, 2, 2], "gamma": 0.7, "seeds": list(SEEDS), "step": 1.0,
                            "iterations": RATE_K, "kappa": 0.5})
def tail_check(seed, mdp, run):
    """The local rate of ``run`` (κ = 0.5) against its errors at block ends: the table's row, and
    the guaranteed blocks' step sums, errors and bounds (None if the run never enters). Asserts
    that no error from the entry block on exceeds the proven tail, and that the exponent fitted
    where e > 10⁻¹¹ (below that f* − f is rounding; at least 3 such blocks) is at least the
    proven one."""
    rate = bounds.local_rate(mdp, run, kappa=0.5)
    row = {"seed": seed, "gap": rate.gap, "entry block": np.nan, "error at entry": np.nan,
           "proven exponent": rate.rate, "measured exponent": np.nan, "m·gap": rate.tau // mdp.n_tasks * rate.gap,
           "largest error / bound": np.nan}
    if rate.entry_block is None:  # the condition never held within the run: nothing is guaranteed
        return row, None
    block_errors = ipmd.optimal_objective(mdp) - np.concatenate([[run.objective0], run.objective])[::rate.tau]
    guaranteed = np.arange(rate.entry_block, rate.last_block + 1)
    assert np.all(block_errors[guaranteed] <= rate.tail_bound[guaranteed]), seed  # never above the proven tail
    step_sums = np.concatenate([[0.0], np.cumsum(rate.steps)])
    fitted = guaranteed[block_errors[guaranteed] > 1e-11]
    row.update({"entry block": rate.entry_block, "error at entry": block_errors[rate.entry_block]})
    if fitted.size > 2:  # enough measurable errors for a slope
        measured = float(-np.polyfit(step_sums[fitted], np.log(block_errors[fitted]), 1)[0])
        assert measured >= rate.rate, seed  # at least the proven exponent
        row.update({"measured exponent": measured,
                    "largest error / bound": float(np.max(block_errors[fitted] / rate.tail_bound[fitted]))})
    curve = pd.DataFrame({"seed": seed, "step sum": step_sums[guaranteed], "error": block_errors[guaranteed],
                          "bound": rate.tail_bound[guaranteed]})
    return row, curve


rate_rows, rate_curves = [], []
for seed in SEEDS:
    garnet = ipmd.generators.garnet(4, 3, 2, 2, seed=seed, gamma=0.7)
    row, curve = tail_check(seed, garnet, ipmd.ipmd(garnet, RATE_K, 1.0, keep_policies=True))
    rate_rows.append(row)
    if curve is not None:
        rate_curves.append(curve)
rates = pd.DataFrame(rate_rows)
rate_curves = pd.concat(rate_curves, ignore_index=True)
print(rates.to_string(index=False))
# seed 2's gap is 0.005: its condition needs a margin it does not reach within 300 blocks
assert rates["entry block"].notna().sum() >= 3

# %% [markdown]
# **Random mazes with unique optimal actions.** 4×4 `gridworld.random_mazes` (obstacle density
# 0.3, slip 0.1, γ = 0.7, N = 2, cyclic), kept only if no state where actions differ has tied
# summed optimal Q (`local_rate.optimal_sets`): the seeds of 0–199 that qualify. Deterministic
# grid moves make ties common (most seeds have some), and the condition charges the
# within-block fall 2cτα with c = ΔR/(2(1 − γ)), so a small constant step α = 0.1 enters sooner
# (in errors) than α = 1, which enters only at rounding level. Every qualifying seed is run; a
# seed whose gap Δ is small does not enter within the run, and the table says so.

# %%
from ipmd.theory.local_rate import optimal_sets

MAZE_SEEDS = range(60) if fast() else range(200)
MAZE_K, MAZE_ALPHA = (600, 0.1) if fast() else (6000, 0.1)
record_settings(local_rate_mazes={"side": 4, "n_tasks": 2, "density": 0.3, "slip": 0.1, "gamma": 0.7,
                                  "seeds scanned": [MAZE_SEEDS.start, MAZE_SEEDS.stop], "step": MAZE_ALPHA,
                                  "iterations": MAZE_K, "kappa": 0.5})


def maze(seed):
    return ipmd.gridworld.random_mazes(4, 2, density=0.3, seed=seed, slip=0.1, gamma=0.7)


def unique_optimal_actions(mdp) -> bool:
    sets = optimal_sets(mdp)
    return not np.any((sets.optimal.sum(axis=1) > 1) & sets.differ)


qualifying = [seed for seed in MAZE_SEEDS if unique_optimal_actions(maze(seed))]
print(f"{len(qualifying)} of {len(MAZE_SEEDS)} seeds have unique optimal actions: {qualifying}")
maze_rates = pd.DataFrame([tail_check(seed, maze(seed), ipmd.ipmd(maze(seed), MAZE_K, MAZE_ALPHA,
                                                                  keep_policies=True))[0] for seed in qualifying])
print(maze_rates.to_string(index=False))
if not fast():  # the seeds with the larger gaps enter and give a slope within the 6,000 iterations
    assert maze_rates["measured exponent"].notna().sum() >= 3

# %% [markdown]
# ## The figure

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
ax = axes[0]
styles = series_styles(4)
ax.loglog(along.k, np.maximum(along.error, 1e-16), label="error f(π*) − f(π_k)", **styles[0])
ax.loglog(along.k, along.certificate, label="reach certificate C(π_k)", **styles[1])
ax.loglog(along.k, along["advantage gap"], label="advantage gap max A/(1 − γ)", **styles[2])
ax.loglog(bound_rows.k, bound_rows["repaired bound"], label="repaired bound (best block end)", **styles[3])
ax.set_xlabel("iteration k")
ax.set_ylabel("f(π*) − f(π_k) and its bounds")
ax.set_title("thesis mazes, γ = 0.99, α_k = 2/√(k+τ+1)", fontsize=9)
ax.legend(fontsize=7)
ax = axes[1]
for index, (seed, line) in enumerate(rate_curves.groupby("seed")):
    measurable = line[line.error > 1e-13]  # below that, f* − f is rounding
    ax.semilogy(measurable["step sum"], measurable.error, label=f"GARNET seed {seed}: error (where > 10⁻¹³)",
                color=PALETTE[index], ls="-")
    ax.semilogy(line["step sum"], line.bound, label=f"GARNET seed {seed}: proven tail", color=PALETTE[index], ls="--")
ax.set_xlabel("Σ α over the blocks (from b = 0)")
ax.set_ylabel("error at block ends")
ax.set_title("the local linear rate, from the entry block b₀ on (κ = 0.5)", fontsize=9)
ax.legend(fontsize=7)
fig.tight_layout()
save_figure(fig, "certificates")
save_table(along, "certificates_run")
save_table(bound_rows, "certificates_bound")
save_table(stops, "certificates_stops")
save_table(rates, "certificates_local_rate")
save_table(maze_rates, "certificates_local_rate_mazes")
