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
#    GARNET MDPs of 10⁴ and 10⁵ states. Among the methods, plain IPMD with a constant step:
#    with a cyclic order and a constant α, aggregated IPMD's logits are θ₀ + α Σ_{t<k} min(N, k − t)
#    Q^{i_t}_{π_t} (tested in `tests/test_aggregated.py`), plain IPMD's with step Nα are
#    θ₀ + Nα Σ_{t<k} Q^{i_t}_{π_t}: the memory only ramps the weights of the latest N − 1 Qs. So
#    IPMD with α = 6 = N·1 is the fair partner of aggregated IPMD with α = 1, and both methods'
#    constant steps are also tuned, on a problem not reported (`sweeps/aggregated_tuning.toml`).
# 2. The same constant-step methods under an i.i.d. random order, where the identity fails.
# 3. The linear rate of aggregated IPMD (α = 1) against N, the order and γ.
# 4. With sampled Q (Monte Carlo): error against transitions, IPMD and aggregated IPMD.
#
# Every experiment is a sweep (`sweeps/aggregated_*.toml`); the large ones are committed in
# `sweeps/aggregated_large/`, `sweeps/aggregated_garnet/` (run with GMRES) and, for the
# constant-step lines at 10⁴ states, `sweeps/aggregated_large_constant/` and
# `sweeps/aggregated_garnet_constant/`, and only plotted here.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, experiments, theory
from ipmd.outputs import (
    PALETTE,
    check_certificates,
    check_sweep_certificates,
    fast,
    record_settings,
    save_figure,
    save_table,
)
from ipmd.problems.specs import parse_task_spec

certified = []  # the runs that record C(π_k), checked (check_certificates); tabled at the end
LABELS = {
    ("ipmd", "theorem"): "IPMD, α = 2/√(k+τ+1) (Theorem 3.6)",
    ("ipmd", "thesis"): "IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)",
    ("aggregated_ipmd", "constant:1"): "aggregated IPMD, α = 1",
    ("aggregated_ipmd", "geometric:1,1.001677"): "aggregated IPMD, α = γ^(−k/N)",
    ("pmd", "thesis:1"): "PMD, α = 1/√(k+1)",
    ("pmd", "geometric:1,1.010101"): "PMD, α = γ^(−k) (Xiao 2022)",
    ("adaptive_pmd", "adaptive"): "PMD, adaptive (Johnson et al. 2023)",
    ("federated_npg", "constant:1"): "federated NPG, α = 1",
    ("ipmd", "constant:6"): "IPMD, α = 6 = N·1 (constant)",
    ("ipmd", "constant:1.8"): "IPMD, α = 1.8 = N·0.3 (constant)",
    ("ipmd", "constant:0.6"): "IPMD, α = 0.6 = N·0.1 (constant, tuned)",
    ("aggregated_ipmd", "constant:10"): "aggregated IPMD, α = 10 (tuned)",
    ("aggregated_ipmd", "constant:0.3"): "aggregated IPMD, α = 0.3",
    ("aggregated_ipmd", "constant:0.1"): "aggregated IPMD, α = 0.1",
}
# the constant steps chosen by aggregated_tuning.toml (checked against that sweep below)
TUNED = {"ipmd": "constant:0.6", "aggregated_ipmd": "constant:10"}
# the constant-step lines of §§1–2: aggregated IPMD, its fair partner IPMD with α = Nα, and the tuned steps
CONSTANT = [("aggregated_ipmd", "constant:1"), ("ipmd", "constant:6"), ("aggregated_ipmd", "constant:10"),
            ("ipmd", "constant:0.6")]
RELATIVE = "error relative to the initial error:\n(f* − f(π_k)) / (f* − f(π₀))"
# the window in which linear rates are fitted, as fractions of the initial error
LOW, HIGH = 1e-10, 1e-2


def label(run) -> str:
    name = LABELS[(run.method, run.step)]
    return name + (f", {run.graph}" if run.method == "federated_npg" else "")


def problem(tasks: str) -> str:
    spec = parse_task_spec(tasks)
    if spec.family == "maze":
        side = spec.parameters["side"]
        return f"random maze, S = {side * side:,}" + (", ρ uniform" if spec.parameters.get("rho") == "uniform" else "")
    if spec.family == "garnet":
        return f"GARNET, S = {spec.parameters['states']:,}"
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


