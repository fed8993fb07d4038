"""How precisely inference networks of other shapes and objectives learn a reaching task's goal from a
LILAC run's stored episodes, fitted offline: no RL, no prior LSTM, no acting.

A LILAC run's return on a reaching task is bounded by how precisely its latent knows the goal
(docs/experiments.md, "What a loosely known goal costs"). Measuring that precision through RL takes a
30-minute training per configuration; this takes a minute per variant, on the same episodes.

The run's stored episodes are split at random into a training three quarters and a held-out quarter.
For each variant, fresh networks are fitted on the training episodes alone, in the run's own
standardised units, by one of three objectives:

- ``"elbo"`` (LILAC's, without the prior LSTM): an encoder q(z | tau) (the run's attention or mean
  pool, the variant's widths) and a decoder p(s' - s, r | s, a, z) by J_dec + kl_weight * KL(q || N(0, I))
  per transition. The encoder reads ``context_steps`` transitions of an episode drawn with
  replacement; the decoder scores an independent draw of as many from the same episode (the same
  transitions once ``context_steps`` covers the episode), or, with ``"scored_episode_offset": k``, from
  the training episode k places later: not LILAC's J_dec, but one that no longer lets the decoder
  read the goal from the states of the path the encoder saw, at the price of the task's drift over k
  episodes. With ``"supervised_warm_start": true`` the encoder's first latent entries are first
  regressed on the goal for as many steps: whether the ELBO keeps a precise goal it is handed.
- ``"supervised"``: the encoder's mean, of the goal's size, regressed on the standardised true goal:
  what the architecture can learn from these episodes, not what the ELBO makes it learn.
- ``"true_goal"``: no encoder; the decoder fitted with the standardised true goal as its z: how well
  the decoder's objective can fit, and tell apart, the rewards of these episodes when z is exact.

Then every stored episode is encoded whole, a linear map from the posterior means to the goal is
fitted on the training episodes, and the distance between the mapped and the true goal is averaged
over the held-out quarter (``goal_error``, in the goal's units: metres on Sawyer Reaching).
``goal_error_of_the_mean_goal`` is the error of knowing nothing (the training episodes' mean goal).
Wherever there is a decoder, ``decoder_reward_error`` and ``decoder_reward_error_off_path`` are its
reward errors over the held-out episodes as ``diagnose_lilac.py`` defines them: on each episode's own
states, and on another held-out episode's states against the reward they would earn under the own
episode's goal; the off-path error says how far latent and decoder together know the goal, whatever a
linear read-out makes of z. ``run_encoder`` is the same measures of the run's own networks, which
trained (by the ELBO and J_Q, in RL) on every stored episode: only its read-out is held out.

    python benchmarks/goal_inference.py runs/bench/NAME/lilac-s0 --steps 3000 \\
        --variant '{"name": "wide", "encoder_hidden": [256, 256], "decoder_hidden": [256, 256]}' \\
        --out results/NAME-goal-inference.json

Each ``--variant`` is a JSON object of GoalInferenceVariant's fields; unnamed fields keep its defaults
(Appendix B's Sawyer sizes). With no ``--variant``, the default one alone is fitted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from diagnose_lilac import (
    decoder_off_path_error,
    decoder_reward_errors,
    goal_columns,
    linear_map,
    load_run,
    observation_is_goal_space,
    read_rows,
    task_table,
)
from lilac.agents.config import check_fields
from lilac.agents.distributions import DiagGaussian, kl_divergence
from lilac.agents.lilac import (
    ENCODER_POOL_CHOICES,
    Decoder,
    EpisodeEncoder,
    TransitionScales,
    transition_rows,
)
from lilac.agents.replay import EpisodeBatch, EpisodeReplay
from lilac.io import atomic_write_bytes

OBJECTIVES = ("elbo", "supervised", "true_goal")


@dataclass
class GoalInferenceVariant:
    """One inference network and objective to fit offline."""

    name: str = "appendix-b"
    encoder_hidden: list = field(default_factory=lambda: [64, 64])   # per-transition widths
    decoder_hidden: list = field(default_factory=lambda: [64, 64])   # decoder widths
    latent_dim: int = 8                                               # size of z (the goal's
                                                                      # for the other objectives)
    pool: str = ""                                                    # "mean" or "attention" ("": the run's)
    pool_hidden: list = field(default_factory=list)                   # hidden widths of the
                                                                      # head after the pool
    context_steps: int = 32                                           # transitions the encoder
                                                                      # reads per episode
    kl_weight: float = 1.0                                            # weight of KL(q || N(0, I))
                                                                      # per transition
    lr: float = 3e-4                                                  # Adam learning rate of the encoder
    decoder_lr: float = 3e-4                                          # Adam learning rate of the decoder
    episodes_per_step: int = 32                                       # episodes in each gradient step
    objective: str = "elbo"                                           # "elbo", "supervised" or "true_goal"
    sample_latent: bool = True                                        # the decoder reads a
                                                                      # sample of q, not its mean
    decode_state: bool = True                                         # J_dec scores s' - s as well as r
    supervised_warm_start: bool = False                               # regress z's first
                                                                      # entries on the goal first
    scored_episode_offset: int = 0                                    # J_dec scores the
                                                                      # episode this many later

    def __post_init__(self):
        try:
            check_fields(self,
                         positive=("latent_dim", "context_steps", "lr", "decoder_lr", "episodes_per_step"),
                         non_negative=("kl_weight", "scored_episode_offset"),
                         widths=("encoder_hidden", "decoder_hidden"), widths_or_empty=("pool_hidden",))
        except ValueError as error:
            raise SystemExit(f"variant {self.name!r}: {error}") from None
        for name in ("latent_dim", "context_steps", "episodes_per_step", "scored_episode_offset"):
            if not isinstance(getattr(self, name), int) or isinstance(getattr(self, name), bool):
                raise SystemExit(f"variant {self.name!r}: {name} must be a whole number, "
                                 f"got {getattr(self, name)!r}")
        if self.objective not in OBJECTIVES:
            raise SystemExit(f"variant {self.name!r}: objective must be one of {OBJECTIVES}, "
                             f"got {self.objective!r}")
        if self.pool not in ("", *ENCODER_POOL_CHOICES):
            raise SystemExit(f"variant {self.name!r}: pool must be one of {ENCODER_POOL_CHOICES} "
                             f"or '' (the run's), got {self.pool!r}")
        if self.supervised_warm_start and self.objective != "elbo":
            raise SystemExit(f"variant {self.name!r}: supervised_warm_start applies to the 'elbo' objective, "
                             f"not {self.objective!r}")

    @classmethod
    def from_json(cls, text: str) -> GoalInferenceVariant:
        try:
            values = json.loads(text)
        except json.JSONDecodeError as error:
            raise SystemExit(f"--variant must be a JSON object, got {text!r} ({error})") from None
        known = {f.name for f in fields(cls)}
        if not isinstance(values, dict) or set(values) - known:
            unknown = sorted(set(values) - known) if isinstance(values, dict) else values
            raise SystemExit(f"--variant takes a JSON object with fields from {sorted(known)}, "
                             f"got {unknown!r}")
        return cls(**values)


@dataclass
class StoredEpisodes:
    """A run's stored episodes, the true goal of each, and the run's standardisation."""

    replay: EpisodeReplay
    goals: torch.Tensor          # (episodes, goal entries that vary)
    full_goals: np.ndarray       # (episodes, every goal entry): the truth of the off-path rewards
    scales: TransitionScales
    pool: str

    def standardised_goals(self, positions: torch.Tensor, train: np.ndarray) -> torch.Tensor:
        """The goals of ``positions`` in units of the training episodes' mean and spread."""
        fitted = self.goals[torch.as_tensor(train)]
        return (self.goals[positions] - fitted.mean(0)) / fitted.std(0).clamp(min=1e-6)


