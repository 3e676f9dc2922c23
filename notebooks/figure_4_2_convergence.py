# %% [markdown]
# # Figure 4.2: IPMD on the six GridWorlds
#
# The thesis' setting: six tasks, γ = 0.99, cyclic order, π₀ uniform, 600 iterations, exact Q,
# and the step size of Appendix A, α_k = 1/√(⌊k/6⌋+1). Left: the objective
# f(π_k) = Σᵢ Vⁱ_{π_k}(s₀); right: the error f(π*) − f(π_k). Further lines: the step size of
# Theorem 3.6, α_k = 2/√(k+τ+1), and Appendix A's own SLSQP mirror step (`mirror="slsqp"`),
# with the points of Appendix A's code itself (`reference/appendix_a/appendix_run.csv`).

# %%
import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ipmd
from ipmd import bounds, steps
from ipmd import gridworld as gw
from ipmd.appendix_a import THESIS_COLORS
from ipmd.outputs import check_certificates, fast, record_settings, save_figure, save_table

ITERATIONS = 60 if fast() else 600
SLSQP_ITERATIONS = 12 if fast() else 600
mdp = gw.thesis_tasks(0.99)
N = TAU = mdp.n_tasks
f_star = ipmd.optimal_objective(mdp)
record_settings(tasks="thesis", gamma=0.99, iterations=ITERATIONS, slsqp_iterations=SLSQP_ITERATIONS,
                steps={"Appendix A": repr(steps.thesis_code(N)), "Theorem 3.6": repr(steps.theorem(TAU))})

# %%
runs = {
    "exact step, Appendix A's α_k": ipmd.ipmd(mdp, ITERATIONS, steps.thesis_code(N), certify=True),
    "exact step, Theorem 3.6's α_k": ipmd.ipmd(mdp, ITERATIONS, steps.theorem(TAU), certify=True),
    "SLSQP step (Appendix A), Appendix A's α_k": ipmd.ipmd(mdp, SLSQP_ITERATIONS, steps.thesis_code(N), mirror="slsqp",
                                                           certify=True),
}
appendix = pd.read_csv(Path("..") / "reference" / "appendix_a" / "appendix_run.csv")
for name, run in runs.items():
    print(f"{name:45s} f(π_{run.iterations}) = {run.objective[-1]:.6f}, error {f_star - run.objective[-1]:.4f}")
print(f"{'Appendix A code':45s} f(π_600) = {appendix.objective.iloc[-1]:.6f}; f(π*) = {f_star:.6f}")

# %% [markdown]
# ## What each run can prove about itself
#
# Every run also records the reach certificate C(π_k) ≥ f(π*) − f(π_k) (`certify=True`;
# docs/theory.md, C1–C8), which needs no f*: asserted at every iterate, 0 ≤ error ≤ C(π_k), and
# certificate/error reported.

# %%
certified = pd.DataFrame([check_certificates(name, f_star - run.objective, run.certificate, optimum=f_star)
                          for name, run in runs.items()])
print(certified[["run", "smallest certificate / error", "median certificate / error",
                 "largest certificate / error"]].to_string(index=False))
save_table(certified, "figure_4_2_certificates")

# %% [markdown]
# ## Against Theorem 3.6
#
# Under the theorem's own ρ* (the stationary distribution of π*) the goal is absorbing, ρ* sits
# on it and f(π) = 0 for every π: the theorem says nothing about this problem. The figure plots
# V(s₀), so we evaluate the bound with the start-state terms gap0 = f(π*) − f(π₀) and
# D0 = D_{π₀}^{π*}(s₀) and compare it with the trivial bound N(r_max − r_min)/(1−γ) = 1200.

# %%
star = bounds.rho_star(mdp)
print(star.reason)
assert not star.informative
pi0 = ipmd.uniform_policy(mdp)
gap0 = f_star - ipmd.objective(mdp, pi0)
D0 = float(ipmd.bregman_kl(pi0, star.pi_star) @ mdp.rho)
assert math.isclose(D0, math.log(4))
trivial = bounds.trivial_bound(N, mdp.gamma, r_max=1, r_min=-1)
rows = []
for name, run in runs.items():
    k = np.arange(1, run.iterations + 1)
    error = f_star - run.objective
    bound = bounds.theorem_3_6(N, TAU, mdp.gamma, k, gap0, D0)
    assert np.all(error <= bound), name  # the printed form (not a proven bound) lies above the error at every k
    assert np.all(error <= trivial), name
    print(f"{name:45s} bound/error ≥ {np.min(bound / error):.3g}; bound/trivial ≥ {np.min(bound / trivial):.3g}")
    rows.append(pd.DataFrame({"line": name, "k": k, "objective": run.objective, "error": error,
                              "theorem_3_6": bound, "trivial": trivial}))
table = pd.concat(rows, ignore_index=True)
print(f"at k = {ITERATIONS}: bound {bounds.theorem_3_6(N, TAU, mdp.gamma, ITERATIONS, gap0, D0):.4g}, "
      f"trivial {trivial:.4g}; informative from: "
      f"{bounds.informative_from(N, TAU, mdp.gamma, gap0, D0, r_min=-1, r_max=1)}")

# %%
fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
styles = {0: dict(color=THESIS_COLORS["line"], lw=2), 1: dict(color="#2F5597", lw=1.2, ls="--"),
          2: dict(color="#C55A11", lw=1.2, ls=":")}
for i, (name, run) in enumerate(runs.items()):
    k = np.arange(1, run.iterations + 1)
    left.plot(k, run.objective, label=name, **styles[i])
    right.semilogy(k, f_star - run.objective, label=name, **styles[i])
shown = appendix[(appendix.k >= 0) & (appendix.k < ITERATIONS)].iloc[::20]
left.plot(shown.k + 1, shown.objective, "k.", ms=3, label="Appendix A's code")
right.semilogy(shown.k + 1, f_star - shown.objective, "k.", ms=3, label="Appendix A's code")
left.axhline(f_star, color="0.5", lw=0.8, label=f"f* = f(π*) = {f_star:.4f}, the optimum")
left.set(xlabel="iteration k", ylabel="f(π_k)", title="Objective vs iteration", ylim=(-10, 5))
right.set(xlabel="iteration k", ylabel="f(π*) − f(π_k)", title="Error vs iteration")
right.text(0.98, 0.95,
           f"Theorem 3.6 bound ≥ {table.theorem_3_6.min():.2g}\ntrivial bound {trivial:.0f}\n(both off the chart)",
           transform=right.transAxes, ha="right", va="top", fontsize=8)
left.legend(fontsize=8, loc="lower right")  # serves both panels
fig.suptitle(f"IPMD on the six GridWorlds (Figure 4.2): N = {N} tasks, γ = {mdp.gamma}, cyclic order, "
             "π₀ uniform, exact Q", fontsize=11)
fig.tight_layout()
save_figure(fig, "figure_4_2")
save_table(table, "figure_4_2")
