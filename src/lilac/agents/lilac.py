"""Lifelong Latent Actor-Critic (Xie, Harrison & Finn, 2020), Section 4.3 and Algorithm 1.

    z^0 <- 0
    for episode i = 1, 2, ...:
        z^i ~ p_psi(z^i | z^{i-1}, h_{i-1})        prior LSTM, fed the posterior of episode i-1
        collect tau^i with pi(a | s, z^i); D[i] <- tau^i
        repeat N times:
            sample windows of consecutive episodes E from D
            critic  <- J_Q(s, a, z ~ q_phi(. | tau))
            actor   <- J_pi(s, z) with z held fixed
            encoder <- J_dec + beta2 J_KL + beta1 J_Q
            decoder <- J_dec;   prior <- J_KL

Parts, and the choices where the paper is silent:

- Inference network q_phi(z | tau): an MLP over each standardised transition (s, a, r, s'), pooled over
  the episode's valid steps by a masked (by default attention-weighted) mean, then a linear head to a
  diagonal Gaussian. The pool ignores
  the order of transitions (the task is fixed within an episode) and takes any number of them, so an
  update encodes ``context_steps`` transitions drawn from each episode.
- Decoder: an MLP over (s, a, z) to a unit-variance Gaussian over the standardised (s' - s, r). J_dec and
  J_KL are per transition (an episode's KL divided by its length), which keeps the ELBO's weighting and
  J_Q's scale.
- Prior: an LSTM over episode latents, fed each previous episode's posterior sample as data, trained on
  windows of consecutive episodes by truncated backpropagation from the LSTM state stored with each
  window's first episode when the agent acted in it, so an update's cost does not grow with the lifetime.
- beta1 weighs J_Q's gradient into the encoder, beta2 J_KL's (our reading of Appendix B; the prior always
  takes J_KL at weight 1); both are schedules over gradient steps.
- Acting: the policy reads the prior's mean for the coming episode, the LSTM carried forward one step per
  episode with the previous posterior's mean.
- The Open World's segments end without termination, so a segment's last transition bootstraps V(s', z)
  with its own episode's z although s' starts the next segment (one transition in 100; the paper is silent).

The recommended configuration, the defaults, turns on five switches (``--preset paper`` turns them off;
docs/algorithms.md and docs/experiments.md have what each does to the returns):

- ``standardize_obs``: the actor and critic read s in units of its running spread, the latent's scale.
- ``rl_episodes`` N: J_Q's, J_pi's and J_dec's batch comes from N episodes drawn uniformly from the
  replay, not from the windows' consecutive (hence alike) episodes.
- ``encoder_pool="attention"``: a softmax of a learned score per transition weighs the pool, so an
  episode's few telling transitions can outweigh the rest.
- ``train_latent="mean"``: J_Q and J_pi read the posterior's mean, the noiseless kind of latent the policy
  acts with (Algorithm 1: a sample; or ``"prior"``, the prior mean the policy acted with, no hindsight).
- ``portable_kernels``: the two operations whose rounding moves with the processor's vector width (torch's
  fused softmax, oneDNN's LSTM) run as exp over sum and on torch's own LSTM kernels, so that a seed writes
  the same rows on AVX2 and AVX-512 machines; it changes no formula.

Options off by default:

- ``encoder_pool_hidden``: an MLP head after the pool (a DeepSets encoder).
- ``act_latent="sample"``: the policy acts with a sample of the prior rather than its mean.
- ``prior_burn_in`` B: each window runs the current LSTM over B more episodes before its scored ones, so
  the stored state (older weights, older posteriors) is rewritten first (R2D2's burn-in).
- ``decode_context``: J_dec scores every context transition of the RL episodes, not the SAC batch's.
- ``filter_within_episode``: every ``filter_every`` steps the partial episode's posterior is fused with the
  prior (a product of Gaussians, a heuristic: q was trained towards the prior, so the prior counts twice).
- ``train_latent="acted"``: J_Q and J_pi read each stored episode's prior mean as the current model would
  act with it (``ReplayedLatents``: every stored episode encoded whole and the current LSTM re-run over their
  posterior means, once per model change); acting reads the same re-run, and J_Q sends no gradient into q.
  With it, ``posterior_fraction`` mixes posterior means into the RL batch and ``model_every`` K steps the
  latent model every K gradient steps.
- ``freeze_scales``: the running standardisers stop when learning starts.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from lilac.agents.base import OffPolicyAgent, as_tensor, make_adam
from lilac.agents.config import check_fields, hp
from lilac.agents.device import random_draw
from lilac.agents.distributions import DiagGaussian, WeightSchedule, kl_divergence, product
from lilac.agents.networks import mlp, scale_gradient
from lilac.agents.normalization import RunningStandardizer, standardized
from lilac.agents.replay import EpisodeBatch, EpisodeReplay
from lilac.agents.sac import SACConfig, SoftActorCritic

#: Algorithm 1's values of the switches the recommended configuration turns on (``--preset paper``).
ALGORITHM_1_SWITCHES: dict[str, Any] = {"standardize_obs": False, "rl_episodes": 0, "encoder_pool": "mean",
                                        "train_latent": "sample", "freeze_scales": False, "model_every": 1,
                                        "posterior_fraction": 0.0, "portable_kernels": False}
ACT_LATENT_CHOICES = ("mean", "sample")
TRAIN_LATENT_CHOICES = ("sample", "mean", "prior", "acted")
#: Stored episodes encoded at once when every episode's latent is recomputed (bounds the memory it takes).
REPLAY_ENCODING_CHUNK = 256
ENCODER_POOL_CHOICES = ("mean", "attention")


@dataclass
class LILACConfig(SACConfig):
    """LILAC hyperparameters: SAC's, plus the latent variable model's. The defaults are the configuration the
    project recommends; ``--preset paper`` turns its five switches back to Algorithm 1's
    (``ALGORITHM_1_SWITCHES``)."""

    standardize_obs: bool = hp(True, "actor and critic read observations in units of the running mean and "
                                     "spread of those lived so far (Algorithm 1: false)")
    latent_dim: int = hp(8, "size of the task latent z (Appendix B: 8 for Sawyer and Open World, 40 "
                            "otherwise)")
    encoder_hidden: list = hp([64, 64], "hidden widths of the per-transition inference network")
    encoder_pool: str = hp("attention", "how the inference network pools transition features over time: "
                                        "'mean' (Algorithm 1), or 'attention' (a softmax of a learned score "
                                        "per transition)")
    encoder_pool_hidden: list = hp([], "hidden widths of the inference head after the pooling over time "
                                       "([]: linear)")
    decoder_hidden: list = hp([64, 64], "hidden widths of the decoder")
    prior_hidden: int = hp(128, "LSTM width of the prior")
    lr_encoder: float = hp(3e-4, "inference network learning rate")
    lr_decoder: float = hp(3e-4, "decoder learning rate")
    lr_prior: float = hp(3e-4, "prior LSTM learning rate")
    episode_windows: int = hp(4, "windows of consecutive episodes sampled per gradient step")
    window_length: int = hp(4, "episodes per window whose prior predictions J_KL scores")
    prior_burn_in: int = hp(0, "episodes the prior runs over before a window's scored ones, refreshing the "
                               "stored LSTM state")
    context_steps: int = hp(32, "transitions drawn from each sampled episode for the inference network")
    decode_context: bool = hp(False, "J_dec on every context transition of the sampled episodes, not the SAC "
                                     "batch's")
    rl_episodes: int = hp(64, "episodes drawn uniformly from the replay for J_Q, J_pi and J_dec (0: the "
                              "windows' episodes, Algorithm 1's)")
    beta1: str = hp("step:10000:0:1", "weight of J_Q's gradient into the encoder, by gradient step")
    beta2: str = hp("ramp:10000:0:1e-6:1", "weight of J_KL's gradient into the encoder, by gradient step")
    act_latent: str = hp("mean", "latent the policy acts with: the prior's 'mean' or a 'sample'")
    train_latent: str = hp("mean", "latent J_Q and J_pi train with: a 'sample' of q(z|tau) (Algorithm 1), "
                                   "its 'mean', the windows' 'prior' mean (needs rl_episodes 0), or 'acted': "
                                   "each stored episode's prior mean as the policy now acts with it, "
                                   "recomputed once per episode over the whole replay")
    posterior_fraction: float = hp(0.0, "with train_latent 'acted': the fraction of J_Q's and J_pi's "
                                        "transitions that read their episode's posterior mean, not its "
                                        "prior mean")
    model_every: int = hp(1, "gradient steps per step of the latent model (J_dec, J_KL); above 1 needs "
                              "train_latent 'acted'")
    freeze_scales: bool = hp(False, "the running standardisers stop at learning_starts, so the inputs of "
                                    "every network keep their units from then on")
    portable_kernels: bool = hp(True, "the attention pool's softmax from exp and sum, and the prior's LSTM "
                                      "on torch's own kernels, not oneDNN's: the operations whose rounding "
                                      "moves with the processor's vector width, so that AVX2 and AVX-512 "
                                      "machines write the same rows")
    filter_within_episode: bool = hp(False, "fuse the prior with the partial episode's posterior while "
                                            "acting")
    filter_every: int = hp(10, "steps between within-episode latent updates")

    def __post_init__(self):
        super().__post_init__()
        check_fields(self, choices={"act_latent": ACT_LATENT_CHOICES, "train_latent": TRAIN_LATENT_CHOICES,
                                    "encoder_pool": ENCODER_POOL_CHOICES},
                     positive=("latent_dim", "prior_hidden", "episode_windows", "window_length",
                               "filter_every", "context_steps", "lr_encoder", "lr_decoder", "lr_prior",
                               "model_every"),
                     non_negative=("prior_burn_in", "rl_episodes"), unit=("posterior_fraction",),
                     widths=("encoder_hidden",), widths_or_empty=("encoder_pool_hidden", "decoder_hidden"))
        if self.train_latent == "acted" and (self.act_latent != "mean" or self.filter_within_episode):
            raise ValueError("train_latent='acted' trains on the prior mean the policy acts with, so it "
                             f"needs act_latent='mean' (got {self.act_latent!r}) and "
                             f"filter_within_episode=False (got {self.filter_within_episode!r})")
        if self.posterior_fraction and self.train_latent != "acted":
            raise ValueError(f"posterior_fraction={self.posterior_fraction} mixes posteriors into the acted "
                             f"latents, so it needs train_latent='acted' (got {self.train_latent!r})")
        if self.model_every > 1 and self.train_latent != "acted":
            raise ValueError(f"model_every={self.model_every} needs train_latent='acted' (got "
                             f"{self.train_latent!r}): the other latents come from the model's own encoding")
        if self.rl_episodes and self.train_latent == "prior":
            raise ValueError("train_latent='prior' needs the windows' prior predictions, so rl_episodes "
                             "must be 0")
        # 'prior' trains on the prior's mean because that is what the policy acted with; a sampled or
        # filtered acting latent would make J_Q and J_pi train on a latent the policy never saw.
        if self.train_latent == "prior" and (self.act_latent != "mean" or self.filter_within_episode):
            raise ValueError("train_latent='prior' trains on the prior mean the policy acted with, so it "
                             f"needs act_latent='mean' (got {self.act_latent!r}) and "
                             f"filter_within_episode=False (got {self.filter_within_episode!r})")
        WeightSchedule(self.beta1), WeightSchedule(self.beta2)


def portable_softmax(scores: torch.Tensor, dim: int) -> torch.Tensor:
    """The softmax as exp over sum: torch's fused softmax kernel rounds differently on AVX2 and AVX-512
    processors, exp and sum do not (``benchmarks/isa_ops.py``)."""
    weights = torch.exp(scores - scores.amax(dim, keepdim=True))
    return weights / weights.sum(dim, keepdim=True)


@contextlib.contextmanager
def without_onednn(active: bool = True) -> Iterator[None]:
    """Inside the block (if ``active``), CPU operations run on torch's own kernels, not oneDNN's: oneDNN's
    LSTM rounds differently with the instruction set it dispatches to, torch's does not."""
    if not active:
        yield
        return
    was = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = False
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = was


