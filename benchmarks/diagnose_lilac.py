"""Where a LILAC run's pipeline breaks: latent inference, latent prediction, or the policy's use of z.

For each LILAC run folder (its ``checkpoint.pt``, ``config.json`` and ``episodes.csv``; the folder
itself is not modified), this measures:

- ``returns``: mean return over ``--episodes`` fresh episodes continuing the lifetime (deterministic
  actions), acting with four latents: the prior's mean (how LILAC acts), the prior fused during the
  episode with the partial episode's posterior (``--filter-within-episode``, every ``filter_every``
  steps of the run's config), the *hindsight* posterior mean of the same task (encoded from the
  prior-latent episode just played, then that task replayed with it), and z = 0. If hindsight is no
  better than z = 0, the policy has not learned to use a correct latent, whatever the prior does.
- ``task_probe_r2``: how well the posterior means of the stored episodes (current encoder) determine
  the true task parameters (the ``task_*`` columns that vary), held out: a linear probe and a
  5-nearest-neighbour probe fitted on a random half, scored on the other half.
- ``goal_trilateration_r2`` (reaching tasks, whose observation is the position s and reward
  -||s' - g||): the goal solved from each
  stored episode's (s', r) by linear least squares, against the true goal. It says whether the
  episodes carry the task at all, so a low task probe is the encoder's fault, not the data's.
- ``decoder_reward_error``: the decoder's mean |predicted - true reward| over the stored transitions
  (reward units), with each episode's own posterior mean, with the next episode's (a task one step of
  the schedule away) and with that of another episode (the one half the replay away). The first is
  what the ELBO asks of the posterior: the reward of the states its own episode visited; the gap to the
  second says how finely the posterior and decoder together tell one step of the task's drift.
- ``decoder_reward_error_off_path`` (reaching tasks): the same decoder with each episode's own
  posterior mean, on the states of the episode half the replay away, against the reward those states
  would have earned under the own episode's goal, -||s' - g||. Beside ``own_posterior`` it says whether
  the posterior knows the goal, or only the reward along the path its episode took.
- ``goal_readout_error`` (tasks with a goal): the mean distance between the true goal and the goal
  read from the stored episodes' posterior means by a 5-fold cross-validated linear map, in the
  goal's units.
- ``prior_r2_stored_state`` / ``prior_r2_carried_state``: R^2 of the current prior's one-episode-ahead
  prediction against the current posterior over the stored episodes, started from the LSTM state
  stored with each episode (how training starts a window) or carried through the whole stored
  sequence from a zero state (how acting carries it). A gap says the prior learned to read stale
  stored states rather than its own.
- ``encoder_capacity`` (with ``--capacity-steps N``): fresh encoders of the run's architecture
  trained for N steps by regression on the true task from each stored episode's transitions
  (supervised, no decoder), with a linear head after the mean over time and with a one-layer MLP
  head: train and held-out R^2. It separates what the architecture can represent from what the
  ELBO makes it learn.
- ``prior_r2_by_phase``: over training, from ``episodes.csv`` in ``--phases`` consecutive chunks:
  the R^2 of the prior's predicted latent mean against the coming episode's posterior mean, and
  5-fold cross-validated linear task probes of each, as logged then (the encoder and prior of that time, not
  the final ones). When returns fall, these say whether the posterior stopped carrying the task
  (inference) or only the prior stopped predicting it. ``--log-only`` measures this alone, from
  ``episodes.csv`` with no checkpoint, so committed results can be read.

    python benchmarks/diagnose_lilac.py runs/bench/pointreach-50/lilac-s0 --out results/diagnosis.json
    python benchmarks/diagnose_lilac.py results/figure5-quick/rate-0.2/lilac/s0 --log-only --phases 4
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from lilac.agents.distributions import DiagGaussian
from lilac.agents.lilac import (
    Decoder,
    EpisodeEncoder,
    LILACAgent,
    RunningPool,
    TransitionScales,
    transition_rows,
)
from lilac.envs.open_world import OpenWorldEnv
from lilac.io import atomic_write_bytes
from lilac.train import Trainer, restore_run


def load_run(folder: Path, scratch: Path) -> Trainer:
    """The run's trainer restored from its checkpoint, its folder only read."""
    trainer = restore_run(folder, scratch)
    refusal = None
    if trainer.config["algo"] != "lilac":
        refusal = f"{folder} is a {trainer.config['algo']!r} run; this diagnosis reads LILAC runs"
    elif isinstance(trainer.env.unwrapped, OpenWorldEnv):
        refusal = (f"{folder} is a {trainer.config['env_id']} run; this diagnosis plays fresh episodes of "
                   "chosen tasks, and the Open World never ends one (its segments run on without a reset)")
    if refusal:
        trainer.env.close()
        raise SystemExit(refusal)
    return trainer


