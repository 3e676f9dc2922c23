# %% [markdown]
# # Sample complexity: IPMD from samples, and the actor-critic
#
# The thesis' simulation uses exact Q. Here step [2] of Algorithm 3.1 estimates Qⁱ_{π_k} from
# transitions of the same model: Monte Carlo from a generative model (geometric-length rollouts,
# unbiased; or truncated at H steps), or the TD estimator of Algorithm 2.2 on one trajectory.
# The actor-critic of Algorithm 2.3 takes one transition per update. The x-axis is transitions
# sampled; the error is f(π*) − f(π_k) with f = Σᵢ Vⁱ(s₀), evaluated exactly. Over 10 seeds,
# drawn from one master seed by the sweep engine: the interquartile mean (IQM, the mean of the
# middle half of the seeds) with its 95% percentile-bootstrap confidence interval (Agarwal et al.,
# NeurIPS 2021; `analysis.interval_estimate`, 2,000 resamples of the seeds from a fixed seed).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import analysis, bounds, experiments, steps, theory
from ipmd import gridworld as gw
from ipmd.outputs import check_certificates, check_sweep_certificates, fast, save_figure, save_table, series_styles

# Each experiment is a sweep spec under sweeps/ (10 seeds from one master seed), run by
# ipmd.experiments on every core; finished runs are kept in paper_figures/.sweeps/.
SPECS = ("sample_mc_099", "sample_td_099", "sample_mc_09", "sample_mc_truncated_09", "sample_td_09")
TARGET = {0.99: 1.0, 0.9: 0.1}  # the error whose cost in transitions the table reports
BOOTSTRAP_SEED = 0  # seeds every bootstrap resampling of the seeds below


def label(row) -> str:
    budget = f"{int(row.q_budget) // 1000}k/estimate"
    if row.q_estimator == "td":
        return f"TD (Alg. 2.2), {budget}"
    if "horizon" in row.index and pd.notna(row.horizon):
        return f"MC truncated H={int(row.horizon)}, {budget}"
    return f"MC geometric, {budget}"


# %%
parts, optima, iterations_of = [], {}, {}
certified = []  # the runs that record C(π_k), checked (check_certificates); tabled at the end
for name in SPECS:
    results, runs_of, spec = experiments.notebook_sweep(name, fast(), iterations=15)
    certified.append(check_sweep_certificates(f"sweep {name}", results, runs_of))
    labels = runs_of.set_index("run").apply(label, axis=1)
    for run_id, group in results.groupby("run", sort=False):
        run_row = runs_of.set_index("run").loc[run_id]
        optima.setdefault(run_row.gamma, run_row.optimum)
        iterations_of[labels[run_id]] = int(run_row.iterations)
        parts.append(pd.DataFrame({"gamma": run_row.gamma, "method": labels[run_id], "seed": run_row.seed,
                                   "k": group.k.to_numpy(), "samples": group.transitions.to_numpy(),
                                   "error": group.error.to_numpy(), "q_error_max": group.q_error_max.to_numpy()}))
results, runs_of, spec = experiments.notebook_sweep("sample_actor_critic_09", fast(), iterations=2_000)
for _, group in results.groupby("run", sort=False):
    parts.append(pd.DataFrame({"gamma": 0.9, "method": "actor-critic (Alg. 2.3, ε = 0.3)",
                               "seed": group.seed.iloc[0], "k": group.k.to_numpy(),
                               "samples": group.transitions.to_numpy(), "error": group.error.to_numpy()}))
runs = pd.concat(parts, ignore_index=True)
SEEDS = sorted(runs.seed.unique())
assert (runs.error > -1e-9).all()  # nothing beats π*

# %% [markdown]
# Every sample-based IPMD run stays under the repaired bound at its own accuracy
# (docs/theorem_3_6.md §7–8): at every recorded k ≥ τ, the best error so far against
# `bounds.repaired_from_steps` for the runs' step 1/√(⌊k/6⌋ + 1), cyclic order (τ = N = 6),
# rewards in [−1, 1], D0 under π*'s visitation from the start state (`problem_terms(weighting=
# "start")`: ln 4), and ε the largest ‖Q̂_t − Q_{π_t}‖∞ of the run's estimates up to k (the
# bound grows with ε). The actor-critic's critic error is not measured per update, so its runs
# are not checked. The bound is vacuous here: the ratio column says how far above the trivial
# N·ΔR/(1 − γ) it stays.