class EpisodeEncoder(nn.Module):
    """q_phi(z | tau): per-transition features, pooled over the episode's valid steps, then a head
    (linear, or an MLP with ``pool_hidden``) to a Gaussian.

    ``pool="mean"`` averages the features. ``pool="attention"`` weighs each transition by the softmax
    of a learned linear score of its features, so an episode's few telling transitions (a reaching
    episode's closest approach to the goal) can outweigh the rest. Both ignore the order of the
    transitions and take any number of them.
    """

    def __init__(self, transition_dim: int, hidden: list[int], latent_dim: int, pool_hidden: list[int],
                 pool: str = "mean", portable: bool = True):
        super().__init__()
        self.softmax = portable_softmax if portable else torch.softmax
        if pool not in ENCODER_POOL_CHOICES:
            raise ValueError(f"pool must be one of {ENCODER_POOL_CHOICES}, got {pool!r}")
        self.features = nn.Sequential(mlp(transition_dim, hidden[:-1], hidden[-1]), nn.ReLU())
        self.score = nn.Linear(hidden[-1], 1) if pool == "attention" else None
        # A bare Linear when there is no hidden layer keeps the parameter names of earlier checkpoints.
        self.head = (mlp(hidden[-1], pool_hidden, 2 * latent_dim) if pool_hidden
                     else nn.Linear(hidden[-1], 2 * latent_dim))

    def transition_features(self, transitions: torch.Tensor) -> torch.Tensor:
        return self.features(transitions)

    def transition_scores(self, features: torch.Tensor) -> torch.Tensor:
        """Each transition's log-weight in the pool (all 0 for the mean)."""
        if self.score is None:
            return features.new_zeros(features.shape[:-1])
        return self.score(features).squeeze(-1)

    def from_pooled_features(self, pooled: torch.Tensor) -> DiagGaussian:
        return DiagGaussian.from_params(self.head(pooled))

    def forward(self, transitions: torch.Tensor, mask: torch.Tensor) -> DiagGaussian:
        """``transitions`` (episodes, time, dim), ``mask`` (episodes, time) -> q per episode."""
        features = self.transition_features(transitions)
        if self.score is None:
            pooled = (features * mask.unsqueeze(-1)).sum(1) / mask.sum(1, keepdim=True).clamp(min=1.0)
        else:
            # A large finite fill rather than -inf keeps an all-padding row finite: its softmax is
            # uniform, and the mask then zeroes it.
            scores = self.transition_scores(features).masked_fill(mask == 0, -1e9)
            pooled = (features * (self.softmax(scores, dim=1) * mask).unsqueeze(-1)).sum(1)
        return self.from_pooled_features(pooled)


