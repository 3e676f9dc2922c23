# %% [markdown]
# # Environments no one here wrote: Gymnasium's toy-text problems
#
# Every other study runs on problems this package generates. Here the problems are Gymnasium's
# FrozenLake-v1 (8×8, slippery), CliffWalking-v1 and Taxi-v4, read exactly from their `P` tables
# by `ipmd.problems.from_gymnasium` (one absorbing state appended for the terminal
# transitions; ρ the environment's own start distribution), each with its own reward and as a
# multi-task family on the same dynamics (`frozenlake_goals`, `cliffwalking_penalties`,
# `taxi_destinations`).
#
# 1. Exact IPMD (Algorithm 3.1) with the step of Theorem 3.6, Appendix A's step, constant steps
#    and a geometrically growing step, against aggregated IPMD, PMD and adaptive PMD, at equal
#    cost in task Q-evaluations. The repaired bound and the lemma checks are asserted on every
#    exact IPMD run they cover.
# 2. **The stall.** The theorem's step stalls on FrozenLake (γ = 0.99) and CliffWalking
#    (γ = 0.95): why, measured, and a step that does not stall, against a tuned constant step.
# 3. Sample-based IPMD driven by the live environments (`ipmd.sampling.env_estimator`), against
#    the same estimators on the model, and IPMD with no model at all (`ipmd.env_ipmd`).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import steps, theory
from ipmd.bounds import problem_terms, repaired_from_steps
from ipmd.evaluation.exact import Evaluator
from ipmd.outputs import check_certificates, fast, record_settings, save_figure, save_table, series_styles
from ipmd.problems import gymnasium as gym_problems

K = 120 if fast() else 3000  # task Q-evaluations of every exact run
K_TAXI = 24 if fast() else 600  # Taxi converges within a few dozen (and costs more per iteration)
PROBLEMS = {  # name -> (problem, task Q-evaluations)
    "FrozenLake 8×8, γ = 0.99": (gym_problems.from_gymnasium("FrozenLake-v1", gamma=0.99, map_name="8x8"), K),
    "CliffWalking, γ = 0.95": (gym_problems.from_gymnasium("CliffWalking-v1", gamma=0.95), K),
    "FrozenLake 8×8 goals (N = 3), γ = 0.99": (gym_problems.frozenlake_goals(gamma=0.99, map_name="8x8"), K),
    "CliffWalking penalties (N = 3), γ = 0.95": (gym_problems.cliffwalking_penalties(gamma=0.95), K),
    "Taxi destinations (N = 4), γ = 0.99": (gym_problems.taxi_destinations(gamma=0.99), K_TAXI),
}
STALLING = ["FrozenLake 8×8, γ = 0.99", "CliffWalking, γ = 0.95"]
CONSTANTS = (1.0, 10.0, 100.0)
TARGETS = (1e-1, 1e-2, 1e-4)  # relative errors (f* − f(π_k)) / (f* − f(π₀))
record_settings(q_evaluations=K, q_evaluations_taxi=K_TAXI, constants=list(CONSTANTS), targets=list(TARGETS),
                problems={name: {"states": mdp.n_states, "actions": mdp.n_actions, "tasks": mdp.n_tasks,
                                 "gamma": mdp.gamma} for name, (mdp, _) in PROBLEMS.items()})

# %% [markdown]
# ## The problems as read
#
# P has one non-zero in a row on CliffWalking and Taxi, three on slippery FrozenLake. Taxi's 501
# states given dense are evaluated in the sparse layout (`ipmd.linsolve.choose_layout`); the
# reason is recorded with the solver choice.

