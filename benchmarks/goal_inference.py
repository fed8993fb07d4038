"""How precisely inference networks of other shapes learn a reaching task's goal from a LILAC run's
stored episodes, trained offline by the ELBO alone: no RL, no prior LSTM, no acting.

A LILAC run's return on a reaching task is bounded by how precisely its latent knows the goal
(docs/experiments.md, "What a loosely known goal costs"). Measuring that precision through RL takes a
30-minute training per configuration; this takes a minute per variant, on the same episodes.

For each variant, a fresh encoder q(z | tau) (the run's attention or mean pool, the variant's widths)
and decoder p(s' - s, r | s, a, z) are fitted on three quarters of the run's stored episodes by
J_dec + kl_weight * KL(q || N(0, I)) per transition, the encoder reading ``context_steps``
transitions of an episode and the decoder scoring ``context_steps`` others of the same episode, both
in the run's own standardised units. With ``"objective": "supervised"`` the encoder's mean is instead
regressed on the true goal (standardised): what the architecture can represent, not what the ELBO
makes it learn. With ``"objective": "true_goal"`` there is no encoder: the decoder is fitted with the
standardised true goal as its z, which says how well the decoder's objective can fit, and tell apart,
the rewards of these episodes when z is exact. With ``"supervised_warm_start": true`` an ELBO
variant's encoder first regresses its latent's first entries on the goal for as many steps, then
trains by the ELBO: whether the ELBO keeps a precise goal it is handed. With
``"scored_episode_offset": k`` J_dec scores, with each episode's latent, the transitions of the
episode k places later (both from the training quarters): an objective that no longer lets the
decoder read the goal from the states of the path the encoder saw, at the price of the task's drift
over k episodes. It is not LILAC's J_dec; it asks whether that is what holds the goal loose.
Then every stored episode is encoded whole, a linear map from the posterior means to the goal is
fitted on the training episodes, and the distance between the mapped and the true goal is averaged
over the held-out quarter (``goal_error``, in the goal's units: metres on Sawyer Reaching).
``goal_error_of_the_mean_goal`` is the error of knowing nothing (the training episodes' mean goal);
``run_encoder`` is the same read-out of the run's own trained encoder, on the same split. For the
ELBO variants and the run's own networks, ``decoder_reward_error`` and ``decoder_reward_error_off_path``
are the decoder's reward errors over the held-out episodes as ``diagnose_lilac.py`` defines them: on
each episode's own states, and on another held-out episode's states against the reward they would
earn under the own episode's goal. The off-path error says how far the latent and decoder together
know the goal, whatever a linear read-out makes of z.

    python benchmarks/goal_inference.py runs/bench/NAME/lilac-s0 --steps 4000 \\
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
    load_run,
    read_rows,
    varying_task_columns,
)
from lilac.agents.distributions import DiagGaussian, kl_divergence
from lilac.agents.lilac import Decoder, EpisodeEncoder, LILACAgent, TransitionScales, transition_rows
from lilac.agents.replay import EpisodeReplay
from lilac.train import atomic_write_bytes

OBJECTIVES = ("elbo", "supervised", "true_goal")


@dataclass
class GoalInferenceVariant:
    """One inference network and objective to fit offline."""

    name: str = "appendix-b"
    encoder_hidden: list = field(default_factory=lambda: [64, 64])   # per-transition widths
    decoder_hidden: list = field(default_factory=lambda: [64, 64])   # decoder widths
    latent_dim: int = 8                                               # size of z
    pool: str = ""                                                    # "mean" or "attention" ("": the run's)
    pool_hidden: list = field(default_factory=list)                   # hidden widths of the head after the pool
    context_steps: int = 32                                           # transitions the encoder reads per episode
    kl_weight: float = 1.0                                            # weight of KL(q || N(0, I)) per transition
    lr: float = 3e-4                                                  # Adam learning rate of the encoder
    decoder_lr: float = 3e-4                                          # Adam learning rate of the decoder
    episodes_per_step: int = 32                                       # episodes in each gradient step
    objective: str = "elbo"                                           # "elbo", "supervised" or "true_goal"
    sample_latent: bool = True                                        # the decoder reads a sample of q, not its mean
    decode_state: bool = True                                         # J_dec scores s' - s as well as r
    supervised_warm_start: bool = False                               # regress z's first entries on the goal first
    scored_episode_offset: int = 0                                    # J_dec scores the episode this many later

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise SystemExit(f"a variant's objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.scored_episode_offset < 0:
            raise SystemExit(f"scored_episode_offset must be 0 or more, got {self.scored_episode_offset}")
        if self.supervised_warm_start and self.objective != "elbo":
            raise SystemExit(f"supervised_warm_start applies to the 'elbo' objective, not {self.objective!r}")

    @classmethod
    def from_json(cls, text: str) -> GoalInferenceVariant:
        try:
            values = json.loads(text)
        except json.JSONDecodeError as error:
            raise SystemExit(f"--variant must be a JSON object, got {text!r} ({error})") from None
        known = {f.name for f in fields(cls)}
        if not isinstance(values, dict) or set(values) - known:
            unknown = sorted(set(values) - known) if isinstance(values, dict) else values
            raise SystemExit(f"--variant takes a JSON object with fields from {sorted(known)}, got {unknown!r}")
        return cls(**values)


@dataclass
class StoredEpisodes:
    """A run's stored episodes, the true goal of each, and the run's standardisation."""

    replay: EpisodeReplay
    goals: torch.Tensor          # (episodes, goal entries that vary)
    full_goals: np.ndarray       # (episodes, every goal entry): the truth of the off-path rewards
    scales: TransitionScales
    pool: str


def stored_episodes(agent: LILACAgent, rows: list[dict[str, str]]) -> StoredEpisodes:
    goal_columns = [c for c in varying_task_columns(rows) if c.startswith("task_goal_")]
    if not goal_columns:
        raise SystemExit("this run's task has no goal that varies: goal_inference reads reaching tasks")
    by_episode = {int(r["episode"]): r for r in rows}
    numbers = agent.replay.episode_numbers(list(range(agent.replay.num_episodes)))
    goals = torch.tensor([[float(by_episode[n][c]) for c in goal_columns] for n in numbers])
    every_goal_column = [c for c in rows[0] if c.startswith("task_goal_")]
    full_goals = np.array([[float(by_episode[n][c]) for c in every_goal_column] for n in numbers])
    return StoredEpisodes(agent.replay, goals, full_goals, agent.scales, agent.config.encoder_pool)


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
    design = np.c_[means, np.ones(len(means))]
    weights = np.linalg.lstsq(design[train], goals[train], rcond=None)[0]
    error = np.linalg.norm(design @ weights - goals, axis=1)
    return {"goal_error": float(error[test].mean()), "goal_error_train": float(error[train].mean())}


def held_out_decoder_errors(decoder: Decoder, episodes: StoredEpisodes, test: np.ndarray,
                            latents: np.ndarray) -> dict[str, float]:
    """The decoder's reward errors over the held-out episodes (reward units), with their ``latents``,
    as diagnose_lilac.py measures them: on each episode's own states, and on another held-out
    episode's states against the reward they would earn under the own episode's goal."""
    batch = episodes.replay.gather_episodes(test.tolist())
    rows, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
    z = torch.as_tensor(latents, dtype=torch.float32)
    own = decoder_reward_errors(decoder, episodes.scales, batch, rows, z)["own_posterior"]
    off_path = decoder_off_path_error(decoder, episodes.scales, batch, rows, z, episodes.full_goals[test])
    return {"decoder_reward_error": own, "decoder_reward_error_off_path": off_path}


@dataclass
class FittedVariant:
    """What a variant's fit leaves: the encoder (none for ``true_goal``), the decoder (none for
    ``supervised``), and the standardisation of the goal that ``supervised`` and ``true_goal`` use."""

    encoder: EpisodeEncoder | None
    decoder: Decoder | None
    goal_mean: torch.Tensor
    goal_scale: torch.Tensor

    def latents(self, episodes: StoredEpisodes, positions: list[int]) -> np.ndarray:
        """Each episode's latent: the posterior mean of its whole episode, or its standardised goal."""
        if self.encoder is None:
            return ((episodes.goals[positions] - self.goal_mean) / self.goal_scale).numpy()
        return encoded_means(self.encoder, episodes, positions)


