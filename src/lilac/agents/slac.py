"""Stochastic Latent Actor-Critic (Lee, Nagabandi, Abbeel & Levine, 2019) on state observations:
the SLAC baseline of the paper's Appendix B.

    D <- learning_starts steps (uniform random actions for the first random_steps)
    pre-train the latent model for pretrain_steps gradient steps on sequences from D
    for each episode:
        act with pi(a_t | x_{t-K+1:t}, a_{t-K+1:t-1}), the history zero before the episode's start
        D <- the episode
        repeat updates_per_step times per step taken:
            sample sequences of K transitions (x_{1:K+1}, a_{1:K}, r_{1:K}), each inside one episode
            z_{1:K+1} ~ q(z | x, a), filtered forward in time
            model           <- -ELBO on the first model_batch_size sequences
            critic          <- J_Q(z_tau, a_tau, r_tau, z_{tau+1}) with the latents as data
            actor, alpha    <- J_pi, J_alpha on the histories of the same transitions

The latent variable model, with two stochastic layers per step (z_t = [z1_t, z2_t]):

    prior       p(z1_1) = N(0, I)                   p(z2_1 | z1_1)
                p(z1_{t+1} | z2_t, a_t)             p(z2_{t+1} | z1_{t+1}, z2_t, a_t)
    posterior   q(z1_1 | x_1)                       q(z2_1 | z1_1) = p(z2_1 | z1_1)
                q(z1_{t+1} | x_{t+1}, z2_t, a_t)    q(z2_{t+1} | z1_{t+1}, z2_t, a_t) = p(z2_{t+1} | ...)
    decoder     p(x_t | z1_t, z2_t)                 reward p(r_t | z_t, a_t, z_{t+1})

    ELBO = sum_t log p(x_t | z_t) + log p(r_t | z_t, a_t, z_{t+1})
                 - KL(q(z1_t | x_t, z2_{t-1}, a_{t-1}) || p(z1_t | z2_{t-1}, a_{t-1})),   z ~ q

The KL at step t+1 is taken against the latent dynamics fed the *posterior* sample z2_t, the
same sample the posterior at t+1 is conditioned on; z2's KL is zero because its posterior is its
prior. Every distribution is a diagonal Gaussian whose mean and log-std an MLP computes: the
inference networks and the latent dynamics have ``encoder_hidden`` widths, the decoder and the
reward model ``decoder_hidden`` (Appendix B gives the inference and decoder sizes; the original
sizes its dynamics like its inference networks).

Choices where the sources leave room:

- Sequences. A gradient step draws transitions uniformly from the replay; each brings the window
  of K = ``sequence_length`` consecutive transitions of its own episode that ends at it, or, in
  the episode's first K - 1 steps, the episode's first K (the filter is causal, so the latent at
  the drawn transition only sees its past either way). Episodes shorter than K give shorter
  windows, padded and masked. No window crosses an episode boundary, and the filter starts
  fresh at each window's first step, as the original resets at every sequence's start.
- Batching, as the original: one batch of ``batch_size`` sequences per gradient step; SAC learns
  from all of them, the model from the first ``model_batch_size`` (the ELBO already has K steps
  of supervision per sequence). The filter runs over the whole batch, keeping a graph for the
  model's sequences only, since the critics take their latents as data.
- The actor sees the last K observations and K - 1 actions, zeros before the episode's start,
  both when acting and in training; it never sees the latents, and the critics' latents carry no
  gradient into the model (the original's stop-gradient), so the model learns from its ELBO only.
- Observation units. The model reads observations standardised by the mean and spread of those
  collected before pre-training, fixed from then on, so that its inputs never shift under it: the original
  decodes pixels scaled to about unit range, while raw states can be centimetres (docs/experiments.md
  measures what raw units cost on stationary Sawyer). The actor's history stays raw, as SAC's observation is.
- Pre-training. The original pre-trains its pixel model for 100k steps. Within a ~100k-step
  budget at one update per step, that would be as many gradient steps as the whole run. The
  default, 10k, already takes a state model through hundreds of passes over the
  ``learning_starts`` random steps (10k steps x 32 sequences x 8 transitions, about 2.6M
  transitions, against 5k collected), for minutes of CPU where the run takes hours.
- No memory across episodes: history and filter restart at every episode (an Open World segment
  included), which is what separates SLAC from LILAC in the paper's comparison.
- Decoder spread. The original's decoder has a fixed spread (sqrt(0.1) on pixels of unit range), and so
  has ours by default: ``decoder_std`` = 0.1 of each observation's spread. On pixels, thousands of
  reconstructed dimensions outweigh the KL whatever the spread; a state of a few dimensions does not, and a
  learned spread (``decoder_std`` = 0) leaves the latent loose (docs/experiments.md has the runs).
- Three departures, off by default, for finding why SLAC slid on stationary Sawyer (docs/experiments.md has
  the runs): ``model_update_every`` N updates the model on every N-th gradient step only once RL
  runs, ``critic_latent="mean"`` gives the critics the filter run on means instead of samples, and
  ``actor_history`` H < K shortens the actor's history (H = 1: the current observation alone, as
  SAC's actor sees it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from lilac.agents.base import MetricAccumulator, OffPolicyAgent, as_tensor, make_adam
from lilac.agents.config import check_fields, hp
from lilac.agents.device import random_draw
from lilac.agents.distributions import DiagGaussian, kl_divergence
from lilac.agents.networks import mlp
from lilac.agents.replay import EpisodeReplay
from lilac.agents.sac import SACConfig, SoftActorCritic

#: The smallest spread an observation is divided by: a dimension constant in the pre-training data
#: (a fixed object, a padded zero) is then centred, not blown up.
OBS_STD_FLOOR = 1e-3
CRITIC_LATENT_CHOICES = ("sample", "mean")


@dataclass
class SLACConfig(SACConfig):
    """SLAC hyperparameters: SAC's, plus the latent variable model's (defaults of Lee et al. 2019)."""

    z1_dim: int = hp(64, "size of the latent layer z1 (Appendix B: 16 in Sawyer and Open World, else 64)")
    z2_dim: int = hp(32, "size of the latent layer z2 (Appendix B: 8 in Sawyer and Open World, else 32)")
    encoder_hidden: list = hp([64, 64], "hidden widths of the inference networks and the latent dynamics")
    decoder_hidden: list = hp([64, 64], "hidden widths of the observation decoder and the reward model")
    lr_model: float = hp(1e-4, "latent model learning rate")
    sequence_length: int = hp(8, "transitions per training sequence; the actor sees that many observations "
                                 "unless actor_history is set")
    model_batch_size: int = hp(32, "sequences of each batch the model trains on (the first of the SAC batch)")
    pretrain_steps: int = hp(10_000, "model-only gradient steps before the first SAC update")
    standardize_obs: bool = hp(True, "the latent model reads observations standardised by the pre-training "
                                     "data's statistics")
    model_update_every: int = hp(1, "gradient steps per latent-model update once RL runs "
                                    "(1: every step, as the original)")
    critic_latent: str = hp("sample", "what the critics read: a 'sample' of the filter (the original) "
                                      "or the filter run on means")
    actor_history: int = hp(0, "observations the actor sees, the newest last, with the actions between them "
                               "(0: sequence_length, the original)")
    decoder_std: float = hp(0.1, "fixed spread of the observation decoder, in the model's observation units "
                                 "(0: learned)")

    def __post_init__(self):
        super().__post_init__()
        check_fields(self, positive=("z1_dim", "z2_dim", "sequence_length", "model_batch_size",
                                     "model_update_every", "lr_model"),
                     non_negative=("pretrain_steps",), widths=("encoder_hidden", "decoder_hidden"))
        if not 0 <= self.actor_history <= self.sequence_length:
            raise ValueError(f"actor_history must be between 0 (sequence_length) and sequence_length "
                             f"({self.sequence_length}), got {self.actor_history}")
        if self.decoder_std < 0:
            raise ValueError(f"decoder_std must be 0 (learned) or positive, got {self.decoder_std}")
        check_fields(self, choices={"critic_latent": CRITIC_LATENT_CHOICES})

    @property
    def actor_history_length(self) -> int:
        """H: the actor reads the last H observations and the H - 1 actions between them."""
        return self.actor_history or self.sequence_length


# -- sequences from the replay -------------------------------------------------------------------

def flatten_history(past_obs: torch.Tensor, obs: torch.Tensor, past_actions: torch.Tensor) -> torch.Tensor:
    """The actor's input: (batch, H-1, obs), (batch, obs), (batch, H-1, action) -> (batch, history)."""
    observations = torch.cat([past_obs, obs.unsqueeze(1)], dim=1)
    return torch.cat([observations.flatten(1), past_actions.flatten(1)], dim=-1)


