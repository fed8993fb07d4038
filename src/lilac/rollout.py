"""Acting in the environment: making it, keeping its state across a checkpoint, and playing one episode."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lilac.agents.base import Agent
from lilac.presets import algorithm
from lilac.runconfig import EnvFactory, RunError, RunSpec, env_name, import_factory, import_modules


def make_env(config: Mapping[str, Any], render_mode: str | None = None, factory: EnvFactory | None = None,
             env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """The run's environment: ``factory`` (or the one its config names) or ``gym.make`` of its id, with
    ``env_kwargs`` (default: the config's), and ``oracle=True`` for the oracle."""
    kwargs = dict(config["env_kwargs"] if env_kwargs is None else env_kwargs)
    if config["oracle"]:
        kwargs["oracle"] = True
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    if factory is None and config.get("env_factory"):
        factory = import_factory(config["env_id"])
    import_modules(config.get("imports", []))
    try:
        return factory(**kwargs) if factory is not None else gym.make(config["env_id"], **kwargs)
    except (ValueError, TypeError, gym.error.Error) as error:
        if config["oracle"] and "oracle" in str(error):
            raise RunError(f"--algo oracle needs an environment that takes oracle=True (every lilac/ "
                           f"environment and lilac.envs.DPMDPWrapper do); {config['env_id']} does not: "
                           f"{error}") from None
        raise RunError(f"cannot make {config['env_id']} with {kwargs}: {error}") from None


def lifetime_holder(env: gym.Env) -> Any:
    """The outermost layer of ``env`` that keeps a lifetime (every lilac/ environment, DPMDPWrapper)."""
    layer = env
    while True:
        if callable(getattr(type(layer), "lifetime_state", None)):
            return layer
        if not isinstance(layer, gym.Wrapper):
            return None
        layer = layer.env


def env_state(env: gym.Env) -> dict[str, Any]:
    """What a checkpoint between episodes keeps of the environment: its lifetime or, for an environment that
    keeps none, the generator its resets draw from."""
    holder = lifetime_holder(env)
    return (holder.lifetime_state() if holder is not None
            else {"np_random": env.unwrapped.np_random.bit_generator.state})


def restore_env_state(env: gym.Env, state: Mapping[str, Any]) -> None:
    holder = lifetime_holder(env)
    if holder is not None:
        holder.restore_lifetime_state(state)
    else:
        env.unwrapped.np_random.bit_generator.state = state["np_random"]


def first_reset(env: gym.Env, config: Mapping[str, Any], seed: int) -> tuple[np.ndarray, dict[str, Any]]:
    """The lifetime's first reset; a task the environment refuses (a schedule's value outside what it
    can simulate) is a bad argument of the run, not a crash."""
    try:
        return env.reset(seed=seed)
    except ValueError as error:
        raise RunError(f"{config['env_id']} with {config['env_kwargs']} refused its first task: "
                       f"{error}") from None


def make_agent(spec: RunSpec, env: gym.Env, hyper: Any) -> Agent:
    """The run's agent, for an environment of continuous observations and actions."""
    spaces = {"observation": env.observation_space, "action": env.action_space}
    for name, space in spaces.items():
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise RunError(f"{env_name(spec.env_id)} has the {name} space {space}; the agents here need flat "
                           f"continuous ones, Box of one dimension (as every lilac/ environment has), for "
                           f"observations and actions")
    return algorithm(spec.algo).agent(env.observation_space, env.action_space, hyper, spec.seed)


def parameters_finite(optimizer: torch.optim.Optimizer) -> bool:
    """Whether every trained parameter is finite (targets and running statistics follow from them)."""
    checks = [torch.isfinite(p).all() for group in optimizer.param_groups for p in group["params"]]
    return bool(torch.stack(checks).all())


@dataclass
class PlayedEpisode:
    """An episode (an Open World segment) as played, and where the environment stands after it."""

    task: Mapping[str, np.ndarray]
    task_index: int
    episode_return: float
    length: int
    obs: np.ndarray
    info: dict[str, Any]
    needs_reset: bool


def play_episode(env: gym.Env, agent: Agent, obs: np.ndarray, info: dict[str, Any], needs_reset: bool,
                 act: Callable[[np.ndarray], np.ndarray], observe: Callable[..., None],
                 frames: list[np.ndarray] | None = None, episode: int = 0,
                 segment_steps: int | None = None) -> PlayedEpisode:
    """The lifetime's next episode, the ``episode``-th: reset ``env`` if the last one ended (a never-ending
    world goes on from ``obs``), begin ``agent``'s episode, then step with ``act`` until it ends (or, with
    ``segment_steps``, after that many steps), handing each transition to ``observe``. With ``frames``, each
    rendered state is appended to it. An environment whose info has no ``task_index`` has the episode's
    number as its index, and one without ``task`` no task columns."""
    if needs_reset:
        obs, info = env.reset()
    task, task_index = info.get("task", {}), info.get("task_index", episode)
    agent.begin_episode(obs, info)
    episode_return, length = 0.0, 0
    while True:
        if frames is not None:
            frames.append(env.render())
        action = act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        observe(obs, action, reward, next_obs, terminated, truncated, info)
        episode_return += float(reward)
        length += 1
        obs = next_obs
        # A never-ending world ends an episode where its next segment starts, with no reset.
        if terminated or truncated or info.get("segment_start") or length == segment_steps:
            break
    needs_reset = bool(terminated or truncated)
    if frames is not None and needs_reset:  # otherwise the next segment's first frame shows it
        frames.append(env.render())
    return PlayedEpisode(task, task_index, episode_return, length, obs, info, needs_reset)
