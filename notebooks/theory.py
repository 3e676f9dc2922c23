# %% [markdown]
# # Theorem 3.6 against measurement
#
# 1. **Which iterate does the bound hold for?** Eq. (3.2) prints max_{t≤k}[f* − f(π_t)]. On a
#    problem where the forms become small within 10⁵ iterations, the worst iterate crosses the
#    printed form; the best stays under every form, and under `repaired`, the only proven one
#    (`docs/theorem_3_6.md`).
# 2. **The rate.** The fitted slope of log error against log k, next to the −1/2 of O(1/√k).
# 3. **The lemma checks** and the steps of the repaired chain, with their worst slack.
# 4. **The claims** the README makes about the theory, computed here into `theory_claims.csv`
#    (`tests/test_claims.py` checks the README against it).
# 5. **A search for violations** of every form over small MDPs (`theory_search.csv`).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import bounds, steps, theory
from ipmd.outputs import PALETTE, check_certificates, fast, record_settings, save_figure, save_table

claims = []  # (claim, value, what it is): written to theory_claims.csv at the end
certified = []  # each certified run: 0 ≤ error ≤ C(π_k) at every iterate (check_certificates)


def claim(name, value, note):
    claims.append({"claim": name, "value": float(value), "note": note})
    print(f"{name} = {value:.6g}  ({note})")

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
run = ipmd.ipmd(example, K, steps.theorem(TAU), pi0=pi0, certify=True)
record_settings(example_run={"iterations": K, "gamma": 0.5, **run.settings})
errors = theory.iterate_errors(run, ipmd.optimal_objective(example))
certified.append(check_certificates("two-state example (§1)", ipmd.optimal_objective(example) - run.objective,
                                    run.certificate, optimum=ipmd.optimal_objective(example)))
k_grid = np.unique(np.geomspace(2, 10**6, 400).astype(int))
curves = pd.DataFrame({"k": k_grid} | {form: bounds.evaluate_form(form, N, TAU, 0.5, k_grid, gap0, D0)
                                       for form in ("theorem_3_6", "proof_final", "corrected")})
