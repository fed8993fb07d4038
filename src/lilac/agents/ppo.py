"""Proximal policy optimisation (Schulman et al., 2017), the paper's on-policy baseline.

In the lifelong loop (the paper runs it for 10 million steps):

1. Act with a diagonal Gaussian policy whose log-std does not depend on the state. The raw
   sample is stored; the environment receives it clipped to the action box.
2. Store each transition in a rollout of ``n_steps`` that runs across episode boundaries.
   A trajectory ends in the rollout when the episode terminates (the value of what follows is 0),
   when it is truncated (the value of the state it stopped in is bootstrapped), and at the end of
   the rollout (likewise bootstrapped). An Open World segment ends an "episode" of the loop without
   ending the trajectory, so nothing is cut there.
3. When the rollout is full (possibly mid-episode), compute advantages by generalised advantage
   estimation (GAE) and run ``n_epochs`` epochs of minibatch steps on the clipped surrogate
   objective, the value loss and an entropy bonus, with gradient-norm clipping; then start an
   empty rollout.

Observations are normalised by their running mean and variance and clipped; rewards are divided
by the running standard deviation of the discounted return and clipped, as the VecNormalize
wrappers of OpenAI baselines and SB3 do for MuJoCo. Every buffer has a fixed size, so a checkpoint
is as small after 10 million steps as after one rollout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from lilac.agents.base import MetricAccumulator, as_tensor
from lilac.agents.config import MATMUL_PRECISION_HELP, check_fields, check_matmul_precision, hp
from lilac.agents.device import random_draw
from lilac.agents.distributions import DiagGaussian
from lilac.agents.networks import mlp
from lilac.agents.normalization import NORM_EPS, RunningMeanStd

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


@dataclass
class PPOConfig:
    """PPO hyperparameters: Schulman et al. (2017)'s MuJoCo settings (SB3's defaults), networks as SAC's."""

    hidden: list = hp([256, 256], "hidden layer widths of the actor and of the critic, as SAC's (Appendix B)")
    activation: str = hp("tanh", "hidden-layer nonlinearity: tanh (Schulman et al. 2017, SB3) or relu")
    n_steps: int = hp(2048, "environment steps per rollout; the policy is updated each time it is full")
    batch_size: int = hp(64, "transitions per minibatch gradient step")
    n_epochs: int = hp(10, "passes over each rollout, in freshly shuffled minibatches")
    lr: float = hp(3e-4, "Adam learning rate of actor, log-std and critic (constant)")
    gamma: float = hp(0.99, "discount factor")
    gae_lambda: float = hp(0.95, "GAE lambda: bias-variance trade-off of the advantage estimates")
    clip_range: float = hp(0.2, "clip epsilon of the probability ratio in the surrogate objective")
    # Schulman et al. (2017) use no entropy bonus on MuJoCo and SB3 defaults to none: with a
    # state-independent log-std, the bonus only pushes the std up, and exploration is left to the
    # std the policy gradient learns.
    ent_coef: float = hp(0.0, "entropy bonus coefficient (0: none, as on MuJoCo in Schulman et al. 2017)")
    vf_coef: float = hp(0.5, "weight of the value loss in the summed loss whose gradient norm is clipped")
    max_grad_norm: float = hp(0.5, "clip the global gradient norm of each minibatch step to this")
    init_log_std: float = hp(0.0, "initial log standard deviation of the policy (state-independent)")
    standardize_obs: bool = hp(True, "observations in units of their running mean and spread")
    clip_obs: float = hp(10.0, "clip normalised observations to [-clip_obs, clip_obs]")
    normalize_reward: bool = hp(True, "divide rewards by the running std of the discounted return")
    clip_reward: float = hp(10.0, "clip normalised rewards to [-clip_reward, clip_reward]")
    matmul_precision: str = hp("highest", MATMUL_PRECISION_HELP)

    def __post_init__(self):
        check_matmul_precision(self.matmul_precision)
        check_fields(self, positive=("n_steps", "batch_size", "n_epochs", "lr", "clip_range", "max_grad_norm",
                                     "clip_obs", "clip_reward"),
                     non_negative=("ent_coef", "vf_coef"), unit=("gamma", "gae_lambda"), widths=("hidden",),
                     choices={"activation": sorted(ACTIVATIONS)})


# -- normalisation ------------------------------------------------------------------------------