def stored_episodes(trainer, rows: list[dict[str, str]]) -> StoredEpisodes:
    """The episodes in a restored LILAC run's replay, with their goals from its ``episodes.csv``."""
    agent = trainer.agent
    varying, every = goal_columns(rows)
    if not varying:
        raise SystemExit("this run's task has no goal that varies: goal_inference reads reaching tasks")
    if not observation_is_goal_space(agent.scales.obs_dim, every):
        raise SystemExit(f"this run's observation ({agent.scales.obs_dim} entries) is not a position "
                         f"in the goal's space ({len(every)} entries), so its reward is not -||s' - g||: "
                         f"an oracle's run?")
    numbers = agent.replay.episode_numbers(list(range(agent.replay.num_episodes)))
    return StoredEpisodes(agent.replay, torch.tensor(task_table(rows, numbers, varying), dtype=torch.float32),
                          task_table(rows, numbers, every), agent.scales, agent.config.encoder_pool)


def split(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random three quarters of the episodes to fit on, and the held-out rest, each in order."""
    if count < 8:
        raise SystemExit(f"the run stores {count} episodes; a held-out quarter needs at least 8")
    order = np.random.default_rng(seed).permutation(count)
    return np.sort(order[: 3 * count // 4]), np.sort(order[3 * count // 4:])


def encoded_means(encoder: EpisodeEncoder, episodes: StoredEpisodes, positions: list[int]) -> np.ndarray:
    """Posterior means of whole episodes, in chunks to bound the memory of long replays."""
    means = []
    with torch.no_grad():
        for start in range(0, len(positions), 256):
            batch = episodes.replay.gather_episodes(positions[start:start + 256])
            rows, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
            means.append(encoder(episodes.scales.transition(rows), batch.mask).mean.numpy())
    return np.concatenate(means)


def held_out_goal_error(means: np.ndarray, goals: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict:
    """Mean distance to the true goal of a linear read-out fitted on ``train``, on both splits."""
    error = np.linalg.norm(linear_map(means, goals, train) - goals, axis=1)
    return {"goal_error": float(error[test].mean()), "goal_error_train": float(error[train].mean())}


def held_out_decoder_errors(decoder: Decoder, episodes: StoredEpisodes, test: np.ndarray,
                            latents: np.ndarray) -> dict[str, float]:
    """The decoder's reward errors over the held-out episodes (reward units), with their ``latents``:
    on each episode's own states, and off its path, on another held-out episode's states."""
    batch = episodes.replay.gather_episodes(test.tolist())
    rows, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
    z = torch.as_tensor(latents, dtype=torch.float32)
    own = decoder_reward_errors(decoder, episodes.scales, batch, rows, z)["own_posterior"]
    off_path = decoder_off_path_error(decoder, episodes.scales, batch, rows, z, episodes.full_goals[test])
    return {"decoder_reward_error": own, "decoder_reward_error_off_path": off_path}


@dataclass
class FittedVariant:
    """A variant's networks: the encoder (none for ``true_goal``) and the decoder (none for
    ``supervised``), and the size of the latent between them."""

    encoder: EpisodeEncoder | None
    decoder: Decoder | None
    latent_dim: int

    def latents(self, episodes: StoredEpisodes, positions: np.ndarray, train: np.ndarray) -> np.ndarray:
        """Each episode's latent: the posterior mean of its whole episode, or its standardised goal."""
        if self.encoder is None:
            return episodes.standardised_goals(torch.as_tensor(positions), train).numpy()
        return encoded_means(self.encoder, episodes, positions.tolist())


