# %% [markdown]
# # Scaling: how IPMD's cost grows with S, N, τ and 1/(1 − γ)
#
# The thesis' claims are about growth: the bound of Theorem 3.6 grows with the number of tasks
# N, the window τ of Assumption 1 and the horizon 1/(1 − γ), and says nothing of the number of
# states S. At 100 states none of this can be measured. Here exact IPMD (Algorithm 3.1, the
# theorem's step α_k = 2/√(k+τ+1)) runs on random mazes with the thesis' semantics
# (`gridworld.random_mazes`, density 0.15, ±1 rewards) from S = 10² to 10⁶ states, N = 1 to
# 100 tasks, block orders with τ = N to 16N, and 1/(1 − γ) = 5 to 200. The 10⁶-state maze
# (`sweeps/scaling_million.toml`, one maze) runs 200 iterations, the smaller ones 1,000: at
# 10⁶ states the 0.1% target lies beyond the run's end.
#
# The objective weighs every state equally (ρ uniform, `rho=uniform`): with the thesis' ρ on
# the start state and γ = 0.9, only the few hundred states near the start would matter and a
# 10⁶-state maze would be a 100-state one in disguise. Each replicate is a new maze.
#
# Measured: the iterations after which the error f(π*) − f(π_k) stays below 1% and 0.1% of
# its initial value, and the time per iteration. Against them, the iterations each form of
# the bound promises for the same targets (`bounds.first_k_below`, with gap0 the measured
# initial error and D0 = ln 4, π* deterministic and π₀ uniform), and log-log slopes of both.
#
# The runs are sweeps (`sweeps/scaling_*.toml`): together they take hours (the 10⁴-state runs
# minutes each, the 10⁶ one over an hour), so they run outside `make figures` and their tables are
# committed in `sweeps/scaling_*/`; this notebook plots them. `make test` runs a small variant of
# every sweep instead.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ipmd import bounds, experiments
from ipmd.outputs import PALETTE, fast, save_figure, save_table
from ipmd.problems.specs import parse_task_spec

TARGETS = (0.01, 0.001)
FORMS = ("theorem_3_6", "corrected", "repaired")  # as printed, the proof mended, the proven repair
D0 = float(np.log(4))  # E_ρ[KL(π*‖π₀)] for a deterministic π* and the uniform π₀ on 4 actions


def maze(side: int, tasks: int | str, seed: str = "{seed}") -> str:
    return f"maze:side={side},tasks={tasks},seed={seed},rho=uniform"


def parameters(tasks: str) -> dict:
    """side, tasks, … of a `maze:KEY=VALUE,…` problem string, typed."""
    return parse_task_spec(tasks).parameters


def load(name: str, dimension: str, **small) -> tuple[pd.DataFrame, pd.DataFrame]:
    results, runs, _ = experiments.committed_sweep(name, fast(), **small)
    assert (runs.status == "ok").all()
    assert (results.error > -1e-9).all(), "nothing beats π*"
    runs = runs.assign(dimension=dimension, n_states=[int(parameters(t)["side"]) ** 2 for t in runs.tasks],
                       n_tasks=[int(parameters(t)["tasks"]) for t in runs.tasks])
    return results, runs


SMALL = dict(fast_seeds=2)
size_results, size_runs = load(
    "scaling_size", "S", **SMALL, fast_problem={"tasks": [maze(4, 2), maze(8, 2)]}, iterations=300)
million_results, million_runs = load("scaling_million", "S", **SMALL, fast_problem={"tasks": maze(12, 2, "1")},
                                     iterations=60)
_, task_runs = load("scaling_tasks", "N", **SMALL, fast_problem={"tasks": [maze(4, n) for n in (1, 2, 4)]},
                    iterations=500)
_, tau_runs = load("scaling_tau", "τ", **SMALL, fast_problem={"tasks": maze(4, 6)}, tau=[6, 12], iterations=500)
_, gamma_runs = load("scaling_gamma", "1/(1−γ)", **SMALL, fast_problem={"tasks": maze(4, 6), "gamma": [0.8, 0.9]},
                     iterations=500)

# %% [markdown]
# ## 1. The iterations each bound form promises
#
# For every run: the smallest k at which the form's right-hand side falls to the run's target
# (rewards in [−1, 1]). The thesis' forms take τ from Assumption 1: N for cyclic order, and
# 2τ − 2τ/N + 1 for a block order of block length τ (a task drawn first in one block and last
# in the next waits that long). `repaired` takes the block length. The theorem is stated for
# the objective under ρ*, π*'s stationary distribution, on which these episodic mazes make f
# constant (the goal absorbs), so these numbers show how the bound's shape scales, not a
# certified prediction for the ρ-uniform objective.

