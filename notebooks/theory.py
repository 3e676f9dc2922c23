# %% [markdown]
# # Theorem 3.6 against measurement
#
# 1. **Which iterate does the bound hold for?** Eq. (3.2) prints max_{t≤k}[f* − f(π_t)]; the proof
#    bounds the best iterate. On a problem where the bound becomes informative within 10⁵
#    iterations, the worst iterate crosses the printed bound and the best stays under it.
# 2. **The rate.** The fitted slope of log error against log k, next to the −1/2 of O(1/√k).
# 3. **The lemma checks**, with their worst slack.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import bounds, steps, theory
from ipmd.plotting import fast, save_figure, save_table

# %% [markdown]
# ## 1. The printed form fails
#
# Two identical tasks on an ergodic two-state MDP (every action moves to either state with
# probability ½, so ρ* is uniform), rewards in [0, 1], γ = 0.5, cyclic order (τ = N = 2), the
# theorem's step size, and a strictly positive but poor π₀ (probability 0.001 on the rewarded
# action).

# %%
P = np.full((2, 2, 2), 0.5)
R = np.zeros((2, 2, 2))
R[:, :, 0] = 1.0
example = ipmd.MultiTaskMDP(P, R, 0.5, [0.5, 0.5])
pi0 = np.tile([0.001, 0.999], (2, 1))
star = bounds.rho_star(example)
assert star.informative
example = example.with_rho(star.distribution)  # f under ρ*, as in Theorem 3.6
gap0, D0 = bounds.problem_terms(example, pi0)
N = TAU = 2
K = 2_000 if fast() else 20_000
run = ipmd.ipmd(example, K, steps.theorem(TAU), pi0=pi0)
errors = theory.iterate_errors(run, ipmd.optimal_objective(example))
k_grid = np.unique(np.geomspace(2, 10**6, 400).astype(int))
curves = pd.DataFrame({"k": k_grid} | {form: bounds.evaluate_form(form, N, TAU, 0.5, k_grid, gap0, D0)
                                       for form in ("theorem_3_6", "proof_final", "corrected")})
worst = errors["worst"].iloc[-1]  # = f* − f(π₁), for every k
crossing = int(curves.k[np.argmax(curves.theorem_3_6.to_numpy() < worst)])
k_fail = next(k for k in range(crossing // 2, 10**6) if bounds.theorem_3_6(N, TAU, 0.5, k, gap0, D0) < worst)
print(f"gap0 = {gap0:.4f}, D0 = {D0:.4f}, f* − f(π₁) = {worst:.4f}")
print(f"Eq. (3.2) as printed drops below max_t≤k [f* − f(π_t)] from k = {k_fail}: the printed form is false")
assert k_fail < 10**5
table = theory.against_bound(errors, N, TAU, 0.5, gap0, D0, forms=("theorem_3_6", "proof_final", "corrected"))
for form in ("theorem_3_6", "proof_final", "corrected"):
    assert (table[f"{form} − best"] >= 0).all(), form  # best-iterate form holds for k ≤ K
# for k > K the best error can only fall, while every bound stays positive
assert errors["best"].iloc[-1] <= curves.corrected.min()

# %%
fig, ax = plt.subplots(figsize=(7, 4.5))
floor = 1e-17
ax.loglog(errors.k, np.maximum(errors["last"], floor), color="#2F5597", label="last iterate f* − f(π_k)")
ax.loglog(errors.k, np.maximum(errors["best"], floor), color="#70AD47", ls="--", label="best iterate min_t≤k")
ax.loglog(k_grid, np.full(k_grid.shape, worst), color="#C00000", label="worst iterate max_t≤k (= f* − f(π₁))")
ax.loglog(curves.k, curves.theorem_3_6, color="k", label="Eq. (3.2) as printed")
ax.loglog(curves.k, curves.corrected, color="0.5", ls=":", label="corrected form")
ax.axvline(k_fail, color="#C00000", lw=0.6)
ax.annotate(f"printed form fails\nfrom k = {k_fail:,}", (k_fail, worst), xytext=(k_fail * 1.5, worst * 30), fontsize=8)
ax.set(xlabel="iteration k", ylabel="error", ylim=(floor, 1e4), title="Theorem 3.6 bounds the best iterate, not the worst")
ax.legend(fontsize=7, loc="lower left")
save_figure(fig, "theory_iterates")
save_table(curves.merge(errors, on="k", how="outer").sort_values("k"), "theory_iterates")

# %% [markdown]
# ## 2. The rate on the thesis tasks
#
# The thesis observes that IPMD converges faster than 1/√k on its GridWorlds. Fitting the slope
# of log(f* − f(π_k)) against log k on the start-state objective:

# %%
thesis = ipmd.gridworld.thesis_tasks()
f_star = ipmd.optimal_objective(thesis)
K_RATE = 2_000 if fast() else 20_000
rates = []
for name, schedule in (("Theorem 3.6 step", steps.theorem(6)), ("Appendix A step", steps.thesis_code(6))):
    run = ipmd.ipmd(thesis, K_RATE, schedule)
    k = np.arange(1, K_RATE + 1)
    window = k >= K_RATE // 10
    slope = theory.fitted_rate(k[window], (f_star - run.objective)[window])
    rates.append({"step": name, "k from": K_RATE // 10, "k to": K_RATE, "fitted slope": slope,
                  "error at end": f_star - run.objective[-1]})
rates = pd.DataFrame(rates)
print(rates.to_string(index=False))
assert (rates["fitted slope"] < -0.5).all()  # faster than O(1/√k), as the thesis observes
save_table(rates, "theory_rates")

# %% [markdown]
# ## 3. The lemma checks
#
# Worst slack of each ingredient of the proof on a thesis run and on a random ergodic MDP, and
# the three step-size sums (k ≤ 10⁶, τ ≤ 100 in the full setting).

# %%
thesis_run = ipmd.ipmd(thesis, 120 if fast() else 600, steps.theorem(6), keep_policies=True)
rng_mdp_seed = 3
P = np.random.default_rng(rng_mdp_seed).random((6, 3, 6)) ** 3
P /= P.sum(axis=2, keepdims=True)
R = np.random.default_rng(rng_mdp_seed + 1).random((3, 6, 3))
random_mdp = ipmd.MultiTaskMDP(P, R, 0.5, np.full(6, 1 / 6))
random_run = ipmd.ipmd(random_mdp, 500 if fast() else 2000, steps.theorem(5), order="bounded", tau=5,
                       seed=1, keep_policies=True)
tables = []
for name, mdp_, run_, tau_ in (("thesis tasks", thesis, thesis_run, 6), ("random MDP", random_mdp, random_run, 5)):
    frame = theory.lemma_checks(mdp_, run_, tau_)
    frame.insert(0, "problem", name)
    tables.append(frame)
sums = theory.step_size_sums(k_max=10**4 if fast() else 10**6, taus=range(1, 11 if fast() else 101))
tables.append(pd.DataFrame([c.as_row() | {"problem": "step sizes"} for c in sums]))
checks = pd.concat(tables, ignore_index=True)
print(checks.to_string(index=False))
assert checks.passed.all()
save_table(checks, "theory_checks")
