# %% [markdown]
# # Figure 4.1: the GridWorlds
#
# Three of the six 10×10 task mazes of Chapter 4 (Appendix A, `HELL_COORD`), each with its own
# optimal path, and the union maze (`HELL_COORD_TOTAL`) with the common optimal path: the path
# of π*, the optimal policy of the multi-task objective. Start top left, goal bottom right,
# obstacles red, in the colours of `maze_env.py`. Every path is computed with
# `ipmd.optimal_policy`, none is drawn by hand.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Patch, Rectangle

import ipmd
from ipmd import gridworld as gw
from ipmd import theory
from ipmd.appendix_a import THESIS_COLORS
from ipmd.outputs import check_certificates, record_settings, save_figure, save_table

GAMMA = 0.99
EXAMPLE_TASKS = (0, 1, 2)  # "the first three figures in Figure 4.1 present some examples"
mdp = gw.thesis_tasks(GAMMA)
record_settings(tasks="thesis", gamma=GAMMA, example_tasks=list(EXAMPLE_TASKS))

# %%
def task_path(task):
    single = mdp.with_rewards(mdp.R[task:task + 1])
    return gw.greedy_path(single, ipmd.optimal_policy(single))


paths = {f"task {i}": task_path(i) for i in EXAMPLE_TASKS}
paths["union"] = gw.greedy_path(mdp, ipmd.optimal_policy(mdp))
obstacles = {f"task {i}": set(gw.HELL_COORD[i]) for i in EXAMPLE_TASKS}
obstacles["union"] = set(gw.HELL_COORD_TOTAL)
for name, path in paths.items():
    print(f"{name}: {len(path) - 1} moves")

# %% [markdown]
# What the figure claims, checked: every task path reaches the goal without touching its own
# obstacles, and the common path reaches the goal touching no obstacle of *any* task.

# %%
goal = gw.state_of(*gw.GOAL_COORD)
for name, path in paths.items():
    cells = {gw.coords_of(s) for s in path}
    assert path[0] == gw.state_of(*gw.START_COORD) and path[-1] == goal, name
    assert not cells & obstacles[name], name
common = {gw.coords_of(s) for s in paths["union"]}
assert not any(common & set(task) for task in gw.HELL_COORD)
f_star = ipmd.optimal_objective(mdp)
assert np.isclose(f_star, mdp.n_tasks * GAMMA ** (len(paths["union"]) - 2))
print(f"common path: {len(paths['union']) - 1} moves, f* = {f_star:.6f} = 6·γ^{len(paths['union']) - 2}")

# %% [markdown]
# The reach certificate (`theory.certificate`, docs/theory.md C1–C8) proves without f* that the
# policy drawn is optimal: C(π*) = 0 up to rounding, and for the uniform π₀ of the thesis' runs
# it bounds the error from above.

# %%
pi_star, pi0 = ipmd.optimal_policy(mdp), ipmd.uniform_policy(mdp)
certified = pd.DataFrame([check_certificates(name, [f_star - ipmd.objective(mdp, pi)], [theory.certificate(mdp, pi)],
                                             optimum=f_star) for name, pi in (("π*", pi_star), ("uniform π₀", pi0))])
print(certified[["run", "largest error", "smallest certificate", "median certificate / error"]].to_string(index=False))
assert certified["smallest certificate"][0] <= 1e-9 * abs(f_star)  # C(π*) = 0: π* is optimal from every state
save_table(certified, "figure_4_1_certificates")

# %%
START_COLOR = "#5B9BD5"  # the start square (maze_env.py draws the agent there)


def draw(ax, cells, path, title):
    ax.set_xticks(range(11))  # the cell borders, as the grid
    ax.set_yticks(range(11))
    ax.tick_params(length=0, labelbottom=False, labelleft=False)
    ax.grid(True, color=THESIS_COLORS["grid"], lw=0.6)
    for s in path[1:-1]:
        x, y = gw.coords_of(s)
        ax.add_patch(Rectangle((x + 0.03, y + 0.03), 0.94, 0.94, color=THESIS_COLORS["path"], lw=0))
    for x, y in cells:
        ax.add_patch(Rectangle((x + 0.12, y + 0.12), 0.76, 0.76, color=THESIS_COLORS["wall"], lw=0))
    sx, sy = gw.START_COORD
    ax.add_patch(Rectangle((sx + 0.12, sy + 0.12), 0.76, 0.76, color=START_COLOR, lw=0))
    gx, gy = gw.GOAL_COORD
    ax.add_patch(Rectangle((gx + 0.12, gy + 0.12), 0.76, 0.76, color=THESIS_COLORS["goal"], lw=0))
    ax.set(xlim=(0, 10), ylim=(10, 0), aspect="equal", title=title)


fig, axes = plt.subplots(1, 4, figsize=(14, 4.2))
for ax, name in zip(axes, paths):
    label = (f"Task {name.split()[-1]} and its optimal path" if name != "union"
             else "All obstacles, the common path of π*")
    draw(ax, obstacles[name], paths[name], label)
fig.legend(handles=[Patch(color=START_COLOR, label="start"), Patch(color=THESIS_COLORS["goal"], label="goal"),
                    Patch(color=THESIS_COLORS["wall"], label="obstacle"),
                    Patch(color=THESIS_COLORS["path"], label="path (greedy in the optimal policy)")],
           loc="lower center", ncol=4, fontsize=9, bbox_to_anchor=(0.5, -0.02), frameon=False)
fig.suptitle(f"The thesis GridWorlds (Figure 4.1): 10×10, N = {mdp.n_tasks} tasks, γ = {GAMMA}", fontsize=11)
fig.tight_layout(rect=(0, 0.06, 1, 1))
save_figure(fig, "figure_4_1")

# %%
rows = [
    {"panel": name, "step": i, "state": s, "x": gw.coords_of(s)[0], "y": gw.coords_of(s)[1]}
    for name, path in paths.items() for i, s in enumerate(path)
]
save_table(pd.DataFrame(rows), "figure_4_1")
