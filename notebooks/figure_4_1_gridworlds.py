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
from matplotlib.patches import Rectangle

import ipmd
from ipmd import gridworld as gw
from ipmd.appendix_a import THESIS_COLORS
from ipmd.outputs import record_settings, save_figure, save_table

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

# %%
def draw(ax, cells, path, title):
    for x in range(11):
        ax.plot([x, x], [0, 10], color=THESIS_COLORS["grid"], lw=0.6)
        ax.plot([0, 10], [x, x], color=THESIS_COLORS["grid"], lw=0.6)
    for s in path[1:-1]:
        x, y = gw.coords_of(s)
        ax.add_patch(Rectangle((x + 0.03, y + 0.03), 0.94, 0.94, color=THESIS_COLORS["path"], lw=0))
    for x, y in cells:
        ax.add_patch(Rectangle((x + 0.12, y + 0.12), 0.76, 0.76, color=THESIS_COLORS["wall"], lw=0))
    sx, sy = gw.START_COORD
    ax.add_patch(Rectangle((sx + 0.12, sy + 0.12), 0.76, 0.76, color="#5B9BD5", lw=0))
    gx, gy = gw.GOAL_COORD
    ax.add_patch(Rectangle((gx + 0.12, gy + 0.12), 0.76, 0.76, color=THESIS_COLORS["goal"], lw=0))
    ax.set(xlim=(0, 10), ylim=(10, 0), aspect="equal", xticks=[], yticks=[], title=title)


fig, axes = plt.subplots(1, 4, figsize=(14, 3.8))
for ax, name in zip(axes, paths):
    label = f"Task {name.split()[-1]}" if name != "union" else "All obstacles, common path"
    draw(ax, obstacles[name], paths[name], label)
fig.tight_layout()
save_figure(fig, "figure_4_1")

# %%
rows = [
    {"panel": name, "step": i, "state": s, "x": gw.coords_of(s)[0], "y": gw.coords_of(s)[1]}
    for name, path in paths.items() for i, s in enumerate(path)
]
save_table(pd.DataFrame(rows), "figure_4_1")