worst = errors["worst"].iloc[-1]  # = f* − f(π₁), for every k
crossing = int(curves.k[np.argmax(curves.theorem_3_6.to_numpy() < worst)])
k_fail = next(k for k in range(crossing // 2, 10**6) if bounds.theorem_3_6(N, TAU, 0.5, k, gap0, D0) < worst)
curves["repaired"] = bounds.repaired(N, TAU, 0.5, k_grid, gap0, D0)
print(f"gap0 = {gap0:.4f}, D0 = {D0:.4f}, f* − f(π₁) = {worst:.4f}")
print(f"Eq. (3.2) as printed drops below max_t≤k [f* − f(π_t)] from k = {k_fail}: the printed form is false")
assert k_fail < 10**5
claim("two_state_first_error", worst, "f* − f(π₁) in the two-state counterexample")
claim("two_state_k_fail", k_fail, "first k at which Eq. (3.2) < f* − f(π₁), two-state counterexample")
FORM_NAMES = tuple(bounds.FORMS)
table = theory.against_bound(errors, N, TAU, 0.5, gap0, D0, forms=FORM_NAMES)
for form in FORM_NAMES:
    assert (table[f"{form} − best"] >= 0).all(), form  # every form is above the best iterate for k ≤ K
# for k > K the best error can only fall, while every form stays positive
assert errors["best"].iloc[-1] <= curves.repaired.min()

# %%
fig, ax = plt.subplots(figsize=(7, 4.8))
floor = 1e-17
blue, vermillion, green, purple = PALETTE[0], PALETTE[1], PALETTE[2], PALETTE[3]  # Okabe–Ito
# the last and best iterates coincide where the error falls monotonically: the wide line shows under the dashed one
ax.loglog(errors.k, np.maximum(errors["last"], floor), color=blue, lw=3.5, label="last iterate f* − f(π_k)")
ax.loglog(errors.k, np.maximum(errors["best"], floor), color=green, ls="--", label="best iterate min_t≤k")
ax.loglog(k_grid, np.full(k_grid.shape, worst), color=vermillion, label="worst iterate max_t≤k (= f* − f(π₁))")
ax.loglog(curves.k, curves.theorem_3_6, color="k", label="Eq. (3.2) as printed")
ax.loglog(curves.k, curves.corrected, color="0.5", ls=":",
          label="corrected form (false under Assumption 1, unproven for block orders)")
ax.loglog(curves.k, curves.repaired, color=purple, ls="-.", label="repaired form (proven, best iterate)")
ax.axvline(k_fail, color=vermillion, lw=0.8, ls=":", label=f"k = {k_fail:,}: Eq. (3.2) < the worst iterate from here")
ax.annotate(f"printed form fails\nfrom k = {k_fail:,}", (k_fail, worst), xytext=(k_fail * 1.5, worst * 30), fontsize=8)
ax.set(xlabel="iteration k", ylabel="error under ρ* (floor 10⁻¹⁷)", ylim=(floor, 1e4))
ax.set_title("Eq. (3.2) fails for the worst iterate it names\n"
             f"two-state MDP, N = τ = {N} identical tasks, γ = 0.5, cyclic order, α_k = 2/√(k+τ+1), "
             f"π₀ = {pi0[0, 0]:g} on the rewarded action", fontsize=9)
ax.legend(fontsize=7, loc="lower left")
save_figure(fig, "theory_iterates")
save_table(curves.merge(errors, on="k", how="outer").sort_values("k"), "theory_iterates")

# %% [markdown]
# ## 1b. Eq. (3.2) is not implied by the display it simplifies
#
# (3.2) should be at least the proof's last display. It is smaller for small k and again for all
# large k: its ln k coefficient Nτ/(2(1−γ)³√k) is 2(1+γ) times smaller than the display's. Where
# (3.2) falls below the display, at the thesis' N = τ = 6, γ = 0.99 with the start-state terms
# (section 4) and in the two-state example:


# %%
def below_display(n, t, g, G, D, lo, hi):
    """The first k in (lo, hi] with (3.2) < the last display, given (3.2) ≥ display at lo, < at hi."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = ((lo, mid) if bounds.theorem_3_6(n, t, g, mid, G, D) < bounds.proof_final(n, t, g, mid, G, D)
                  else (mid, hi))
    return hi


thesis = ipmd.gridworld.thesis_tasks()
f_star = ipmd.optimal_objective(thesis)
thesis_gap0 = f_star - ipmd.objective(thesis, ipmd.uniform_policy(thesis))  # start-state terms
thesis_D0 = float(ipmd.bregman_kl(ipmd.uniform_policy(thesis), ipmd.optimal_policy(thesis)) @ thesis.rho)
setting = (6, 6, 0.99, thesis_gap0, thesis_D0)
small = [kk for kk in range(2, 600) if bounds.theorem_3_6(*setting[:3], kk, *setting[3:])
         < bounds.proof_final(*setting[:3], kk, *setting[3:])]
assert small == list(range(2, small[-1] + 1))  # a prefix of k ≥ 2
large = below_display(*setting, 600, 10**18)
grid = np.unique(np.geomspace(large, 10**18, 200).astype(np.int64))
assert np.all(bounds.theorem_3_6(*setting[:3], grid, *setting[3:])
              < bounds.proof_final(*setting[:3], grid, *setting[3:]))
claim("simplification_small_k_max", small[-1], "(3.2) < last display for 2 ≤ k ≤ this, thesis setting")
claim("simplification_large_k", large, "(3.2) < last display from this k on, thesis setting")
claim("printed_at_1e13", bounds.theorem_3_6(*setting[:3], 10**13, *setting[3:]),
      "Eq. (3.2) at k = 1e13, thesis setting")
claim("display_at_1e13", bounds.proof_final(*setting[:3], 10**13, *setting[3:]),
      "last display at k = 1e13, thesis setting")
two_state = below_display(N, TAU, 0.5, gap0, D0, 600, 10**18)
claim("two_state_simplification_k", two_state, "(3.2) < last display from this k on, two-state example")

# %% [markdown]
# ## 2. The rate on the thesis tasks
#
# The thesis observes that IPMD converges faster than 1/√k on its GridWorlds. Fitting the slope
# of log(f* − f(π_k)) against log k on the start-state objective:

# %%
K_RATE = 2_000 if fast() else 20_000
record_settings(rate_runs={"tasks": "thesis", "gamma": 0.99, "iterations": K_RATE})
rates = []
for name, schedule in (("Theorem 3.6 step", steps.theorem(6)), ("Appendix A step", steps.thesis_code(6))):
    run = ipmd.ipmd(thesis, K_RATE, schedule, certify=not fast())  # (the fast setting certifies §3's runs)
    if not fast():
        certified.append(check_certificates(f"thesis mazes, {name} (§2)", f_star - run.objective, run.certificate,
                                            optimum=f_star))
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
# ## 3. The lemma checks and the repaired chain
#
# Worst slack of each ingredient of the thesis' proof on a thesis run and on a random ergodic MDP,
# and the three step-size sums (k ≤ 10⁶, τ ≤ 100 in the full setting); then every step R1–R7 of
# the repaired chain along runs in block orders, and its three step-size sums (B ≤ 10⁶).

# %%
thesis_run = ipmd.ipmd(thesis, 120 if fast() else 600, steps.theorem(6), keep_policies=True, certify=True)
rng_mdp_seed = 3
P = np.random.default_rng(rng_mdp_seed).random((6, 3, 6)) ** 3
P /= P.sum(axis=2, keepdims=True)
R = np.random.default_rng(rng_mdp_seed + 1).random((3, 6, 3))
random_mdp = ipmd.MultiTaskMDP(P, R, 0.5, np.full(6, 1 / 6))
random_run = ipmd.ipmd(random_mdp, 500 if fast() else 2000, steps.theorem(5), order="bounded", tau=5,
                       seed=1, keep_policies=True, certify=True)
record_settings(check_runs={name: {"iterations": r.iterations, **r.settings}
                            for name, r in (("thesis tasks", thesis_run), ("random MDP", random_run))})
tables = []
for name, mdp_, run_, tau_ in (("thesis tasks", thesis, thesis_run, 6), ("random MDP", random_mdp, random_run, 5)):
    optimum_ = ipmd.optimal_objective(mdp_)
    certified.append(check_certificates(f"{name}, lemma checks (§3)", optimum_ - run_.objective, run_.certificate,
                                        optimum=optimum_))
    frame = theory.lemma_checks(mdp_, run_, tau_)
    frame.insert(0, "problem", name)
    tables.append(frame)
sums = theory.step_size_sums(k_max=10**4 if fast() else 10**6, taus=range(1, 11 if fast() else 101))
tables.append(pd.DataFrame([c.as_row() | {"problem": "step sizes"} for c in sums]))
# The repaired chain (R1–R7) on block orders: the random MDP in cyclic and shuffled order, the
# continuing mazes (where ρ* is informative) in cyclic order.
continuing = ipmd.gridworld.thesis_tasks(continuing=True)
continuing_rho = bounds.rho_star(continuing).distribution
continuing = continuing.with_rho(continuing_rho)
random_rho = bounds.rho_star(random_mdp).distribution
for name, mdp_, rho_, order in (("random MDP, cyclic (repaired chain)", random_mdp, random_rho, "cyclic"),
                                ("random MDP, shuffled (repaired chain)", random_mdp, random_rho, "shuffled"),
                                ("continuing mazes, cyclic (repaired chain)", continuing, continuing_rho, "cyclic")):
    run_ = ipmd.ipmd(mdp_, 300 if fast() else 1200, steps.theorem(mdp_.n_tasks), order=order, seed=2,
                     keep_policies=True, certify=True)
    optimum_ = ipmd.optimal_objective(mdp_)
    certified.append(check_certificates(f"{name} (§3)", optimum_ - run_.objective, run_.certificate,
                                        optimum=optimum_))
    frame = theory.repaired_checks(mdp_, run_, rho_)
    frame.insert(0, "problem", name)
    tables.append(frame)
repaired_sums = theory.repaired_step_sums(n_blocks=10**4 if fast() else 10**6, taus=range(1, 11 if fast() else 101))
tables.append(pd.DataFrame([c.as_row() | {"problem": "step sizes (repaired)"} for c in repaired_sums]))
checks = pd.concat(tables, ignore_index=True)
print(checks.to_string(index=False))
assert checks.passed.all()
save_table(checks, "theory_checks")

# %% [markdown]
# ## 4. The thesis' own setting
#
# N = τ = 6, γ = 0.99, k = 600, rewards in [−1, 1]. Under the theorem's ρ* the goal is absorbing
# and f ≡ 0; with the start-state terms the figure plots (gap0 = f(π*) − f(π₀), D0 = D_{π₀}^{π*}(s₀)):

# %%
K_THESIS = 600
trivial = bounds.trivial_bound(6, 0.99, r_max=1, r_min=-1)
claim("thesis_gap0", thesis_gap0, "f(π*) − f(π₀) at the start state, thesis mazes")
claim("thesis_printed", bounds.theorem_3_6(6, 6, 0.99, K_THESIS, thesis_gap0, thesis_D0), "Eq. (3.2) at k = 600")
claim("thesis_repaired", bounds.repaired(6, 6, 0.99, K_THESIS, thesis_gap0, thesis_D0, r_min=-1), "repaired at k = 600")
claim("thesis_trivial", trivial, "trivial bound N(r_max − r_min)/(1 − γ)")
for name, schedule in (("appendix", steps.thesis_code(6)), ("theorem", steps.theorem(6))):
    claim(f"thesis_error_{name}_step", f_star - ipmd.ipmd(thesis, K_THESIS, schedule).objective[-1],
          f"f* − f(π_600), {name} step")
for form, horizon in (("theorem_3_6", 10**15), ("corrected", 10**18), ("repaired", 10**15)):
    found = bounds.informative_from(6, 6, 0.99, thesis_gap0, thesis_D0, r_min=-1, horizon=horizon, form=form)
    assert found.k is not None, found
    claim(f"thesis_informative_{form}", found.k, f"first k at which {form} < the trivial bound")
claim("thesis_rho_star_informative", bounds.rho_star(thesis).informative, "1 if ρ* of the thesis mazes is informative")

# %% [markdown]
# ## 5. What the proof gets wrong, measured
#
# **Per-task gaps go negative.** On the continuing mazes (goal → start, ρ* informative), the
# largest negative E_ρ*[Vⁱ_* − Vⁱ_k] along a run with the theorem's step:

# %%
gap_run = ipmd.ipmd(continuing, 300 if fast() else 1000, steps.theorem(6), keep_policies=True, certify=True)
certified.append(check_certificates("continuing mazes (§5)", ipmd.optimal_objective(continuing) - gap_run.objective,
                                    gap_run.certificate, optimum=ipmd.optimal_objective(continuing)))
gap_check = theory.per_task_gaps(theory.trajectory(continuing, gap_run), continuing_rho)
where = dict(part.split("=") for part in gap_check.where.split(", "))
assert not gap_check.passed
claim("negative_gap", gap_check.slack, "most negative per-task gap under ρ*, continuing mazes")
claim("negative_gap_task", int(where["i"]), "the task (0-based) with that gap")
claim("negative_gap_k", int(where["k"]), "the iterate k with that gap")
claim("continuing_rho_star_states", int(np.count_nonzero(continuing_rho)),
      "states in the support of ρ*, continuing mazes")

# %% [markdown]
# **Assumption 1 is not enough** (`docs/theorem_3_6.md`, §5). One state, two actions, two tasks,
# γ = 0.5, ℛ¹ = (0.4, 0), ℛ² = (0, 0.6); the order 0, 0, 1, 0, 0, 1, … satisfies Assumption 1
# with τ = 3, and the policy drifts to the wrong action. Each thesis form tends to 0, so each
# eventually claims less than the best iterate's error:

# %%
skewed = ipmd.MultiTaskMDP(np.ones((1, 2, 1)), np.array([[[0.4, 0.0]], [[0.0, 0.6]]]), 0.5, [1.0])
K_SKEW = 10_000 if fast() else 100_000
skew_run = ipmd.ipmd(skewed, K_SKEW, steps.theorem(3), order=np.resize([0, 0, 1], K_SKEW), certify=not fast())
assert skew_run.tau == 3
skew_error = ipmd.optimal_objective(skewed) - skew_run.objective
if not fast():  # (the fast setting, a smoke test, leaves the certificates of its 10⁴ updates out)
    # one state: the certificate is the error itself (docs/theory.md), so the ratio is 1 up to rounding
    certified.append(check_certificates("skewed order, one state (§5)", skew_error, skew_run.certificate,
                                        optimum=ipmd.optimal_objective(skewed)))
plateau = skew_error.min()
skew_gap0 = ipmd.optimal_objective(skewed) - skew_run.objective0
skew_D0 = float(np.log(2))  # KL(π* ‖ uniform) on the one state
claim("skewed_plateau", plateau, "best-iterate error of the skewed Assumption-1 order over the run")
claim("skewed_final_error", skew_error[-1], "its last-iterate error")
for form in ("theorem_3_6", "proof_final", "corrected"):
    lo, hi = 8, 10**18
    assert bounds.evaluate_form(form, 2, 3, 0.5, lo, skew_gap0, skew_D0) > plateau
    while hi - lo > 1:  # every form decreases from k = 8 on
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if bounds.evaluate_form(form, 2, 3, 0.5, mid, skew_gap0, skew_D0) < plateau else (mid, hi)
    claim(f"skewed_{form}_below_from", hi, f"first k at which {form} < the plateau")

# %% [markdown]
# **How each form grows with the horizon 1/(1−γ).** The slope of log(bound) against log(1/(1−γ))
# between γ = 0.999 and 0.9999, at N = τ = 6, k = 10¹⁸, gap0 = 0, D0 = ln 4. The thesis'
# conclusion says "cubically"; the corrected chain, with Eq. (3.5)'s lost factor restored, is quartic.

# %%
for form in bounds.FORMS:
    values = [bounds.evaluate_form(form, 6, 6, g, 10**18, 0.0, float(np.log(4))) for g in (0.999, 0.9999)]
    claim(f"horizon_exponent_{form}", np.log(values[1] / values[0]) / np.log(10), f"d log {form} / d log 1/(1−γ)")

# %% [markdown]
# **The common path is optimal only for γ near 1** (Figure 4.1): the moves of π*'s path and the
# obstacles it hits (summed over the tasks), and f* against the value of the 36-move common path.

# %%
common = []
for g in (0.9, 0.95, 0.97, 0.99):
    mdp_g = ipmd.gridworld.thesis_tasks(g)
    path = ipmd.gridworld.greedy_path(mdp_g, ipmd.optimal_policy(mdp_g))
    cells = [ipmd.gridworld.coords_of(s) for s in path]
    hits = sum(len(set(cells) & set(map(tuple, task))) for task in ipmd.gridworld.HELL_COORD)
    common.append({"gamma": g, "moves": len(path) - 1, "obstacle hits": hits,
                   "f*": ipmd.optimal_objective(mdp_g), "common path": 6 * g**35})
common = pd.DataFrame(common)
print(common.to_string(index=False))
for row in common.itertuples():
    tag = f"{row.gamma:g}".replace(".", "")
    claim(f"path_moves_{tag}", row.moves, f"moves of π*'s path at γ = {row.gamma}")
    claim(f"path_hits_{tag}", row._3, f"obstacle hits of π*'s path at γ = {row.gamma}, summed over tasks")
claim("f_star_09", common["f*"][0], "f* at γ = 0.9")
claim("common_path_09", common["common path"][0], "value of the 36-move common path at γ = 0.9")
record_settings(claim_runs={"thesis_iterations": K_THESIS,
                            "gap_run": {"iterations": gap_run.iterations, **gap_run.settings},
                            "skew_run": {"iterations": skew_run.iterations, **skew_run.settings}})
save_table(pd.DataFrame(claims), "theory_claims")
certified = pd.DataFrame(certified)
print(certified[["run", "iterates", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "theory_certificates")

# %% [markdown]
# ## 6. A search for violations
#
# Over small MDPs (|𝒮| 2–5, |𝒜| 2–3, N 1–3, γ ∈ [0.1, 0.99], π₀ uniform or biased; orders
# cyclic, shuffled, bounded and the skewed order above), screening then differential evolution
# maximise error/bound for each form and iterate, and the winner is re-run exactly to k = 10⁵
# (`theory.search_violations`). `repaired` is evaluated on block orders only (cyclic, shuffled).

# %%
if fast():
    search = theory.search_violations(states=(2,), actions=(2,), tasks=(1, 2), orders=("cyclic", "shuffled", "skewed"),
                                      horizon=3_000, screen_horizon=200, population=8, generations=2, seed=0)
else:
    search = theory.search_violations(horizon=10**5, screen_horizon=1_000, population=16, generations=12, seed=0)
print(search.to_string(index=False))
ratio = search.set_index(["form", "iterate"]).ratio
assert ratio["theorem_3_6", "worst"] > 1  # expected: Eq. (3.2) fails for the worst iterate it names
assert ratio["repaired", "best"] <= 1  # if this failed, the derivation would be wrong
save_table(search, "theory_search")