# %%
rows = []
for name, (mdp, _) in PROBLEMS.items():
    evaluator = Evaluator(mdp, mdp.R)
    nonzeros = int(np.count_nonzero(mdp.P)) if isinstance(mdp.P, np.ndarray) else int(mdp.P.nnz)
    rows.append({"problem": name, "states": mdp.n_states, "actions": mdp.n_actions, "tasks": mdp.n_tasks,
                 "gamma": mdp.gamma, "nonzeros per row": nonzeros / (mdp.n_states * mdp.n_actions),
                 "optimum": ipmd.optimal_objective(mdp), "layout": evaluator.layout, "solver": evaluator.solver_name,
                 "reason": evaluator.layout_reason})
problems = pd.DataFrame(rows)
print(problems.drop(columns="reason").to_string(index=False))
assert problems.set_index("problem").loc["Taxi destinations (N = 4), γ = 0.99", "layout"] == "sparse"
save_table(problems, "environments_problems")


# %% [markdown]
# ## 1. Every method at equal cost
#
# Cost is task Q-evaluations: IPMD and aggregated IPMD evaluate one task an iteration, PMD and
# adaptive PMD all N. π₀ is uniform, the order cyclic.

# %%
def methods(N: int, gamma: float, budget: int) -> list[tuple[str, str, object, int]]:
    """(label, solver, step, iterations) of every method at ``budget`` task Q-evaluations."""
    listed = [("IPMD, α = 2/√(k+τ+1) (Theorem 3.6)", "ipmd", steps.theorem(N), budget),
              ("IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)", "ipmd", steps.thesis_code(N), budget)]
    listed += [(f"IPMD, α = {alpha:g}", "ipmd", alpha, budget) for alpha in CONSTANTS]
    listed += [("IPMD, α = γ^(−k/N)", "ipmd", steps.geometric(1.0, (1 / gamma) ** (1 / N)), budget),
               ("aggregated IPMD, α = 1", "aggregated_ipmd", 1.0, budget),
               ("PMD, α = 1/√(k+1)", "pmd", steps.thesis_code(1), budget // N),
               ("PMD, adaptive (Johnson et al. 2023)", "adaptive_pmd", None, budget // N)]
    return listed


def run_method(mdp, solver: str, step, iterations: int, keep: bool = False):
    """The run, with its reach certificates C(π_k) where the method records them (all but adaptive
    PMD; in the fast setting, a smoke test, the theorem step's runs only)."""
    certify = keep or not fast()
    if solver == "ipmd":
        return ipmd.ipmd(mdp, iterations, step, keep_policies=keep, certify=certify)
    if solver == "aggregated_ipmd":
        return ipmd.aggregated_ipmd(mdp, iterations, step, certify=certify)
    if solver == "pmd":
        return ipmd.pmd(mdp, iterations, step, certify=certify)
    return ipmd.baselines.adaptive_pmd(mdp, iterations)


def first_below(relative: np.ndarray, evaluations: np.ndarray, target: float) -> float:
    """The task Q-evaluations from which the relative error stays ≤ target (NaN: never)."""
    above = np.flatnonzero(relative > target)
    if above.size == 0:
        return float(evaluations[0])
    return float(evaluations[above[-1] + 1]) if above[-1] + 1 < relative.size else np.nan


curves, summary, checks, certified = [], [], [], []
for name, (mdp, budget) in PROBLEMS.items():
    f_star = ipmd.optimal_objective(mdp)
    r_min, r_max = theory.reward_interval(mdp)
    D0 = problem_terms(mdp, weighting="start")[1]
    for label, solver, step, iterations in methods(mdp.n_tasks, mdp.gamma, budget):
        # the lemma checks need every iterate: kept for the runs of the theorem's step
        keep = label.endswith("(Theorem 3.6)")
        run = run_method(mdp, solver, step, iterations, keep)
        error = f_star - run.objective
        initial = f_star - run.objective0
        assert np.all(error >= -1e-9 * max(1.0, abs(f_star))), (name, label)  # nothing beats π*
        if run.certificate is not None:  # and 0 ≤ error ≤ C(π_k) at every iterate (docs/theory.md, C1–C8)
            certified.append({"problem": name, **check_certificates(label, error, run.certificate, optimum=f_star)})
        relative = np.maximum(error, 0.0) / initial
        row = {"problem": name, "method": label, "initial error": initial, "final error": error[-1],
               "final relative error": relative[-1]}
        for target in TARGETS:
            row[f"evaluations to {target:g}"] = first_below(relative, run.q_evaluations, target)
        summary.append(row)
        curves.append(pd.DataFrame({"problem": name, "method": label, "q_evaluations": run.q_evaluations,
                                    "relative error": relative}))
        if solver == "ipmd" and np.all(np.diff(run.steps) <= 0):
            # the repaired bound (docs/theorem_3_6.md §7, start weighting) on the best block end,
            # for every non-increasing step: cyclic order, τ = N
            N = mdp.n_tasks
            bound = repaired_from_steps(N, N, mdp.gamma, run.steps, D0, r_min=r_min, r_max=r_max)
            block_ends = error[N - 1::N][: bound.size]
            best = np.minimum.accumulate(block_ends)
            checks.append({"problem": name, "method": label, "check": "repaired bound",
                           "passed": bool(np.all(best <= bound)), "worst ratio": float(np.max(best / bound))})
        if keep:
            frame = theory.lemma_checks(mdp, run, mdp.n_tasks)
            for check in frame.itertuples():
                checks.append({"problem": name, "method": label, "check": check.check, "passed": bool(check.passed),
                               "worst ratio": np.nan})
summary = pd.DataFrame(summary)
curves = pd.concat(curves, ignore_index=True)
checks = pd.DataFrame(checks)
print(summary.drop(columns=["initial error"]).to_string(index=False))
print(checks.groupby("check").passed.agg(["sum", "size"]).to_string())
assert checks.passed.all()
certified = pd.DataFrame(certified)
print(certified[["problem", "run", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "environments_certificates")

# %% [markdown]
# ## 2. The stall
#
# With the theorem's step, FrozenLake's error after K evaluations is still above 10% of the
# initial error, and CliffWalking's stops falling after about a hundred: from k = 100 on it
# moves by less than 10⁻⁶ of itself. The constant steps α = 10 and α = 100 reach 10⁻⁴
# of the initial error on both. Every constant step and the growing step reach 10⁻⁴ of the initial
# error on both.

# %%
by = summary.set_index(["problem", "method"])
THEOREM = "IPMD, α = 2/√(k+τ+1) (Theorem 3.6)"
frozen, cliff = STALLING
assert by.loc[(frozen, THEOREM), "final relative error"] > 0.1
cliff_theorem = curves[(curves.problem == cliff) & (curves.method == THEOREM)]["relative error"].to_numpy()
late = cliff_theorem[99:]
assert np.ptp(late) <= 1e-6 * late[-1] and late[-1] > 1e-3  # flat from k = 100 on, far from 0
if not fast():  # within the full run's K = 3000 evaluations
    for problem in STALLING:
        for alpha in (10.0, 100.0):
            assert np.isfinite(by.loc[(problem, f"IPMD, α = {alpha:g}"), "evaluations to 0.0001"]), (problem, alpha)

# %% [markdown]
# **Two stalls with two causes.** A KL step moves the logits by α_k·Q, so what a step does is
# set by α_k times the advantages A = Q − V of the drawn task, and the theorem's α_k is fixed by
# k alone. Multiplying the step by λ shows which part matters:
#
# - on FrozenLake the rewards are 0 or 1 and the goal is far: the advantages are of order
#   10⁻²–10⁻¹, and α_k·max A is below 0.2 from the first iteration and 4·10⁻⁴ at the last.
#   λ = 10, 100, 1000 each take the error lower: the theorem's step is too small for this problem's scale.
# - on CliffWalking the error curve is **the same for every λ**. The first step meets
#   advantages down to −237 (the cliff's −100, and the walk back) and moves logits by up to
#   α₀·|A| = 336 nats; at the end, the advantages that favour the route are about 1 (a step's
#   cost saved), and they raise those logits by α_k·1 an iteration (0.045 at k = 3000). Both
#   sides scale with λ, so the iterations needed do not: they are set by the decay of
#   α_k = 2/√(k+τ+1) and by the ratio of the two advantage scales, a few hundred. Only a step
#   that does not decay closes that deficit in a number of iterations independent of it.
#
# (The table below gives these products at the first and the last iteration.)

# %%
LAMBDAS = (1.0, 10.0, 100.0, 1000.0)
scale_rows, scale_curves = [], []
for problem in STALLING:
    mdp, budget = PROBLEMS[problem]
    f_star = ipmd.optimal_objective(mdp)
    for lam in LAMBDAS:
        run = ipmd.ipmd(mdp, budget, steps.StepSize(f"{lam:g}·2/sqrt(k+τ+1)",
                                                     lambda k, lam=lam, N=mdp.n_tasks: lam * 2 / np.sqrt(k + N + 1)))
        error = f_star - run.objective
        relative = np.maximum(error, 0) / (f_star - run.objective0)
        scale_rows.append({"problem": problem, "lambda": lam, "relative error at K/10": relative[budget // 10 - 1],
                           "final relative error": relative[-1]})
        scale_curves.append(pd.DataFrame({"problem": problem, "lambda": lam, "q_evaluations": run.q_evaluations,
                                          "relative error": relative}))
scale = pd.DataFrame(scale_rows)
scale_curves = pd.concat(scale_curves, ignore_index=True)
print(scale.to_string(index=False))
frozen_final = scale[scale.problem == frozen]["final relative error"].to_numpy()
assert np.all(np.diff(frozen_final) < 0)  # FrozenLake: every larger λ ends lower
cliff_final = scale[scale.problem == cliff]["final relative error"].to_numpy()
assert np.ptp(cliff_final) <= 1e-6 * cliff_final.max() and cliff_final.min() > 1e-3  # CliffWalking: λ does not matter

# %% [markdown]
# The advantage scale against the step, along the theorem's run: α_k·max A (the largest
# logit gain a step can give an action, A of the drawn task at π_k) and α_k·min A (the largest
# push down), at the first and the last iteration.

# %%
advantage_rows = []
for problem in STALLING:
    mdp, budget = PROBLEMS[problem]
    run = ipmd.ipmd(mdp, budget, steps.theorem(mdp.n_tasks), keep_policies=True)
    for k in (0, budget - 1):
        v, q = ipmd.evaluate(mdp, run.policies[k])
        advantage = q[run.tasks[k]] - v[run.tasks[k]][:, None]
        advantage_rows.append({"problem": problem, "k": k, "step": run.steps[k],
                               "max advantage": advantage.max(), "min advantage": advantage.min(),
                               "step × max advantage": run.steps[k] * advantage.max(),
                               "step × min advantage": run.steps[k] * advantage.min()})
advantages = pd.DataFrame(advantage_rows)
print(advantages.to_string(index=False))
at = advantages.set_index(["problem", "k"])
assert at.loc[(frozen, K - 1), "step × max advantage"] < 0.01  # FrozenLake: a step moves a logit by < 0.01
assert at.loc[(cliff, 0), "step × min advantage"] < -100  # CliffWalking: the first step pushes > 100 nats
assert at.loc[(cliff, K - 1), "step × max advantage"] < 1  # … and the last raises by < 1

# %% [markdown]
# **A step that does not stall.** The geometrically growing step α_k = γ^(−k/N) (Xiao's
# linear-rate step for PMD, made incremental) does not decay, and grows past any advantage
# scale: it reaches 1% of the initial error on every problem here. Against the strongest simple
# baseline, a constant step tuned over 1, 10 and 100 per problem (tuned on the reported problem
# itself, so the comparison flatters the baseline), it wins on CliffWalking and loses on
# FrozenLake and Taxi, where the tuned α = 100 is a few iterations from the optimum. Neither
# has a proven rate for IPMD: growing steps make plain IPMD cycle when the tasks' greedy
# policies conflict (issue 31 measures it on random MDPs), and these families' tasks conflict
# little. Centralised adaptive PMD (Johnson et al. 2023) is the fastest on CliffWalking per
# task Q-evaluation.

# %%
GEOMETRIC = "IPMD, α = γ^(−k/N)"
comparison = []
for problem in PROBLEMS:
    constant = by.loc[[(problem, f"IPMD, α = {alpha:g}") for alpha in CONSTANTS]]
    tuned = constant.sort_values(["evaluations to 0.0001", "final relative error"]).index[0][1]
    row = {"problem": problem, "tuned constant": tuned}
    for target in TARGETS:
        column = f"evaluations to {target:g}"
        row[f"geometric, to {target:g}"] = by.loc[(problem, GEOMETRIC), column]
        row[f"tuned constant, to {target:g}"] = by.loc[(problem, tuned), column]
        row[f"theorem, to {target:g}"] = by.loc[(problem, THEOREM), column]
    comparison.append(row)
comparison = pd.DataFrame(comparison)
print(comparison.to_string(index=False))
compared = comparison.set_index("problem")
if not fast():  # the full run's K = 3000 evaluations
    assert comparison["geometric, to 0.01"].notna().all()  # the growing step reaches 1% everywhere
    for problem in (cliff, "CliffWalking penalties (N = 3), γ = 0.95"):
        assert compared.loc[problem, "geometric, to 0.0001"] < compared.loc[problem, "tuned constant, to 0.0001"]
    for problem in (frozen, "FrozenLake 8×8 goals (N = 3), γ = 0.99", "Taxi destinations (N = 4), γ = 0.99"):
        assert compared.loc[problem, "tuned constant, to 0.01"] <= compared.loc[problem, "geometric, to 0.01"]

# %% [markdown]
# ## 3. Learning from the live environment
#
# FrozenLake 4×4 (slippery), γ = 0.95, one task, α = 100: IPMD with each update's Q estimated
# by Monte Carlo rollouts (Algorithm 2.3's estimator) and by TD (Algorithm 2.2), once stepping
# the Gymnasium environment itself (`env_estimator`) and once sampling the model read from its
# table, on the same seeds and budgets (env steps). The model-driven TD restarts from ρ, as
# the environment's episodes do. Then IPMD with no model at all (`ipmd.env_ipmd`): its
# objective estimated by episodes from ρ with a 95% t interval, held against the exact
# objective of the model. At an equal budget the environment-driven Monte Carlo ends lower:
# an episode that falls into a hole stops, where the model's rollout goes on counting steps in
# the absorbing state, so the same budget buys it more rollouts.

# %%
import gymnasium  # noqa: E402  (the gym extra; make figures installs it)

from ipmd.sampling import env_estimator  # noqa: E402

small = gym_problems.from_gymnasium("FrozenLake-v1", gamma=0.95)
small_star = ipmd.optimal_objective(small)
LIVE_K, LIVE_BUDGET, LIVE_STEP = (5, 4_000, 100.0) if fast() else (30, 20_000, 100.0)
LIVE_SEEDS = range(2 if fast() else 6)
record_settings(live={"env": "FrozenLake-v1", "gamma": 0.95, "iterations": LIVE_K, "q_budget": LIVE_BUDGET,
                      "step": LIVE_STEP, "seeds": len(LIVE_SEEDS)})
env = gymnasium.make("FrozenLake-v1").unwrapped  # the table's dynamics, without the 100-step time limit
live_rows = []
for method in ("monte_carlo", "td"):
    options = {"restart": "rho"} if method == "td" else None
    for seed in LIVE_SEEDS:
        for driver in ("environment", "model"):
            estimator = env_estimator(env, method) if driver == "environment" else method
            run = ipmd.ipmd(small, LIVE_K, LIVE_STEP, q_estimator=estimator, q_budget=LIVE_BUDGET, seed=seed,
                            estimator_options=options if driver == "model" else None)
            live_rows.append({"method": method, "driver": driver, "seed": seed,
                              "final error": small_star - run.objective[-1],
                              "initial error": small_star - run.objective0, "transitions": int(run.samples[-1])})
live = pd.DataFrame(live_rows)
live_summary = live.groupby(["method", "driver"])["final error"].agg(["mean", "std", "size"]).reset_index()
print(live_summary.to_string(index=False))
for method, group in live_summary.groupby("method"):
    env_row, model_row = group.set_index("driver").loc["environment"], group.set_index("driver").loc["model"]
    standard_error = np.sqrt(env_row["std"] ** 2 / env_row["size"] + model_row["std"] ** 2 / model_row["size"])
    # the two drivers sample the same law: their means differ by a few standard errors at most
    assert abs(env_row["mean"] - model_row["mean"]) <= 4 * standard_error + 1e-12, method

free = ipmd.env_ipmd(env, LIVE_K, LIVE_STEP, gamma=0.95, q_budget=LIVE_BUDGET * 2, method="td", seed=0,
                     episodes=300, evaluate_every=max(1, LIVE_K // 3), model=small)
estimates = free.to_frame()
estimates = estimates[estimates.estimated_objective.notna()][["k", "estimated_objective", "lower", "upper",
                                                              "objective", "evaluation_samples"]]
print(estimates.to_string(index=False))
covered = ((estimates.lower <= estimates.objective) & (estimates.objective <= estimates.upper)).mean()
# learning from the environment alone improved π: the last interval lies above π₀'s
assert free.objective_interval[-1, 0] > free.objective_interval[0, 1]
assert covered >= 0.5

# %% [markdown]
# ## The figure

# %%
SHOWN = [THEOREM, "IPMD, α = 1/√(⌊k/N⌋+1) (Appendix A)", "IPMD, α = 100", GEOMETRIC, "aggregated IPMD, α = 1",
         "PMD, α = 1/√(k+1)", "PMD, adaptive (Johnson et al. 2023)"]
fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
floor = 1e-12
for ax, problem in zip(axes.flat, PROBLEMS):
    for method, style in zip(SHOWN, series_styles(len(SHOWN))):
        line = curves[(curves.problem == problem) & (curves.method == method)]
        ax.semilogy(line.q_evaluations, np.maximum(line["relative error"], floor), label=method, **style)
    ax.set_title(problem, fontsize=9)
    ax.set_xlabel("task Q-evaluations")
    ax.set_ylabel("relative error")
axes.flat[0].legend(fontsize=6)
ax = axes.flat[5]
for (problem, lam), style in zip(((p, lam) for p in STALLING for lam in LAMBDAS), series_styles(2 * len(LAMBDAS))):
    line = scale_curves[(scale_curves.problem == problem) & (scale_curves["lambda"] == lam)]
    ax.semilogy(line.q_evaluations, np.maximum(line["relative error"], floor),
                label=f"{problem.split(',')[0]}, λ = {lam:g}", **style)
ax.set_title("the theorem's step × λ: FrozenLake improves, CliffWalking does not", fontsize=9)
ax.set_xlabel("task Q-evaluations")
ax.set_ylabel("relative error")
ax.legend(fontsize=6)
fig.tight_layout()
save_figure(fig, "environments")
save_table(summary, "environments_methods")
save_table(checks, "environments_checks")
save_table(scale, "environments_scale")
save_table(advantages, "environments_advantages")
save_table(comparison, "environments_steps")
save_table(live, "environments_live")
save_table(estimates, "environments_model_free")
