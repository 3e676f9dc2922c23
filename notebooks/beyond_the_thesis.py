# %% [markdown]
# # Beyond the thesis
#
# 1. IPMD against centralised PMD, counting the cost in task Q-evaluations: PMD evaluates all N
#    tasks per iteration, IPMD one.
# 2. Task orders: cyclic against random against shuffled, over 20 seeds: the interquartile mean
#    (IQM) over the seeds with its 95% percentile-bootstrap confidence interval (Agarwal et al.,
#    NeurIPS 2021; `analysis.interval_bands`).
# 3. A sweep over γ and N: iterations IPMD needs to reach a given error.
#
# All on the thesis mazes (the first N of them for the sweep), exact Q, π₀ uniform, f(π) =
# Σᵢ Vⁱ_π(s₀) as in the thesis' figure.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, steps
from ipmd import gridworld as gw
from ipmd.outputs import (
    check_certificates,
    check_sweep_certificates,
    fast,
    record_settings,
    save_figure,
    save_table,
    series_styles,
)
from ipmd.problems.specs import parse_task_spec

mdp = gw.thesis_tasks(0.99)
N = mdp.n_tasks
f_star = ipmd.optimal_objective(mdp)
EVALUATIONS = 600 if fast() else 12_000
record_settings(tasks="thesis", gamma=0.99, q_evaluations=EVALUATIONS)

# %% [markdown]
# ## 1. IPMD vs centralised PMD per Q-evaluation