def fit_variant(variant: GoalInferenceVariant, episodes: StoredEpisodes, train: np.ndarray, steps: int,
                seed: int) -> FittedVariant:
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    obs_dim, action_dim = episodes.scales.obs_dim, episodes.scales.action_dim
    goal_mean, goal_scale = episodes.goals[train].mean(0), episodes.goals[train].std(0).clamp(min=1e-6)
    goal_dim = episodes.goals.shape[1]
    latent_dim = variant.latent_dim if variant.objective == "elbo" else goal_dim
    fitted = FittedVariant(
        None if variant.objective == "true_goal" else
        EpisodeEncoder(2 * obs_dim + action_dim + 1, variant.encoder_hidden, latent_dim, variant.pool_hidden,
                       variant.pool or episodes.pool),
        None if variant.objective == "supervised" else Decoder(obs_dim, action_dim, latent_dim, variant.decoder_hidden),
        goal_mean, goal_scale)
    groups = [{"params": list(net.parameters()), "lr": lr}
              for net, lr in ((fitted.encoder, variant.lr), (fitted.decoder, variant.decoder_lr)) if net is not None]
    optimizer = torch.optim.Adam(groups)
    standard = DiagGaussian(torch.zeros(latent_dim), torch.zeros(latent_dim))
    # With an offset, only training episodes whose partner is a training episode too are drawn.
    offset = variant.scored_episode_offset
    train_positions = torch.as_tensor(np.intersect1d(train, train - offset) if offset else train)
    if not len(train_positions):
        raise SystemExit(f"no training episode has a training episode {offset} places later")
    # A warm start asks whether the ELBO keeps a precise goal it is given, or loses it again.
    objectives = ["supervised"] * variant.supervised_warm_start + [variant.objective]
    for objective in (o for o in objectives for _ in range(steps)):
        picked = train_positions[torch.randint(len(train_positions), (variant.episodes_per_step,), generator=generator)]
        goal = (episodes.goals[picked] - goal_mean) / goal_scale
        if fitted.encoder is not None:
            context = episodes.replay.gather_episodes(picked.tolist(), variant.context_steps, generator)
            rows, _ = transition_rows(context.obs, context.action, context.reward, context.next_obs)
            posterior = fitted.encoder(episodes.scales.transition(rows), context.mask)
        if objective == "supervised":
            loss = (posterior.mean[:, :goal_dim] - goal).pow(2).mean()
        else:
            # The decoder scores other draws of the same episodes than the encoder read (or of later ones).
            scored = episodes.replay.gather_episodes((picked + offset).tolist(), variant.context_steps, generator)
            rows, targets = transition_rows(scored.obs, scored.action, scored.reward, scored.next_obs)
            z = goal if fitted.encoder is None else posterior.rsample() if variant.sample_latent else posterior.mean
            predicted = fitted.decoder(episodes.scales.decoder_input(rows), z.unsqueeze(1).expand(-1, rows.shape[1], -1))
            error = (predicted - episodes.scales.target(targets)).pow(2)
            loss = 0.5 * (error if variant.decode_state else error[..., -1:]).sum(-1).mean()
            if fitted.encoder is not None:
                loss = loss + variant.kl_weight * (kl_divergence(posterior, standard) / context.lengths).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return fitted


