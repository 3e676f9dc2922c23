# %% [markdown]
# # Aggregated IPMD against IPMD and the baselines
#
# IPMD (Algorithm 3.1) uses one task's Q per iteration and forgets it. Aggregated IPMD
# (`ipmd.aggregated_ipmd`) remembers the latest Q of every task and steps on their sum, at the
# same cost: one task Q-evaluation per iteration. The thesis' Chapter 5 asks whether variance
# reduction can give IPMD an exponential rate; this is the incremental aggregated gradient
# answer, measured (no rate is proven for it: `docs/aggregated.md`).
#
# 1. Error against task Q-evaluations, every method at equal cost, on the thesis mazes, their
#    continuing variant, a random maze, a GARNET MDP, random mazes of 10⁴ and 10⁵ states and
#    GARNET MDPs of 10⁴ and 10⁵ states.
# 2. The linear rate of aggregated IPMD (α = 1) against N, the order and γ.
# 3. With sampled Q (Monte Carlo): error against transitions, IPMD and aggregated IPMD.
#
# Every experiment is a sweep (`sweeps/aggregated_*.toml`); the large ones are committed in
# `sweeps/aggregated_large/` and `sweeps/aggregated_garnet/` (run with GMRES) and only plotted here.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, experiments, theory
from ipmd.outputs import fast, record_settings, save_figure, save_table

LABELS = {
    ("ipmd", "theorem"): "IPMD, α = 2/√(k+τ+1) (Theorem 3.6)",
    ("ipmd", "thesis"): "IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)",
    ("aggregated_ipmd", "constant:1"): "aggregated IPMD, α = 1",
    ("aggregated_ipmd", "geometric:1,1.001677"): "aggregated IPMD, α = γ^(−k/N)",
    ("pmd", "thesis:1"): "PMD, α = 1/√(k+1)",
    ("pmd", "geometric:1,1.010101"): "PMD, α = γ^(−k) (Xiao 2022)",
    ("adaptive_pmd", "adaptive"): "PMD, adaptive (Johnson et al. 2023)",
    ("federated_npg", "constant:1"): "federated NPG, α = 1",
}
# the window in which linear rates are fitted, as fractions of the initial error
LOW, HIGH = 1e-10, 1e-2


def label(run) -> str:
    name = LABELS[(run.method, run.step)]
    return name + (f", {run.graph}" if run.method == "federated_npg" else "")


def problem(tasks: str) -> str:
    if tasks.startswith("maze:"):
        side = int(dict(item.split("=") for item in tasks[5:].split(","))["side"])
        return f"random maze, S = {side * side:,}" + (", ρ uniform" if "rho=uniform" in tasks else "")
    if tasks.startswith("garnet:"):
        return f"GARNET, S = {int(dict(item.split('=') for item in tasks[7:].split(','))['states']):,}"
    return {"thesis": "thesis mazes", "thesis-continuing": "thesis mazes, continuing"}.get(tasks, tasks)