def play(trainer: Trainer, z: torch.Tensor, task_index: int,
         filter_from: DiagGaussian | None = None) -> float:
    """One episode of task ``task_index`` acting deterministically with latent ``z``; it stays in the
    agent's recorder for encoding. With ``filter_from`` (the prior of the episode) the latent is
    updated during the episode as ``--filter-within-episode`` does, whatever the run's setting."""
    env, agent = trainer.env.unwrapped, trainer.agent
    obs, _ = env.reset(options={"task_index": task_index})
    agent.recorder.clear()
    agent.episode_prior, agent.episode_pool, agent.z_act = filter_from, RunningPool(), z
    episode_return = 0.0
    while True:
        with torch.no_grad():
            state = agent.rl_observation(torch.as_tensor(obs, dtype=torch.float32)[None])
            action, _ = agent.sac.actor(torch.cat([state, agent.z_act], -1), deterministic=True)
        action = action[0].numpy()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.recorder.add(obs, action, reward, next_obs, terminated)
        if filter_from is not None:
            agent.filter_latent(obs, action, reward, next_obs)
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            return episode_return


def returns_by_latent(trainer: Trainer, episodes: int) -> dict[str, float]:
    agent: LILACAgent = trainer.agent
    played = {"prior_mean": [], "prior_filtered_within_episode": [], "hindsight_posterior": [], "zero": []}
    for k in range(episodes):
        task_index = trainer.episode + k + 1
        with torch.no_grad():
            prior, agent.prior_state = agent.prior(agent.previous_posterior, agent.prior_state)
        z_prior = prior.mean[:, 0]
        belief = DiagGaussian(z_prior, prior.log_std[:, 0])
        played["prior_filtered_within_episode"].append(play(trainer, z_prior, task_index, filter_from=belief))
        played["prior_mean"].append(play(trainer, z_prior, task_index))
        z_posterior = agent.infer_episode().mean       # also feeds the prior of the next episode
        played["hindsight_posterior"].append(play(trainer, z_posterior, task_index))
        played["zero"].append(play(trainer, torch.zeros_like(z_posterior), task_index))
    return {name: float(np.mean(values)) for name, values in played.items()}


def r2(prediction: np.ndarray, target: np.ndarray) -> float:
    return float(1.0 - ((prediction - target) ** 2).sum() / ((target - target.mean(0)) ** 2).sum())


def linear_map(features: np.ndarray, targets: np.ndarray, fitted_on: np.ndarray) -> np.ndarray:
    """The predictions, for every row, of the least-squares affine map from ``features`` to ``targets``
    fitted on the rows ``fitted_on`` alone."""
    design = np.c_[features, np.ones(len(features))]
    return design @ np.linalg.lstsq(design[fitted_on], targets[fitted_on], rcond=None)[0]


