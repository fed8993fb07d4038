"""``lilac/PointReach-v0``: the Sawyer Reaching DP-MDP on a pure-numpy 3-D point mass.

Our addition, not the paper's: the same goal schedule, state (position in the paper's frame),
action (a displacement of at most 1 cm per axis per step, as Meta-World scales Sawyer's mocap),
reward and episode length as ``lilac/SawyerReach-v0``, with none of MuJoCo's cost, for fast tests,
demonstrations and learning checks.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from lilac.envs import raster
from lilac.envs.core import DPMDPEnv
from lilac.envs.reaching import (
    ACTION_SCALE,
    EPISODE_STEPS,
    GOAL_SPEC,
    HAND_START,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    reach_reward,
    reach_schedule,
)
from lilac.envs.schedules import ScheduleLike


class PointReachEnv(DPMDPEnv):
    """A point whose position moves by ``0.01 * clip(action, -1, 1)`` each step, kept in the workspace."""

    spec_of_task = GOAL_SPEC

    def __init__(self, rate: float | None = None, schedule: ScheduleLike | None = None, oracle: bool = False,
                 oracle_noise: float | Sequence[float] = 0.0, episode_steps: int = EPISODE_STEPS,
                 render_mode: str | None = None):
        self.observation_space = gym.spaces.Box(WORKSPACE_LOW.astype(np.float32),
                                                WORKSPACE_HIGH.astype(np.float32), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._init_lifetime(reach_schedule(rate, schedule), oracle,
                            episode_steps, render_mode, oracle_noise)
        self.position = HAND_START.copy()

    def _reset_sim(self, task):
        self.position = HAND_START.copy()
        return self.position

    def _step_sim(self, action):
        step = ACTION_SCALE * np.clip(action, -1.0, 1.0)
        self.position = np.clip(self.position + step, WORKSPACE_LOW, WORKSPACE_HIGH)
        return self.position, reach_reward(self.position, self.lifetime.task["goal"]), False

    def render(self):
        """Top view (x right, y up) beside a side view (x right, z up); the goal in red."""
        if self.render_mode != "rgb_array":
            return None
        size, half = 256, 0.3
        image = raster.blank(size, 2 * size)

        def pixel(u: float, v: float, centre_v: float, panel: int) -> tuple[float, float]:
            return (size / 2 - (v - centre_v) / half * size / 2,
                    panel * size + size / 2 + u / half * size / 2)

        goal = self.lifetime.task.get("goal", HAND_START)
        for panel, (axis, centre) in enumerate(((1, 0.0), (2, 0.2))):
            raster.ring(image, *pixel(0.0, centre if axis == 1 else 0.2, centre, panel),
                        0.1 / half * size / 2 if axis == 1 else 1, (190, 190, 190))
            raster.disc(image, *pixel(goal[0], goal[axis], centre, panel), 7, (210, 40, 40))
            raster.disc(image, *pixel(self.position[0], self.position[axis], centre, panel), 5, (40, 40, 200))
        image[:, size - 1:size + 1] = (120, 120, 120)
        return image