# %% [markdown]
# ## 0. The constant steps, chosen on a problem that is not reported
#
# A GARNET MDP of 200 states with seed 1 (the reported one has seed 0), γ = 0.99, cyclic order,
# 3,000 task Q-evaluations; IPMD's constant c and aggregated IPMD's α on a grid matched in the
# effective step (c = N·α), 2.3 decades. Chosen per method: the smallest relative error after
# the 3,000 evaluations. These two steps are then run on every problem below, not re-tuned.

# %%
# (the fast setting, a smoke test, certifies the other sweeps only: here a certificate on the dense
# 200-state GARNET costs about 2.5 updates, 4 ms against 1.6, measured)
tuning_results, tuning_runs, _ = experiments.notebook_sweep("aggregated_tuning", fast(), iterations=60,
                                                            **({"certify": False} if fast() else {}))
if not fast():
    certified.append(check_sweep_certificates("sweep aggregated_tuning", tuning_results, tuning_runs))
tuning = tuning_runs[["method", "step", "optimum", "objective0", "error", "k_to_1e-10"]].copy()
tuning["relative_error"] = tuning.error / (tuning.optimum - tuning.objective0)
tuning["alpha"] = tuning.step.str.partition(":")[2].astype(float)
tuning["effective_step"] = np.where(tuning.method == "aggregated_ipmd", 6, 1) * tuning.alpha
at_600 = tuning_results[tuning_results.k == 600].set_index("run").error  # absent in the fast setting
tuning["relative_error_600"] = (tuning_runs.run.map(at_600) / (tuning.optimum - tuning.objective0)).to_numpy()
tuning = tuning.drop(columns=["optimum", "objective0", "error"]).sort_values(["method", "effective_step"])
print(tuning.to_string(index=False, float_format="%.3g"))
save_table(tuning, "aggregated_tuning")
chosen = tuning.loc[tuning.groupby("method").relative_error.idxmin()].set_index("method").step.to_dict()
print("chosen:", chosen)
if not fast():
    assert chosen == TUNED, f"the tuning sweep now chooses {chosen}: update TUNED and the specs"

# %%
SMALL_METHODS = [300] * 4 + [50] * 5 + [300] * 3
results, runs, _ = experiments.notebook_sweep(
    "aggregated_methods", fast(), fast_problem={"tasks": ["thesis", "maze:side=6,tasks=6,seed=1"]},
    iterations=SMALL_METHODS)
certified.append(check_sweep_certificates("sweep aggregated_methods", results, runs))
large_results, large_runs, _ = experiments.committed_sweep(
    "aggregated_large", fast(), fast_problem={"tasks": ["maze:side=8,tasks=6,seed=1,rho=uniform"]},
    iterations=[60, 60, 10, 10])
garnet_results, garnet_runs, _ = experiments.committed_sweep(
    "aggregated_garnet", fast(), fast_problem={"tasks": ["garnet:states=60,actions=4,branching=5,tasks=6,seed=0"]},
    iterations=[60, 60, 10, 10])
constant_results, constant_runs = [], []
for name, fast_tasks in [("aggregated_large_constant", "maze:side=8,tasks=6,seed=1,rho=uniform"),
                         ("aggregated_garnet_constant", "garnet:states=60,actions=4,branching=5,tasks=6,seed=0")]:
    more_results, more_runs, _ = experiments.committed_sweep(name, fast(), fast_problem={"tasks": fast_tasks},
                                                             iterations=60)
    constant_results.append(more_results)
    constant_runs.append(more_runs)
runs = pd.concat([runs, large_runs, garnet_runs, *constant_runs], ignore_index=True)
curves = pd.concat([curves_of(frame, runs) for frame in [results, large_results, garnet_results, *constant_results]],
                   ignore_index=True)
assert (curves.error > -1e-9).all(), "nothing beats π*"

# %% [markdown]
# ## 1. Every method at equal cost
#
# The table gives, per problem and method, the relative error after the last evaluation and the
# linear rate per task Q-evaluation fitted where the relative error lies in [10⁻¹⁰, 10⁻²]
# (`analysis.linear_rate`; NaN where the error never enters that window), with the
# corresponding factor per pass of N = 6 evaluations. The constant-step lines at 10⁴ states
# come from their own committed sweeps; at 10⁵ states they were not run (an IPMD run there takes
# 7 to 15 minutes on one core).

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
    # at equal cost, aggregated IPMD with α = 1 beats IPMD with the theorem's decaying step
    assert ends[(name, LABELS[("aggregated_ipmd", "constant:1")])] < ends[(name, LABELS[("ipmd", "theorem")])]
