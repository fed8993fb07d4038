"""The DP-MDP core shared by every environment: task specs, the lifetime's task index, oracle
observations, reset semantics and checkpointable lifetime state.

Conventions (one interface for every environment):

- ``info["task_index"]``: the paper's index, the episode i counted from 1, or the Open World's
  segment k = floor(t / segment_length); in reset's info and in every step's.
- ``info["task"]``: the current task's true parameters, a dict of floats (scalar parameters) and
  float arrays (vector parameters).
- ``reset(seed=s)`` restarts the lifetime (task index back to the first, schedule reseeded);
  ``reset(options={"task_index": k})`` makes the coming episode's index k.
- ``oracle=True`` appends the flattened task to the observation; ``oracle_noise=sigma`` adds to it
  Gaussian noise of standard deviation sigma (in the task's own units; one value, or one per entry of
  the flattened task), drawn once per task, as if the task were known only to that precision.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from lilac.envs.schedules import Schedule, ScheduleLike, Task, representative_tasks, schedule_from_spec

#: Option keys that ``reset(options=...)`` accepts.
RESET_OPTIONS = ("task_index",)


@dataclass(frozen=True)
class TaskSpec:
    """Names, shapes and plausible bounds of an environment's task parameters."""

    shapes: Mapping[str, tuple[int, ...]]
    low: Mapping[str, float]
    high: Mapping[str, float]

    @property
    def size(self) -> int:
        return sum(math.prod(s) for s in self.shapes.values())

    def validate(self, values: Mapping[str, Any], source: str) -> Task:
        """Check a schedule's output against the spec; return read-only float arrays."""
        if not isinstance(values, Mapping) or set(values) != set(self.shapes):
            got = sorted(values) if isinstance(values, Mapping) else type(values).__name__
            raise ValueError(f"{source} must yield the task parameters {sorted(self.shapes)}, got {got}")
        task = {}
        for name, shape in self.shapes.items():
            array = np.array(values[name], dtype=np.float64)
            if array.shape != shape:
                raise ValueError(f"{source} yielded {name!r} of shape {array.shape}; expected shape {shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"{source} yielded a non-finite {name!r}: {array}")
            array.setflags(write=False)
            task[name] = array
        return task

    def flatten(self, task: Task) -> np.ndarray:
        return np.concatenate([np.ravel(task[name]) for name in self.shapes]).astype(np.float32)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = [np.full(math.prod(s), self.low[n]) for n, s in self.shapes.items()]
        high = [np.full(math.prod(s), self.high[n]) for n, s in self.shapes.items()]
        return np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32)


def oracle_space(base: gym.spaces.Box, spec: TaskSpec,
                 noise_std: np.ndarray | None = None) -> gym.spaces.Box:
    """The observation space with the flattened task appended; the entries given Gaussian noise
    (``noise_std`` > 0) are unbounded, as a task near its bounds plus noise can leave them."""
    low, high = spec.bounds()
    if noise_std is not None:
        low, high = np.where(noise_std > 0, -np.inf, low), np.where(noise_std > 0, np.inf, high)
    return gym.spaces.Box(np.concatenate([base.low, low]).astype(np.float32),
                          np.concatenate([base.high, high]).astype(np.float32), dtype=np.float32)


def check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


#: Mixed into the oracle noise's seed so that its stream differs from any other drawn from the
#: lifetime's seed.
ORACLE_NOISE_STREAM = 0x0AC1E


def check_oracle_noise(value: Any, oracle: bool, size: int) -> np.ndarray | None:
    """The noise's standard deviation per entry of the flattened task, or None for an exact oracle."""
    entries = np.atleast_1d(np.array(value, dtype=object))
    numeric = all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                  for v in entries)
    if not numeric or entries.ndim != 1 or len(entries) not in (1, size) \
            or not all(math.isfinite(v) and v >= 0 for v in entries):
        raise ValueError(f"oracle_noise must be a finite number >= 0 or a list of {size} of them "
                         f"(one per task entry), got {value!r}")
    std = np.broadcast_to(entries.astype(np.float64), (size,)).copy()
    if not std.any():
        return None
    if not oracle:
        raise ValueError(f"oracle_noise={value!r} perturbs the oracle's task observation and needs "
                         f"oracle=True")
    return std


def check_schedule(schedule: Any, spec: TaskSpec, first_index: int = 1) -> Schedule:
    """A schedule object as it is, or one built from a mapping spec (``schedule_from_spec``).

    A spec's wrong parameter names, shapes or non-finite values surface here, when the environment
    is made, named by the spec, rather than when the lifetime first reaches them."""
    if isinstance(schedule, Mapping):
        built = schedule_from_spec(schedule, first_index)
        for task in representative_tasks(built, first_index):
            spec.validate(task, f"schedule {dict(schedule)}")
        return built
    if not (callable(getattr(schedule, "task", None)) and callable(getattr(schedule, "reseed", None))):
        raise ValueError(f"schedule must have task(index) and reseed(seed) methods "
                         f"(see lilac.envs.schedules), got {schedule!r}")
    return schedule


