"""What the agents share: the episode being played, the metrics of an episode's updates, the update schedule,
and the off-policy agents' common state (replay, random phase, counters, generators).

``Agent`` is what the training loop asks of every algorithm, off-policy or not.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch

from lilac.agents.replay import EpisodeReplay


class Agent(Protocol):
    """What the lifelong loop and ``lilac evaluate`` call on an agent."""

    optimizer: torch.optim.Optimizer

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None: ...
    def act(self, obs: np.ndarray) -> np.ndarray: ...
    def record(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
               terminated: bool, truncated: bool, info: dict[str, Any]) -> None: ...
    def end_episode(self, episode: int) -> dict[str, float]: ...
    def evaluation_action(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray: ...
    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: dict[str, Any]) -> None: ...
    def end_evaluation_episode(self) -> None: ...
    def episode_log(self) -> dict[str, float]: ...
    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class UpdateSchedule(Protocol):
    """The fields of an off-policy config that say when and how often to update."""

    random_steps: int
    learning_starts: int
    updates_per_step: float


def as_tensor(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float32))


class EpisodeRecorder:
    """Collects the current episode's transitions until it ends."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self.obs, self.action, self.reward, self.next_obs, self.terminated = [], [], [], [], []

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        self.obs.append(np.asarray(obs, np.float32))
        self.action.append(np.asarray(action, np.float32))
        self.reward.append(float(reward))
        self.next_obs.append(np.asarray(next_obs, np.float32))
        self.terminated.append(float(terminated))

    def __len__(self) -> int:
        return len(self.reward)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"obs": np.stack(self.obs), "action": np.stack(self.action),
                "reward": np.asarray(self.reward, np.float32), "next_obs": np.stack(self.next_obs),
                "terminated": np.asarray(self.terminated, np.float32)}


def make_adam(groups: list[dict[str, Any]]) -> torch.optim.Adam:
    """One Adam over several parameter groups, groups sharing a learning rate merged.

    The fused implementation updates each tensor in one kernel; on this project's CPU a whole 2x256
    SAC update runs about 1.15x faster with it than with the foreach one (docs/experiments.md, "Where an
    update's time goes")."""
    merged: dict[float, list[torch.Tensor]] = {}
    for group in groups:
        merged.setdefault(float(group["lr"]), []).extend(group["params"])
    return torch.optim.Adam([{"params": params, "lr": lr} for lr, params in merged.items()], fused=True)


class MetricAccumulator:
    """Sums losses as tensors and reads them once per episode: no host sync per gradient step, and
    two operations per step (stack, add) whatever the number of metrics. Steps may report different
    metrics (LILAC's model losses come only on its model steps): each is the mean over the steps that
    reported it."""

    def __init__(self):
        # One running sum and count per set of metric names, in the order the names came.
        self.sums: dict[tuple[str, ...], list] = {}

    def add(self, values: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            stacked = torch.stack(list(values.values()))
        names = tuple(values)
        if names in self.sums:
            self.sums[names][0] += stacked
            self.sums[names][1] += 1
        else:
            self.sums[names] = [stacked, 1]

    def means(self) -> dict[str, float]:
        totals: dict[str, list[float]] = {}
        for names, (sums, count) in self.sums.items():
            for name, value in zip(names, sums.double().tolist()):
                total = totals.setdefault(name, [0.0, 0])
                total[0] += value
                total[1] += count
        return {name: value / count for name, (value, count) in totals.items()}


def updates_due(config: UpdateSchedule, env_steps: int, episode_steps: int, debt: float) -> tuple[int, float]:
    """Gradient steps to run after an episode, carrying fractional steps over to the next one."""
    if env_steps <= config.learning_starts:
        return 0, debt
    owed = debt + config.updates_per_step * min(episode_steps, env_steps - config.learning_starts)
    return int(owed), owed - int(owed)


class OffPolicyAgent:
    """What SAC, LILAC and SLAC share in the lifelong loop: the episode being played, the replay of
    whole episodes, the random-action phase, the update schedule, counters and generators.

    An agent adds its networks, ``act`` after the random phase (``policy_action``), ``end_episode``
    and the rest of its state (``state_dict`` and ``load_state_dict`` extend these).
    """

    def __init__(self, action_space: gym.spaces.Box, config: UpdateSchedule, replay: EpisodeReplay,
                 seed: int):
        self.config = config
        self.action_space = action_space
        self.replay = replay
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.recorder = EpisodeRecorder()
        self.env_steps = 0
        self.gradient_steps = 0
        self.update_debt = 0.0

    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.recorder.clear()

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.env_steps < self.config.random_steps:
            return self.rng.uniform(self.action_space.low, self.action_space.high).astype(np.float32)
        with torch.no_grad():
            return self.policy_action(obs)

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        raise NotImplementedError

    def record(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        self.observe(obs, action, reward, next_obs, terminated, truncated, info)
        self.env_steps += 1

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: dict[str, Any]) -> None:
        """What acting in the rest of the episode needs of a step (the episode so far); all that an
        evaluation, which learns nothing, does with it."""
        # Only termination is stored: a truncated episode's last state still bootstraps.
        self.recorder.add(obs, action, reward, next_obs, terminated)

    # -- evaluation: acting without learning ---------------------------------------------------
    def evaluation_action(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action (its mean, unless ``deterministic`` is false), never the random phase's."""
        with torch.no_grad():
            return self.policy_action(obs, deterministic)

    def end_evaluation_episode(self) -> None:
        """Carry the acting state into the next episode without storing this one or learning from it."""

    def end_episode(self, episode: int) -> dict[str, float]:
        """Store the finished episode, then take the gradient steps it makes due (Algorithm 1's inner loop;
        Stable-Baselines3 splits ``learn`` from ``train`` the same way). An algorithm adds to the episode
        what it stores beside it (``episode_extras``), does what comes before its updates
        (``before_updates``), and says when it can first update (``ready_to_update``)."""
        count = self.store_episode(episode, self.episode_extras())
        logged = self.before_updates(count)
        metrics = MetricAccumulator()
        if self.ready_to_update():
            for _ in range(count):
                metrics.add(self.update())
        return {**logged, **metrics.means()}

    def episode_extras(self) -> dict[str, torch.Tensor] | None:
        """Tensors stored with the finished episode (LILAC: the prior's state when it was played)."""
        return None

    def before_updates(self, count: int) -> dict[str, float]:
        """Work between storing the episode and its ``count`` gradient steps; what it logs."""
        return {}

    def ready_to_update(self) -> bool:
        return True

    def update(self) -> dict[str, torch.Tensor]:
        """One gradient step; its losses and diagnostics."""
        raise NotImplementedError

    def store_episode(self, number: int, extras: dict[str, torch.Tensor] | None = None) -> int:
        """Move the finished episode into the replay; the number of gradient steps now due."""
        length = len(self.recorder)
        self.replay.add_episode(number, self.recorder.arrays(), extras)
        count, self.update_debt = updates_due(self.config, self.env_steps, length, self.update_debt)
        return count

    def episode_log(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {"replay": self.replay.state_dict(), "generator": self.generator.get_state(),
                "rng": self.rng.bit_generator.state, "env_steps": self.env_steps,
                "gradient_steps": self.gradient_steps, "update_debt": self.update_debt}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.replay.load_state_dict(state["replay"])
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
        self.env_steps = state["env_steps"]
        self.gradient_steps = state["gradient_steps"]
        self.update_debt = state["update_debt"]