# %%
bound_rows = []
for gamma, group_gamma in runs[runs.method.str.startswith(("MC", "TD"))].groupby("gamma"):
    mdp = gw.thesis_tasks(gamma)
    D0_start = bounds.problem_terms(mdp, weighting="start")[1]
    assert abs(D0_start - np.log(4)) < 1e-12  # π₀ uniform, π* deterministic
    trivial = bounds.trivial_bound(6, gamma, 1.0, -1.0)
    for (method, seed), group in group_gamma.groupby(["method", "seed"]):
        group = group.sort_values("k")
        K = int(group.k.max())
        schedule = steps.thesis_code(6)(np.arange(K))
        best = np.minimum.accumulate(group.error.to_numpy())
        rows_k = group.k.to_numpy()
        at = np.unique(np.geomspace(6, K, 40).astype(int))  # the recorded k ≥ τ to check (record = "all")
        ratios, over_trivial = [], []
        for k in at:
            i = int(np.searchsorted(rows_k, k))
            assert rows_k[i] == k  # every k is recorded (record = "all")
            bound = bounds.repaired_from_steps(6, 6, gamma, schedule[:k], D0_start, r_min=-1.0, r_max=1.0,
                                               q_error=float(group.q_error_max.iloc[i]))[k // 6 - 1]
            ratios.append(best[i] / bound)
            over_trivial.append(bound / trivial)
        bound_rows.append({"gamma": gamma, "method": method, "seed": seed, "held": max(ratios) <= 1.0,
                           "largest error/bound": max(ratios), "smallest bound/trivial": min(over_trivial)})
bound_checks = pd.DataFrame(bound_rows)
print(bound_checks.groupby(["gamma", "method"]).agg({"largest error/bound": "max", "smallest bound/trivial": "min"})
      .to_string())
assert bound_checks.held.all()

# %%
LONGEST = max(iterations_of.values())
exact = {g: ipmd.ipmd(gw.thesis_tasks(g), LONGEST, steps.thesis_code(6), certify=True) for g in (0.9, 0.99)}
for g, run in exact.items():  # 0 ≤ error ≤ C(π_k) at every iterate (docs/theory.md, C1–C8)
    certified.append(check_certificates(f"exact Q, γ = {g:g}", optima[g] - run.objective, run.certificate,
                                        optimum=optima[g]))
def errors_by_seed(group: pd.DataFrame) -> pd.DataFrame:
    """The errors of one (γ, method) as a (seed, k) table: every seed records every k."""
    table = group.pivot(index="seed", columns="k", values="error")
    assert not table.isna().any().any(), "a seed lacks some k"
    return table


summary = []
for (gamma, method), group in runs.groupby(["gamma", "method"], sort=False):
    errors = errors_by_seed(group).to_numpy()
    curve = analysis.iqm(errors, axis=0)  # the IQM over seeds at every k
    mean_samples = group.groupby("k").samples.mean().to_numpy()
    final = analysis.interval_estimate(errors[:, -1], seed=BOOTSTRAP_SEED)
    usable = curve > 0
    slope = theory.fitted_rate(mean_samples[usable][len(mean_samples) // 3:],
                               curve[usable][len(mean_samples) // 3:]) if usable.sum() > 6 else float("nan")
    target = TARGET[gamma]
    reached = analysis.iterations_to_error(curve, target)
    summary.append({"gamma": gamma, "method": method, "seeds": errors.shape[0],
                    "transitions": float(mean_samples[-1]), "IQM final error": final.estimate,
                    "IQM 95% CI low": final.low, "IQM 95% CI high": final.high,
                    "median final error": float(np.median(errors[:, -1])),
                    "slope of log IQM error vs log transitions (last 2/3)": slope,
                    "exact-Q error at the same k": optima[gamma] - exact[gamma].objective[len(mean_samples) - 1]
                    if method.startswith(("MC", "TD")) else np.nan,
                    "target error": target,
                    "transitions to target (IQM)": float(mean_samples[reached - 1]) if reached else np.nan})
summary = pd.DataFrame(summary)
print(summary.to_string(index=False))
save_table(analysis.thin(runs, ["gamma", "method", "seed"], 150), "sample_complexity_runs")  # log-spaced rows
save_table(summary, "sample_complexity")

# %% [markdown]
# What the measurement asserts: more transitions per estimate buy a lower final error (IQM) for
# the unbiased Monte Carlo estimator (up to 0.01 of seed noise), and at γ = 0.9 Monte Carlo with
# 40k transitions per estimate ends within 0.1 of the exact-Q run at the same iteration.

# %%
by = summary.set_index(["gamma", "method"])["IQM final error"]
assert by[(0.9, "MC geometric, 40k/estimate")] <= by[(0.9, "MC geometric, 8k/estimate")] + 0.01
same_k = summary.set_index(["gamma", "method"])["exact-Q error at the same k"]
assert by[(0.9, "MC geometric, 40k/estimate")] < same_k[(0.9, "MC geometric, 40k/estimate")] + 0.1

# %%
FLOOR = 1e-6  # errors below are drawn at the floor (log axes)
fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=False)
for ax, gamma in zip(axes, (0.9, 0.99)):
    methods = runs[runs.gamma == gamma].groupby("method", sort=False)
    for (method, group), style in zip(methods, series_styles(len(methods))):
        table = errors_by_seed(group)
        drawn = analysis.log_spaced(table.shape[1], 150)  # the bootstrap at 150 log-spaced k of each curve
        band = analysis.interval_estimate(table.to_numpy()[:, drawn], seed=BOOTSTRAP_SEED)
        x = group.groupby("k").samples.mean().to_numpy()[drawn]
        ax.loglog(x, np.maximum(band.estimate, FLOOR), label=method, **style)
        ax.fill_between(x, np.maximum(band.low, FLOOR), np.maximum(band.high, FLOOR), color=style["color"],
                        alpha=0.2, lw=0)
    k_max = int(runs[(runs.gamma == gamma) & runs.method.str.startswith(("MC", "TD"))].k.max())
    ax.axhline(optima[gamma] - exact[gamma].objective[k_max - 1], color="0.3", lw=0.9, ls=(0, (6, 3)),
               label=f"exact-Q IPMD at k = {k_max} (reference)")
    ax.set(xlabel="transitions sampled", ylabel="f(π*) − f(π_k) (IQM, floor 10⁻⁶)",
           title=f"thesis mazes, N = 6, γ = {gamma}: IQM and 95% CI over {len(SEEDS)} seeds")
    ax.legend(fontsize=7)
fig.tight_layout()
save_figure(fig, "sample_complexity")

# %% [markdown]
# ## What the runs prove about themselves
#
# The runs that record the reach certificate C(π_k) ≥ f(π*) − f(π_k) (docs/theory.md, C1–C8,
# computed from the exact Q of each iterate, also where the run learned from samples): 0 ≤ error
# ≤ C(π_k) asserted at every recorded iterate, and certificate/error.

# %%
certified = pd.DataFrame(certified)
print(certified[["run", "iterates", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "sample_complexity_certificates")
