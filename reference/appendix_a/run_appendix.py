"""The main loop of Appendix A.1 (IPMD.py) without its plots and GIFs, writing cum_f to CSV.

Needs Tk and a display: ``xvfb-run -a python run_appendix.py [episodes] [out.csv]``.
Each row: k (update index), f = f(pi_{k+1}) as IPMD.py's cum_f, seconds spent on update k
(compute_Qi + learn + the evaluation over all tasks, as IPMD.py does them). What it prints also
goes to the .log beside out.csv (appendix_run.log for appendix_run.csv). ``out.csv`` may be
anywhere (``make appendix`` gives build/appendix/appendix_run.csv); both files are written
whole or not at all (a temporary file beside each, renamed into place).
"""

import csv
import os
import sys
import time
import warnings

import numpy as np

from maze_env import Maze
from RL_brain import ThetaLearningTable

warnings.simplefilter("ignore", RuntimeWarning)

HELL_COORD = [
    [[2, 0], [2, 2], [2, 3], [2, 7], [7, 9], [7, 6], [7, 4], [7, 3], [7, 1]],
    [[2, 1], [2, 0], [2, 5], [2, 8], [7, 8], [7, 5], [7, 4], [7, 2], [7, 3]],
    [[2, 2], [2, 1], [2, 4], [2, 8], [7, 7], [7, 9], [7, 6], [7, 1], [7, 3]],
    [[2, 3], [2, 0], [2, 5], [2, 6], [2, 7], [7, 6], [7, 8], [7, 5], [7, 2]],
    [[2, 4], [2, 1], [2, 3], [2, 7], [2, 6], [7, 5], [7, 9], [7, 7], [7, 2]],
    [[2, 5], [2, 2], [2, 4], [2, 8], [2, 6], [7, 4], [7, 8], [7, 7], [7, 1]],
]
GOAL_COORD = [[9, 9]] * 6
GAMMA = 0.99



def _replace(path, write):
    """Write ``path`` through ``write(handle)`` into a temporary file beside it, then rename."""
    temporary = f"{path}.{os.getpid()}.part"
    try:
        with open(temporary, "w", newline="") as handle:
            write(handle)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


if __name__ == "__main__":
    num_episode = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    out = os.path.abspath(sys.argv[2] if len(sys.argv) > 2 else "appendix_run.csv")
    if num_episode < 1:
        sys.exit(f"run_appendix.py: episodes must be >= 1, got {num_episode}")
    if not os.path.isdir(os.path.dirname(out)):
        sys.exit(f"run_appendix.py: directory {os.path.dirname(out)!r} of {out!r} does not exist")
    log = []

    def say(line):
        print(line, flush=True)
        log.append(line)

    env_list = [
        Maze(name="Maze " + str(n), MAZE_H=10, MAZE_W=10, UNIT=40, hell_coord=HELL_COORD[n], goal_coord=[GOAL_COORD[n]])
        for n in range(len(HELL_COORD))
    ]
    Theta_RL = ThetaLearningTable(env_list[0].n_actions, env_list[0].n_states, name="Maze")
    f0 = sum(env.compute_Vi(GAMMA, Theta_RL.theta_table, env)[0, 0] for env in env_list)
    rows = []
    for episode in range(num_episode):
        for i, env in enumerate(env_list):
            start = time.perf_counter()
            Qi = env.compute_Qi(GAMMA, Theta_RL.theta_table, env)
            Theta_RL.learn(Qi, episode, len(env_list))
            f = 0
            for env1 in env_list:
                f += env1.compute_Vi(GAMMA, Theta_RL.theta_table, env1)[0, 0]
            rows.append((episode * len(env_list) + i, f, time.perf_counter() - start))
        say(f"episode {episode}: f = {f:.10f}")

    # The hand-coded optimum of IPMD.py (optimal_state_actions, 1e-10 off-path mass).
    optimal_theta = np.zeros((100, 4))
    optimal_state_actions = [
        [96, 86, 76, 66, 56, 46, 36, 26, 16],
        [0, 10, 20, 30, 40, 50, 60, 70, 80, 9, 19, 29, 39, 49, 59, 69, 79, 89],
        [90, 91, 92, 93, 94, 95, 6, 7, 8],
        [],
    ]
    for a in range(4):
        for s in optimal_state_actions[a]:
            optimal_theta[s] = np.ones(4) * 10**-10
            optimal_theta[s][a] = 1 - 3 * 10**-10
    for s in range(100):
        if np.sum(optimal_theta[s]) == 0:
            optimal_theta[s] = np.ones(4) * 0.25
    f_opt = sum(env.compute_Vi(GAMMA, optimal_theta, env)[0, 0] for env in env_list)

    def write_rows(handle):
        writer = csv.writer(handle)
        writer.writerow(["k", "objective", "seconds"])
        writer.writerow([-1, repr(float(f0)), 0.0])
        for k, f, seconds in rows:
            writer.writerow([k, repr(float(f)), seconds])

    _replace(out, write_rows)
    say(f"f(pi_0) = {float(f0)!r}; f(pi_{len(rows)}) = {float(rows[-1][1])!r}; f_opt (IPMD.py) = {float(f_opt)!r}")
    say(f"mean seconds per update: {np.mean([r[2] for r in rows]):.4f}")
    _replace(os.path.splitext(out)[0] + ".log", lambda handle: handle.write("\n".join(log) + "\n"))
