# %% [markdown]
# # Beyond the thesis
#
# 1. IPMD against centralised PMD, counting the cost in task Q-evaluations: PMD evaluates all N
#    tasks per iteration, IPMD one.
# 2. Task orders: cyclic against random against shuffled, over 20 seeds.
# 3. A sweep over γ and N: iterations IPMD needs to reach a given error.
#
# All on the thesis mazes (the first N of them for the sweep), exact Q, π₀ uniform, f(π) =
# Σᵢ Vⁱ_π(s₀) as in the thesis' figure.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, gridworld as gw, steps
from ipmd.plotting import fast, save_figure, save_table

mdp = gw.thesis_tasks(0.99)
N = mdp.n_tasks
f_star = ipmd.optimal_objective(mdp)
EVALUATIONS = 600 if fast() else 12_000

# %% [markdown]
# ## 1. IPMD vs centralised PMD per Q-evaluation

# %%
settings = (  # plain data: (label, solver, step)
    ("IPMD, α_k = 2/√(k+τ+1)", "ipmd", steps.theorem(N)),
    ("IPMD, α_k = 1/√(⌊k/N⌋+1) (Appendix A)", "ipmd", steps.thesis_code(N)),
    ("PMD, α_k = 1/√(k+1)", "pmd", steps.thesis_code(1)),
    ("PMD, α_k = 1/γᵏ (Xiao 2022)", "pmd", steps.geometric(1.0, 1 / 0.99)),
)
rows = []
for label, solver, schedule in settings:
    if solver == "ipmd":
        run = ipmd.ipmd(mdp, EVALUATIONS, schedule)
    else:
        run = ipmd.pmd(mdp, EVALUATIONS // N, schedule)
    rows.append(pd.DataFrame({"method": label, "q_evaluations": run.q_evaluations, "error": f_star - run.objective}))
cost = pd.concat(rows, ignore_index=True)
final = cost.groupby("method", sort=False).last()
print(final.to_string())
# the linear-rate PMD beats every sublinear method at equal cost
assert final.loc["PMD, α_k = 1/γᵏ (Xiao 2022)", "error"] < final.error.drop("PMD, α_k = 1/γᵏ (Xiao 2022)").min()
save_table(analysis.thin(cost, "method", 300), "beyond_pmd_vs_ipmd")

# %% [markdown]
# ## 2. Task orders over 20 seeds

# %%
SEEDS = range(5 if fast() else 20)
K = 300 if fast() else 3_000
order_rows = [analysis.run_errors(ipmd.ipmd(mdp, K, steps.theorem(N), order="cyclic"), f_star, "cyclic", 0)]
for order in ("random", "shuffled"):
    for seed in SEEDS:
        order_rows.append(analysis.run_errors(ipmd.ipmd(mdp, K, steps.theorem(N), order=order, seed=seed), f_star, order, seed))
orders = pd.concat(order_rows, ignore_index=True)
bands = analysis.spread(orders)
at_end = bands[bands.x == K].set_index("group")
print(at_end.to_string())
assert (bands["low"] <= bands["median"]).all() and (bands["median"] <= bands["high"]).all()
save_table(analysis.thin(bands, "group", 300), "beyond_orders")

# %% [markdown]
# ## 3. Iterations to reach 1% of the initial error, over γ and N

# %%
SWEEP = tuple({"gamma": g, "n_tasks": n} for g in (0.9, 0.95, 0.99) for n in (1, 2, 3, 6))
CAP = 1_000 if fast() else 10_000
sweep_rows = []
for setting in SWEEP:
    problem = gw.multitask(10, gw.HELL_COORD[: setting["n_tasks"]], gamma=setting["gamma"])
    optimum = ipmd.optimal_objective(problem)
    run = ipmd.ipmd(problem, CAP, steps.theorem(setting["n_tasks"]))
    errors = optimum - run.objective
    target = 0.01 * (optimum - run.objective0)
    sweep_rows.append(setting | {"f_star": optimum, "initial_error": optimum - run.objective0, "target": target,
                                 "iterations": analysis.iterations_to_error(errors, target),
                                 "final_error": errors[-1], "cap": CAP})
sweep = pd.DataFrame(sweep_rows)
print(sweep.to_string(index=False))
save_table(sweep, "beyond_sweep")

# %%
fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
for label, group in cost.groupby("method", sort=False):
    axes[0].semilogy(group.q_evaluations, np.maximum(group.error, 1e-16), label=label)
axes[0].set(xlabel="task Q-evaluations", ylabel="f(π*) − f(π)", title="IPMD vs centralised PMD")
axes[0].legend(fontsize=7)
for group, colour in (("cyclic", "k"), ("random", "#2F5597"), ("shuffled", "#C55A11")):
    band = bands[bands.group == group]
    axes[1].loglog(band.x, band["median"], color=colour, label=f"{group} (median)" if group != "cyclic" else group)
    if group != "cyclic":
        axes[1].fill_between(band.x, band["low"], band["high"], color=colour, alpha=0.2, lw=0)
axes[1].set(xlabel="iteration k", ylabel="f(π*) − f(π_k)", title=f"orders, {len(SEEDS)} seeds (10–90% band)")
axes[1].legend(fontsize=7)
for n, group in sweep.groupby("n_tasks"):
    axes[2].plot(group.gamma, group.iterations, "o-", label=f"N = {n}")
axes[2].set(xlabel="γ", ylabel="iterations to 1% of the initial error", yscale="log", title="sweep over γ and N")
axes[2].legend(fontsize=7)
fig.tight_layout()
save_figure(fig, "beyond_the_thesis")
