# %% [markdown]
# # Sample complexity: transitions to ε, against ε, N and 1/(1 − γ), and what the bound promises
#
# The thesis' title question. Sample-based IPMD (Algorithm 3.1, step [2] from samples) runs on
# random 10×10 mazes (`gridworld.random_mazes`, 100 states, 4 actions, ±1 rewards), every state
# weighted equally in f (ρ uniform), cyclic order and the theorem's step α_k = 2/√(k + τ + 1),
# with three estimators of Qⁱ_{π_k}: Monte Carlo with geometric-length rollouts (4 rounds per
# estimate), Monte Carlo with rollouts truncated at H = ⌈ln 0.01/ln γ⌉ steps (2 rounds), and TD
# on one trajectory (Algorithm 2.2, ε = 0.1, 20·|𝒮||𝒜|/(1 − γ) transitions per estimate); and
# the actor-critic (Algorithm 2.3, one transition and one mirror step per iteration, ε = 0.3).
# Each replicate is a new maze; 20 replicates per setting.
#
# Measured: T(ε), the transitions sampled until the best iterate's error f(π*) − f(π_k) is
# within ε of its initial value, for ε = 0.3, 0.1, 0.03 (and the transitions after which the
# last iterate stays within it). Medians over the replicates, with 95% bootstrap intervals;
# log-log slopes against 1/ε (N = 2, γ = 0.9), against N (γ = 0.9, ε = 0.1) and against
# 1/(1 − γ) (N = 2, ε = 0.1), each with a bootstrap interval over the replicates. Against them,
# the transitions that `bounds.sample_complexity` proves sufficient (probability ≥ 0.9,
# truncated Monte Carlo, the theorem's step; docs/theorem_3_6.md E8) for the same targets, and
# its slopes. Every sample-based IPMD run is also checked against `bounds.repaired(...,
# q_error=ε)` at the accuracy its estimates had along the run.
#
# The runs are sweeps (`sweeps/samples_*.toml`, 46 minutes with two workers together); they run
# outside `make figures` and their tables are committed in `sweeps/samples_*/`. `make test` runs
# a small variant of every sweep instead.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import NullFormatter

from ipmd import bounds, experiments
from ipmd import gridworld as gw
from ipmd._core.paths import require_repository_root
from ipmd.outputs import PALETTE, fast, save_figure, save_table
from ipmd.problems.specs import parse_task_spec

TARGETS = (0.3, 0.1, 0.03)
METHODS = {"mc": "MC geometric, 4 rounds", "mct": "MC truncated, 2 rounds", "td": "TD (Alg. 2.2)",
           "ac": "actor-critic (Alg. 2.3)"}
COLORS = dict(zip(METHODS.values(), PALETTE))  # Okabe–Ito, colour-blind safe
DELTA = 0.1  # the bound's failure probability
BOOTSTRAP = 200 if fast() else 1000


def parameters(tasks: str) -> dict:
    """side, tasks, … of a `maze:KEY=VALUE,…` problem string, typed."""
    return parse_task_spec(tasks).parameters