def variant_networks(variant: GoalInferenceVariant, episodes: StoredEpisodes) -> FittedVariant:
    """Fresh networks of the variant's shapes, untrained."""
    obs_dim, action_dim = episodes.scales.obs_dim, episodes.scales.action_dim
    latent_dim = variant.latent_dim if variant.objective == "elbo" else episodes.goals.shape[1]
    if variant.supervised_warm_start and latent_dim < episodes.goals.shape[1]:
        raise SystemExit(f"variant {variant.name!r}: a supervised warm start regresses the goal's "
                         f"{episodes.goals.shape[1]} entries on z's first ones; "
                         f"latent_dim {latent_dim} is too small")
    encoder = decoder = None
    if variant.objective != "true_goal":
        encoder = EpisodeEncoder(2 * obs_dim + action_dim + 1, variant.encoder_hidden, latent_dim,
                                 variant.pool_hidden, variant.pool or episodes.pool)
    if variant.objective != "supervised":
        decoder = Decoder(obs_dim, action_dim, latent_dim, variant.decoder_hidden)
    return FittedVariant(encoder, decoder, latent_dim)


def fitting_positions(train: np.ndarray, offset: int) -> torch.Tensor:
    """The training episodes a step may draw: with an offset, those whose partner is a training
    episode too, so that no held-out transition ever trains the decoder."""
    positions = np.intersect1d(train, train - offset)
    if not len(positions):
        raise SystemExit(f"no training episode has a training episode {offset} places later")
    return torch.as_tensor(positions)


def decoder_loss(variant: GoalInferenceVariant, decoder: Decoder, scales: TransitionScales,
                 scored: EpisodeBatch, z: torch.Tensor) -> torch.Tensor:
    """J_dec per valid transition of ``scored``, each episode with its latent; s' - s's terms only
    with ``decode_state``."""
    rows, targets = transition_rows(scored.obs, scored.action, scored.reward, scored.next_obs)
    predicted = decoder(scales.decoder_input(rows), z.unsqueeze(1).expand(-1, rows.shape[1], -1))
    squared = (predicted - scales.target(targets)).pow(2)
    nll = 0.5 * (squared if variant.decode_state else squared[..., -1:]).sum(-1)
    return (nll * scored.mask).sum() / scored.mask.sum()


