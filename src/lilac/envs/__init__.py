"""Non-stationary environments (DP-MDPs), registered with Gymnasium as ``lilac/<Name>-v0``.

Importing :mod:`lilac` (or :mod:`lilac.envs`) registers them; the simulators are imported only when
an environment is made.
"""

from __future__ import annotations

import functools
import importlib
import inspect
from typing import Any

import gymnasium as gym

from lilac.envs.core import DPMDPEnv, TaskLifetime, TaskSpec
from lilac.envs.schedules import (
    ConstantSchedule,
    FunctionSchedule,
    GaussianRandomWalk,
    MarkovJumps,
    Schedule,
    ScheduleLike,
    schedule_from_spec,
)
from lilac.envs.wrapper import DPMDPWrapper

#: Environment id -> entry point.
ENVIRONMENTS = {
    "lilac/SawyerReach-v0": "lilac.envs.sawyer_reach:SawyerReachEnv",
    "lilac/HalfCheetahVel-v0": "lilac.envs.half_cheetah:HalfCheetahVelEnv",
    "lilac/HalfCheetahWindVel-v0": "lilac.envs.half_cheetah:HalfCheetahWindVelEnv",
    "lilac/MinitaurMass-v0": "lilac.envs.minitaur:MinitaurMassEnv",
    "lilac/OpenWorld-v0": "lilac.envs.open_world:OpenWorldEnv",
    "lilac/PointReach-v0": "lilac.envs.point_reach:PointReachEnv",
}


def environment_class(env_id: str) -> type:
    """The class behind a ``lilac/*`` id (imports its simulator)."""
    if env_id not in ENVIRONMENTS:
        raise ValueError(f"unknown environment {env_id!r}; available: {sorted(ENVIRONMENTS)}")
    module, name = ENVIRONMENTS[env_id].split(":")
    return getattr(importlib.import_module(module), name)


def _construct(env_id: str, **kwargs: Any) -> gym.Env:
    """Make the environment, turning an unknown keyword into a ValueError that lists the allowed ones."""
    cls = environment_class(env_id)
    allowed = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(f"{env_id} got unknown keyword argument(s) {unknown}; allowed: {allowed}")
    return cls(**kwargs)


def register_all() -> None:
    for env_id in ENVIRONMENTS:
        if env_id not in gym.registry:
            # The environments truncate their own episodes (the length is part of each task's
            # definition), so no TimeLimit is stacked on top; pass max_episode_steps to add one.
            gym.register(id=env_id, entry_point=functools.partial(_construct, env_id))


register_all()

__all__ = ["ENVIRONMENTS", "ConstantSchedule", "DPMDPEnv", "DPMDPWrapper", "FunctionSchedule",
           "GaussianRandomWalk", "MarkovJumps", "Schedule", "ScheduleLike", "TaskLifetime", "TaskSpec",
           "environment_class", "register_all", "schedule_from_spec"]