class RunningPool:
    """An encoder's pool over a growing episode, O(1) per transition: the score-weighted mean of the
    features kept with a running maximum score (log-sum-exp), which for equal scores is the mean."""

    def __init__(self):
        self.max_score: torch.Tensor | None = None
        self.weighted: torch.Tensor | None = None
        self.total: torch.Tensor | None = None

    def add(self, features: torch.Tensor, score: torch.Tensor) -> None:
        if self.max_score is None:
            self.max_score, self.weighted, self.total = score, features, torch.ones_like(score)
            return
        top = torch.maximum(self.max_score, score)
        old, new = torch.exp(self.max_score - top), torch.exp(score - top)
        self.weighted = self.weighted * old.unsqueeze(-1) + features * new.unsqueeze(-1)
        self.total = self.total * old + new
        self.max_score = top

    def value(self) -> torch.Tensor:
        return self.weighted / self.total.unsqueeze(-1)


class Decoder(nn.Module):
    """p(s', r | s, a; z): a Gaussian over (s' - s, r), in units of each output's running spread."""

    def __init__(self, obs_dim: int, action_dim: int, latent_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp(obs_dim + action_dim + latent_dim, hidden, obs_dim + 1)

    def forward(self, inputs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The predicted mean of the standardised (s' - s, r) given the standardised (s, a) and z."""
        return self.net(torch.cat([inputs, z], dim=-1))

    def negative_log_likelihood(self, inputs: torch.Tensor, z: torch.Tensor,
                                target: torch.Tensor) -> torch.Tensor:
        """Per transition, up to a constant: -log p(target | inputs; z), with ``target`` standardised."""
        return 0.5 * (self(inputs, z) - target).pow(2).sum(-1)


class TransitionScales:
    """Running mean and spread of transitions (s, a, r, s') and of the decoder's targets (s' - s, r).

    The encoder sees standardised transitions and the decoder predicts standardised targets: the
    reaching tasks' positions and rewards differ by centimetres, and a nearly deterministic output
    (s' - s is 0.01 a there) would otherwise, with a learned variance, swamp every other output's
    gradient. Measuring each target's error in units of its own spread weighs them alike.
    """

    def __init__(self, obs_dim: int, action_dim: int):
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.transitions = RunningStandardizer(2 * obs_dim + action_dim + 1)
        self.targets = RunningStandardizer(obs_dim + 1)

    def update(self, transitions: torch.Tensor, targets: torch.Tensor) -> None:
        self.transitions.update(transitions)
        self.targets.update(targets)

    def transition(self, raw: torch.Tensor) -> torch.Tensor:
        return self.transitions(raw)

    def observation(self, raw_obs: torch.Tensor) -> torch.Tensor:
        """Observations standardised by the running statistics of the transitions' s."""
        s = slice(0, self.obs_dim)
        return (raw_obs - self.transitions.mean[s]) / self.transitions.std[s]

    def decoder_input(self, raw_transition: torch.Tensor) -> torch.Tensor:
        """The standardised (s, a) part of a transition."""
        return self.transition(raw_transition)[..., :self.obs_dim + self.action_dim]

    def target(self, targets: torch.Tensor) -> torch.Tensor:
        return self.targets(targets)

    def state_dict(self) -> dict[str, Any]:
        return {"transitions": self.transitions.state_dict(), "targets": self.targets.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.transitions.load_state_dict(state["transitions"])
        self.targets.load_state_dict(state["targets"])


def transition_rows(obs, action, reward, next_obs) -> tuple[torch.Tensor, torch.Tensor]:
    """(s, a, r, s') rows for the encoder and (s' - s, r) rows for the decoder."""
    reward = reward.unsqueeze(-1)
    return torch.cat([obs, action, reward, next_obs], dim=-1), torch.cat([next_obs - obs, reward], dim=-1)


class LatentPrior(nn.Module):
    """p_psi(z^i | z^{i-1}, h_{i-1}): an LSTM over episode latents."""

    def __init__(self, latent_dim: int, hidden: int, portable: bool = True):
        super().__init__()
        self.lstm = nn.LSTM(latent_dim, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 2 * latent_dim)
        self.hidden = hidden
        self.portable = portable

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(1, batch, self.hidden), torch.zeros(1, batch, self.hidden)

    def forward(self, previous_z: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """``previous_z`` (batch, steps, latent) -> (prior over the next latents, final state)."""
        # The kernels are chosen at the forward pass, the backward pass runs those of its forward.
        with without_onednn(self.portable):
            out, state = self.lstm(previous_z, state)
        return DiagGaussian.from_params(self.head(out)), state


@dataclass
class EncodedEpisodes:
    """Sampled episodes' context transitions and what the inference network makes of each episode."""

    batch: EpisodeBatch
    transitions: torch.Tensor    # (s, a, r, s') rows, (episodes, steps, .)
    targets: torch.Tensor        # the decoder's (s' - s, r) rows
    posterior: DiagGaussian      # q(z | tau), one per episode
    z: torch.Tensor              # a sample of it, one per episode


@dataclass
class Windows:
    """``count`` windows of ``span`` consecutive episodes, ordered (window, position): the episode before the
    window, ``burn_in`` episodes the prior runs over unscored, then the scored ones."""

    episodes: EncodedEpisodes
    count: int
    span: int
    burn_in: int

    @cached_property
    def start(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The prior's LSTM state stored with each window's second episode when the agent acted in it."""
        return tuple(self.per_window(self.episodes.batch.extras[name])[:, 1].unsqueeze(0).contiguous()
                     for name in ("h", "c"))

    def per_window(self, rows: torch.Tensor) -> torch.Tensor:
        """(count * span, ...) rows as (count, span, ...)."""
        return rows.reshape(self.count, self.span, *rows.shape[1:])

    def scored(self, rows: torch.Tensor) -> torch.Tensor:
        """The scored episodes' rows, (count, scored, ...)."""
        return self.per_window(rows)[:, self.burn_in + 1:]

    def scored_predictions(self, prior: DiagGaussian) -> DiagGaussian:
        """Of the prior's predictions for positions 1 .. span - 1, those for the scored episodes."""
        return DiagGaussian(prior.mean[:, self.burn_in:], prior.log_std[:, self.burn_in:])


@dataclass
class ReplayedLatents:
    """Every stored episode's latents under the model as it stands (``train_latent="acted"``): the posterior
    mean of the whole episode, as acting encodes it, and the prior's mean for it, the LSTM re-run from the
    oldest stored episode (fed z = 0 before it) over the posterior means of the episodes before, as acting
    carries it. Position ``p`` is the FIFO's; the last state and prediction are the coming episode's."""

    version: tuple
    posterior: torch.Tensor                      # (episodes, latent)
    prior: DiagGaussian                          # (episodes + 1, latent): the last for the coming episode
    states: tuple[torch.Tensor, torch.Tensor]    # (episodes + 1, hidden): the LSTM state each prediction
                                                 # starts from, before it reads the previous posterior


@dataclass
class RLEpisodes:
    """The episodes J_dec, J_Q and J_pi draw their batch from, with the latent J_Q and J_pi read for each."""

    episodes: EncodedEpisodes
    latents: torch.Tensor
    eligible: torch.Tensor       # 1 for the episodes the batch may draw from


class LILACAgent(OffPolicyAgent):
    """LILAC in the lifelong loop; see the module docstring for the algorithm."""

    name = "lilac"

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box, config: LILACConfig,
                 seed: int):
        self.obs_dim = int(np.prod(observation_space.shape))
        action_dim = int(np.prod(action_space.shape))
        latent = config.latent_dim
        super().__init__(action_space, config, EpisodeReplay(
            config.replay_capacity, self.obs_dim, action_dim,
            episode_extras={"h": config.prior_hidden, "c": config.prior_hidden}), seed)
        self.sac = SoftActorCritic(self.obs_dim + latent, action_space, config)
        self.encoder = EpisodeEncoder(2 * self.obs_dim + action_dim + 1, list(config.encoder_hidden), latent,
                                      list(config.encoder_pool_hidden), config.encoder_pool,
                                      config.portable_kernels)
        self.decoder = Decoder(self.obs_dim, action_dim, latent, list(config.decoder_hidden))
        self.prior = LatentPrior(latent, config.prior_hidden, config.portable_kernels)
        self.optimizer = make_adam(self.sac.param_groups(config) + [
            {"params": list(self.encoder.parameters()), "lr": config.lr_encoder},
            {"params": list(self.decoder.parameters()), "lr": config.lr_decoder},
            {"params": list(self.prior.parameters()), "lr": config.lr_prior}])
        self.scales = TransitionScales(self.obs_dim, action_dim)
        self.beta1, self.beta2 = WeightSchedule(config.beta1), WeightSchedule(config.beta2)
        # The lifelong acting state: the LSTM's running state and the last episode's posterior mean.
        self.prior_state = self.prior.initial_state()
        self.previous_posterior = torch.zeros(1, 1, latent)
        self.episode_prior: DiagGaussian | None = None
        self.episode_state: tuple[torch.Tensor, torch.Tensor] | None = None
        self.z_act = torch.zeros(1, latent)
        self.episode_pool = RunningPool()
        # The options, resolved once: where the RL batch comes from, what J_dec scores.
        self.draw_rl_episodes = self.uniform_episodes if config.rl_episodes else self.window_episodes
        self.posterior_latents = (self.posterior_means if config.train_latent == "mean"
                                  else self.posterior_samples)
        self.window_latents = (self.window_prior_latents if config.train_latent == "prior"
                               else self.window_posterior_latents)
        self.decoder_loss = self.context_decoder_loss if config.decode_context else self.batch_decoder_loss
        # train_latent="acted": the latents of the replay under the current model, recomputed when it changes,
        # those the current episode's updates read, and the model version the acting state was last set from.
        self.replayed: ReplayedLatents | None = None
        self.update_latents: ReplayedLatents | None = None
        self.synced_version: tuple | None = None

    # -- acting --------------------------------------------------------------------------------
    def begin_episode(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Carry the prior one episode forward: z^i ~ p(z^i | z^{i-1}, h_{i-1})."""
        super().begin_episode(obs, info)
        self.episode_pool = RunningPool()
        if self.config.train_latent == "acted":
            self.sync_prior()
        with torch.no_grad():
            self.episode_state = tuple(s.clone() for s in self.prior_state)
            prior, self.prior_state = self.prior(self.previous_posterior, self.prior_state)
        self.episode_prior = DiagGaussian(prior.mean[:, 0], prior.log_std[:, 0])
        self.z_act = self._latent_from(self.episode_prior)

    def sync_prior(self) -> None:
        """Set the acting state from the replay's latents under the current model, once per model change: the
        LSTM carried forward by the current weights over the current posteriors, not by every weight the
        lifetime has had. Between changes (an evaluation, which learns nothing) it is carried as before."""
        latents = self.replayed_latents()
        if latents.version == self.synced_version:
            return
        self.synced_version = latents.version
        self.prior_state = tuple(s[-1:].unsqueeze(0).clone() for s in latents.states)
        if len(latents.posterior):
            self.previous_posterior = latents.posterior[-1:].unsqueeze(0).clone()

    def model_version(self) -> tuple:
        """What the replay's latents depend on: the weights, the input scales and the stored episodes."""
        stored = self.replay.episode_numbers([0, -1]) if self.replay.num_episodes else []
        return (self.gradient_steps, self.scales.transitions.stats.count, *stored)

    def replayed_latents(self) -> ReplayedLatents:
        """Every stored episode's posterior and prior means under the current model (cached per version)."""
        version = self.model_version()
        if self.replayed is not None and self.replayed.version == version:
            return self.replayed
        count = self.replay.num_episodes
        with torch.no_grad():
            chunks = [list(range(start, min(start + REPLAY_ENCODING_CHUNK, count)))
                      for start in range(0, count, REPLAY_ENCODING_CHUNK)]
            posterior = torch.cat([self.stored_posterior_means(chunk) for chunk in chunks]
                                  + [torch.zeros(0, self.config.latent_dim)])
            inputs = torch.cat([torch.zeros(1, self.config.latent_dim), posterior]).unsqueeze(1)
            state, outputs, h, c = self.prior.initial_state(), [], [], []
            for previous in inputs:
                h.append(state[0][0, 0])
                c.append(state[1][0, 0])
                output, state = self.prior.lstm(previous.unsqueeze(0), state)
                outputs.append(output[0, 0])
            prior = DiagGaussian.from_params(self.prior.head(torch.stack(outputs)))
        self.replayed = ReplayedLatents(version, posterior, prior, (torch.stack(h), torch.stack(c)))
        return self.replayed

    def stored_posterior_means(self, positions: list[int]) -> torch.Tensor:
        """The posterior means of stored episodes, each encoded from all its transitions, as acting does."""
        batch = self.replay.gather_episodes(positions)
        transitions, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
        return self.encoder(self.scales.transition(transitions), batch.mask).mean

    def _latent_from(self, belief: DiagGaussian) -> torch.Tensor:
        if self.config.act_latent == "sample":
            with torch.no_grad():
                return belief.rsample()
        return belief.mean

    def rl_observation(self, obs: torch.Tensor) -> torch.Tensor:
        """What the actor and critic read of s: as it is, or with ``standardize_obs`` in units of its
        running spread, the scale the latent has (Sawyer's hand spreads a few centimetres while each
        latent coordinate spreads about 1, so raw, the latent dominates the networks' first layer)."""
        return standardized(obs, self.scales.observation, self.config.standardize_obs)

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        state = self.rl_observation(as_tensor(obs).unsqueeze(0))
        action, _ = self.sac.actor(torch.cat([state, self.z_act], dim=-1), deterministic)
        return action.squeeze(0).cpu().numpy()

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool, info: dict[str, Any]) -> None:
        super().observe(obs, action, reward, next_obs, terminated, truncated, info)
        if self.config.filter_within_episode:
            self.filter_latent(obs, action, reward, next_obs)

    def filter_latent(self, obs, action, reward, next_obs) -> None:
        """Fuse the prior with the posterior of the episode so far (its running pool of features), every
        ``filter_every`` transitions of the recorder; the transition must already be recorded."""
        transition, _ = transition_rows(as_tensor(obs), as_tensor(action), torch.tensor(float(reward)),
                                        as_tensor(next_obs))
        with torch.no_grad():
            features = self.encoder.transition_features(self.scales.transition(transition.unsqueeze(0)))
            self.episode_pool.add(features, self.encoder.transition_scores(features))
            if len(self.recorder) % self.config.filter_every == 0:
                partial = self.encoder.from_pooled_features(self.episode_pool.value())
                self.z_act = self._latent_from(product(self.episode_prior, partial))

    # -- learning ------------------------------------------------------------------------------
    def episode_extras(self) -> dict[str, torch.Tensor]:
        """The episode's posterior (which the next episode's prior reads), and the prior's LSTM state when
        the episode was played, stored beside it for the windows that start there."""
        # Frozen, the scales keep what the episodes begun before learning starts made of them.
        self.infer_episode(update_scales=not self.config.freeze_scales
                           or self.env_steps - len(self.recorder) < self.config.learning_starts)
        return {"h": self.episode_state[0][0, 0], "c": self.episode_state[1][0, 0]}

    def before_updates(self, count: int) -> dict[str, float]:
        """With ``train_latent="acted"``, the latents this episode's updates read: fixed for all of them, so
        the TD target's z does not move with every step of the encoder."""
        if self.config.train_latent == "acted" and count:
            self.update_latents = self.replayed_latents()
        return {}

    def ready_to_update(self) -> bool:
        # A window needs its burn-in, its scored episodes and the episode before them. The steps lived
        # before one exists are not owed later, as the steps before learning_starts are not: learning
        # starts at the rate it keeps, without a burst of updates on the first few episodes.
        return self.replay.num_episodes > self.config.prior_burn_in + self.config.window_length

    def end_evaluation_episode(self) -> None:
        """The episode's posterior feeds the prior of the next, as in training; nothing is stored, and
        the input scales it is encoded with stay as they are (training first adds the episode to them)."""
        self.infer_episode()

    def infer_episode(self, update_scales: bool = False) -> DiagGaussian:
        """q(z | tau) of the episode just played; its mean feeds the prior of the next episode."""
        arrays = {k: torch.as_tensor(v) for k, v in self.recorder.arrays().items()}
        transitions, targets = transition_rows(arrays["obs"], arrays["action"], arrays["reward"],
                                               arrays["next_obs"])
        if update_scales:
            self.scales.update(transitions, targets)
        with torch.no_grad():
            posterior = self.encoder(self.scales.transition(transitions).unsqueeze(0),
                                     torch.ones(1, len(self.recorder)))
        self.previous_posterior = posterior.mean.unsqueeze(1)
        return posterior

    def update(self) -> dict[str, torch.Tensor]:
        """One gradient step of Algorithm 1's inner loop: every loss, one backward pass, one Adam step.

        With ``train_latent="acted"`` the latent is data to the RL losses (J_Q sends no gradient into q), and
        the model's losses, J_KL and J_dec on the windows' episodes, come every ``model_every`` steps."""
        beta1, beta2 = self.beta1(self.gradient_steps), self.beta2(self.gradient_steps)
        if self.config.train_latent == "acted":
            losses = self.rl_losses(self.acted_batch(), beta1)    # J_Q, J_pi, J_alpha on the acted latents
            if self.gradient_steps % self.config.model_every == 0:
                windows = self.sample_windows()                   # consecutive episodes: q(z|tau), z ~ q
                losses.update(self.model_losses(windows, self.kl_loss(windows, beta2),
                                                self.episode_decoder_loss(windows.episodes)))
        else:
            windows = self.sample_windows()              # consecutive episodes, encoded: q(z|tau), z ~ q
            kl_loss = self.kl_loss(windows, beta2)       # J_KL: each posterior against the prior's prediction
            rl = self.draw_rl_episodes(windows)          # the episodes J_dec, J_Q and J_pi draw from
            step = self.transition_batch(rl)             # one batch of their transitions, each with its z
            decoder_loss = self.decoder_loss(rl, step)   # J_dec
            losses = self.rl_losses(step, beta1)         # J_Q (beta1 of its gradient into q), J_pi, J_alpha
            losses.update(self.model_losses(windows, kl_loss, decoder_loss))

        total = sum(losses[name] for name in ("critic_loss", "actor_loss", "alpha_loss", "decoder_loss", "kl")
                    if name in losses)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        self.sac.update_targets()
        self.gradient_steps += 1
        losses.update(beta1=torch.tensor(beta1), beta2=torch.tensor(beta2))
        return losses

    @staticmethod
    def model_losses(windows: Windows, kl_loss: torch.Tensor,
                     decoder_loss: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"decoder_loss": decoder_loss, "kl": kl_loss,
                "posterior_std": windows.episodes.posterior.log_std.exp().mean().detach()}

    def encode(self, batch: EpisodeBatch) -> EncodedEpisodes:
        transitions, targets = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
        posterior = self.encoder(self.scales.transition(transitions), batch.mask)
        return EncodedEpisodes(batch, transitions, targets, posterior, posterior.rsample())

    def sample_windows(self) -> Windows:
        """``episode_windows`` windows of consecutive episodes, each the episode before it, ``prior_burn_in``
        episodes and ``window_length`` scored ones, encoded from ``context_steps`` transitions each."""
        config = self.config
        batch, span = self.replay.sample_windows(config.episode_windows,
                                                 config.prior_burn_in + config.window_length,
                                                 self.generator, config.context_steps)
        if config.train_latent == "acted":
            # Each window starts from the state the current prior reaches there, not the one stored when the
            # episode was played by older weights.
            batch.extras = {name: states[batch.positions]
                            for name, states in zip(("h", "c"), self.update_latents.states)}
        return Windows(self.encode(batch), config.episode_windows, span, config.prior_burn_in)

    def kl_loss(self, windows: Windows, beta2: float) -> torch.Tensor:
        """J_KL per transition over the scored episodes, the prior fed each previous posterior sample as data.

        Only predictions after the burn-in are scored: by then the stored state (computed by older weights
        from older posteriors) has been rewritten by the current ones."""
        posterior = windows.episodes.posterior
        prior, _ = self.prior(windows.per_window(windows.episodes.z)[:, :-1].detach(), windows.start)
        q = DiagGaussian(*(scale_gradient(windows.scored(t), beta2)
                           for t in (posterior.mean, posterior.log_std)))
        lengths = windows.scored(windows.episodes.batch.lengths)
        return (kl_divergence(q, windows.scored_predictions(prior)) / lengths).mean()

    def window_episodes(self, windows: Windows) -> RLEpisodes:
        """Algorithm 1's: the windows' own episodes."""
        return RLEpisodes(windows.episodes, *self.window_latents(windows))

    def uniform_episodes(self, windows: Windows) -> RLEpisodes:
        """``rl_episodes`` episodes drawn uniformly from the replay, encoded as the windows' are: a window's
        consecutive episodes are alike (the task drifts slowly), a narrow slice of the replay to learn
        from."""
        positions = random_draw(torch.randint, self.replay.num_episodes, (self.config.rl_episodes,),
                                generator=self.generator)
        episodes = self.encode(self.replay.gather_episodes(positions.tolist(), self.config.context_steps,
                                                           self.generator))
        return RLEpisodes(episodes, *self.posterior_latents(episodes))

    def window_posterior_latents(self, windows: Windows) -> tuple[torch.Tensor, torch.Tensor]:
        return self.posterior_latents(windows.episodes)

    @staticmethod
    def posterior_samples(episodes: EncodedEpisodes) -> tuple[torch.Tensor, torch.Tensor]:
        """Each episode's sample of q(z | tau) (Algorithm 1's), every episode eligible."""
        return episodes.z, torch.ones(episodes.z.shape[0])

    @staticmethod
    def posterior_means(episodes: EncodedEpisodes) -> tuple[torch.Tensor, torch.Tensor]:
        """Each episode's mean of q(z | tau): the noiseless kind of latent the policy acts with."""
        return episodes.posterior.mean, torch.ones(episodes.z.shape[0])

    def window_prior_latents(self, windows: Windows) -> tuple[torch.Tensor, torch.Tensor]:
        """The prior mean each window episode was acted with (the LSTM fed the previous posterior means), and
        which episodes have one after the burn-in (the first of a window has none)."""
        with torch.no_grad():
            acted, _ = self.prior(windows.per_window(windows.episodes.posterior.mean)[:, :-1], windows.start)
        latents = torch.cat([torch.zeros_like(acted.mean[:, :1]), acted.mean], 1).reshape(
            windows.count * windows.span, -1)
        eligible = (torch.arange(windows.span) > windows.burn_in).float().repeat(windows.count)
        return latents, eligible

    def transition_batch(self, rl: RLEpisodes) -> dict[str, torch.Tensor]:
        """``batch_size`` transitions drawn from the eligible episodes' context steps, with where each came
        from."""
        mask = rl.episodes.batch.mask
        weights = (mask * rl.eligible.unsqueeze(1)).reshape(-1)
        # Drawn on the generator's device (multinomial takes its device from the weights).
        pick = torch.multinomial(weights.to(self.generator.device), self.config.batch_size, replacement=True,
                                 generator=self.generator).to(weights.device)
        rows = weights.shape[0]
        step = {name: getattr(rl.episodes.batch, name).reshape(rows, -1)[pick]
                for name in ("obs", "action", "next_obs")}
        step.update({name: getattr(rl.episodes.batch, name).reshape(-1)[pick]
                     for name in ("reward", "terminated")})
        episode = pick // mask.shape[1]
        return {**step, "row": pick, "episode": episode, "z": rl.latents[episode]}

    def acted_batch(self) -> dict[str, torch.Tensor]:
        """``batch_size`` transitions drawn uniformly from the replay, each with the prior mean its episode is
        acted with under the model of this episode's updates."""
        step = self.replay.sample_transitions(self.config.batch_size, self.generator, with_episodes=True)
        latents = self.update_latents
        z = latents.prior.mean[step["episode"]]
        if self.config.posterior_fraction:
            # Hindsight beside prediction: the actor and critic see where an episode's latent ends up, and
            # the kind of latent they act with.
            drawn = random_draw(torch.rand, len(z), generator=self.generator)
            hindsight = drawn < self.config.posterior_fraction
            z = torch.where(hindsight.unsqueeze(-1), latents.posterior[step["episode"]], z)
        return {**step, "z": z}

    def batch_decoder_loss(self, rl: RLEpisodes, step: dict[str, torch.Tensor]) -> torch.Tensor:
        """J_dec per transition on the RL batch's transitions, each with its episode's posterior sample: the
        decoder then costs as much as a critic, whatever the episode count."""
        episodes, rows = rl.episodes, rl.episodes.batch.mask.numel()
        return self.decoder.negative_log_likelihood(
            self.scales.decoder_input(episodes.transitions.reshape(rows, -1)[step["row"]]),
            episodes.z[step["episode"]],
            self.scales.target(episodes.targets.reshape(rows, -1)[step["row"]])).mean()

    def context_decoder_loss(self, rl: RLEpisodes, step: dict[str, torch.Tensor]) -> torch.Tensor:
        """J_dec per transition on every context transition of the RL episodes (``decode_context``): each
        episode's reconstruction from ``context_steps`` of its transitions, not the few a SAC batch holds."""
        return self.episode_decoder_loss(rl.episodes)

    def episode_decoder_loss(self, episodes: EncodedEpisodes) -> torch.Tensor:
        """J_dec per transition on every context transition of ``episodes``, with its episode's sample."""
        mask = episodes.batch.mask
        nll = self.decoder.negative_log_likelihood(
            self.scales.decoder_input(episodes.transitions),
            episodes.z.unsqueeze(1).expand(-1, mask.shape[1], -1), self.scales.target(episodes.targets))
        return (nll * mask).sum() / mask.sum()

    def rl_losses(self, step: dict[str, torch.Tensor], beta1: float) -> dict[str, torch.Tensor]:
        """SAC's losses on (s, z): the latent is data to every loss but J_Q's own critic evaluation, through
        which beta1 of J_Q's gradient reaches the inference network."""
        z = step["z"]
        fixed = z.detach()
        obs, next_obs = self.rl_observation(step["obs"]), self.rl_observation(step["next_obs"])
        state, next_state = torch.cat([obs, fixed], -1), torch.cat([next_obs, fixed], -1)
        critic_loss, q_mean = self.sac.critic_loss(torch.cat([obs, scale_gradient(z, beta1)], -1),
                                                   step["action"], reward=step["reward"],
                                                   terminated=step["terminated"], next_actor_obs=next_state,
                                                   next_critic_obs=next_state)
        return {"critic_loss": critic_loss, **self.sac.actor_losses(state, state), "q_mean": q_mean}

    def episode_log(self) -> dict[str, float]:
        """The prior's predicted latent mean for the episode just played and its posterior mean, how far apart
        they lie and how large each is, and the spreads the standardisers give the inputs (the mean over the
        coordinates of the observations', the transitions' and the decoder targets')."""
        prior, posterior = self.episode_prior.mean[0], self.previous_posterior[0, 0]
        observation_spread = self.scales.transitions.std[:self.obs_dim]
        return {**{f"prior_mean_{k}": v for k, v in enumerate(prior.tolist())},
                **{f"posterior_mean_{k}": v for k, v in enumerate(posterior.tolist())},
                "prior_norm": prior.norm().item(), "posterior_norm": posterior.norm().item(),
                "prior_posterior_distance": (prior - posterior).norm().item(),
                "observation_spread": observation_spread.mean().item(),
                "transition_spread": self.scales.transitions.std.mean().item(),
                "target_spread": self.scales.targets.std.mean().item()}

    # -- checkpoints ---------------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        return {"sac": self.sac, "encoder": self.encoder, "decoder": self.decoder, "prior": self.prior}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "modules": {k: m.state_dict() for k, m in self.modules().items()},
                "optimizer": self.optimizer.state_dict(), "scales": self.scales.state_dict(),
                "prior_state": self.prior_state,
                "previous_posterior": self.previous_posterior}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        for name, module in self.modules().items():
            module.load_state_dict(state["modules"][name])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scales.load_state_dict(state["scales"])
        self.prior_state = state["prior_state"]
        self.previous_posterior = state["previous_posterior"]
