"""How far each of LILAC's moving parts moves the latent its actor and critic read, on a run's checkpoint.

Each measure is a distance between two latents the agent could read for the same episode, in units of the
spread of the stored episodes' posterior means (the root-mean-square distance of a posterior mean from their
centre), so 1 is as far as two unrelated episodes lie apart:

- ``train_act_gap``: the posterior mean J_Q and J_pi train on (``train_latent="mean"``) against the prior mean
  the policy acts with for the same episode (the current prior re-run over the stored posteriors). Also the
  distance of each acting latent to its nearest stored posterior mean against that of a posterior mean to its
  nearest other one (``acting_off_cloud``): above 1, the policy acts off the cloud it was trained on.
- ``context``: the posterior mean of a whole episode (acting's, logging's, the prior's input) against that of
  the ``context_steps`` transitions drawn with replacement that training encodes.
- ``stale_prior``: the prediction made from the LSTM state stored when an episode was played (where a training
  window starts) and the one carried through the lifetime to the coming episode, each against the current
  prior re-run over the current posteriors.
- ``moving_target``: how far one episode's worth of gradient steps moves the stored episodes' posterior
  means, the latent of the next state's value in the TD target.
- ``overlap``: the decoder's error on the context transitions the encoder read against that on other
  transitions of the same episodes (per transition, in standardised units): a gap says J_dec rewards
  reconstructing what was read rather than the episode.
- ``scales`` (with ``--against`` another checkpoint of the same run): the standardisers' change between the
  two, and how far the current weights' posterior means move when the inputs are read with the other
  checkpoint's statistics instead.

    python benchmarks/latent_drift.py runs/r04s3-12k runs/r04s3-30k --against runs/r04s3-12k \\
        --out results/log/latent-drift.json
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from diagnose_lilac import load_run as load_lilac_run
from lilac.agents.lilac import LILACAgent, transition_rows
from lilac.io import atomic_write_bytes

#: The most recent stored episodes each measure reads.
RECENT = 60


def cloud_spread(means: torch.Tensor) -> float:
    return float((means - means.mean(0)).pow(2).sum(-1).mean().sqrt())


def relative(distances: torch.Tensor, spread: float) -> dict[str, float]:
    values = (distances / spread).numpy()
    return {"median": round(float(np.median(values)), 3), "p90": round(float(np.quantile(values, 0.9)), 3)}


def train_act_gap(agent: LILACAgent, positions: list[int], spread: float) -> dict:
    latents = agent.replayed_latents()
    posterior, acting = latents.posterior[positions], latents.prior.mean[positions]
    cloud = latents.posterior
    to_cloud = torch.cdist(acting, cloud).min(1).values
    within = torch.cdist(posterior, cloud)
    within[torch.arange(len(positions)), torch.tensor(positions)] = float("inf")
    return {"distance": relative((posterior - acting).norm(dim=-1), spread),
            "acting_off_cloud": round(float(to_cloud.median() / within.min(1).values.median()), 3)}


def context_gap(agent: LILACAgent, positions: list[int], spread: float, draws: int = 5) -> dict:
    whole = agent.replayed_latents().posterior[positions]
    distances = []
    with torch.no_grad():
        for _ in range(draws):
            batch = agent.replay.gather_episodes(positions, agent.config.context_steps, agent.generator)
            distances.append((agent.encode(batch).posterior.mean - whole).norm(dim=-1))
    return {"context_steps": agent.config.context_steps, "distance": relative(torch.cat(distances), spread)}


def stale_prior(agent: LILACAgent, positions: list[int], spread: float) -> dict:
    latents = agent.replayed_latents()
    batch = agent.replay.gather_episodes(positions)
    previous = latents.posterior[[p - 1 for p in positions]].unsqueeze(1)
    with torch.no_grad():
        stored = (batch.extras["h"].unsqueeze(0), batch.extras["c"].unsqueeze(0))
        stored_prediction, _ = agent.prior(previous, stored)
        carried, _ = agent.prior(agent.previous_posterior, agent.prior_state)
    resynced = latents.prior.mean
    return {"stored_state": relative((stored_prediction.mean[:, 0] - resynced[positions]).norm(dim=-1),
                                     spread),
            "carried_state": round(float((carried.mean[0, 0] - resynced[-1]).norm() / spread), 3)}


def moving_target(agent: LILACAgent, positions: list[int], spread: float, steps: int) -> dict:
    before = agent.replayed_latents()
    moved = copy.deepcopy(agent)
    if moved.config.train_latent == "acted":
        moved.before_updates(steps)
    for _ in range(steps):
        moved.update()
    after = moved.replayed_latents()
    def moved(later: torch.Tensor, earlier: torch.Tensor) -> dict[str, float]:
        return relative((later[positions] - earlier[positions]).norm(dim=-1), spread)

    return {"gradient_steps": steps, "posterior": moved(after.posterior, before.posterior),
            "prior": moved(after.prior.mean, before.prior.mean)}


def overlap(agent: LILACAgent, positions: list[int]) -> dict:
    """J_dec per transition on the read context and on as many other transitions of the same episodes."""
    steps = agent.config.context_steps
    batch = agent.replay.gather_episodes(positions)
    errors = {"context": [], "held_out": []}
    with torch.no_grad():
        for row in range(len(positions)):
            length = int(batch.lengths[row])
            order = torch.randperm(length, generator=agent.generator)
            if length < 2 * steps:
                continue
            transitions, targets = transition_rows(batch.obs[row], batch.action[row], batch.reward[row],
                                                   batch.next_obs[row])
            read = order[:steps]
            context = agent.scales.transition(transitions[read]).unsqueeze(0)
            z = agent.encoder(context, torch.ones(1, steps)).mean
            for name, chosen in (("context", read), ("held_out", order[steps:2 * steps])):
                nll = agent.decoder.negative_log_likelihood(agent.scales.decoder_input(transitions[chosen]),
                                                            z.expand(len(chosen), -1),
                                                            agent.scales.target(targets[chosen]))
                errors[name].append(float(nll.mean()))
    return {name: round(float(np.mean(values)), 4) for name, values in errors.items()}


def scales_change(agent: LILACAgent, other: LILACAgent, positions: list[int], spread: float) -> dict:
    own, theirs = agent.scales.transitions, other.scales.transitions
    moved = copy.deepcopy(agent)
    moved.scales.load_state_dict(other.scales.state_dict())
    moved.replayed = None
    shift = ((own.mean - theirs.mean) / theirs.std).abs()
    own_latents, other_latents = agent.replayed_latents(), moved.replayed_latents()
    under_other = other_latents.posterior[positions] - own_latents.posterior[positions]
    return {"std_ratio": [round(float(x), 3) for x in own.std / theirs.std],
            "mean_shift_in_std": round(float(shift.max()), 3),
            "posterior_under_other_scales": relative(under_other.norm(dim=-1), spread)}


def measure(folder: Path, against: Path | None, seed: int) -> dict:
    torch.manual_seed(seed)
    with tempfile.TemporaryDirectory() as scratch:
        trainer = load_lilac_run(folder, Path(scratch) / "a")
        agent: LILACAgent = trainer.agent
        count = agent.replay.num_episodes
        positions = list(range(max(1, count - RECENT), count))
        spread = cloud_spread(agent.replayed_latents().posterior[positions])
        steps = int(np.median([length for _, _, length in agent.replay.episodes]))
        result = {"run": str(folder), "episode": trainer.episode, "env_steps": trainer.env_steps,
                  "posterior_spread": round(spread, 3),
                  "train_act_gap": train_act_gap(agent, positions, spread),
                  "context": context_gap(agent, positions, spread),
                  "stale_prior": stale_prior(agent, positions, spread),
                  "overlap": overlap(agent, positions),
                  "moving_target": moving_target(agent, positions, spread, steps)}
        if against is not None:
            other = load_lilac_run(against, Path(scratch) / "b").agent
            result["scales"] = {"against": str(against), **scales_change(agent, other, positions, spread)}
        trainer.env.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="LILAC run folders with a checkpoint")
    parser.add_argument("--against", type=Path, help="another checkpoint of the same run, for the scales")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    results = [measure(folder, args.against, args.seed) for folder in args.runs]
    text = json.dumps(results, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(args.out, text.encode())


if __name__ == "__main__":
    main()
