"""Appendix A.2 of the thesis, maze_env.py, transcribed for running outside CI.

Changes from the printed listing, all mechanical: the drawing-only ``plot_path`` is dropped;
lines cut at the page margin are completed (``env.goal_coord``); and ``compute_Qi`` reads
``Vi[state_, 0]`` because numpy >= 2 refuses to store a shape-(1,) array into a scalar slot.
The maze visualization part is, per the thesis, from https://morvanzhou.github.io/tutorials/.
"""

import numpy as np
import tkinter as tk

GOAL_COLOR = "#D8B25C"
AGENT_COLOR = "#A5AB81"
WALL_COLOR = "#F24F5C"
GRID_COLOR = "#595959"
PATH_COLOR = "#4169E1"


class Maze(tk.Tk, object):
    def __init__(self, name, MAZE_H, MAZE_W, UNIT, hell_coord, goal_coord):
        super(Maze, self).__init__()
        self.action_space = ["u", "d", "l", "r"]
        self.n_actions = len(self.action_space)
        self.n_states = MAZE_W * MAZE_H
        self.title(name)
        self.geometry("{}x{}".format(MAZE_H * UNIT, MAZE_W * UNIT))
        self.MAZE_H = MAZE_H
        self.MAZE_W = MAZE_W
        self.UNIT = UNIT
        self.hell_coord = hell_coord
        self.goal_coord = goal_coord
        self.hell_array = []
        self._build_maze([0, 0])

    def _build_maze(self, start_position=[0, 0]):
        self.canvas = tk.Canvas(self, bg="white", height=self.MAZE_H * self.UNIT, width=self.MAZE_W * self.UNIT)
        for c in range(0, (self.MAZE_W + 1) * self.UNIT, self.UNIT):
            x0, y0, x1, y1 = c, 0, c, self.MAZE_H * self.UNIT
            self.canvas.create_line(x0, y0, x1, y1, fill=GRID_COLOR)
        for r in range(0, (self.MAZE_H + 1) * self.UNIT, self.UNIT):
            x0, y0, x1, y1 = 0, r, self.MAZE_W * self.UNIT, r
            self.canvas.create_line(x0, y0, x1, y1, fill=GRID_COLOR)
        origin = np.array([20, 20])
        start = np.array([20 + self.UNIT * start_position[0], 20 + self.UNIT * start_position[1]])
        for h_coord in self.hell_coord:
            hell_center = origin + np.array([self.UNIT * h_coord[0], self.UNIT * h_coord[1]])
            self.hell = self.canvas.create_rectangle(
                hell_center[0] - 15, hell_center[1] - 15, hell_center[0] + 15, hell_center[1] + 15,
                fill=WALL_COLOR, outline="",
            )
            self.hell_array.append(self.canvas.coords(self.hell))
        for g_coord in self.goal_coord:
            oval_center = origin + np.array([self.UNIT * g_coord[0], self.UNIT * g_coord[1]])
            self.oval = self.canvas.create_oval(
                oval_center[0] - 15, oval_center[1] - 15, oval_center[0] + 15, oval_center[1] + 15,
                fill=GOAL_COLOR, outline="",
            )
        self.rect = self.canvas.create_rectangle(
            start[0] - 15, start[1] - 15, start[0] + 15, start[1] + 15, fill=AGENT_COLOR, outline="",
        )
        self.canvas.pack()

    def reset(self, start_position=[0, 0]):
        self.canvas.delete(self.rect)
        origin = np.array([20 + self.UNIT * start_position[0], 20 + self.UNIT * start_position[1]])
        self.rect = self.canvas.create_rectangle(
            origin[0] - 15, origin[1] - 15, origin[0] + 15, origin[1] + 15, fill=AGENT_COLOR,
        )
        return int(start_position[1] * self.MAZE_H + start_position[0]), self.canvas.coords(self.rect)

    def step(self, action):
        s = self.canvas.coords(self.rect)
        base_action = np.array([0, 0])
        if action == 0:  # up
            if s[1] > self.UNIT:
                base_action[1] -= self.UNIT
        elif action == 1:  # down
            if s[1] < (self.MAZE_H - 1) * self.UNIT:
                base_action[1] += self.UNIT
        elif action == 2:  # right
            if s[0] < (self.MAZE_W - 1) * self.UNIT:
                base_action[0] += self.UNIT
        elif action == 3:  # left
            if s[0] > self.UNIT:
                base_action[0] -= self.UNIT
        self.canvas.move(self.rect, base_action[0], base_action[1])
        s_ = self.canvas.coords(self.rect)
        state_ = int(self.MAZE_H * (s_[1] // self.UNIT) + s_[0] // self.UNIT)
        reward, done = self.reward(s_)
        return state_, s_, reward, done

    def reward(self, state):
        if state == self.canvas.coords(self.oval):
            reward = 1
            done = True
        elif state in self.hell_array:
            reward = -1
            done = True
        else:
            reward = 0
            done = False
        return reward, done

    def render(self):
        self.update()

    def compute_Vi(self, gamma, theta, env):
        P = np.zeros((self.n_states, self.n_states))
        R_list = np.zeros((self.n_states, 1))
        for state in range(self.n_states):
            for action in range(self.n_actions):  # up, down, left, right
                if [np.remainder(state, env.MAZE_H), np.floor(state / env.MAZE_H)] in env.goal_coord:
                    P[state][state] = 1
                else:
                    env.reset([np.remainder(state, env.MAZE_H), np.floor(state / env.MAZE_H)])
                    state_, observation_, reward, done = env.step(action)
                    P[state, state_] += theta[state][action]
                    R_list[state] += theta[state][action] * reward
        return np.matmul(np.linalg.inv(np.identity(self.n_states) - gamma * P), R_list)

    def compute_Qi(self, gamma, theta, env):
        Vi = env.compute_Vi(gamma, theta, env)
        Qi = np.zeros((self.n_states, self.n_actions))
        for state in range(self.n_states):
            for action in range(self.n_actions):
                env.reset([np.remainder(state, env.MAZE_H), np.floor(state / env.MAZE_H)])
                state_, observation_, reward, done = env.step(action)
                Qi[state][action] = reward + gamma * Vi[state_, 0]  # numpy >= 2: Vi[state_, 0]
        return Qi
