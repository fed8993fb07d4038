"""A DP-MDP of any Gymnasium environment: a schedule of tasks and a function that sets each on the simulator.

As in NS-Gym's split of a scheduler from an update function, the schedule says *what* the task is at each
episode and ``apply(env, task)`` says *how* a task is set on the environment (a gravity, a mass, a goal):

    def set_gravity(env, task):
        env.g = float(task["g"])

    env = DPMDPWrapper(gym.make("Pendulum-v1"),
                       FunctionSchedule(lambda i: {"g": 10.0 + 2.0 * np.sin(0.3 * i)}), set_gravity)

The wrapped environment then behaves as the built-in ones do: ``info["task"]`` and ``info["task_index"]``
(from 1) in every reset's and step's info, ``oracle=True`` appending the flattened task to the observation,
``reset(seed=s)`` restarting the lifetime, ``reset(options={"task_index": k})`` choosing the coming episode's
index, and ``lifetime_state()`` / ``restore_lifetime_state()`` for exact resume between episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from lilac.envs.core import TaskLifetime, TaskSpec, oracle_space
from lilac.envs.schedules import Schedule, ScheduleLike, Task, schedule_from_spec

#: apply(unwrapped environment, task): sets the task's parameters on the simulator.
ApplyTask = Callable[[gym.Env, Mapping[str, Any]], None]


def task_spec_of(schedule: Schedule, low: float, high: float) -> TaskSpec:
    """The names and shapes of the tasks a schedule yields, read off its first task."""
    schedule.reseed(0)
    first = schedule.task(1)
    if not isinstance(first, Mapping) or not first:
        raise ValueError(f"the schedule must yield a mapping of task parameters, got {first!r}")
    shapes = {name: np.shape(value) for name, value in first.items()}
    return TaskSpec(shapes, {n: low for n in shapes}, {n: high for n in shapes})


class DPMDPWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``env`` made a DP-MDP: at every reset the lifetime moves to its next task, which ``apply`` sets on the
    unwrapped environment right after the wrapped reset (so that the reset cannot undo it).

    ``task_low`` / ``task_high`` bound the task entries in the oracle's observation space (default:
    unbounded).
    """

    def __init__(self, env: gym.Env, schedule: ScheduleLike, apply: ApplyTask, oracle: bool = False,
                 task_low: float = -np.inf, task_high: float = np.inf):
        gym.utils.RecordConstructorArgs.__init__(self, schedule=schedule, apply=apply, oracle=oracle,
                                                 task_low=task_low, task_high=task_high)
        gym.Wrapper.__init__(self, env)
        if not callable(apply):
            raise ValueError(f"apply must be a function apply(env, task), got {apply!r}")
        if not isinstance(oracle, (bool, np.bool_)):
            raise ValueError(f"oracle must be True or False, got {oracle!r}")
        if isinstance(schedule, Mapping):
            schedule = schedule_from_spec(schedule, 1)
        elif not (callable(getattr(schedule, "task", None)) and callable(getattr(schedule, "reseed", None))):
            raise ValueError(f"schedule must have task(index) and reseed(seed) methods "
                             f"(see lilac.envs.schedules), got {schedule!r}")
        self.apply = apply
        self.oracle = bool(oracle)
        self.task_spec = task_spec_of(schedule, task_low, task_high)
        self.lifetime = TaskLifetime(self.task_spec, schedule, first_index=1)
        self._rng = np.random.default_rng()
        if self.oracle:
            if not isinstance(env.observation_space, gym.spaces.Box):
                raise ValueError(f"oracle=True appends the task to a Box observation, "
                                 f"not {env.observation_space}")
            self.observation_space = oracle_space(env.observation_space, self.task_spec)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        if not self.oracle:
            return obs
        task = self.task_spec.flatten(self.lifetime.task)
        return np.concatenate([np.asarray(obs, dtype=np.float32), task]).astype(self.observation_space.dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        index = options.pop("task_index", None)
        if seed is not None or not self.lifetime.started:
            self._rng = np.random.default_rng(seed)
            self.lifetime.restart(self._rng)
        task = self.lifetime.move_to(index)
        obs, info = self.env.reset(seed=seed, options=options or None)
        self.apply(self.env.unwrapped, plain(task))
        return self._observe(obs), {**info, **self.lifetime.info()}

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, {**info, **self.lifetime.info()}

    def lifetime_state(self) -> dict[str, Any]:
        """The lifetime and the generators the next reset draws from (the wrapper's and the simulator's)."""
        return {"rng": self._rng.bit_generator.state, "lifetime": self.lifetime.state_dict(),
                "env_np_random": self.env.unwrapped.np_random.bit_generator.state}

    def restore_lifetime_state(self, state: Mapping[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]
        self.lifetime.load_state_dict(state["lifetime"])
        self.env.unwrapped.np_random.bit_generator.state = state["env_np_random"]
        if self.lifetime.index is not None:
            self.apply(self.env.unwrapped, plain(self.lifetime.task))


def plain(task: Task) -> dict[str, Any]:
    """A task as ``apply`` receives it: floats for scalar parameters, arrays for the others."""
    return {name: float(value) if np.ndim(value) == 0 else np.array(value) for name, value in task.items()}