class TaskLifetime:
    """The task index and current task over one environment's lifetime."""

    def __init__(self, spec: TaskSpec, schedule: ScheduleLike, first_index: int):
        self.spec = spec
        self.schedule = check_schedule(schedule, spec, first_index)
        self.first_index = first_index
        self.seed: int | None = None
        self.index: int | None = None
        self.task: Task = {}

    @property
    def started(self) -> bool:
        return self.seed is not None

    def restart(self, rng: np.random.Generator) -> None:
        """A new lifetime: reseed the schedule from ``rng``; the next index is the first."""
        self.seed = int(rng.integers(2**63 - 1))
        self.schedule.reseed(self.seed)
        self.index = None

    def move_to(self, index: int | None = None) -> Task:
        """Enter task ``index``, or the one after the current."""
        if index is None:
            index = self.first_index if self.index is None else self.index + 1
        elif isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < self.first_index:
            raise ValueError(f"options['task_index'] must be an integer >= {self.first_index}, got {index!r}")
        self.index = int(index)
        self.task = self.spec.validate(self.schedule.task(self.index), f"schedule {self.schedule!r}")
        return self.task

    def info(self) -> dict[str, Any]:
        """``task_index`` and ``task``: scalar parameters as floats, the others as fresh array copies
        (users keep infos, and Gymnasium's checker forbids infos that share data)."""
        return {"task_index": self.index,
                "task": {name: float(value) if value.ndim == 0 else value.copy()
                         for name, value in self.task.items()}}

    def state_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "index": self.index}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.seed, self.index = state["seed"], state["index"]
        if self.seed is not None:
            self.schedule.reseed(self.seed)
        if self.index is not None:
            self.move_to(self.index)


class DPMDPEnv(gym.Env):
    """Base of the episodic DP-MDP environments: one task per episode, index i from 1.

    A subclass sets ``observation_space`` (without the task), ``action_space``, ``spec_of_task``
    and implements ``_reset_sim(task) -> obs`` and ``_step_sim(action) -> (obs, reward, terminated)``.
    It truncates its own episodes at ``episode_steps``, part of the task's definition in the paper.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    spec_of_task: TaskSpec
    first_task_index = 1

    def _init_lifetime(self, schedule: ScheduleLike, oracle: bool, episode_steps: int,
                       render_mode: str | None, oracle_noise: float | Sequence[float] = 0.0) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        if not isinstance(oracle, (bool, np.bool_)):
            raise ValueError(f"oracle must be True or False, got {oracle!r}")
        self.render_mode = render_mode
        self.oracle = bool(oracle)
        self.oracle_noise = check_oracle_noise(oracle_noise, self.oracle, self.spec_of_task.size)
        self._oracle_error: tuple[tuple[int, int], np.ndarray] | None = None
        self.episode_steps = check_positive_int(episode_steps, "episode_steps")
        self.lifetime = TaskLifetime(self.spec_of_task, schedule, self.first_task_index)
        self.state_space = self.observation_space
        if self.oracle:
            self.observation_space = oracle_space(self.observation_space, self.spec_of_task,
                                                  self.oracle_noise)
        self._elapsed = 0

    # -- subclass hooks ------------------------------------------------------------------------
    def _reset_sim(self, task: Task) -> np.ndarray:
        raise NotImplementedError

    def _step_sim(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        raise NotImplementedError

    def _sim_rngs(self) -> list[np.random.Generator]:
        """Generators besides ``np_random`` whose state a checkpoint must keep."""
        return []

    # -- Gymnasium API -------------------------------------------------------------------------
    def _observe(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state).astype(np.float32)
        if not self.oracle:
            return state
        task = self.spec_of_task.flatten(self.lifetime.task)
        return np.concatenate([state, task + self._task_error() if self.oracle_noise is not None else task])

    def _task_error(self) -> np.ndarray:
        """The current task's oracle noise: a function of the lifetime's seed and the task index alone,
        so it needs no checkpoint state and draws nothing from ``np_random`` (a noisy oracle and an exact
        one with the same seed live the same lifetime)."""
        key = (self.lifetime.seed, self.lifetime.index)
        if self._oracle_error is None or self._oracle_error[0] != key:
            rng = np.random.default_rng([ORACLE_NOISE_STREAM, *key])
            self._oracle_error = (key, rng.normal(0.0, self.oracle_noise).astype(np.float32))
        return self._oracle_error[1]

    def _start_task(self, seed: int | None, options: Mapping[str, Any] | None) -> Task:
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(RESET_OPTIONS)}")
        if seed is not None or not self.lifetime.started:
            self.lifetime.restart(self.np_random)
        return self.lifetime.move_to(options.get("task_index"))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        task = self._start_task(seed, options)
        self._elapsed = 0
        return self._observe(self._reset_sim(task)), self.lifetime.info()

    def step(self, action):
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        state, reward, terminated = self._step_sim(action)
        self._elapsed += 1
        truncated = self._elapsed >= self.episode_steps and not terminated
        return self._observe(state), float(reward), bool(terminated), bool(truncated), self.lifetime.info()

    # -- checkpoints ---------------------------------------------------------------------------
    def lifetime_state(self) -> dict[str, Any]:
        """What a checkpoint taken between episodes needs to continue this lifetime exactly."""
        return {"np_random": self.np_random.bit_generator.state,
                "sim_rngs": [g.bit_generator.state for g in self._sim_rngs()],
                "lifetime": self.lifetime.state_dict()}

    def restore_lifetime_state(self, state: Mapping[str, Any]) -> None:
        self.np_random.bit_generator.state = state["np_random"]
        for generator, saved in zip(self._sim_rngs(), state["sim_rngs"], strict=True):
            generator.bit_generator.state = saved
        self.lifetime.load_state_dict(state["lifetime"])