@dataclass
class SequenceBatch:
    """Windows of K transitions, (batch, time, ...), each inside one episode and padded at its end.

    ``position`` is where in its window the drawn transition lies: the one SAC learns from, with
    ``history``/``next_history`` the actor's inputs before and after it.
    """

    obs: torch.Tensor           # (B, K+1, obs): x_1 .. x_{K+1}
    action: torch.Tensor        # (B, K, action)
    reward: torch.Tensor        # (B, K)
    obs_mask: torch.Tensor      # (B, K+1)
    step_mask: torch.Tensor     # (B, K)
    position: torch.Tensor      # (B,), long
    terminated: torch.Tensor    # (B,), of the drawn transition
    history: torch.Tensor       # (B, history)
    next_history: torch.Tensor  # (B, history)

    def rows(self, first: int, stop: int) -> SequenceBatch:
        return SequenceBatch(**{f.name: getattr(self, f.name)[first:stop] for f in dataclasses.fields(self)})


class SequenceSampler:
    """Draws SequenceBatches from an EpisodeReplay; ``refresh`` after the replay changes."""

    def __init__(self, replay: EpisodeReplay, length: int, history_length: int | None = None):
        self.replay = replay
        self.length = length
        self.history_length = history_length or length
        self.refresh()

    def refresh(self) -> None:
        # Index tensors over the stored episodes, so a draw costs no Python loop over them.
        self.starts = torch.tensor([start for _, start, _ in self.replay.episodes], dtype=torch.long)
        self.lengths = torch.tensor([n for _, _, n in self.replay.episodes], dtype=torch.long)
        self.ends = torch.cumsum(self.lengths, 0)

    def _slots(self, start: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        return (start.unsqueeze(1) + offsets) % self.replay.capacity

    def _history(self, start: torch.Tensor, step: torch.Tensor, newest_obs: torch.Tensor) -> torch.Tensor:
        """x_{step-H+1 .. step-1}, newest_obs, a_{step-H+1 .. step-1}; zeros before the episode's start."""
        past = step.unsqueeze(1) + torch.arange(1 - self.history_length, 0)
        before_start = (past < 0).unsqueeze(-1)
        slots = self._slots(start, past.clamp(min=0))
        data = self.replay.data
        return flatten_history(data["obs"][slots].masked_fill(before_start, 0.0), newest_obs,
                               data["action"][slots].masked_fill(before_start, 0.0))

    def sample(self, count: int, generator: torch.Generator) -> SequenceBatch:
        data, K = self.replay.data, self.length
        drawn = random_draw(torch.randint, self.replay.size, (count,), generator=generator)
        episode = torch.searchsorted(self.ends, drawn, right=True)
        start, length = self.starts[episode], self.lengths[episode]
        step = drawn - (self.ends[episode] - length)      # the drawn transition's index in its episode
        first = (step - K + 1).clamp(min=0)
        offsets = first.unsqueeze(1) + torch.arange(K)
        step_mask = offsets < length.unsqueeze(1)
        # Padding repeats the episode's last transition; the masks keep it out of every loss.
        window = self._slots(start, torch.minimum(offsets, length.unsqueeze(1) - 1))
        drawn_slot = self._slots(start, step.unsqueeze(1)).squeeze(1)
        next_obs = data["next_obs"][drawn_slot]
        return SequenceBatch(
            obs=torch.cat([data["obs"][window[:, :1]], data["next_obs"][window]], dim=1),
            action=data["action"][window], reward=data["reward"][window],
            obs_mask=torch.cat([torch.ones(count, 1), step_mask.float()], dim=1), step_mask=step_mask.float(),
            position=step - first, terminated=data["terminated"][drawn_slot],
            history=self._history(start, step, data["obs"][drawn_slot]),
            next_history=self._history(start, step + 1, next_obs))


# -- the latent variable model -------------------------------------------------------------------

class ConditionalGaussian(nn.Module):
    """A diagonal Gaussian whose mean and log-std an MLP computes from its concatenated inputs, or
    whose mean alone it computes, around a fixed ``std`` when that is given."""

    def __init__(self, in_dim: int, hidden: list[int], out_dim: int, std: float | None = None):
        super().__init__()
        self.log_std = None if std is None else float(np.log(std))
        self.net = mlp(in_dim, hidden, out_dim if std else 2 * out_dim, nn.LeakyReLU)

    def forward(self, *inputs: torch.Tensor) -> DiagGaussian:
        params = self.net(torch.cat(inputs, dim=-1))
        if self.log_std is None:
            return DiagGaussian.from_params(params)
        return DiagGaussian(params, torch.full_like(params, self.log_std))


@dataclass
class Posterior:
    """Samples z1, z2 of q over a sequence, (batch, K+1, ...), and q(z1_t | ...) itself."""

    z1: torch.Tensor
    z2: torch.Tensor
    z1_dist: DiagGaussian

    @property
    def latent(self) -> torch.Tensor:
        return torch.cat([self.z1, self.z2], dim=-1)


def _steps(dist: DiagGaussian, steps: slice) -> DiagGaussian:
    return DiagGaussian(dist.mean[:, steps], dist.log_std[:, steps])


class LatentModel(nn.Module):
    """The sequential latent variable model of SLAC; see the module docstring."""

    def __init__(self, obs_dim: int, action_dim: int, config: SLACConfig):
        super().__init__()
        z1, z2, z = config.z1_dim, config.z2_dim, config.z1_dim + config.z2_dim
        encoder, decoder = list(config.encoder_hidden), list(config.decoder_hidden)
        # q(z1_1 | x_1) and q(z1_t+1 | x_t+1, z2_t, a_t)
        self.first_posterior_z1 = ConditionalGaussian(obs_dim, encoder, z1)
        self.posterior_z1 = ConditionalGaussian(obs_dim + z2 + action_dim, encoder, z1)
        # p(z2_1 | z1_1) and p(z2_t+1 | z1_t+1, z2_t, a_t), the posterior's as well
        self.first_z2 = ConditionalGaussian(z1, encoder, z2)
        self.z2 = ConditionalGaussian(z1 + z2 + action_dim, encoder, z2)
        # p(z1_t+1 | z2_t, a_t)
        self.prior_z1 = ConditionalGaussian(z2 + action_dim, encoder, z1)
        # p(x_t | z_t) and p(r_t | z_t, a_t, z_t+1)
        self.decoder = ConditionalGaussian(z, decoder, obs_dim, config.decoder_std or None)
        self.reward = ConditionalGaussian(2 * z + action_dim, decoder, 1)
        # The units the model reads observations in (see the module docstring); identity until set.
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def set_observation_scale(self, observations: torch.Tensor) -> None:
        """Read observations from now on in units of the mean and spread of ``observations`` (N, obs)."""
        self.obs_mean.copy_(observations.mean(0))
        self.obs_std.copy_(observations.std(0, unbiased=False).clamp(min=OBS_STD_FLOOR))

    def standardize(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def filter(self, obs: torch.Tensor, action: torch.Tensor, sample: bool = True) -> Posterior:
        """z_{1:K+1} ~ q(z | x_{1:K+1}, a_{1:K}), forward in time; obs (B, K+1, .), action (B, K, .).

        With ``sample=False`` each layer takes its distribution's mean instead of a sample, and the
        next step is conditioned on those means: a noiseless run of the same filter.
        """
        def draw(dist: DiagGaussian) -> torch.Tensor:
            return dist.rsample() if sample else dist.mean

        obs = self.standardize(obs)
        q = self.first_posterior_z1(obs[:, 0])
        z1 = draw(q)
        z2 = draw(self.first_z2(z1))
        dists, z1s, z2s = [q], [z1], [z2]
        for t in range(action.shape[1]):
            q = self.posterior_z1(obs[:, t + 1], z2, action[:, t])
            z1 = draw(q)
            z2 = draw(self.z2(z1, z2, action[:, t]))
            dists.append(q)
            z1s.append(z1)
            z2s.append(z2)
        z1_dist = DiagGaussian(torch.stack([d.mean for d in dists], 1),
                               torch.stack([d.log_std for d in dists], 1))
        return Posterior(torch.stack(z1s, 1), torch.stack(z2s, 1), z1_dist)

    def kl(self, posterior: Posterior, action: torch.Tensor) -> torch.Tensor:
        """KL(q(z1_t | .) || p(z1_t | .)) per step, (B, K+1): N(0, I) at the first step, then the
        dynamics fed the previous step's posterior sample z2 and action."""
        q = posterior.z1_dist
        first = _steps(q, slice(0, 1))
        standard = DiagGaussian(torch.zeros_like(first.mean), torch.zeros_like(first.log_std))
        dynamics = self.prior_z1(posterior.z2[:, :-1], action)
        later = kl_divergence(_steps(q, slice(1, None)), dynamics)
        return torch.cat([kl_divergence(first, standard), later], 1)

    def loss(self, batch: SequenceBatch, posterior: Posterior) -> dict[str, torch.Tensor]:
        """The negative ELBO per sequence (summed over its valid steps), averaged over sequences."""
        z = posterior.latent
        kl = self.kl(posterior, batch.action)
        obs_nll = -self.decoder(z).log_prob(self.standardize(batch.obs))
        reward_nll = -self.reward(z[:, :-1], batch.action, z[:, 1:]).log_prob(batch.reward.unsqueeze(-1))
        kl, obs_nll, reward_nll = kl * batch.obs_mask, obs_nll * batch.obs_mask, reward_nll * batch.step_mask
        steps = batch.obs_mask.sum()
        return {"model_loss": (kl.sum(1) + obs_nll.sum(1) + reward_nll.sum(1)).mean(),
                "kl": kl.sum().detach() / steps, "decoder_nll": obs_nll.sum().detach() / steps,
                "reward_nll": reward_nll.sum().detach() / batch.step_mask.sum()}


# -- the agent -------------------------------------------------------------------------------------

class SLACAgent(OffPolicyAgent):
    """SLAC in the lifelong loop; see the module docstring for the algorithm."""

    name = "slac"

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box, config: SLACConfig,
                 seed: int):
        obs_dim = int(np.prod(observation_space.shape))
        action_dim = int(np.prod(action_space.shape))
        H = config.actor_history_length
        super().__init__(action_space, config, EpisodeReplay(config.replay_capacity, obs_dim, action_dim),
                         seed)
        self.model = LatentModel(obs_dim, action_dim, config)
        # The actor reads the recent history, the critics the latent.
        self.sac = SoftActorCritic(H * obs_dim + (H - 1) * action_dim, action_space, config,
                                   critic_in_dim=config.z1_dim + config.z2_dim)
        self.optimizer = make_adam(self.sac.param_groups(config) +
                                   [{"params": list(self.model.parameters()), "lr": config.lr_model}])
        self.sampler = SequenceSampler(self.replay, config.sequence_length, H)
        self.pretrained = False
        self.past_obs = torch.zeros(H - 1, obs_dim)
        self.past_actions = torch.zeros(H - 1, action_dim)

    # -- acting --------------------------------------------------------------------------------
    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Forget the previous episode: SLAC's history starts empty (zeros) in each one."""
        super().begin_episode(obs, info)
        self.past_obs.zero_()
        self.past_actions.zero_()

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        history = flatten_history(self.past_obs.unsqueeze(0), as_tensor(obs).reshape(1, -1),
                                  self.past_actions.unsqueeze(0))
        action, _ = self.sac.actor(history, deterministic)
        return action.squeeze(0).cpu().numpy()

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: dict[str, Any]) -> None:
        super().observe(obs, action, reward, next_obs, terminated, truncated, info)
        # Concatenate then drop the oldest, which also holds for an empty history (K = 1).
        self.past_obs = torch.cat([self.past_obs, as_tensor(obs).reshape(1, -1)])[1:]
        self.past_actions = torch.cat([self.past_actions, as_tensor(action).reshape(1, -1)])[1:]

    # -- learning ------------------------------------------------------------------------------
    def before_updates(self, count: int) -> dict[str, float]:
        """The sequence index follows the replay; the model pre-trains once, before the first update."""
        self.sampler.refresh()
        return self.pretrain() if count and not self.pretrained else {}

    def _step(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()

    def pretrain(self) -> dict[str, float]:
        """Fix the model's observation units, then model-only gradient steps on the data collected so
        far, once, before RL starts."""
        if self.config.standardize_obs:
            self.model.set_observation_scale(self.replay.stored("obs"))
        metrics = MetricAccumulator()
        for _ in range(self.config.pretrain_steps):
            batch = self.sampler.sample(self.config.model_batch_size, self.generator)
            losses = self.model.loss(batch, self.model.filter(batch.obs, batch.action))
            self._step(losses["model_loss"])
            metrics.add(losses)
        self.pretrained = True
        return {f"pretrain_{name}": value for name, value in metrics.means().items()}

    def update(self) -> dict[str, torch.Tensor]:
        """One fused gradient step of the model (every ``model_update_every`` steps), the critics, the
        actor and the temperature."""
        config = self.config
        model_rows, sac_rows = config.model_batch_size, config.batch_size
        batch = self.sampler.sample(max(sac_rows, model_rows), self.generator)
        model_batch = batch.rows(0, model_rows)
        # Between model updates the model's parameters get no gradient, so Adam leaves them and their
        # moments as they are: the model then moves at 1/N of its pace while the critics learn on it.
        train_model = self.gradient_steps % config.model_update_every == 0
        with torch.set_grad_enabled(train_model):
            posterior = self.model.filter(model_batch.obs, model_batch.action)
            model_losses = self.model.loss(model_batch, posterior)
        # The critics take the latents as data: the sequences the model does not learn from need no graph.
        with torch.no_grad():
            if config.critic_latent == "mean":
                z = self.model.filter(batch.obs, batch.action, sample=False).latent
            else:
                others = batch.rows(model_rows, sac_rows)
                z = torch.cat([posterior.latent.detach(),
                               self.model.filter(others.obs, others.action).latent])

        sac_batch = batch.rows(0, sac_rows)
        at = (torch.arange(sac_rows), sac_batch.position)            # each sequence's drawn transition
        after = (at[0], at[1] + 1)
        critic_loss, q_mean = self.sac.critic_loss(z[at], sac_batch.action[at], reward=sac_batch.reward[at],
                                                   terminated=sac_batch.terminated,
                                                   next_actor_obs=sac_batch.next_history,
                                                   next_critic_obs=z[after])
        losses = {"critic_loss": critic_loss, **self.sac.actor_losses(sac_batch.history, z[at]),
                  "q_mean": q_mean}

        rl_loss = losses["critic_loss"] + losses["actor_loss"] + losses["alpha_loss"]
        self._step(rl_loss + model_losses["model_loss"] if train_model else rl_loss)
        self.sac.update_targets()
        self.gradient_steps += 1
        return {**losses, **model_losses}

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "model": self.model.state_dict(), "sac": self.sac.state_dict(),
                "optimizer": self.optimizer.state_dict(), "pretrained": self.pretrained,
                "past_obs": self.past_obs.clone(), "past_actions": self.past_actions.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.model.load_state_dict(state["model"])
        self.sac.load_state_dict(state["sac"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.sampler.refresh()
        self.pretrained = state["pretrained"]
        self.past_obs = state["past_obs"].clone()
        self.past_actions = state["past_actions"].clone()