def evaluate_run(folder: Path, variants: list[GoalInferenceVariant], steps: int, seed: int) -> dict:
    rows = read_rows(folder)
    with tempfile.TemporaryDirectory() as scratch:
        trainer = load_run(folder, Path(scratch))
        trainer.env.close()
    episodes = stored_episodes(trainer.agent, rows)
    count = episodes.replay.num_episodes
    order = np.random.default_rng(seed).permutation(count)
    train, test = np.sort(order[: 3 * count // 4]), np.sort(order[3 * count // 4:])
    positions, goals = list(range(count)), episodes.goals.numpy()
    spread = np.linalg.norm(goals[test] - goals[train].mean(0), axis=1).mean()
    agent = trainer.agent
    result = {"run": str(folder), "episodes": count, "held_out": len(test), "steps": steps,
              "goal_error_of_the_mean_goal": float(spread),
              "run_encoder": {**held_out_goal_error(encoded_means(agent.encoder, episodes, positions),
                                                    goals, train, test),
                              **held_out_decoder_errors(agent.decoder, episodes, test,
                                                        encoded_means(agent.encoder, episodes, test.tolist()))},
              "variants": []}
    for variant in variants:
        started = time.process_time()
        fitted = fit_variant(variant, episodes, train, steps, seed)
        errors = {}
        if fitted.encoder is not None:
            errors.update(held_out_goal_error(fitted.latents(episodes, positions), goals, train, test))
        if fitted.decoder is not None:
            errors.update(held_out_decoder_errors(fitted.decoder, episodes, test,
                                                  fitted.latents(episodes, test.tolist())))
        result["variants"].append({**asdict(variant), **errors, "cpu_s": round(time.process_time() - started, 1)})
        print(f"{folder} {variant.name}: " + ", ".join(f"{k} {v:.4f}" for k, v in errors.items())
              + f"; the run's encoder {result['run_encoder']['goal_error']:.4f}", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="LILAC run folders on a reaching task")
    parser.add_argument("--variant", action="append", type=GoalInferenceVariant.from_json, default=[],
                        help="a JSON object of GoalInferenceVariant fields (repeatable)")
    parser.add_argument("--steps", type=int, default=4000, help="gradient steps per variant")
    parser.add_argument("--seed", type=int, default=0, help="seeds the split, the networks and the draws")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args()
    if args.steps <= 0:
        parser.error(f"--steps must be positive, got {args.steps}")
    torch.set_num_threads(args.threads)
    variants = args.variant or [GoalInferenceVariant()]
    results = [evaluate_run(folder, variants, args.steps, args.seed) for folder in args.runs]
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(args.out, json.dumps(results, indent=2).encode())


if __name__ == "__main__":
    main()