class ObservationNormalizer:
    """(obs - mean) / std over every observation the policy acted on, clipped."""

    def __init__(self, dim: int, clip: float, enabled: bool):
        self.stats = RunningMeanStd((dim,))
        self.clip = clip
        self.enabled = enabled

    def __call__(self, obs: np.ndarray, update: bool) -> np.ndarray:
        obs = np.asarray(obs, np.float64).reshape(-1)
        if not self.enabled:
            return obs.astype(np.float32)
        if update:
            self.stats.update(obs)
        normalised = (obs - self.stats.mean) / np.sqrt(self.stats.var + NORM_EPS)
        return np.clip(normalised, -self.clip, self.clip).astype(np.float32)


class RewardScaler:
    """r / std(R), R the running discounted return of the current trajectory; clipped.

    Dividing without centring keeps the sign of rewards (and so what termination means), while
    bringing returns of any environment to a scale the critic's initialisation and learning rate suit.
    """

    def __init__(self, gamma: float, clip: float, enabled: bool):
        self.stats = RunningMeanStd()
        self.gamma = gamma
        self.clip = clip
        self.enabled = enabled
        self.discounted_return = 0.0

    def __call__(self, reward: float, trajectory_ends: bool) -> float:
        if not self.enabled:
            return float(reward)
        self.discounted_return = self.gamma * self.discounted_return + float(reward)
        self.stats.update(self.discounted_return)
        scaled = float(reward) / math.sqrt(float(self.stats.var) + NORM_EPS)
        scaled = max(-self.clip, min(self.clip, scaled))
        if trajectory_ends:
            self.discounted_return = 0.0
        return scaled

    def state_dict(self) -> dict[str, Any]:
        return {"stats": self.stats.state_dict(), "discounted_return": self.discounted_return}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stats.load_state_dict(state["stats"])
        self.discounted_return = state["discounted_return"]


