"""``lilac/HalfCheetahVel-v0`` and ``lilac/HalfCheetahWindVel-v0`` (Appendix A.2 and A.3).

Gymnasium's HalfCheetah-v5 physics and 17-d observation, 50 steps per episode, never terminating.
The reward tracks a target velocity that moves between episodes,
r = -|v_s - v_g| - 0.05 ||a||_2 with v_g = 1.5 + 1.5 sin(0.5 i); the Wind+Vel variant also pushes
the torso along +x with a constant force f_w = 10 + 10 sin(0.2 i) newtons for the whole episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv

from lilac.envs.core import DPMDPEnv, TaskSpec
from lilac.envs.schedules import FunctionSchedule, ScheduleLike, sinusoid

EPISODE_STEPS = 50
#: Weight of the action's L2 norm (not squared) in the reward.
CTRL_COST_WEIGHT = 0.05

#: The appendix's schedules of the episode index i (from 1): v_g(i) in m/s and f_w(i) in newtons.
target_velocity = sinusoid(1.5, 1.5, 0.5)
wind_force = sinusoid(10.0, 10.0, 0.2)

VEL_SPEC = TaskSpec(shapes={"target_velocity": ()}, low={"target_velocity": 0.0},
                    high={"target_velocity": 3.0})
WIND_VEL_SPEC = TaskSpec(shapes={"target_velocity": (), "wind": ()},
                         low={"target_velocity": 0.0, "wind": 0.0},
                         high={"target_velocity": 3.0, "wind": 20.0})


def vel_schedule() -> FunctionSchedule:
    return FunctionSchedule(lambda index: {"target_velocity": target_velocity(index)},
                            description="v_g = 1.5 + 1.5 sin(0.5 i)")


def wind_vel_schedule() -> FunctionSchedule:
    return FunctionSchedule(lambda index: {"target_velocity": target_velocity(index),
                                           "wind": wind_force(index)},
                            description="v_g = 1.5 + 1.5 sin(0.5 i), f_w = 10 + 10 sin(0.2 i)")


class HalfCheetahVelEnv(DPMDPEnv):
    """HalfCheetah-v5 rewarded for running at the episode's target velocity.

    ``cheetah`` is the inner HalfCheetah-v5 env (its MuJoCo ``model`` and ``data``). ``info`` carries
    its ``x_position`` and ``x_velocity`` (v_s) besides the task. ``reset(seed=s)`` seeds it with
    ``s`` too, so with no wind the episodes start and run exactly as HalfCheetah-v5's with seed ``s``.
    """

    spec_of_task = VEL_SPEC
    default_schedule = staticmethod(vel_schedule)

    def __init__(self, schedule: ScheduleLike | None = None, oracle: bool = False,
                 oracle_noise: float | Sequence[float] = 0.0, episode_steps: int = EPISODE_STEPS,
                 render_mode: str | None = None):
        # An unsupported render_mode is refused by _init_lifetime before anything is rendered.
        self.cheetah = HalfCheetahEnv(render_mode=render_mode)
        inner = self.cheetah.observation_space
        self.observation_space = gym.spaces.Box(inner.low.astype(np.float32), inner.high.astype(np.float32),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(self.cheetah.action_space.low, self.cheetah.action_space.high,
                                           dtype=np.float32)
        self._init_lifetime(schedule if schedule is not None else self.default_schedule(), oracle,
                            episode_steps, render_mode, oracle_noise)
        self._target_velocity = 0.0
        self._cheetah_seed: int | None = None
        self._cheetah_info: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # The inner env draws the initial states with its own generator; _reset_sim seeds it with
        # the same seed, so a seeded lifetime starts from HalfCheetah-v5's state for that seed.
        self._cheetah_seed = seed
        observation, info = super().reset(seed=seed, options=options)
        info["x_position"] = self._cheetah_info["x_position"]
        return observation, info

    def _reset_sim(self, task):
        observation, self._cheetah_info = self.cheetah.reset(seed=self._cheetah_seed)
        self._target_velocity = float(task["target_velocity"])
        return observation

    def _step_sim(self, action):
        observation, _, _, _, info = self.cheetah.step(action)
        self._cheetah_info = info
        # math.hypot on a list is several times faster than np.linalg.norm for 6 entries.
        control_cost = CTRL_COST_WEIGHT * math.hypot(*action.tolist())
        return observation, -abs(info["x_velocity"] - self._target_velocity) - control_cost, False

    def step(self, action):
        # On this hot path an explicit base call and the base's own tuple cost half what super()
        # and unpacking do.
        result = DPMDPEnv.step(self, action)
        info, cheetah_info = result[4], self._cheetah_info
        info["x_position"] = cheetah_info["x_position"]
        info["x_velocity"] = cheetah_info["x_velocity"]
        return result

    def _sim_rngs(self) -> list[np.random.Generator]:
        return [self.cheetah.np_random]

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.cheetah.render()

    def close(self) -> None:
        self.cheetah.close()


class HalfCheetahWindVelEnv(HalfCheetahVelEnv):
    """HalfCheetahVel with a constant force of ``wind`` newtons along +x on the torso."""

    spec_of_task = WIND_VEL_SPEC
    default_schedule = staticmethod(wind_vel_schedule)

    def _reset_sim(self, task):
        observation = super()._reset_sim(task)
        # MuJoCo's reset zeroes xfrc_applied; set again, the force persists through every mj_step
        # of the episode. It acts at the torso's centre of mass, in the world frame.
        self.cheetah.data.xfrc_applied[self.cheetah.model.body("torso").id, 0] = task["wind"]
        return observation
