"""Appendix A.3 of the thesis, RL_brain.py, transcribed (unused ``softmax``/``load``/``save``
dropped; the call cut at the page margin completed as ``bounds=bounds)``)."""

import numpy as np
from scipy.optimize import minimize
from scipy.optimize import Bounds


def rosen_with_args(x, a, b, c):
    return -a * np.inner(b, x) + np.inner(x, np.log(np.divide(x, c)))


cons = ({'type': 'eq', 'fun': lambda x: x[0] + x[1] + x[2] + x[3] - 1})
bounds = Bounds([0, 0, 0, 0], [1, 1, 1, 1])


class ThetaLearningTable:
    def __init__(self, num_actions, num_states, learning_rate=0.2, name=''):
        self.name = name
        self.num_actions = num_actions
        self.num_states = num_states
        self.lr = learning_rate
        self.theta_table = 0.25 * np.ones((num_states, num_actions), dtype=np.float64)

    def learn(self, Qi, episode, num_agents):
        alpha_k = 1 / np.sqrt(episode + 1)
        theta = np.zeros((self.num_states, self.num_actions))
        x0 = self.theta_table
        for i in range(self.num_states):
            res = minimize(rosen_with_args, x0[i, :], method='SLSQP',
                           args=(alpha_k, Qi[i, :], x0[i, :]), constraints=cons, bounds=bounds)
            theta[i, :] = np.array(res.x, dtype=np.float64)
        self.theta_table = theta