# %%
runs = pd.concat([size_runs, million_runs, task_runs, tau_runs, gamma_runs], ignore_index=True)
runs["initial_error"] = runs.optimum - runs.objective0
runs["block"] = np.where(runs.order == "block", runs.tau, runs.n_tasks).astype(int)
runs["window"] = np.where(runs.order == "block", 2 * runs.block - 2 * runs.block // runs.n_tasks + 1,
                          runs.n_tasks).astype(int)
runs["horizon"] = 1 / (1 - runs.gamma)
runs["seconds_per_iteration"] = runs.solver_time / runs.iterations
runs["x"] = [{"S": r.n_states, "N": r.n_tasks, "τ": r.block, "1/(1−γ)": r.horizon}[r.dimension]
             for r in runs.itertuples()]
for target in TARGETS:
    for form in FORMS:
        promised = []
        for r in runs.itertuples():
            tau, order = ((r.block, "block" if r.order == "block" else "cyclic") if form == "repaired"
                          else (r.window, "cyclic"))
            k = bounds.first_k_below(form, target * r.initial_error, r.n_tasks, tau, r.gamma, r.initial_error, D0,
                                     r_min=-1.0, r_max=1.0, order=order)
            promised.append(np.nan if k is None else float(k))
        runs[f"{form}_k_to_{target:g}"] = promised

# every measured count is at most the run's length, and reaching 0.1% comes no earlier than 1%
reached = runs.dropna(subset=["k_to_0.01", "k_to_0.001"])
assert (reached["k_to_0.01"] <= reached["k_to_0.001"]).all()
assert (runs[["k_to_0.01", "k_to_0.001"]].max(axis=1).fillna(0) <= runs.iterations).all()

# %% [markdown]
# ## 2. Medians per setting, and log-log slopes
#
# A setting's median counts a run that never reached the target as +∞, so the median is finite
# only when at least half its runs reached it. Slopes are least-squares fits of log(median)
# against log(x) over the settings with a finite median.


# %%
def median(values: pd.Series) -> float:
    value = np.median(values.fillna(np.inf).to_numpy())
    return float(value) if np.isfinite(value) else np.nan


columns = ["k_to_0.01", "k_to_0.001", "seconds_per_iteration"] + [
    f"{form}_k_to_{t:g}" for t in TARGETS for form in FORMS]
table = (runs.groupby(["dimension", "x"], sort=False)
         .agg(runs=("run", "size"), n_states=("n_states", "first"), n_tasks=("n_tasks", "first"),
              block=("block", "first"), gamma=("gamma", "first"), iterations=("iterations", "first"),
              reached_0_01=("k_to_0.01", lambda v: int(v.notna().sum())),
              reached_0_001=("k_to_0.001", lambda v: int(v.notna().sum())),
              initial_error=("initial_error", "median"),
              **{column: (column, median) for column in columns})
         .reset_index())
print(table[["dimension", "x", "runs", "reached_0_01", "k_to_0.01", "reached_0_001", "k_to_0.001",
             "seconds_per_iteration", "repaired_k_to_0.01"]].to_string(index=False))
save_table(table, "scaling")


def slope(frame: pd.DataFrame, column: str) -> tuple[float, int]:
    finite = frame[np.isfinite(frame[column])]
    if len(finite) < 2:
        return np.nan, len(finite)
    return float(np.polyfit(np.log(finite.x.astype(float)), np.log(finite[column]), 1)[0]), len(finite)


QUANTITIES = {"k_to_0.01": "measured iterations to 1%", "k_to_0.001": "measured iterations to 0.1%",
              "seconds_per_iteration": "measured seconds per iteration"}
QUANTITIES.update({f"{form}_k_to_{t:g}": f"{form}: promised iterations to {t:.1%}".replace(".0%", "%")
                   for t in TARGETS for form in FORMS})
rows = []
for dimension, frame in table.groupby("dimension", sort=False):
    for column, quantity in QUANTITIES.items():
        if dimension != "S" and column == "seconds_per_iteration":
            continue
        value, points = slope(frame, column)
        rows.append({"dimension": dimension, "quantity": quantity, "column": column, "slope": value, "points": points})
exponents = pd.DataFrame(rows)
print(exponents.pivot(index="quantity", columns="dimension", values="slope").to_string(float_format="%.2f"))
save_table(exponents, "scaling_exponents")