def load(method: str, dimension: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A committed sweep; in the fast setting a small variant: 1 maze, 15 iterations (2,000
    transitions for the actor-critic), and only the first two γ or N (the zipped lists cut alike)."""
    name = f"samples_{method}_{dimension}"
    if not fast():
        results, runs, _ = experiments.committed_sweep(name, False)
    else:
        sweeps = require_repository_root("the sample sweeps") / "notebooks" / "sweeps"
        spec = experiments.load_spec(sweeps / f"{name}.toml")
        small = {"iterations": 2_000 if method == "ac" else 15}
        problem = {"gamma": spec["problem"]["gamma"][:2]} if dimension == "gamma" else \
            {"tasks": spec["problem"]["tasks"][:2]}
        if dimension == "gamma" and method != "ac":  # the solver lists zipped with γ
            small = {key: value[:2] for key, value in spec["solver"].items() if isinstance(value, list)}
            small["iterations"] = [15, 15]
        results, runs, _ = experiments.committed_sweep(name, True, fast_seeds=1, fast_problem=problem, **small)
    assert (runs.status == "ok").all()
    assert (results.error > -1e-9).all(), "nothing beats π*"
    runs = runs.assign(method=METHODS[method], dimension=dimension,
                       n_tasks=[int(parameters(t)["tasks"]) for t in runs.tasks],
                       initial=runs.optimum - runs.objective0)
    return results, runs


loaded = {(m, d): load(m, d) for m in METHODS for d in ("gamma", "tasks")}
runs = pd.concat([r for _, r in loaded.values()], ignore_index=True)
print(runs.groupby(["method", "dimension"]).size().to_string())

# %% [markdown]
# ## T(ε): medians and bootstrap intervals

# %%
rng = np.random.default_rng(0)


def median_with_interval(values: np.ndarray) -> tuple[float, float, float]:
    """The median of T over the replicates (a replicate that never reached ε counts as +inf, so
    the median is finite only if more than half reached it) and its 95% bootstrap interval."""
    values = np.where(np.isnan(values), np.inf, values)
    draws = np.median(rng.choice(values, size=(BOOTSTRAP, values.size)), axis=1)
    low, high = np.percentile(draws, 2.5, method="lower"), np.percentile(draws, 97.5, method="higher")
    return float(np.median(values)), float(low), float(high)


def x_of(row) -> float:
    return 1 / (1 - row.gamma) if row.dimension == "gamma" else float(row.n_tasks)


rows = []
for (method, dimension, gamma, n_tasks), group in runs.groupby(["method", "dimension", "gamma", "n_tasks"]):
    for target in TARGETS:
        for kind, column in (("best", f"best_transitions_to_{target:g}"), ("last", f"transitions_to_{target:g}")):
            median, low, high = median_with_interval(group[column].to_numpy(dtype=float))
            rows.append({"method": method, "dimension": dimension, "gamma": gamma, "n_tasks": n_tasks,
                         "horizon": 1 / (1 - gamma), "target": target, "iterate": kind, "replicates": len(group),
                         "reached": int(group[column].notna().sum()), "median": median, "low": low, "high": high,
                         "initial error": float(group.initial.median())})
table = pd.DataFrame(rows)

# %% [markdown]
# ## What the bound promises for the same targets
#
# `bounds.sample_complexity(target = ε·e₀, δ = 0.1, N, τ = N, γ, D0 = ln 4, 100 states,
# 4 actions, r ∈ [−1, 1])` with e₀ the median initial error of the setting; +inf where no
# k ≤ 2⁵²·τ brings the bound down to the target (the bound then promises nothing). D0 = ln 4: π₀ is
# uniform and π* deterministic, so KL(π*‖π₀) = ln 4 at every state, under any weighting (checked
# below on the mazes of one setting with `bounds.problem_terms(weighting="start")`).

# %%
for seed in runs[(runs.dimension == "tasks") & (runs.n_tasks == 2)].seed.unique()[:3]:
    mdp = gw.random_mazes(10, 2, seed=int(seed), gamma=0.9, rho="uniform")
    assert abs(bounds.problem_terms(mdp, weighting="start")[1] - np.log(4)) < 1e-12
D0 = float(np.log(4))
promised = {}
for (dimension, gamma, n_tasks), group in table[table.iterate == "best"].groupby(["dimension", "gamma", "n_tasks"]):
    e0 = group["initial error"].iloc[0]
    for target in TARGETS:
        try:
            result = bounds.sample_complexity(target * e0, DELTA, int(n_tasks), int(n_tasks), gamma, D0, 100, 4,
                                              r_min=-1.0, r_max=1.0, max_blocks=2**52)
            promised[(dimension, gamma, n_tasks, target)] = float(result.transitions)
        except ValueError:  # no k ≤ 2⁵²·τ brings the bound down to the target: it promises nothing
            promised[(dimension, gamma, n_tasks, target)] = np.inf
table["bound"] = [promised[(r.dimension, r.gamma, r.n_tasks, r.target)] for r in table.itertuples()]
save_table(table, "sample_scaling")

# %% [markdown]
# ## Slopes
#
# log T against log(1/ε), log N and log 1/(1 − γ), by least squares over the settings; the
# interval resamples the replicates of every setting (1,000 bootstrap draws) and refits. A slope
# is given only where the median is finite at every point of its line.

# %%
LINES = {"1/ε": ("gamma", lambda t: (t.gamma == 0.9) & (t.n_tasks == 2), "target", lambda x: 1 / x),
         "N": ("tasks", lambda t: t.target == 0.1, "n_tasks", lambda x: x),
         "1/(1 − γ)": ("gamma", lambda t: t.target == 0.1, "horizon", lambda x: x)}


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0]) if np.all(np.isfinite(y)) else np.nan


def line_runs(method, dimension, keep, along):
    """(x, the replicates' T at each x) for one slope's points."""
    points = []
    subset = runs[(runs.method == method) & (runs.dimension == dimension)]
    for (gamma, n_tasks), group in subset.groupby(["gamma", "n_tasks"]):
        for target in TARGETS:
            probe = pd.DataFrame({"gamma": [gamma], "n_tasks": [n_tasks], "target": [target]})
            if not keep(probe).iloc[0]:
                continue
            x = {"target": target, "n_tasks": n_tasks, "horizon": 1 / (1 - gamma)}[along]
            values = group[f"best_transitions_to_{target:g}"].to_numpy(dtype=float)
            points.append((x, np.where(np.isnan(values), np.inf, values)))
    return sorted(points, key=lambda p: p[0])


slopes = []
for name, (dimension, keep, along, transform) in LINES.items():
    for method in METHODS.values():
        points = line_runs(method, dimension, keep, along)
        x = np.array([transform(p[0]) for p in points])
        measured = slope(x, np.array([np.median(p[1]) for p in points]))
        draws = [slope(x, np.array([np.median(rng.choice(p[1], p[1].size)) for p in points]))
                 for _ in range(BOOTSTRAP)]
        finite = np.array([d for d in draws if np.isfinite(d)])
        low, high = (np.percentile(finite, [2.5, 97.5]) if finite.size >= 0.9 * BOOTSTRAP else (np.nan, np.nan))
        slopes.append({"against": name, "method": method, "slope": measured, "low": low, "high": high,
                       "points": len(points)})
    sub = table[(table.iterate == "best") & (table.dimension == dimension) & keep(table)]
    sub = sub.drop_duplicates(["gamma", "n_tasks", "target"]).sort_values(along)
    slopes.append({"against": name, "method": "bound (sample_complexity)",
                   "slope": slope(transform(sub[along].to_numpy()), sub.bound.to_numpy()), "low": np.nan,
                   "high": np.nan, "points": len(sub)})
slopes = pd.DataFrame(slopes)
print(slopes.to_string(index=False))
save_table(slopes, "sample_scaling_slopes")

# %% [markdown]
# ## Every sample-based IPMD run under the bound at its own accuracy
#
# For every recorded k ≥ τ of every run: the best error over the recorded iterates up to k
# (at least the best over all iterates, which is what the bound is about) against
# `bounds.repaired(N, τ = N, γ, k, D0 = ln 4, r ∈ [−1, 1], q_error = ε)` with ε the largest
# ‖Q̂_t − Q_{π_t}‖∞ of the run's estimates up to k (the sweep's `q_error_max`; the bound grows
# with ε). The actor-critic is not checked: its Q̂ is a critic updated at every transition, and
# measuring its error would need an exact Q per transition.

# %%
checks = []
for (key, dimension), (results, runs_of) in loaded.items():
    if key == "ac":
        continue
    merged = results.merge(runs_of[["run", "n_tasks"]], on="run")
    for run, group in merged.groupby("run"):
        group = group.sort_values("k")
        N, gamma = int(group.n_tasks.iloc[0]), float(group.gamma.iloc[0])
        best = np.minimum.accumulate(group.error.to_numpy())
        keep = group.k.to_numpy() >= N
        k, eps, best = group.k.to_numpy()[keep], group.q_error_max.to_numpy()[keep], best[keep]
        bound = np.array([bounds.repaired(N, N, gamma, int(kk), 0.0, D0, r_min=-1.0, r_max=1.0, q_error=float(e))
                          for kk, e in zip(k, eps)])
        trivial = bounds.trivial_bound(N, gamma, 1.0, -1.0)
        checks.append({"method": METHODS[key], "dimension": dimension, "run": run, "N": N, "gamma": gamma,
                       "rows": int(keep.sum()), "held": bool(np.all(best <= bound)),
                       "largest error/bound": float(np.max(best / bound)),
                       "smallest bound/trivial": float(np.min(bound / trivial)),
                       "median q_error": float(np.median(group.q_error))})
checks = pd.DataFrame(checks)
summary_checks = checks.groupby(["method", "dimension"]).agg(
    runs=("run", "size"), held=("held", "all"), largest_ratio=("largest error/bound", "max"),
    smallest_bound_over_trivial=("smallest bound/trivial", "min"), median_q_error=("median q_error", "median"))
print(summary_checks.to_string())
save_table(summary_checks.reset_index(), "sample_scaling_bound")
assert checks.held.all(), checks[~checks.held]

# %% [markdown]
# What the measurement asserts (in the full setting; the README states each): every
# sample-based run stays under the bound at its own accuracy (above, vacuous: the bound exceeds
# the trivial N·ΔR/(1 − γ) in every row); γ = 0.99 reaches every target with every method; the
# four slopes against 1/ε have overlapping intervals and are below half the bound's; every
# method grows sublinearly in N and more slowly than the bound in 1/(1 − γ); at ε = 0.1 the
# estimators rank MC geometric < MC truncated < TD at every setting; the actor-critic needs at
# least five times fewer transitions than any estimator at every point both reach.

# %%
if not fast():
    best = table[table.iterate == "best"]
    at_099 = best[(best.dimension == "gamma") & (best.gamma == 0.99)]
    assert np.isfinite(at_099["median"]).all() and len(at_099) == len(METHODS) * len(TARGETS), at_099
    by = slopes.set_index(["against", "method"])
    measured = [m for m in METHODS.values()]
    assert max(by.loc[("1/ε", m), "low"] for m in measured) <= min(by.loc[("1/ε", m), "high"] for m in measured)
    for against in LINES:
        bound_slope = by.loc[(against, "bound (sample_complexity)"), "slope"]
        assert all(by.loc[(against, m), "slope"] < bound_slope / 2 for m in measured), against
    assert all(by.loc[("N", m), "slope"] < 1 for m in measured)
    assert by.loc[("1/(1 − γ)", METHODS["ac"]), "slope"] < 0  # the actor-critic gets cheaper towards γ = 0.99
    cells = best[best.target == 0.1].pivot_table(index=["dimension", "gamma", "n_tasks"], columns="method",
                                                 values="median")
    assert (cells[METHODS["mc"]] < cells[METHODS["mct"]]).all() and (cells[METHODS["mct"]] < cells[METHODS["td"]]).all()
    every = best.pivot_table(index=["dimension", "gamma", "n_tasks", "target"], columns="method", values="median")
    for name in ("mc", "mct", "td"):
        both = np.isfinite(every[METHODS[name]]) & np.isfinite(every[METHODS["ac"]])
        assert (every[METHODS["ac"]][both] * 5 <= every[METHODS[name]][both]).all(), name

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
for ax, (name, (dimension, keep, along, transform)) in zip(axes, LINES.items()):
    sub = table[(table.iterate == "best") & (table.dimension == dimension) & keep(table)]
    for method, group in sub.groupby("method", sort=False):
        group = group[np.isfinite(group["median"])].sort_values(along)  # points the median replicate reached
        if group.empty:
            continue
        x = transform(group[along].to_numpy())
        upper = np.where(np.isfinite(group.high), group.high - group["median"], 0.0)  # an open interval: no bar
        ax.errorbar(x, group["median"], yerr=[group["median"] - group.low, upper],
                    marker="o", ms=4, capsize=3, color=COLORS[method], label=method)
    bound = sub.drop_duplicates(["gamma", "n_tasks", "target"]).sort_values(along)
    bound = bound[np.isfinite(bound.bound)]  # where the bound promises anything
    twin = ax.twinx()
    if not bound.empty:
        twin.loglog(transform(bound[along].to_numpy()), bound.bound, "k--", lw=1,
                    label="bound (sample_complexity, right axis)")
    twin.set_ylabel("transitions the bound needs", fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = np.unique(transform(sub[along].to_numpy()))
    ax.set_xticks(ticks, [f"{t:.3g}" for t in ticks])
    ax.xaxis.set_minor_formatter(NullFormatter())
    where = {"1/ε": "N = 2, γ = 0.9", "N": "γ = 0.9, ε = 0.1", "1/(1 − γ)": "N = 2, ε = 0.1"}[name]
    ax.set(xlabel=name, ylabel="transitions to ε (median, 95% CI)", title=f"against {name} ({where})")
    if ax is axes[0]:
        handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        ax.legend(handles=handles, fontsize=7, loc="upper left")
fig.suptitle("Sample complexity on random 10×10 mazes: transitions until the best iterate is within ε of its "
             "initial error (20 mazes per point; 12 against N)\ncyclic order, ρ uniform; the three estimators in "
             "sample-based IPMD with the theorem's step α_k = 2/√(k+τ+1); the bound with probability ≥ 0.9",
             fontsize=10)
fig.tight_layout()
save_figure(fig, "sample_scaling")
