"""``lilac/SawyerReach-v0``: Sawyer Reaching (Appendix A.1) on Meta-World's reach-v3 Sawyer.

The state is the end-effector position in the paper's frame, the action a change of that position
(Meta-World moves the hand's mocap by ``0.01 * clip(action, -1, 1)`` m per axis per step), the
reward ``-||s - s_g||`` and the goal s_g moves along the circle of :mod:`lilac.envs.reaching`.
Meta-World's own reward and goal sampling go unused and its horizon is lifted; its goal marker is
moved to s_g after each reset so that renders show it.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from metaworld.envs import SawyerReachEnvV3

from lilac.envs.core import DPMDPEnv
from lilac.envs.reaching import EPISODE_STEPS, GOAL_SPEC, reach_reward, reach_schedule
from lilac.envs.schedules import ScheduleLike, Task

#: Meta-World's frame less this is the paper's: it puts the goal circle's centre 10 cm in front of the
#: hand's start, where the whole circle lies inside the arm's reach.
FRAME_OFFSET = np.array([0.0, 0.7, 0.0])
#: Gripper command held on every step: open, the command Meta-World holds while resetting the hand,
#: so the fingers stay still.
GRIPPER_COMMAND = -1.0
#: Meta-World's reset vector (object xyz, goal xyz), frozen to its defaults. With a frozen vector its
#: reset_model redraws forever while the object lies within 0.15 of that goal in xy; these two are
#: 0.22 apart, so it never redraws. Only the object is used: the goal is replaced by ours.
FROZEN_RAND_VEC = np.array([0.0, 0.6, 0.02, -0.1, 0.8, 0.2])
#: The fixed camera that looks down on the table at an angle, showing the arm and the whole circle.
CAMERA = "corner3"
RENDER_SIZE = 256
#: Meta-World draws the goal red like its (unused) puck; green tells them apart.
GOAL_RGBA = np.array([0.1, 0.8, 0.1, 1.0])


class SawyerReachEnv(DPMDPEnv):
    """Meta-World's Sawyer reaching for a goal it does not observe, which moves between episodes.

    With its reset vector frozen, Meta-World draws no random numbers, so a reset always puts the arm
    in the same state; there is no simulator generator for a checkpoint to keep.
    """

    spec_of_task = GOAL_SPEC
    # One frame per step: Meta-World's step is 5 physics steps of 2.5 ms.
    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, rate: float | None = None, schedule: ScheduleLike | None = None, oracle: bool = False,
                 oracle_noise: float | Sequence[float] = 0.0, episode_steps: int = EPISODE_STEPS,
                 render_mode: str | None = None):
        # Meta-World clips the hand's observed position to this box, so no state can leave it.
        hand_space = SawyerReachEnvV3._HAND_SPACE
        self.observation_space = gym.spaces.Box((hand_space.low - FRAME_OFFSET).astype(np.float32),
                                                (hand_space.high - FRAME_OFFSET).astype(np.float32),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._init_lifetime(reach_schedule(rate, schedule), oracle,
                            episode_steps, render_mode, oracle_noise)

        self.sim = SawyerReachEnvV3(render_mode=render_mode, camera_name=CAMERA if render_mode else None,
                                    width=RENDER_SIZE, height=RENDER_SIZE)
        # Meta-World refuses to step until a task is set; a task would only supply the reset vector,
        # so set that directly, as its goal-hidden constructors do. Its observation already hides the
        # goal (_partially_observable is True from construction), and we read only the hand from it.
        self.sim._set_task_called = True
        self.sim._freeze_rand_vec = True
        self.sim._last_rand_vec = FROZEN_RAND_VEC.copy()
        # The episode length is ours (episode_steps); Meta-World's horizon must never end one first.
        self.sim.max_path_length = sys.maxsize
        self._goal_site = self.sim.model.site("goal").id
        self.sim.model.site_rgba[self._goal_site] = GOAL_RGBA
        self._sim_action = np.array([0.0, 0.0, 0.0, GRIPPER_COMMAND])

    def _reset_sim(self, task: Task) -> np.ndarray:
        self.sim.reset()
        target = task["goal"] + FRAME_OFFSET
        self.sim._target_pos = target
        self.sim.model.site_pos[self._goal_site] = target
        # Kinematics recompute the site's world position only at the next step; a render before it needs this.
        self.sim.data.site_xpos[self._goal_site] = target
        return self.sim.get_endeff_pos() - FRAME_OFFSET

    def _step_sim(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        self._sim_action[:3] = action
        state = self.sim.step(self._sim_action)[0][:3] - FRAME_OFFSET
        return state, reach_reward(state, self.lifetime.task["goal"]), False

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        # Meta-World's corner cameras are mounted rolled by 180 degrees: turn the image upright.
        return np.ascontiguousarray(self.sim.render()[::-1, ::-1])

    def close(self) -> None:
        self.sim.close()
        super().close()
