"""A trained agent in your own loop: ``lilac.load(run_folder)``.

The agent is restored from the run's last checkpoint (the folder is only read) and acts as ``lilac evaluate``
has it act: the policy's mean action unless asked otherwise, LILAC's latent from its prior for each coming
episode and the prior carried forward with each finished episode's posterior, SLAC's from the episode's
history. Nothing is learned and nothing is stored. Because a latent belongs to an episode, the loop tells the
agent where episodes begin and end::

    import lilac

    agent = lilac.load("results/make-run/lilac")
    env = agent.make_env()                   # the run's environment, where its lifetime stopped
    for _ in range(5):
        obs, info = env.reset()
        agent.start_episode(obs, info)
        done = False
        while not done:
            action, _ = agent.predict(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(obs, action, reward, next_obs, terminated, truncated, info)
            obs, done = next_obs, terminated or truncated
        agent.end_episode()

``predict`` returns ``(action, None)``, Stable-Baselines3's shape. An episode played without ``observe``
(another process's, a log's) is handed over whole with ``end_episode(transitions)``. Any environment with the
run's spaces serves; ``make_env`` gives the run's own, continuing its lifetime, where ``lilac evaluate``
continues it.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from lilac.rollout import env_state, make_env, restore_env_state
from lilac.runconfig import RunError
from lilac.train import matmul_precision, restore_run

#: The arrays ``end_episode`` takes for a finished episode, one row per step.
TRANSITION_FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "truncated")


class TrainedAgent:
    """A run's agent for acting in a loop of one's own (see the module docstring)."""

    def __init__(self, run: str | Path, device: str = "cpu", threads: int = 1):
        with tempfile.TemporaryDirectory() as scratch:
            trainer = restore_run(Path(run), Path(scratch), threads, device=device)
        self._trainer = trainer
        self.agent = trainer.agent
        self.config: dict[str, Any] = trainer.config
        self.algo: str = trainer.config["algo"]
        self.observation_space: gym.Space = trainer.env.observation_space
        self.action_space: gym.Space = trainer.env.action_space
        #: The lifetime's episode count when the checkpoint was written; grows by one per ``end_episode``.
        self.episode: int = trainer.episode
        self._lifetime = env_state(trainer.env)
        trainer.env.close()
        self._in_episode = False

    @contextlib.contextmanager
    def _acting(self) -> Iterator[None]:
        with matmul_precision(self._trainer.matmul_precision), self._trainer.on_device():
            yield

    def make_env(self, render_mode: str | None = None) -> gym.Env:
        """The run's environment, continuing its lifetime where the checkpoint left it (its next reset starts
        the episode that comes next)."""
        trainer = self._trainer
        env = make_env(self.config, render_mode=render_mode,
                       factory=trainer.spec.env_id if callable(trainer.spec.env_id) else None,
                       env_kwargs=trainer.spec.env_kwargs)
        env.reset(seed=self.config["seed"])
        restore_env_state(env, self._lifetime)
        return env

    def check_env(self, env: gym.Env) -> None:
        """Refuse an environment whose spaces are not the run's, in one line."""
        for name, ours, theirs in (("observation", self.observation_space, env.observation_space),
                                   ("action", self.action_space, env.action_space)):
            if ours != theirs:
                raise RunError(f"the environment's {name} space {theirs} is not the run's {ours}; the agent "
                               f"acts only in environments of the spaces it was trained in")

    def start_episode(self, obs: np.ndarray, info: Mapping[str, Any] | None = None) -> None:
        """A new episode begins with ``obs``: LILAC takes the prior's latent for it."""
        self._check_obs(obs)
        with self._acting():
            self.agent.begin_episode(np.asarray(obs, np.float32), dict(info or {}))
        self._in_episode = True

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The action for ``obs`` in the current episode (the policy's mean, or a sample when not
        ``deterministic``), and no recurrent state (Stable-Baselines3's ``(action, state)``)."""
        self._require_episode("predict")
        self._check_obs(obs)
        with self._acting():
            action = self.agent.evaluation_action(np.asarray(obs, np.float32), deterministic)
        return action, None

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: Mapping[str, Any] | None = None) -> None:
        """One transition of the current episode, which the latent of what follows is inferred from."""
        self._require_episode("observe")
        with self._acting():
            self.agent.observe(np.asarray(obs, np.float32), np.asarray(action, np.float32), float(reward),
                               np.asarray(next_obs, np.float32), bool(terminated), bool(truncated),
                               dict(info or {}))

    def end_episode(self, transitions: Mapping[str, np.ndarray] | None = None) -> None:
        """The episode is over: carry the agent's acting state into the next one (LILAC's prior, fed this
        episode's posterior). ``transitions`` hands over an episode not observed step by step: arrays of the
        keys ``obs``, ``action``, ``reward``, ``next_obs``, ``terminated``, ``truncated``, a row a step."""
        self._require_episode("end_episode")
        if transitions is not None:
            for step in _rows(transitions):
                self.observe(*step)
        with self._acting():
            self.agent.end_evaluation_episode()
        self._in_episode = False
        self.episode += 1

    def _require_episode(self, call: str) -> None:
        if not self._in_episode:
            raise RunError(f"{call}() outside an episode: call start_episode(obs, info) first")

    def _check_obs(self, obs: np.ndarray) -> None:
        shape = np.shape(obs)
        if shape != self.observation_space.shape:
            raise RunError(f"an observation of shape {shape}; the run's observations have shape "
                           f"{self.observation_space.shape}")


def _rows(transitions: Mapping[str, np.ndarray]) -> Iterator[tuple]:
    missing = [name for name in TRANSITION_FIELDS if name not in transitions]
    if missing:
        raise RunError(f"a finished episode needs the arrays {list(TRANSITION_FIELDS)}; missing {missing}")
    columns = [np.asarray(transitions[name]) for name in TRANSITION_FIELDS]
    lengths = {len(column) for column in columns}
    if len(lengths) != 1:
        raise RunError(f"a finished episode's arrays must have one row per step; got lengths "
                       f"{dict(zip(TRANSITION_FIELDS, map(len, columns)))}")
    return zip(*columns)


def load(run: str | Path, device: str = "cpu", threads: int = 1) -> TrainedAgent:
    """The trained agent of a run folder written by ``lilac train``, restored from its last checkpoint on
    ``device`` ("cpu", "cuda" or "auto")."""
    return TrainedAgent(run, device, threads)
