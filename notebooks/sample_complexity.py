# %% [markdown]
# # Sample complexity: IPMD from samples, and the actor-critic
#
# The thesis' simulation uses exact Q. Here step [2] of Algorithm 3.1 estimates Qⁱ_{π_k} from
# transitions of the same model: Monte Carlo from a generative model (geometric-length rollouts,
# unbiased; or truncated at H steps), or the TD estimator of Algorithm 2.2 on one trajectory.
# The actor-critic of Algorithm 2.3 takes one transition per update. The x-axis is transitions
# sampled; the error is f(π*) − f(π_k) with f = Σᵢ Vⁱ(s₀), evaluated exactly. Median and
# 10–90% band over 10 seeds.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, gridworld as gw, steps, theory
from ipmd.plotting import fast, save_figure, save_table

SEEDS = range(2 if fast() else 10)
# Plain data: (γ, label, estimator, options, transitions per Q estimate, IPMD iterations)
SETTINGS = (
    (0.99, "MC geometric, 80k/estimate", "monte_carlo", None, 80_000, 600),
    (0.99, "MC geometric, 320k/estimate", "monte_carlo", None, 320_000, 600),
    (0.99, "TD (Alg. 2.2), 20k/estimate", "td", {"epsilon": 0.1}, 20_000, 300),
    (0.9, "MC geometric, 8k/estimate", "monte_carlo", None, 8_000, 3_000),
    (0.9, "MC geometric, 40k/estimate", "monte_carlo", None, 40_000, 3_000),
    (0.9, "MC truncated H=40, 16k/estimate", "monte_carlo", {"horizon": 40}, 16_000, 3_000),
    (0.9, "TD (Alg. 2.2), 20k/estimate", "td", {"epsilon": 0.1}, 20_000, 1_000),
)
TARGET = {0.99: 1.0, 0.9: 0.1}  # the error whose cost in transitions the table reports
if fast():
    SETTINGS = tuple((g, label, est, opt, budget, 15) for g, label, est, opt, budget, _ in SETTINGS)
ACTOR_CRITIC_ITERATIONS = 2_000 if fast() else 100_000

# %%
rows, optima = [], {}
for gamma, label, estimator, options, budget, iterations in SETTINGS:
    mdp = gw.thesis_tasks(gamma)
    optima.setdefault(gamma, ipmd.optimal_objective(mdp))
    for seed in SEEDS:
        run = ipmd.ipmd(mdp, iterations, steps.thesis_code(mdp.n_tasks), q_estimator=estimator,
                        q_budget=budget, estimator_options=options, seed=seed)
        rows.append(pd.DataFrame({"gamma": gamma, "method": label, "seed": seed, "k": np.arange(1, iterations + 1),
                                  "samples": run.samples, "error": optima[gamma] - run.objective}))
for gamma in (0.9,):
    mdp = gw.thesis_tasks(gamma)
    for seed in SEEDS:
        run = ipmd.actor_critic(mdp, ACTOR_CRITIC_ITERATIONS, steps.constant(0.01), seed=seed, epsilon=0.3)
        keep = np.unique(np.geomspace(1, ACTOR_CRITIC_ITERATIONS, 300).astype(int)) - 1
        rows.append(pd.DataFrame({"gamma": gamma, "method": "actor-critic (Alg. 2.3, ε = 0.3)", "seed": seed,
                                  "k": keep + 1, "samples": run.samples[keep], "error": optima[gamma] - run.objective[keep]}))
runs = pd.concat(rows, ignore_index=True)
assert (runs.error > -1e-9).all()  # nothing beats π*

# %%
LONGEST = max(setting[5] for setting in SETTINGS)
exact = {g: ipmd.ipmd(gw.thesis_tasks(g), LONGEST, steps.thesis_code(6)) for g in (0.9, 0.99)}
summary = []
for (gamma, method), group in runs.groupby(["gamma", "method"], sort=False):
    tidy = group.rename(columns={"method": "group", "k": "x"})
    bands = analysis.spread(tidy)
    mean_samples = group.groupby("k").samples.mean().to_numpy()
    final = bands.iloc[-1]
    usable = bands["median"].to_numpy() > 0
    slope = theory.fitted_rate(mean_samples[usable][len(mean_samples) // 3:], bands["median"].to_numpy()[usable][len(mean_samples) // 3:]) \
        if usable.sum() > 6 else float("nan")
    target = TARGET[gamma]
    reached = analysis.iterations_to_error(bands["median"].to_numpy(), target)
    summary.append({"gamma": gamma, "method": method, "seeds": int(final.seeds),
                    "transitions": float(mean_samples[-1]), "median final error": final["median"],
                    "10%": final["low"], "90%": final["high"],
                    "slope of log error vs log transitions (last 2/3)": slope,
                    "exact-Q error at the same k": optima[gamma] - exact[gamma].objective[len(mean_samples) - 1]
                    if method.startswith(("MC", "TD")) else np.nan,
                    "target error": target,
                    "transitions to target": float(mean_samples[reached - 1]) if reached else np.nan})
summary = pd.DataFrame(summary)
print(summary.to_string(index=False))
save_table(analysis.thin(runs, ["gamma", "method", "seed"], 150), "sample_complexity_runs")  # log-spaced rows
save_table(summary, "sample_complexity")

# %% [markdown]
# What the measurement asserts: more transitions per estimate buy a lower final error for the
# unbiased Monte Carlo estimator (up to 0.01 of seed noise), and at γ = 0.9 Monte Carlo with
# 40k transitions per estimate ends within 0.1 of the exact-Q run at the same iteration.

# %%
by = summary.set_index(["gamma", "method"])["median final error"]
assert by[(0.9, "MC geometric, 40k/estimate")] <= by[(0.9, "MC geometric, 8k/estimate")] + 0.01
same_k = summary.set_index(["gamma", "method"])["exact-Q error at the same k"]
assert by[(0.9, "MC geometric, 40k/estimate")] < same_k[(0.9, "MC geometric, 40k/estimate")] + 0.1

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=False)
for ax, gamma in zip(axes, (0.9, 0.99)):
    for method, group in runs[runs.gamma == gamma].groupby("method", sort=False):
        tidy = group.rename(columns={"method": "group", "k": "x"})
        bands = analysis.spread(tidy)
        x = group.groupby("k").samples.mean().to_numpy()
        line, = ax.loglog(x, np.maximum(bands["median"], 1e-6), label=method)
        ax.fill_between(x, np.maximum(bands["low"], 1e-6), np.maximum(bands["high"], 1e-6), color=line.get_color(), alpha=0.2, lw=0)
    k_max = max(setting[5] for setting in SETTINGS if setting[0] == gamma)
    ax.axhline(optima[gamma] - exact[gamma].objective[k_max - 1], color="k", lw=0.7, ls="--",
               label=f"exact-Q IPMD at k = {k_max}")
    ax.set(xlabel="transitions sampled", ylabel="f(π*) − f(π_k)", title=f"thesis mazes, γ = {gamma}")
    ax.legend(fontsize=7)
fig.tight_layout()
save_figure(fig, "sample_complexity")
