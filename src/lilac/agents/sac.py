"""Soft actor-critic (Haarnoja et al., 2018): tanh-Gaussian actor, twin critics with Polyak-averaged
targets, automatic temperature. Also the oracle of the paper: SAC on an environment's
``oracle=True`` variant, whose observation carries the true task.

Update schedule (the paper's Algorithm 1 shape, used for every off-policy agent here): act for an
episode, store it, then run ``updates_per_step`` gradient steps per environment step it took.

One gradient step computes the critic, actor and temperature losses from the same parameters
and applies them with one backward pass and one fused Adam step, as the original softlearning
implementation does; the actor's loss reads the critic through detached weights, so the critic
is trained by its own loss only. Counting operations, this is about half the per-operation
overhead of sequential updates, which is where a small network's update time goes on a CPU.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch.nn import functional as F

from lilac.agents.base import OffPolicyAgent, as_tensor, make_adam
from lilac.agents.config import MATMUL_PRECISION_HELP, check_fields, check_matmul_precision, hp
from lilac.agents.networks import TanhGaussianActor, TwinQ, polyak_update
from lilac.agents.normalization import RunningStandardizer, standardized
from lilac.agents.replay import EpisodeReplay


@dataclass
class SACConfig:
    """Soft actor-critic hyperparameters (defaults from Haarnoja et al. 2018 unless noted)."""

    hidden: list = hp([256, 256], "hidden layer widths of the actor and of each critic (Appendix B)")
    gamma: float = hp(0.99, "discount factor")
    tau: float = hp(0.005, "Polyak rate of the target critics")
    lr_actor: float = hp(3e-4, "actor learning rate")
    lr_critic: float = hp(3e-4, "critic learning rate")
    lr_alpha: float = hp(3e-4, "temperature learning rate")
    batch_size: int = hp(256, "transitions per gradient step")
    replay_capacity: int = hp(1_000_000, "replay capacity in transitions; oldest episodes leave first")
    random_steps: int = hp(5000, "environment steps with uniform random actions before the policy acts")
    learning_starts: int = hp(5000, "environment steps before the first gradient step")
    updates_per_step: float = hp(1.0, "gradient steps per environment step, run at each episode's end")
    init_alpha: float = hp(0.1, "initial temperature (see README: 1.0 swamps rewards of a tenth per step)")
    target_entropy_scale: float = hp(1.0, "target entropy = -scale * action dimension")
    standardize_obs: bool = hp(False, "actor and critic read observations in units of the running mean and "
                                      "spread of those lived so far (not SLAC)")
    matmul_precision: str = hp("highest", MATMUL_PRECISION_HELP)

    def __post_init__(self):
        check_matmul_precision(self.matmul_precision)
        # A learning rate of 0 for the temperature keeps it fixed at init_alpha, a SAC variant of its own.
        check_fields(self, positive=("tau", "lr_actor", "lr_critic", "batch_size", "replay_capacity",
                                     "init_alpha"),
                     non_negative=("lr_alpha", "random_steps", "learning_starts", "updates_per_step",
                                   "target_entropy_scale"),
                     unit=("gamma", "tau"), widths=("hidden",))


class SoftActorCritic(torch.nn.Module):
    """Actor, twin critics, their targets and the temperature.

    The actor reads inputs of size ``in_dim``; the critics read ``critic_in_dim`` (default the same),
    so that an agent can give them different views, as SLAC does (history for the actor, latent for
    the critics). ``critic_loss`` and ``actor_losses`` take each view apart; ``losses`` is SAC's, one view.
    """

    def __init__(self, in_dim: int, action_space: gym.spaces.Box, config: SACConfig,
                 critic_in_dim: int | None = None):
        super().__init__()
        action_dim = int(np.prod(action_space.shape))
        self.actor = TanhGaussianActor(in_dim, action_dim, config.hidden,
                                       as_tensor(action_space.low), as_tensor(action_space.high))
        self.critic = TwinQ(in_dim if critic_in_dim is None else critic_in_dim, action_dim, config.hidden)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.nn.Parameter(torch.tensor(float(np.log(config.init_alpha))))
        self.target_entropy = -config.target_entropy_scale * action_dim
        self.gamma = config.gamma
        self.tau = config.tau

    def param_groups(self, config: SACConfig) -> list[dict[str, Any]]:
        return [{"params": list(self.actor.parameters()), "lr": config.lr_actor},
                {"params": list(self.critic.parameters()), "lr": config.lr_critic},
                {"params": [self.log_alpha], "lr": config.lr_alpha}]

    def critic_loss(self, critic_obs: torch.Tensor, action: torch.Tensor, *, reward: torch.Tensor,
                    terminated: torch.Tensor, next_actor_obs: torch.Tensor,
                    next_critic_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """J_Q of one batch, and the batch's mean Q.

        The target's next action is the actor's, from its own view of the next state (``next_actor_obs``),
        valued by the target critics on theirs. A terminal next state cuts the bootstrap; a truncated one
        does not (it is not terminal). ``critic_obs`` is the only input J_Q's gradient flows back through.
        """
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor(next_actor_obs)
            next_q = self.target_critic(next_critic_obs, next_action).min(dim=0).values
            target = reward + self.gamma * (1.0 - terminated) * (next_q - alpha * next_log_prob)
        q = self.critic(critic_obs, action)
        # Each critic's mean of 0.5 (Q - target)^2, summed over the critics: one fused loss operation.
        return 0.5 * q.shape[0] * F.mse_loss(q, target.expand_as(q)), q.mean().detach()

    def actor_losses(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """J_pi (the critics' weights held fixed) and J_alpha of one batch, seen by each from its own view."""
        alpha = self.log_alpha.exp().detach()
        new_action, log_prob = self.actor(actor_obs)
        q_new = self.critic(critic_obs, new_action, detach_params=True).min(dim=0).values
        return {"actor_loss": (alpha * log_prob - q_new).mean(),
                "alpha_loss": -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean(),
                "entropy": -log_prob.mean().detach(), "alpha": alpha}

    def losses(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
               terminated: torch.Tensor) -> dict[str, torch.Tensor]:
        """J_Q, J_pi and J_alpha of one batch that actor and critics see alike (SAC's)."""
        critic_loss, q_mean = self.critic_loss(obs, action, reward=reward, terminated=terminated,
                                               next_actor_obs=next_obs, next_critic_obs=next_obs)
        return {"critic_loss": critic_loss, **self.actor_losses(obs, obs), "q_mean": q_mean}

    def update_targets(self) -> None:
        polyak_update(self.target_critic.parameters(), self.critic.parameters(), self.tau)


class SACAgent(OffPolicyAgent):
    """SAC in the lifelong loop (also the oracle, on ``oracle=True`` observations)."""

    name = "sac"

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box, config: SACConfig,
                 seed: int):
        obs_dim = int(np.prod(observation_space.shape))
        super().__init__(action_space, config,
                         EpisodeReplay(config.replay_capacity, obs_dim, int(np.prod(action_space.shape))),
                         seed)
        self.model = SoftActorCritic(obs_dim, action_space, config)
        self.optimizer = make_adam(self.model.param_groups(config))
        self.obs_scale = RunningStandardizer(obs_dim)

    def observation(self, obs: torch.Tensor) -> torch.Tensor:
        """What the actor and critic read of s: as it is, or with ``standardize_obs`` in units of the
        observations' running spread (Sawyer's hand spreads a few centimetres, the oracle's goal
        coordinates tens of them, Half-Cheetah's joint velocities several units)."""
        return standardized(obs, self.obs_scale, self.config.standardize_obs)

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        action, _ = self.model.actor(self.observation(as_tensor(obs).unsqueeze(0)), deterministic)
        return action.squeeze(0).cpu().numpy()

    def episode_extras(self) -> None:
        # The statistics grow by whole episodes, as LILAC's do, so both read the same units.
        self.obs_scale.update(np.stack(self.recorder.obs))
        return None

    def update(self) -> dict[str, torch.Tensor]:
        batch = self.replay.sample_transitions(self.config.batch_size, self.generator)
        losses = self.model.losses(self.observation(batch["obs"]), batch["action"], batch["reward"],
                                   self.observation(batch["next_obs"]), batch["terminated"])
        self.optimizer.zero_grad(set_to_none=True)
        (losses["critic_loss"] + losses["actor_loss"] + losses["alpha_loss"]).backward()
        self.optimizer.step()
        self.model.update_targets()
        self.gradient_steps += 1
        return losses

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(), "obs_scale": self.obs_scale.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.obs_scale.load_state_dict(state["obs_scale"])