def curves_of(results: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    merged = results.merge(runs[["run", "optimum", "objective0"]], on="run")
    if "graph" not in merged:
        merged["graph"] = "ring"
    merged["problem"] = merged.tasks.map(problem)
    merged["label"] = [label(r) for r in merged.itertuples()]
    # every problem here has six tasks: PMD-type methods evaluate all six per iteration
    merged["q_evaluations"] = np.where(merged.method.isin(["ipmd", "aggregated_ipmd"]), 1, 6) * merged.k
    merged["relative_error"] = merged.error / (merged.optimum - merged.objective0)
    return merged


SMALL_METHODS = [300] * 4 + [50] * 5
results, runs, _ = experiments.notebook_sweep(
    "aggregated_methods", fast(), fast_problem={"tasks": ["thesis", "maze:side=6,tasks=6,seed=1"]},
    iterations=SMALL_METHODS)
large_results, large_runs, _ = experiments.committed_sweep(
    "aggregated_large", fast(), fast_problem={"tasks": ["maze:side=8,tasks=6,seed=1,rho=uniform"]},
    iterations=[60, 60, 10, 10])
garnet_results, garnet_runs, _ = experiments.committed_sweep(
    "aggregated_garnet", fast(), fast_problem={"tasks": ["garnet:states=60,actions=4,branching=5,tasks=6,seed=0"]},
    iterations=[60, 60, 10, 10])
runs = pd.concat([runs, large_runs, garnet_runs], ignore_index=True)
curves = pd.concat([curves_of(results, runs), curves_of(large_results, runs), curves_of(garnet_results, runs)],
                   ignore_index=True)
assert (curves.error > -1e-9).all(), "nothing beats π*"

# %% [markdown]
# ## 1. Every method at equal cost
#
# The table gives, per problem and method, the relative error after the last evaluation and the
# linear rate per task Q-evaluation fitted where the relative error lies in [10⁻¹⁰, 10⁻²]
# (`analysis.linear_rate`; NaN where the error never enters that window), with the
# corresponding factor per pass of N = 6 evaluations.

# %%
rows = []
for (name, method), group in curves.groupby(["problem", "label"], sort=False):
    group = group.sort_values("q_evaluations")
    rate = analysis.linear_rate(group.q_evaluations, group.relative_error, LOW, HIGH)
    rows.append({"problem": name, "method": method, "q_evaluations": int(group.q_evaluations.iloc[-1]),
                 "relative_error": float(group.relative_error.iloc[-1]), "rate": rate,
                 "factor_per_pass": float(np.exp(-6 * rate))})
methods = pd.DataFrame(rows)
print(methods.pivot(index="method", columns="problem", values="relative_error").to_string(float_format="%.2e"))
save_table(methods, "aggregated_methods")
ends = methods.set_index(["problem", "method"]).relative_error
for name in methods.problem.unique():
    # at equal cost, remembering the other tasks' Q beats forgetting them
    assert ends[(name, LABELS[("aggregated_ipmd", "constant:1")])] < ends[(name, LABELS[("ipmd", "theorem")])]

# %% [markdown]
# ## 2. The linear rate of aggregated IPMD against N, the order and γ
#
# The first N thesis mazes, α = 1, three seeds per random order. The rate is fitted per
# iteration; for comparison, PMD with the same constant step, whose one iteration costs N
# evaluations, fitted per evaluation as well. The per-pass check (`theory.pass_contraction`)
# asks whether each pass of N iterations contracts the error, by the factor the fit says.

# %%
rate_results, rate_runs, _ = experiments.notebook_sweep(
    "aggregated_rates", fast(), fast_seeds=1, fast_problem={"tasks": ["thesis:n=1", "thesis:n=2"], "gamma": [0.9]},
    iterations=400)
rate_rows, checks = [], []
for run in rate_runs.itertuples():
    errors = rate_results[rate_results.run == run.run].sort_values("k").error.to_numpy()
    initial = run.optimum - run.objective0
    errors = np.concatenate(([initial], errors))
    N = int(run.tasks.split("=")[1])
    rate = analysis.linear_rate(np.arange(errors.size), errors / initial, LOW, HIGH)
    rate_rows.append({"n_tasks": N, "gamma": run.gamma, "order": run.order, "seed": run.seed, "rate": rate,
                      "factor_per_pass": np.exp(-N * rate)})
    if np.isfinite(rate) and rate > 0:
        for check in theory.pass_contraction(errors / initial, N, rate, LOW, HIGH, tolerance=0.25):
            checks.append({"n_tasks": N, "gamma": run.gamma, "order": run.order, "seed": run.seed, **check.as_row()})
rates = pd.DataFrame(rate_rows)
pmd_rows = []
for (N, gamma), _ in rates.groupby(["n_tasks", "gamma"]):
    mdp = ipmd.gridworld.multitask(10, ipmd.gridworld.HELL_COORD[:N], gamma=gamma)
    f_star = ipmd.optimal_objective(mdp)
    run = ipmd.pmd(mdp, 1500 // N if not fast() else 400 // N, 1.0)
    record_settings(**{f"pmd_N{N}_gamma{gamma}": {"iterations": run.iterations, **run.settings}})
    errors = (f_star - run.objective_with_start) / (f_star - run.objective0)
    pmd_rows.append({"n_tasks": N, "gamma": gamma, "pmd_rate_per_evaluation":
                     analysis.linear_rate(N * np.arange(errors.size), errors, LOW, HIGH)})
summary = (rates.groupby(["n_tasks", "gamma", "order"]).rate.median().unstack("order")
           .reset_index().merge(pd.DataFrame(pmd_rows), on=["n_tasks", "gamma"]))
print(summary.to_string(index=False, float_format="%.4f"))
save_table(rates, "aggregated_rates")
checks = pd.DataFrame(checks)
save_table(checks, "aggregated_checks")
print(checks.groupby("check").passed.agg(["sum", "size"]).to_string())

# %% [markdown]
# ## 3. Sampled Q: error against transitions
#
# Monte Carlo Q with 8,000 transitions per estimate, thesis mazes, γ = 0.9, ten seeds: IPMD
# with Appendix A's step against aggregated IPMD with three constant steps. The memory holds
# estimates, so the sum is a stale sum of noisy estimates.

# %%
sampled_results, sampled_runs, _ = experiments.notebook_sweep("aggregated_sampled", fast(), iterations=30)
sampled = sampled_results
sampled["group"] = [LABELS[(m, s)] if m == "ipmd" else f"aggregated IPMD, α = {s.partition(':')[2]}"
                    for m, s in zip(sampled.method, sampled.step)]
sampled["x"] = sampled.k  # seeds sample slightly different numbers of transitions: band over k
bands = analysis.spread(sampled[["group", "seed", "x", "error"]])
bands["transitions"] = bands.merge(sampled.groupby(["group", "x"]).transitions.median().reset_index(),
                                   on=["group", "x"]).transitions.to_numpy()
final = bands[bands.x == bands.groupby("group").x.transform("max")].set_index("group")
print(final.to_string())
save_table(analysis.thin(bands, "group", 200), "aggregated_sampled")

# %%
panels = list(curves.problem.unique())
problem_rows = -(-len(panels) // 3)  # one panel per problem, three to a row, then the rates' row
fig, axes = plt.subplots(problem_rows + 1, 3, figsize=(16, 4.2 * (problem_rows + 1)))
colors = {method: f"C{i}" for i, method in enumerate(curves.label.unique())}  # one colour per method in every panel
assert len(colors) <= 10, "more methods than colours in matplotlib's cycle"
for ax, name in zip(axes[:problem_rows].ravel(), panels, strict=False):
    for method, group in curves[curves.problem == name].groupby("label", sort=False):
        ax.semilogy(group.q_evaluations, np.maximum(group.relative_error, 1e-16), label=method, lw=1,
                    color=colors[method])
    ax.set(xlabel="task Q-evaluations", ylabel="relative error", title=name)
for ax in axes[:problem_rows].ravel()[len(panels):]:
    ax.axis("off")
axes[0, 0].legend(fontsize=6)
medians = rates.groupby(["order", "gamma", "n_tasks"]).factor_per_pass.median().reset_index()
ax = axes[-1, 0]
for (order, gamma), group in medians.groupby(["order", "gamma"]):
    ax.plot(group.n_tasks, group.factor_per_pass, "o-", label=f"{order}, γ = {gamma}")
ax.set(xlabel="tasks N", ylabel="error factor per pass of N iterations", title="aggregated IPMD, α = 1: against N")
ax.legend(fontsize=6)
ax = axes[-1, 1]
for (order, N), group in medians.groupby(["order", "n_tasks"]):
    ax.semilogx(1 / (1 - group.gamma), group.factor_per_pass, "o-", label=f"{order}, N = {N}")
ax.set( xlabel="1/(1 − γ)", ylabel="error factor per pass", title="against the horizon")
ax.legend(fontsize=6, ncol=2)
ax = axes[-1, 2]
for group, band in bands.groupby("group", sort=False):
    ax.loglog(band.transitions, band["median"], label=group)
    ax.fill_between(band.transitions, band["low"], band["high"], alpha=0.2)
ax.set(xlabel="transitions sampled", ylabel="f(π*) − f(π_k)", title="Monte Carlo Q, γ = 0.9 (median, 10–90%)")
ax.legend(fontsize=6)
fig.tight_layout()
save_figure(fig, "aggregated")
