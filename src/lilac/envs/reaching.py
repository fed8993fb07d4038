"""The reaching DP-MDP shared by Sawyer Reaching and its point-mass twin (Appendix A.1).

The goal moves along a circle of radius 0.1 in the plane z = 0.2 of the paper's frame,
s_g(i) = (0.1 cos(rho i), 0.1 sin(rho i), 0.2), by ``rate`` = rho radians per episode
(the paper uses 0.5, and 0.2, 0.4, 0.6, 0.8 in its rate experiment; 0 is stationary).
"""

from __future__ import annotations

import math

import numpy as np

from lilac.envs.core import TaskSpec
from lilac.envs.schedules import FunctionSchedule, ScheduleLike, check_rate

EPISODE_STEPS = 150
GOAL_RADIUS = 0.1
GOAL_HEIGHT = 0.2
DEFAULT_RATE = 0.5
#: Meta-World's per-step end-effector displacement for a unit action (metres).
ACTION_SCALE = 0.01
#: Where Sawyer's hand settles after a reset, in the paper's frame (measured): Meta-World's mocap target
#: hand_init_pos (0, 0.6, 0.2) less (0, 0.7, 0), sagging a few millimetres under gravity.
HAND_START = np.array([0.0046, -0.0986, 0.1951])
#: The box Sawyer's hand reaches under full-throttle pushes, in the paper's frame (measured).
WORKSPACE_LOW = np.array([-0.505, -0.31, 0.045])
WORKSPACE_HIGH = np.array([0.505, 0.235, 0.5])

GOAL_SPEC = TaskSpec(shapes={"goal": (3,)}, low={"goal": -0.5}, high={"goal": 0.5})


def circle_goal(index: int, rate: float = DEFAULT_RATE) -> np.ndarray:
    """The paper's goal at episode ``index``."""
    return np.array([GOAL_RADIUS * math.cos(rate * index), GOAL_RADIUS * math.sin(rate * index), GOAL_HEIGHT])


def goal_schedule(rate: float = DEFAULT_RATE) -> FunctionSchedule:
    rate = check_rate(rate)
    return FunctionSchedule(lambda index: {"goal": circle_goal(index, rate)},
                            description=f"circle goal, rate {rate} rad/episode")


def reach_schedule(rate: float | None, schedule: ScheduleLike | None) -> ScheduleLike:
    """The environment's schedule: ``schedule`` if given, else the paper's circle at ``rate`` (default
    0.5). Both together are refused: the rate would silently go unused (a rate sweep over a custom
    schedule would run the same task at every rate)."""
    if schedule is None:
        return goal_schedule(DEFAULT_RATE if rate is None else rate)
    if rate is not None:
        raise ValueError(f"rate={rate!r} sets the paper's circle schedule and cannot be combined with "
                         f"schedule=")
    return schedule


def reach_reward(position: np.ndarray, goal: np.ndarray) -> float:
    """r(s) = -||s - s_g||_2."""
    return -float(np.linalg.norm(position - goal))
