"""Compare this package with Appendix A's own run (reference/appendix_a/appendix_run.csv).

    .venv/bin/python reference/compare_appendix.py

Prints f(π_600) of the exact step, of the SLSQP mode and of the appendix code, next to f(π*),
and how far the SLSQP mode and the exact step drift from the appendix over the thesis run.
"""

from pathlib import Path

import numpy as np
import pandas as pd

import ipmd
from ipmd import gridworld, steps

HERE = Path(__file__).parent

mdp = gridworld.thesis_tasks()
reference = pd.read_csv(HERE / "appendix_a" / "appendix_run.csv")
appendix = reference.objective.to_numpy()[1:]
schedule = steps.thesis_code(mdp.n_tasks)
exact = ipmd.ipmd(mdp, 600, schedule)
theorem = ipmd.ipmd(mdp, 600, steps.theorem(mdp.n_tasks))
slsqp = ipmd.ipmd(mdp, 600, schedule, mirror="slsqp", progress=True)
f_star = ipmd.optimal_objective(mdp)

print(f"f(π*)                                   = {f_star:.6f}  (= 6·0.99^35)")
print(f"f(π_0), uniform                         = {exact.objective0:.6f}")
print(f"f(π_600) Appendix A code (SLSQP)        = {appendix[-1]:.6f}")
print(f"f(π_600) ipmd mirror='slsqp'            = {slsqp.objective[-1]:.6f}")
print(f"f(π_600) ipmd exact step, thesis α_k    = {exact.objective[-1]:.6f}")
print(f"f(π_600) ipmd exact step, Theorem 3.6 α = {theorem.objective[-1]:.6f}")
print(f"max_k |slsqp − appendix|                = {np.abs(slsqp.objective - appendix).max():.2e}")
print(f"max_k |exact − appendix|                = {np.abs(exact.objective - appendix).max():.3f}"
      f" (at k = {np.abs(exact.objective - appendix).argmax()})")
print(f"seconds: exact {exact.wall_time:.3f}, slsqp {slsqp.wall_time:.1f}, "
      f"appendix {reference.seconds.sum():.1f}")