# the constant-step lines side by side: relative error at the end, and the factor per pass
print(methods[methods.method.isin([LABELS[key] for key in CONSTANT])]
      .pivot(index="problem", columns="method", values=["relative_error", "factor_per_pass"])
      .to_string(float_format="%.3g"))

# %% [markdown]
# ## 2. The constant steps under an i.i.d. random order
#
# The identity of §1 needs the cyclic order: under an i.i.d. random order a Q stays in the memory
# until its task is drawn again, a random wait, so no constant step of plain IPMD reproduces
# aggregated IPMD's weights. Three seeds per problem, the four small problems of §1, 6,000
# evaluations; the table gives every run, the cyclic run of §1 beside it.

# %%
random_results, random_runs, _ = experiments.notebook_sweep(
    "aggregated_random", fast(), fast_seeds=2, fast_problem={"tasks": ["thesis", "maze:side=6,tasks=6,seed=1"]},
    iterations=300)
certified.append(check_sweep_certificates("sweep aggregated_random", random_results, random_runs))
random_curves = curves_of(random_results, random_runs)
random_rows = []
for (name, method, seed), group in random_curves.groupby(["problem", "label", "seed"], sort=False):
    group = group.sort_values("q_evaluations")
    rate = analysis.linear_rate(group.q_evaluations, group.relative_error, LOW, HIGH)
    random_rows.append({"problem": name, "method": method, "seed": seed,
                        "q_evaluations": int(group.q_evaluations.iloc[-1]),
                        "relative_error": float(group.relative_error.iloc[-1]), "rate": rate,
                        "factor_per_pass": float(np.exp(-6 * rate)),
                        "cyclic_relative_error": float(ends.get((name, method), np.nan)),
                        "cyclic_factor_per_pass": float(methods.set_index(["problem", "method"]).factor_per_pass
                                                        .get((name, method), np.nan))})
random_table = pd.DataFrame(random_rows)
print(random_table.groupby(["problem", "method"])[["relative_error", "factor_per_pass", "cyclic_relative_error",
                                                   "cyclic_factor_per_pass"]].median().to_string(float_format="%.3g"))
save_table(random_table, "aggregated_random")

# %% [markdown]
# ## 3. The linear rate of aggregated IPMD against N, the order and γ
#
# The first N thesis mazes, α = 1, three seeds per random order. The rate is fitted per
# iteration; for comparison, PMD with the same constant step, whose one iteration costs N
# evaluations, fitted per evaluation as well. The per-pass check (`theory.pass_contraction`)
# asks whether each pass of N iterations contracts the error, by the factor the fit says.

# %%
rate_results, rate_runs, _ = experiments.notebook_sweep(
    "aggregated_rates", fast(), fast_seeds=1, fast_problem={"tasks": ["thesis:n=1", "thesis:n=2"], "gamma": [0.9]},
    iterations=400)