# %% [markdown]
# ## 3. The error against k, up to 10⁶ states

# %%
curves = []
for results, frame in ((size_results, size_runs), (million_results, million_runs)):
    merged = results.merge(frame[["run", "n_states", "optimum", "objective0"]], on="run")
    merged["relative_error"] = merged.error / (merged.optimum - merged.objective0)
    curves.append(merged.groupby(["n_states", "k"]).relative_error.median().reset_index())
curves = pd.concat(curves, ignore_index=True)
largest = curves[curves.n_states == curves.n_states.max()].sort_values("k")
assert largest.relative_error.iloc[-1] < largest.relative_error.iloc[0] < 1
print(f"S = {int(largest.n_states.iloc[0]):,}: relative error {largest.relative_error.iloc[0]:.3g} after one "
      f"iteration, {largest.relative_error.iloc[-1]:.3g} after {int(largest.k.iloc[-1])}")
save_table(curves, "scaling_curves")

# %%
def fixed(frame: pd.DataFrame, skip: tuple = ()) -> str:
    """The parameters a panel holds fixed, as 'S = 100, N = 6, γ = 0.9' (those with one value in ``frame``)."""
    names = {"n_states": "S", "n_tasks": "N", "block": "τ", "gamma": "γ"}
    return ", ".join(f"{symbol} = {frame[column].iloc[0]:,g}" for column, symbol in names.items()
                     if column not in skip and frame[column].nunique() == 1)


blue, vermillion, green, purple, orange = PALETTE[:5]  # Okabe–Ito
fig, axes = plt.subplots(2, 3, figsize=(16, 8.8))
by_size = table[table.dimension == "S"]
ax = axes[0, 0]
# the curves of the larger mazes nearly coincide: each is drawn thinner and on top of the one before
widths = (("-", 3.2), ("--", 2.4), ("-.", 1.9), (":", 1.7), ("-", 0.9))
assert curves.n_states.nunique() <= len(widths), "more maze sizes than styles"
for i, ((n_states, group), color, (ls, lw)) in enumerate(zip(curves.groupby("n_states"), PALETTE, widths,
                                                             strict=False)):
    ax.loglog(group.k, np.maximum(group.relative_error, 1e-16), color=color, ls=ls, lw=lw, zorder=2 + i,
              label=f"S = {n_states:,}")
for target, ls in zip(TARGETS, (":", "-.")):
    ax.axhline(target, color="0.6", lw=0.8, ls=ls, label=f"target {target:.1%}".replace(".0%", "%"))
ax.set(xlabel="iteration k", ylabel="(f* − f(π_k)) / (f* − f(π₀)), median",
       title=f"error against k ({fixed(by_size, skip=('n_states',))})")
ax.legend(fontsize=7)
ax = axes[0, 1]
for column, style, color in (("k_to_0.01", "o-", blue), ("k_to_0.001", "s--", vermillion)):
    ax.loglog(by_size.x, by_size[column], style, color=color, label=QUANTITIES[column])
ax.set(xlabel="states S", ylabel="iterations", title=f"iterations against S ({fixed(by_size)})")
ax.legend(fontsize=7)
ax = axes[0, 2]
ax.loglog(by_size.x, by_size.seconds_per_iteration, "o-", color=blue, label=QUANTITIES["seconds_per_iteration"])
ax.set(xlabel="states S", ylabel="seconds per exact iteration (one core)",
       title=f"cost per iteration ({fixed(by_size)})")
ax.legend(fontsize=7)
for ax, dimension in zip(axes[1], ("N", "τ", "1/(1−γ)")):
    frame = table[table.dimension == dimension]
    for column, style, color in (("k_to_0.01", "o-", blue), ("k_to_0.001", "s-", vermillion),
                                 ("theorem_3_6_k_to_0.01", "^:", green), ("corrected_k_to_0.01", "v:", purple),
                                 ("repaired_k_to_0.01", "d--", orange)):
        values = frame[column] / frame[column].iloc[0]  # relative to the smallest setting
        ax.loglog(frame.x, values, style, color=color, label=QUANTITIES[column])
    ax.set(xlabel=dimension, ylabel="iterations ÷ iterations at the smallest setting",
           title=f"iterations against {dimension} ({fixed(frame)})")
    ax.legend(fontsize=6)
fig.suptitle("Exact IPMD (Algorithm 3.1, α_k = 2/√(k+τ+1)) on random mazes, ρ uniform: medians over the "
             "replicates (a new maze each); τ = N for cyclic order", fontsize=11)
fig.tight_layout()
save_figure(fig, "scaling")