def held_out_probes(features: np.ndarray, targets: np.ndarray, seed: int = 0) -> dict[str, float]:
    order = np.random.default_rng(seed).permutation(len(features))
    train, test = order[: len(order) // 2], order[len(order) // 2:]
    distances = ((features[test, None] - features[None, train]) ** 2).sum(-1)
    neighbours = np.argsort(distances, axis=1)[:, :5]
    return {"linear": r2(linear_map(features, targets, train)[test], targets[test]),
            "knn5": r2(targets[train][neighbours].mean(1), targets[test])}


def cross_validated_linear_prediction(features: np.ndarray, targets: np.ndarray,
                                      folds: int = 5) -> np.ndarray:
    """A linear probe's out-of-fold predictions, folds interleaved in time: steadier than one random
    half on the few dozen episodes of a phase of training."""
    prediction = np.empty_like(targets)
    fold = np.arange(len(features)) % folds
    for k in range(folds):
        prediction[fold == k] = linear_map(features, targets, fold != k)[fold == k]
    return prediction


def cross_validated_linear_r2(features: np.ndarray, targets: np.ndarray, folds: int = 5) -> float:
    return r2(cross_validated_linear_prediction(features, targets, folds), targets)


def decoded_reward(decoder: Decoder, scales: TransitionScales, inputs: torch.Tensor,
                   z: torch.Tensor) -> torch.Tensor:
    """The decoder's predicted reward, in reward units, for (episodes, steps, .) standardised decoder
    inputs and one latent per episode."""
    with torch.no_grad():
        out = decoder(inputs, z.unsqueeze(1).expand(-1, inputs.shape[1], -1))
    return out[..., -1] * scales.targets.std[-1] + scales.targets.mean[-1]


def decoder_reward_errors(decoder: Decoder, scales: TransitionScales, batch, transitions: torch.Tensor,
                          posterior_means: torch.Tensor) -> dict[str, float]:
    """Mean |predicted - true reward| of the decoder over the episodes' transitions (``transition_rows``
    of ``batch``, consecutive episodes in order), in reward units, with each episode's own posterior
    mean, with the next episode's and with that of the episode half the batch away."""
    inputs, valid = scales.decoder_input(transitions), batch.mask.bool()

    def error(episodes: slice, z: torch.Tensor) -> float:
        predicted = decoded_reward(decoder, scales, inputs[episodes], z)
        return float((predicted - batch.reward[episodes])[valid[episodes]].abs().mean())

    every, but_last = slice(None), slice(0, -1)
    return {"own_posterior": error(every, posterior_means),
            "next_episode": error(but_last, posterior_means[1:]),
            "other_episode": error(every, posterior_means.roll(len(posterior_means) // 2, dims=0))}


def decoder_off_path_error(decoder: Decoder, scales: TransitionScales, batch, transitions: torch.Tensor,
                           posterior_means: torch.Tensor, goals: np.ndarray) -> float:
    """Mean |predicted - true reward| with each episode's posterior on another episode's states (the one
    half the batch away), the truth being -||s' - g|| with the own episode's goal ``goals``."""
    shift = len(posterior_means) // 2
    inputs = scales.decoder_input(transitions).roll(shift, dims=0)
    next_obs, valid = batch.next_obs.roll(shift, dims=0), batch.mask.roll(shift, dims=0).bool()
    truth = -(next_obs - torch.as_tensor(goals, dtype=next_obs.dtype).unsqueeze(1)).norm(dim=-1)
    return float((decoded_reward(decoder, scales, inputs, posterior_means) - truth)[valid].abs().mean())


def read_rows(folder: Path) -> list[dict[str, str]]:
    """The rows of a run's ``episodes.csv``, less a last row still being written (a run that is
    training appends as it goes), whose missing fields would read as None."""
    with open(folder / "episodes.csv", newline="") as handle:
        return [row for row in csv.DictReader(handle) if None not in row.values()]


def task_table(rows: list[dict[str, str]], numbers: list[int], columns: list[str]) -> np.ndarray:
    """The ``columns`` of ``episodes.csv`` for the episodes ``numbers``, one row each."""
    by_episode = {int(r["episode"]): r for r in rows}
    return np.array([[float(by_episode[n][c]) for c in columns] for n in numbers])


def goal_columns(rows: list[dict[str, str]]) -> tuple[list[str], list[str]]:
    """The goal's entries that vary over the lifetime, and all of them."""
    every = [c for c in rows[0] if c.startswith("task_goal_")]
    return [c for c in varying_task_columns(rows) if c in every], every


def varying_task_columns(rows: list[dict[str, str]]) -> list[str]:
    columns = [c for c in rows[0] if c.startswith("task_") and c != "task_index"]
    return [c for c in columns if len({rows[i][c] for i in range(len(rows))}) > 1]


def replay_analysis(trainer: Trainer, rows: list[dict[str, str]]) -> dict[str, float | dict[str, float]]:
    agent: LILACAgent = trainer.agent
    positions = list(range(agent.replay.num_episodes))
    batch = agent.replay.gather_episodes(positions)
    transitions, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
    with torch.no_grad():
        means = agent.encoder(agent.scales.transition(transitions), batch.mask).mean.numpy()
    numbers = agent.replay.episode_numbers(positions)
    columns = varying_task_columns(rows)
    task = task_table(rows, numbers, columns)
    result: dict[str, float | dict[str, float]] = {"episodes": len(positions),
                                                   "task_probe_r2": held_out_probes(means, task),
                                                   **prior_r2_stored_and_carried(agent, batch, means),
                                                   "decoder_reward_error": decoder_reward_errors(
                                                       agent.decoder, agent.scales, batch, transitions,
                                                       torch.as_tensor(means))}
    goal, every_goal_column = goal_columns(rows)
    if goal:
        goals = task_table(rows, numbers, goal)
        readout = cross_validated_linear_prediction(means, goals)
        result["goal_readout_error"] = float(np.linalg.norm(readout - goals, axis=1).mean())
    if goal and observation_is_goal_space(batch.next_obs.shape[-1], every_goal_column):
        result["goal_trilateration_r2"] = trilateration_r2(batch, goals, columns, goal)
        full_goals = task_table(rows, numbers, every_goal_column)
        result["decoder_reward_error_off_path"] = decoder_off_path_error(
            agent.decoder, agent.scales, batch, transitions, torch.as_tensor(means), full_goals)
    return result


def observation_is_goal_space(obs_dim: int, every_goal_column: list[str]) -> bool:
    """Whether the observation is a position in the goal's space (the reaching tasks' hand or point,
    not an oracle's observation with the goal appended), so that -||s' - g|| is the reward."""
    return obs_dim == len(every_goal_column)


def prior_r2_stored_and_carried(agent: LILACAgent, batch, means: np.ndarray) -> dict[str, float]:
    previous, coming = torch.as_tensor(means[:-1]), means[1:]
    with torch.no_grad():
        stored = (batch.extras["h"][1:].unsqueeze(0), batch.extras["c"][1:].unsqueeze(0))
        from_stored, _ = agent.prior(previous.unsqueeze(1), stored)
        carried, _ = agent.prior(previous.unsqueeze(0), agent.prior.initial_state())
    return {"prior_r2_stored_state": r2(from_stored.mean[:, 0].numpy(), coming),
            "prior_r2_carried_state": r2(carried.mean[0].numpy(), coming)}


def trilateration_r2(batch, goals: np.ndarray, columns: list[str], goal_columns: list[str]) -> float:
    """r^2 = |s'|^2 - 2 s'.g + |g|^2 is linear in (g, |g|^2): solve it per episode."""
    full_goal = np.array([int(c.rsplit("_", 1)[1]) for c in goal_columns])
    solved = []
    for e in range(batch.obs.shape[0]):
        valid = batch.mask[e].bool()
        s, r = (batch.next_obs[e][valid].numpy().astype(np.float64),
                batch.reward[e][valid].numpy().astype(np.float64))
        design = np.c_[-2.0 * s, np.ones(len(s))]
        solution = np.linalg.lstsq(design, r ** 2 - (s ** 2).sum(1), rcond=None)[0]
        solved.append(solution[full_goal])
    return r2(np.array(solved), goals)


def encoder_capacity(trainer: Trainer, rows: list[dict[str, str]], steps: int, seed: int) -> dict[str, dict]:
    agent: LILACAgent = trainer.agent
    positions = list(range(agent.replay.num_episodes))
    batch = agent.replay.gather_episodes(positions)
    transitions, _ = transition_rows(batch.obs, batch.action, batch.reward, batch.next_obs)
    inputs = agent.scales.transition(transitions)
    by_episode = {int(r["episode"]): r for r in rows}
    columns = varying_task_columns(rows)
    task = torch.tensor([[float(by_episode[n][c]) for c in columns]
                         for n in agent.replay.episode_numbers(positions)], dtype=torch.float32)
    task = (task - task.mean(0)) / task.std(0)
    order = torch.randperm(len(positions), generator=torch.Generator().manual_seed(seed))
    train, test = order[: 3 * len(order) // 4], order[3 * len(order) // 4:]
    hidden = list(agent.config.encoder_hidden)
    results = {}
    for name, pool_hidden in (("linear_head", []), ("mlp_head", [hidden[-1]])):
        torch.manual_seed(seed)
        encoder = EpisodeEncoder(inputs.shape[-1], hidden, task.shape[1], pool_hidden,
                                 agent.config.encoder_pool)
        optimizer = torch.optim.Adam(encoder.parameters(), lr=1e-3)
        generator = torch.Generator().manual_seed(seed)
        for _ in range(steps):
            pick = train[torch.randint(len(train), (32,), generator=generator)]
            loss = (encoder(inputs[pick], batch.mask[pick]).mean - task[pick]).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            results[name] = {split: r2(encoder(inputs[idx], batch.mask[idx]).mean.numpy(), task[idx].numpy())
                             for split, idx in (("train", train), ("held_out", test))}
    return results


def prior_r2_by_phase(rows: list[dict[str, str]], phases: int) -> list[dict[str, float]]:
    def column(prefix: str) -> np.ndarray:
        return np.array([[float(r[c]) for c in rows[0] if c.startswith(prefix)] for r in rows])

    prior, posterior = column("prior_mean_"), column("posterior_mean_")
    task = np.array([[float(r[c]) for c in varying_task_columns(rows)] for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    chunk = max(1, len(rows) // phases)
    result = []
    for start in range(0, chunk * phases, chunk):
        if start >= len(rows):
            break
        part = slice(start, start + chunk)
        # A piecewise-constant schedule can hold the task still for a whole phase: nothing to probe then.
        moving = task[part][:, np.ptp(task[part], axis=0) > 0]
        result.append({"first_episode": start + 1, "last_episode": min(start + chunk, len(rows)),
                       "mean_return": float(returns[part].mean()),
                       "prior_r2": r2(prior[part], posterior[part]),
                       "posterior_task_probe_r2": cross_validated_linear_r2(posterior[part], moving)
                       if moving.size else None,
                       "prior_task_probe_r2": cross_validated_linear_r2(prior[part], moving)
                       if moving.size else None})
    return result


def diagnose(folder: Path, episodes: int, phases: int, seed: int, capacity_steps: int) -> dict:
    """The diagnosis of one run. The fresh episodes continue the run's own random state, restored from
    its checkpoint; ``seed`` draws the encoder-capacity fits' splits and batches."""
    torch.set_num_threads(1)
    rows = read_rows(folder)
    with tempfile.TemporaryDirectory() as scratch:
        trainer = load_run(folder, Path(scratch))
        try:
            result = {"run": str(folder), "env_id": trainer.config["env_id"],
                      "episodes_lived": trainer.episode,
                      "env_steps": trainer.env_steps, **replay_analysis(trainer, rows),
                      "returns": returns_by_latent(trainer, episodes),
                      "prior_r2_by_phase": prior_r2_by_phase(rows, phases)}
            if capacity_steps:
                result["encoder_capacity"] = encoder_capacity(trainer, rows, capacity_steps, seed)
        finally:
            trainer.env.close()
    return result


def phases_line(phases: list[dict]) -> str:
    """Each phase's episodes, mean return and task probes of the prior's and the posterior's means."""
    def probe(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}"

    return "; ".join(f"episodes {p['first_episode']}-{p['last_episode']}: return {p['mean_return']:.2f}, "
                     f"task probe prior {probe(p['prior_task_probe_r2'])} "
                     f"posterior {probe(p['posterior_task_probe_r2'])}" for p in phases)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="LILAC run folders")
    parser.add_argument("--episodes", type=int, default=25, help="fresh episodes per latent")
    parser.add_argument("--phases", type=int, default=8, help="chunks of training for the prior's R^2")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the encoder-capacity fits "
                             "(the fresh episodes continue the run's own random state)")
    parser.add_argument("--capacity-steps", type=int, default=0,
                        help="also fit fresh encoders to the true task for this many steps (0: skip)")
    parser.add_argument("--log-only", action="store_true",
                        help="only prior_r2_by_phase, from episodes.csv (no checkpoint needed)")
    parser.add_argument("--out", type=Path, help="write the diagnoses as JSON here")
    args = parser.parse_args()
    if args.phases < 1:
        parser.error(f"--phases must be at least 1, got {args.phases}")
    if args.log_only:
        results = [{"run": str(folder),
                    "prior_r2_by_phase": prior_r2_by_phase(read_rows(folder), args.phases)}
                   for folder in args.runs]
        for result in results:
            print(f"{result['run']}: {phases_line(result['prior_r2_by_phase'])}")
    else:
        results = [diagnose(folder, args.episodes, args.phases, args.seed, args.capacity_steps)
                   for folder in args.runs]
        for result in results:
            probe = result["task_probe_r2"]
            posterior_probes = [p["posterior_task_probe_r2"] and round(p["posterior_task_probe_r2"], 2)
                                for p in result["prior_r2_by_phase"]]
            print(f"{result['run']}: returns {result['returns']}; task probe linear {probe['linear']:.2f} "
                  f"knn {probe['knn5']:.2f}; prior R2 stored state {result['prior_r2_stored_state']:.2f}, "
                  f"carried {result['prior_r2_carried_state']:.2f}; "
                  f"trilateration {result.get('goal_trilateration_r2', float('nan')):.2f}; "
                  f"decoder reward error {result['decoder_reward_error']}, off path "
                  f"{result.get('decoder_reward_error_off_path', float('nan')):.4f}; "
                  f"goal readout error {result.get('goal_readout_error', float('nan')):.4f}; "
                  f"prior R2 by phase {[round(p['prior_r2'], 2) for p in result['prior_r2_by_phase']]}; "
                  f"posterior task probe by phase "
                  f"{posterior_probes}"
                  + (f"; encoder capacity {result['encoder_capacity']}"
                     if "encoder_capacity" in result else ""))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(args.out, json.dumps(results, indent=2).encode())


if __name__ == "__main__":
    main()