certified.append(check_sweep_certificates("sweep aggregated_rates", rate_results, rate_runs))
rate_rows, checks = [], []
for run in rate_runs.itertuples():
    errors = rate_results[rate_results.run == run.run].sort_values("k").error.to_numpy()
    initial = run.optimum - run.objective0
    errors = np.concatenate(([initial], errors))
    N = parse_task_spec(run.tasks).parameters["n"]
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
    run = ipmd.pmd(mdp, 1500 // N if not fast() else 400 // N, 1.0, certify=True)
    record_settings(**{f"pmd_N{N}_gamma{gamma}": {"iterations": run.iterations, **run.settings}})
    certified.append(check_certificates(f"PMD, α = 1, N = {N}, γ = {gamma:g}", f_star - run.objective, run.certificate,
                                        optimum=f_star))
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
# ## 4. Sampled Q: error against transitions
#
# Monte Carlo Q with 8,000 transitions per estimate, thesis mazes, γ = 0.9, ten seeds: IPMD
# with Appendix A's step, aggregated IPMD with three constant steps α and with the tuned α = 10,
# and IPMD with the constant steps Nα of the three (0.6 = N·0.1 is also IPMD's tuned step). The
# memory holds estimates, so the sum is a stale sum of noisy estimates; at equal transitions
# (every method samples 8,000 per iteration).

# %%
sampled_results, sampled_runs, _ = experiments.notebook_sweep("aggregated_sampled", fast(), iterations=30)
certified.append(check_sweep_certificates("sweep aggregated_sampled (Monte Carlo Q)", sampled_results, sampled_runs))
sampled = sampled_results
sampled["group"] = [LABELS[(m, s)] for m, s in zip(sampled.method, sampled.step)]
sampled["x"] = sampled.k  # seeds sample slightly different numbers of transitions: band over k
# Over the seeds: the IQM and its 95% percentile-bootstrap CI (analysis.interval_bands, seed 0), at
# about 200 log-spaced k of each method, the last included.
ks = np.sort(sampled.x.unique())
drawn = sampled[sampled.x.isin(ks[analysis.log_spaced(ks.size, 200)])]
bands = analysis.interval_bands(drawn[["group", "seed", "x", "error"]], seed=0)
bands["transitions"] = bands.merge(drawn.groupby(["group", "x"]).transitions.median().reset_index(),
                                   on=["group", "x"]).transitions.to_numpy()
final = bands[bands.x == bands.groupby("group").x.transform("max")].set_index("group")
print(final.to_string())
save_table(bands, "aggregated_sampled")

# %%
# One style per method, the same in every panel (the sampled panel's groups included): the colour
# is the method's family (Okabe–Ito), the line style its step; solid lines are drawn wide and under
# the others, so a dashed or dotted line that coincides with one (aggregated IPMD with α = 1 and
# IPMD with α = 6 = N·1 nearly do) stays visible on top of it.
BLUE, VERMILLION, GREEN, PURPLE, ORANGE, SKY, BLACK = PALETTE[:7]
METHOD_STYLES = {
    ("ipmd", "theorem"): (BLUE, "-"), ("ipmd", "thesis"): (BLUE, "--"),
    ("ipmd", "constant:6"): (SKY, "--"), ("ipmd", "constant:1.8"): (SKY, "-."), ("ipmd", "constant:0.6"): (SKY, ":"),
    ("aggregated_ipmd", "constant:1"): (VERMILLION, "-"),
    ("aggregated_ipmd", "geometric:1,1.001677"): (VERMILLION, "--"),
    ("aggregated_ipmd", "constant:0.3"): (VERMILLION, "-."), ("aggregated_ipmd", "constant:0.1"): (VERMILLION, ":"),
    ("aggregated_ipmd", "constant:10"): (ORANGE, "-"),
    ("pmd", "thesis:1"): (GREEN, "-"), ("pmd", "geometric:1,1.010101"): (GREEN, "--"),
    ("adaptive_pmd", "adaptive"): (BLACK, "-"),
}
assert set(METHOD_STYLES) | {("federated_npg", "constant:1")} == set(LABELS), "a method without a style"
styles = {LABELS[key]: dict(color=color, ls=ls) for key, (color, ls) in METHOD_STYLES.items()}
for graph, ls in (("ring", "-"), ("complete", "--")):
    styles[f"{LABELS[('federated_npg', 'constant:1')]}, {graph}"] = dict(color=PURPLE, ls=ls)
for style in styles.values():
    style.update(dict(lw=1.8, zorder=2) if style["ls"] == "-" else dict(lw=1.3, zorder=3))
names = list(dict.fromkeys([*curves.label.unique(), *sampled.group.unique()]))
assert set(names) <= set(styles), f"methods without a style: {set(names) - set(styles)}"
assert len({(s["color"], s["ls"]) for s in styles.values()}) == len(styles), "two methods share a style"
FLOOR_RELATIVE = 1e-16  # relative errors below are drawn at the floor

panels = list(curves.problem.unique())
problem_rows = -(-(len(panels) + 1) // 3)  # one panel per problem and the random order's, three to a row
fig, axes = plt.subplots(problem_rows + 1, 3, figsize=(16, 4.2 * (problem_rows + 1)))
for ax, name in zip(axes[:problem_rows].ravel(), panels, strict=False):
    shown = curves[curves.problem == name]
    for method, group in shown.groupby("label", sort=False):
        ax.semilogy(group.q_evaluations, np.maximum(group.relative_error, FLOOR_RELATIVE), label=method,
                    **styles[method])
    gammas = ", ".join(f"{g:g}" for g in sorted(shown.gamma.unique()))
    ax.set(xlabel="task Q-evaluations", ylabel=RELATIVE, title=f"{name}, cyclic order, γ = {gammas}")
ax = axes[:problem_rows].ravel()[len(panels)]
showcase = random_curves.problem.unique()[-1]  # the GARNET of 200 states (the last small problem)
for method in [LABELS[key] for key in CONSTANT]:
    cyclic = curves[(curves.problem == showcase) & (curves.label == method)]
    ax.semilogy(cyclic.q_evaluations, np.maximum(cyclic.relative_error, FLOOR_RELATIVE), label=f"{method}, cyclic",
                **styles[method])
    drawn = random_curves[(random_curves.problem == showcase) & (random_curves.label == method)]
    median = drawn.groupby("q_evaluations").relative_error.median()
    ax.semilogy(median.index, np.maximum(median.to_numpy(), FLOOR_RELATIVE), marker="o", ms=3,
                markevery=max(1, median.size // 12), label=f"{method}, random (median of {drawn.seed.nunique()} seeds)",
                **styles[method] | dict(lw=0.9, zorder=4))
gammas = ", ".join(f"{g:g}" for g in sorted(random_curves.gamma.unique()))
ax.set(xlabel="task Q-evaluations", ylabel=RELATIVE,
       title=f"{showcase}, γ = {gammas}: cyclic, i.i.d. random (circles)")
ax.legend(fontsize=5.5, loc="center right")
for ax in axes[:problem_rows].ravel()[len(panels) + 1:]:
    ax.axis("off")
main = list(curves.label.unique())
fig.legend([plt.Line2D([], [], **styles[method]) for method in main], main, loc="lower center", ncol=4, fontsize=8,
           bbox_to_anchor=(0.5, 1.0), title="method (one style in every panel); N = 6 tasks; relative errors below "
           "10⁻¹⁶ are drawn at 10⁻¹⁶")
# §3: colour is γ, line style and marker the order; the orders' points nearly coincide, so the
# cyclic one is drawn wide and hollow under the others
medians = rates.groupby(["order", "gamma", "n_tasks"]).factor_per_pass.median().reset_index()
ORDER_STYLES = {"cyclic": dict(marker="o", ms=10, mfc="none", ls="-", lw=3, zorder=2),
                "shuffled": dict(marker="s", ms=6, mfc="none", ls="--", lw=1.6, zorder=3),
                "random": dict(marker="^", ms=4, ls=":", lw=1, zorder=4)}
gamma_colors = dict(zip(sorted(medians.gamma.unique()), PALETTE))
ax = axes[-1, 0]
for (order, gamma), group in medians.groupby(["order", "gamma"]):
    ax.plot(group.n_tasks, group.factor_per_pass, color=gamma_colors[gamma], label=f"{order}, γ = {gamma}",
            **ORDER_STYLES[order])
ax.set(xlabel="tasks N", ylabel="error factor per pass of N iterations",
       title="aggregated IPMD, α = 1, thesis mazes: against N")
ax.legend(fontsize=6, ncol=3)
ax = axes[-1, 1]
task_colors = dict(zip(sorted(medians.n_tasks.unique()), PALETTE))
for (order, N), group in medians.groupby(["order", "n_tasks"]):
    ax.semilogx(1 / (1 - group.gamma), group.factor_per_pass, color=task_colors[N], label=f"{order}, N = {N}",
                **ORDER_STYLES[order])
ax.set(xlabel="1/(1 − γ)", ylabel="error factor per pass", title="aggregated IPMD, α = 1: against the horizon")
ax.legend(fontsize=6, ncol=3)
ax = axes[-1, 2]
FLOOR = 1e-12  # the band's lower edge is 0 where a tenth of the seeds found π* exactly: drawn at the floor
for group, band in bands.groupby("group", sort=False):
    ax.semilogy(band.transitions, np.maximum(band["iqm"], FLOOR), label=group, **styles[group])
    ax.fill_between(band.transitions, np.maximum(band["ci_low"], FLOOR), np.maximum(band["ci_high"], FLOOR), alpha=0.06,
                    color=styles[group]["color"], lw=0)
ax.set(xlabel="transitions sampled", ylabel="absolute error f(π*) − f(π_k) (floor 10⁻¹²)",
       title=f"thesis mazes, Monte Carlo Q, γ = {sampled.gamma.iloc[0]:g} (IQM, 95% CI over "
             f"{sampled.seed.nunique()} seeds)")
ax.legend(fontsize=5.5)
fig.tight_layout()
save_figure(fig, "aggregated")

# %% [markdown]
# ## What the runs prove about themselves
#
# Every run here that records the reach certificate C(π_k) ≥ f(π*) − f(π_k) (docs/theory.md,
# C1–C8): 0 ≤ error ≤ C(π_k) asserted at every recorded iterate, and certificate/error.

# %%
certified = pd.DataFrame(certified)
print(certified[["run", "iterates", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "aggregated_certificates")