def fit_variant(variant: GoalInferenceVariant, episodes: StoredEpisodes, train: np.ndarray, steps: int,
                seed: int) -> FittedVariant:
    """``steps`` Adam steps of the variant's objective (after as many of the warm start, if any)."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    fitted = variant_networks(variant, episodes)
    groups = [{"params": list(net.parameters()), "lr": lr}
              for net, lr in ((fitted.encoder, variant.lr), (fitted.decoder, variant.decoder_lr))
              if net is not None]
    optimizer = torch.optim.Adam(groups)
    offset, goal_dim = variant.scored_episode_offset, episodes.goals.shape[1]
    positions = fitting_positions(train, offset)
    objectives = (["supervised"] if variant.supervised_warm_start else []) + [variant.objective]
    standardised = episodes.standardised_goals(torch.arange(episodes.replay.num_episodes), train)
    for objective in (o for o in objectives for _ in range(steps)):
        picked = positions[torch.randint(len(positions), (variant.episodes_per_step,), generator=generator)]
        goal = standardised[picked]
        if fitted.encoder is not None:
            context = episodes.replay.gather_episodes(picked.tolist(), variant.context_steps, generator)
            rows, _ = transition_rows(context.obs, context.action, context.reward, context.next_obs)
            posterior = fitted.encoder(episodes.scales.transition(rows), context.mask)
        if objective == "supervised":
            loss = (posterior.mean[:, :goal_dim] - goal).pow(2).mean()
        else:
            scored = episodes.replay.gather_episodes((picked + offset).tolist(), variant.context_steps,
                                                     generator)
            if fitted.encoder is None:
                z = goal
            else:
                z = posterior.rsample() if variant.sample_latent else posterior.mean
            loss = decoder_loss(variant, fitted.decoder, episodes.scales, scored, z)
            if fitted.encoder is not None:
                standard = DiagGaussian(torch.zeros_like(z), torch.zeros_like(z))
                loss = loss + variant.kl_weight * (kl_divergence(posterior, standard)
                                                   / context.lengths).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return fitted


def measured_errors(fitted: FittedVariant, episodes: StoredEpisodes, train: np.ndarray,
                    test: np.ndarray) -> dict[str, float]:
    """The held-out goal read-out (with an encoder) and decoder reward errors (with a decoder)."""
    everyone = np.arange(episodes.replay.num_episodes)
    latents = fitted.latents(episodes, everyone, train)
    errors = {}
    if fitted.encoder is not None:
        errors.update(held_out_goal_error(latents, episodes.goals.numpy(), train, test))
    if fitted.decoder is not None:
        errors.update(held_out_decoder_errors(fitted.decoder, episodes, test, latents[test]))
    return errors


def evaluate_run(folder: Path, variants: list[GoalInferenceVariant], steps: int, seed: int) -> dict:
    """Every variant fitted on one run's episodes, with the run's own networks measured alike."""
    rows = read_rows(folder)
    with tempfile.TemporaryDirectory() as scratch:
        trainer = load_run(folder, Path(scratch))
        trainer.env.close()
    episodes = stored_episodes(trainer, rows)
    train, test = split(episodes.replay.num_episodes, seed)
    goals = episodes.goals.numpy()
    run_networks = FittedVariant(trainer.agent.encoder, trainer.agent.decoder,
                                 trainer.agent.config.latent_dim)
    result = {"run": str(folder), "episodes": episodes.replay.num_episodes, "held_out": len(test),
              "steps": steps,
              "goal_error_of_the_mean_goal": float(np.linalg.norm(goals[test] - goals[train].mean(0),
                                                                  axis=1).mean()),
              "run_encoder": measured_errors(run_networks, episodes, train, test), "variants": []}
    for variant in variants:
        started = time.process_time()
        fitted = fit_variant(variant, episodes, train, steps, seed)
        errors = measured_errors(fitted, episodes, train, test)
        # What the variant ran with: the goal's size for the other objectives, the run's pool for "".
        effective = {"latent_dim": fitted.latent_dim,
                     "pool": "" if fitted.encoder is None else variant.pool or episodes.pool}
        result["variants"].append({**asdict(variant), **effective, **errors,
                                   "cpu_s": round(time.process_time() - started, 1)})
        print(f"{folder} {variant.name}: " + ", ".join(f"{k} {v:.4f}" for k, v in errors.items())
              + f"; the run's encoder {result['run_encoder']['goal_error']:.4f}", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="LILAC run folders on a reaching task")
    parser.add_argument("--variant", action="append", type=GoalInferenceVariant.from_json, default=[],
                        help="a JSON object of GoalInferenceVariant fields (repeatable)")
    parser.add_argument("--steps", type=int, default=3000, help="gradient steps per variant")
    parser.add_argument("--seed", type=int, default=0, help="seeds the split, the networks and the draws")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args()
    if args.steps <= 0:
        parser.error(f"--steps must be positive, got {args.steps}")
    if args.threads <= 0:
        parser.error(f"--threads must be positive, got {args.threads}")
    torch.set_num_threads(args.threads)
    variants = args.variant or [GoalInferenceVariant()]
    results = [evaluate_run(folder, variants, args.steps, args.seed) for folder in args.runs]
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(args.out, json.dumps(results, indent=2).encode())


if __name__ == "__main__":
    main()