# %%
settings = (  # plain data: (label, solver, step)
    ("IPMD, α_k = 2/√(k+τ+1)", "ipmd", steps.theorem(N)),
    ("IPMD, α_k = 1/√(⌊k/N⌋+1) (Appendix A)", "ipmd", steps.thesis_code(N)),
    ("PMD, α_k = 1/√(k+1)", "pmd", steps.thesis_code(1)),
    ("PMD, α_k = 1/γᵏ (Xiao 2022)", "pmd", steps.geometric(1.0, 1 / 0.99)),
)
rows, certified = [], []  # certified: 0 ≤ error ≤ C(π_k) at every iterate of every run (check_certificates)
for label, solver, schedule in settings:
    if solver == "ipmd":
        run = ipmd.ipmd(mdp, EVALUATIONS, schedule, certify=True)
    else:
        run = ipmd.pmd(mdp, EVALUATIONS // N, schedule, certify=True)
    rows.append(pd.DataFrame({"method": label, "q_evaluations": run.q_evaluations, "error": f_star - run.objective}))
    certified.append(check_certificates(label, f_star - run.objective, run.certificate, optimum=f_star))
cost = pd.concat(rows, ignore_index=True)
final = cost.groupby("method", sort=False).last()
print(final.to_string())
# the linear-rate PMD beats every sublinear method at equal cost
assert final.loc["PMD, α_k = 1/γᵏ (Xiao 2022)", "error"] < final.error.drop("PMD, α_k = 1/γᵏ (Xiao 2022)").min()
save_table(analysis.thin(cost, "method", 300), "beyond_pmd_vs_ipmd")

# %% [markdown]
# ## 2. Task orders over 20 seeds
#
# The experiment is a sweep spec, `sweeps/orders.toml`, run by `ipmd.experiments.sweep` on every
# core; finished runs are kept in `paper_figures/.sweeps/`, so re-executing this notebook for a
# change to a plot runs no experiment.

# %%
from ipmd import experiments

# (the fast setting, a smoke test, certifies gamma_n's runs below but not these)
results, orders_runs, orders_spec = experiments.notebook_sweep("orders", fast(), fast_seeds=5, iterations=300,
                                                               **({"certify": False} if fast() else {}))
if not fast():
    certified.append(check_sweep_certificates("sweep orders", results, orders_runs))
K = orders_spec["solver"]["iterations"]
orders = results.rename(columns={"order": "group", "k": "x"})[["group", "seed", "x", "error"]]
SEEDS = sorted(orders.seed.unique())
BOOTSTRAP_SEED = 0  # seeds the bootstrap resampling of the seeds
ks = np.sort(orders.x.unique())
drawn = ks[analysis.log_spaced(ks.size, 300)]  # the intervals at about 300 log-spaced k, the last included
bands = analysis.interval_bands(orders[orders.x.isin(drawn)], seed=BOOTSTRAP_SEED)
record_settings(orders_bootstrap={"statistic": "iqm", "confidence": 0.95, "reps": analysis.BOOTSTRAP_REPS,
                                  "seed": BOOTSTRAP_SEED})
at_end = bands[bands.x == K].set_index("group")
print(at_end.to_string())
assert (bands["ci_low"] <= bands["iqm"]).all() and (bands["iqm"] <= bands["ci_high"]).all()
# docs/figures.md: at k = K the cyclic order's error lies within the other orders' 95% CIs
for group in ("random", "shuffled"):
    assert at_end.loc[group, "ci_low"] <= at_end.loc["cyclic", "iqm"] <= at_end.loc[group, "ci_high"], group
save_table(bands, "beyond_orders")

# %% [markdown]
# ## 3. Iterations to reach 1% of the initial error, over γ and N
#
# Also a sweep, `sweeps/gamma_n.toml`: the first N thesis mazes, cyclic order.

# %%
results, runs, gamma_n_spec = experiments.notebook_sweep("gamma_n", fast(), iterations=300)
certified.append(check_sweep_certificates("sweep gamma_n", results, runs))
CAP = gamma_n_spec["solver"]["iterations"]
sweep_rows = []
for run in runs.itertuples():
    errors = results[results.run == run.run].sort_values("k").error.to_numpy()
    initial = run.optimum - run.objective0
    target = 0.01 * initial
    sweep_rows.append({"gamma": run.gamma, "n_tasks": parse_task_spec(run.tasks).parameters["n"], "f_star": run.optimum,
                       "initial_error": initial, "target": target,
                       "iterations": analysis.iterations_to_error(errors, target), "final_error": errors[-1],
                       "cap": CAP})
sweep = pd.DataFrame(sweep_rows).sort_values(["gamma", "n_tasks"]).reset_index(drop=True)
print(sweep.to_string(index=False))
save_table(sweep, "beyond_sweep")

# %% [markdown]
# ## What the runs prove about themselves
#
# Every run above records the reach certificate C(π_k) ≥ f(π*) − f(π_k) (docs/theory.md,
# C1–C8; the sweeps with `certify = true`): 0 ≤ error ≤ C(π_k) asserted at every recorded
# iterate, and certificate/error.

# %%
certified = pd.DataFrame(certified)
print(certified[["run", "iterates", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "beyond_certificates")

# %%
fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
methods = cost.groupby("method", sort=False)
for (label, group), style in zip(methods, series_styles(len(methods))):
    axes[0].semilogy(group.q_evaluations, np.maximum(group.error, 1e-16), label=label, **style)
axes[0].set(xlabel="task Q-evaluations", ylabel="f(π*) − f(π) (floor 10⁻¹⁶)",
            title=f"IPMD vs centralised PMD, thesis mazes, N = {N}, γ = 0.99")
axes[0].legend(fontsize=7)
for group, style in zip(("cyclic", "random", "shuffled"), series_styles(3)):
    band = bands[bands.group == group]
    axes[1].loglog(band.x, band["iqm"], label=group if group == "cyclic" else f"{group} (IQM, 95% CI)", **style)
    if group != "cyclic":  # the cyclic order draws no random numbers: every seed gives the same run
        axes[1].fill_between(band.x, band["ci_low"], band["ci_high"], color=style["color"], alpha=0.2, lw=0)
axes[1].set(xlabel="iteration k", ylabel="f(π*) − f(π_k)",
            title=f"orders, N = {N}, γ = 0.99, {len(SEEDS)} seeds (IQM, 95% CI)")
axes[1].legend(fontsize=7)
n_values = sweep.groupby("n_tasks")
for (n, group), style in zip(n_values, series_styles(len(n_values))):
    axes[2].plot(group.gamma, group.iterations, marker="o", label=f"N = {n}", **style)
axes[2].set(xlabel="γ", ylabel="iterations to 1% of the initial error", yscale="log", title="sweep over γ and N")
axes[2].legend(fontsize=7)
fig.tight_layout()
save_figure(fig, "beyond_the_thesis")