# -- the rollout and its advantages -------------------------------------------------------------
class Rollout:
    """The current policy's transitions since the last update (up to ``capacity``), across episodes.

    ``ends[t]`` marks a trajectory stopping after step t within the rollout; ``bootstrap[t]`` is
    then the value of the state that follows (0 after a termination).
    """

    def __init__(self, capacity: int, obs_dim: int, action_dim: int):
        self.capacity = capacity
        self.data = {"obs": np.zeros((capacity, obs_dim), np.float32),
                     "action": np.zeros((capacity, action_dim), np.float32),
                     "log_prob": np.zeros(capacity, np.float32), "value": np.zeros(capacity, np.float32),
                     "reward": np.zeros(capacity, np.float32), "ends": np.zeros(capacity, bool),
                     "bootstrap": np.zeros(capacity, np.float32)}
        self.pos = 0

    @property
    def full(self) -> bool:
        return self.pos == self.capacity

    def add(self, obs: np.ndarray, action: np.ndarray, log_prob: float, value: float, reward: float) -> None:
        t = self.pos
        for name, item in (("obs", obs), ("action", action), ("log_prob", log_prob), ("value", value),
                           ("reward", reward), ("ends", False), ("bootstrap", 0.0)):
            self.data[name][t] = item
        self.pos += 1

    def clear(self) -> None:
        self.pos = 0

    def end_trajectory(self, next_value: float) -> None:
        """The trajectory stops after the last added step; ``next_value`` is what follows it."""
        self.data["ends"][self.pos - 1] = True
        self.data["bootstrap"][self.pos - 1] = next_value

    def state_dict(self) -> dict[str, Any]:
        # Slots past ``pos`` are rewritten by ``add`` before they are read, so only the filled ones travel.
        return {"pos": self.pos, "data": {k: v[: self.pos].copy() for k, v in self.data.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["pos"] > self.capacity:
            raise ValueError(f"a rollout of {state['pos']} steps does not fit n_steps = {self.capacity}")
        self.pos = state["pos"]
        for name, values in state["data"].items():
            self.data[name][: self.pos] = values


def generalized_advantages(rewards: np.ndarray, values: np.ndarray, bootstrap: np.ndarray, ends: np.ndarray,
                           gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """GAE (Schulman et al. 2016) over a rollout that may hold several trajectories.

    A_t = delta_t + gamma lam A_{t+1} within a trajectory, with
    delta_t = r_t + gamma V(s_{t+1}) - V(s_t), where V(s_{t+1}) is ``values[t+1]`` while the
    trajectory continues and ``bootstrap[t]`` where it ends after t (``ends[t]``, true at the last
    step). Returns the advantages and the value targets A_t + V(s_t).
    """
    if not ends[-1]:
        raise ValueError("the last step of a rollout must end its trajectory (bootstrapped or terminal)")
    advantages = np.zeros(len(rewards), np.float64)
    following = 0.0
    for t in reversed(range(len(rewards))):
        if ends[t]:
            next_value, following = float(bootstrap[t]), 0.0
        else:
            next_value = float(values[t + 1])
        delta = float(rewards[t]) + gamma * next_value - float(values[t])
        following = delta + gamma * lam * following
        advantages[t] = following
    return advantages, advantages + values


# -- policy and critic --------------------------------------------------------------------------
def clipped_surrogate_loss(log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor,
                           clip_range: float) -> torch.Tensor:
    """-L^CLIP = -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)), rho = pi(a|s) / pi_old(a|s)."""
    ratio = (log_prob - old_log_prob).exp()
    clipped = ratio.clamp(1.0 - clip_range, 1.0 + clip_range)
    return -torch.min(ratio * advantages, clipped * advantages).mean()


def orthogonal_init(net: nn.Sequential, output_gain: float) -> nn.Sequential:
    """Orthogonal weights (gain sqrt 2 in hidden layers), zero biases, as OpenAI baselines and SB3 do.

    The small output gain of the policy makes its initial mean near 0 everywhere, so early
    exploration is set by the log-std rather than by a random initial mapping.
    """
    linears = [m for m in net if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, output_gain if i == len(linears) - 1 else math.sqrt(2.0))
        nn.init.zeros_(layer.bias)
    return net


class GaussianActorCritic(nn.Module):
    """Separate MLPs: the policy mean mu(s) with a free log-std vector, and the state value V(s)."""

    def __init__(self, obs_dim: int, action_dim: int, config: PPOConfig):
        super().__init__()
        activation = ACTIVATIONS[config.activation]
        self.actor = orthogonal_init(mlp(obs_dim, config.hidden, action_dim, activation), 0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(config.init_log_std)))
        self.critic = orthogonal_init(mlp(obs_dim, config.hidden, 1, activation), 1.0)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def entropy(self) -> torch.Tensor:
        """Entropy of the policy, the same in every state: sum_i log std_i + d/2 log(2 pi e)."""
        return self.log_std.sum() + 0.5 * self.log_std.numel() * math.log(2.0 * math.pi * math.e)

    def losses(self, obs: torch.Tensor, action: torch.Tensor, old_log_prob: torch.Tensor,
               advantages: torch.Tensor, returns: torch.Tensor, clip_range: float) -> dict[str, torch.Tensor]:
        """Policy, value and entropy terms of one minibatch, and diagnostics of the policy change."""
        # Per-minibatch advantage normalisation (baselines, SB3) makes the step size independent of
        # the reward scale; a single sample has no spread to normalise by.
        if len(advantages) > 1:
            advantages = (advantages - advantages.mean()) / (advantages.std() + NORM_EPS)
        log_prob = DiagGaussian(self.actor(obs), self.log_std).log_prob(action)
        log_ratio = log_prob - old_log_prob
        with torch.no_grad():
            approx_kl = (log_ratio.exp() - 1.0 - log_ratio).mean()
            clip_fraction = ((log_ratio.exp() - 1.0).abs() > clip_range).float().mean()
        return {"policy_loss": clipped_surrogate_loss(log_prob, old_log_prob, advantages, clip_range),
                "value_loss": (self.value(obs) - returns).pow(2).mean(), "entropy": self.entropy(),
                "approx_kl": approx_kl, "clip_fraction": clip_fraction}


# -- the agent ----------------------------------------------------------------------------------
class PPOAgent:
    """PPO in the lifelong loop: one rollout across episodes, updated whenever it is full."""

    name = "ppo"

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box, config: PPOConfig,
                 seed: int):
        self.config = config
        self.action_low, self.action_high = action_space.low, action_space.high
        obs_dim = int(np.prod(observation_space.shape))
        action_dim = int(np.prod(action_space.shape))
        self.model = GaussianActorCritic(obs_dim, action_dim, config)
        # eps 1e-5 as in baselines' and SB3's PPO.
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr, eps=1e-5, foreach=True)
        self.obs_normalizer = ObservationNormalizer(obs_dim, config.clip_obs, config.standardize_obs)
        self.reward_scaler = RewardScaler(config.gamma, config.clip_reward, config.normalize_reward)
        self.rollout = Rollout(config.n_steps, obs_dim, action_dim)
        # One generator draws the actions and the minibatch orders: the agent's randomness is its own.
        self.generator = torch.Generator().manual_seed(seed)
        self.metrics = MetricAccumulator()
        self.pending: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self.env_steps = 0
        self.updates = 0

    # -- acting --------------------------------------------------------------------------------
    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Nothing to do: trajectories are cut by termination and truncation, not by the loop's episodes."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Sample an action; called once per environment step, as it adds ``obs`` to the statistics."""
        normalised = self.obs_normalizer(obs, update=True)
        with torch.no_grad():
            x = as_tensor(normalised)
            mean = self.model.actor(x)
            action = mean + self.model.log_std.exp() * random_draw(torch.randn, mean.shape,
                                                                   generator=self.generator)
            log_prob = DiagGaussian(mean, self.model.log_std).log_prob(action)
            value = self.model.value(x)
        action = action.cpu().numpy()
        self.pending = (normalised, action, float(log_prob), float(value))
        return np.clip(action, self.action_low, self.action_high)

    # -- evaluation: acting without learning ---------------------------------------------------
    def evaluation_action(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's mean action (or a sample of it), read through the observation statistics
        without adding to them."""
        with torch.no_grad():
            mean = self.model.actor(as_tensor(self.obs_normalizer(obs, update=False)))
            action = mean
            if not deterministic:
                action = mean + self.model.log_std.exp() * random_draw(torch.randn, mean.shape,
                                                                       generator=self.generator)
        return np.clip(action.cpu().numpy(), self.action_low, self.action_high)

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: dict[str, Any]) -> None:
        """Nothing: PPO's policy reads only the current observation."""

    def end_evaluation_episode(self) -> None:
        """Nothing to carry: PPO's policy keeps no state across episodes."""

    def value_of(self, obs: np.ndarray) -> float:
        """V of a raw observation, normalised by the current statistics without adding to them."""
        with torch.no_grad():
            return float(self.model.value(as_tensor(self.obs_normalizer(obs, update=False))))

    def record(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
               terminated: bool, truncated: bool, info: dict[str, Any]) -> None:
        # The rollout keeps the raw sample drawn in ``act``: ``action`` is its clipped copy.
        normalised, raw_action, log_prob, value = self.pending
        self.pending = None
        scaled_reward = self.reward_scaler(reward, bool(terminated or truncated))
        self.rollout.add(normalised, raw_action, log_prob, value, scaled_reward)
        self.env_steps += 1
        if terminated:
            self.rollout.end_trajectory(0.0)
        elif truncated or self.rollout.full:
            self.rollout.end_trajectory(self.value_of(next_obs))
        if self.rollout.full:
            self.update()
            self.rollout.clear()

    # -- learning ------------------------------------------------------------------------------
    def update(self) -> None:
        """``n_epochs`` passes of minibatch steps over the full rollout."""
        config, data = self.config, self.rollout.data
        advantages, returns = generalized_advantages(data["reward"], data["value"], data["bootstrap"],
                                                     data["ends"], config.gamma, config.gae_lambda)
        obs, action = as_tensor(data["obs"]), as_tensor(data["action"])
        old_log_prob = as_tensor(data["log_prob"])
        advantages, returns = as_tensor(advantages), as_tensor(returns)
        parameters = list(self.model.parameters())
        for _ in range(config.n_epochs):
            order = random_draw(torch.randperm, self.rollout.capacity, generator=self.generator)
            for batch in order.split(config.batch_size):
                losses = self.model.losses(obs[batch], action[batch], old_log_prob[batch], advantages[batch],
                                           returns[batch], config.clip_range)
                loss = (losses["policy_loss"] + config.vf_coef * losses["value_loss"]
                        - config.ent_coef * losses["entropy"])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(parameters, config.max_grad_norm, foreach=True)
                self.optimizer.step()
                self.metrics.add({**losses, "grad_norm": grad_norm})
        self.updates += 1

    def end_episode(self, episode: int) -> dict[str, float]:
        """Means of the minibatch metrics of the updates that happened during this episode (if any)."""
        means = self.metrics.means()
        self.metrics = MetricAccumulator()
        return means

    def episode_log(self) -> dict[str, float]:
        return {}

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly, taken between steps (the loop takes it at episode boundaries)."""
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "rollout": self.rollout.state_dict(),
                "obs_normalizer": self.obs_normalizer.stats.state_dict(),
                "reward_scaler": self.reward_scaler.state_dict(),
                "generator": self.generator.get_state(), "env_steps": self.env_steps, "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.rollout.load_state_dict(state["rollout"])
        self.obs_normalizer.stats.load_state_dict(state["obs_normalizer"])
        self.reward_scaler.load_state_dict(state["reward_scaler"])
        self.generator.set_state(state["generator"])
        self.env_steps = state["env_steps"]
        self.updates = state["updates"]
