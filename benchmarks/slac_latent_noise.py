"""How much of what SLAC's critics read is sampling noise: measured on trained runs' checkpoints.

For each run folder, from its last checkpoint: sequences drawn from its replay are filtered by the
latent model, and at each sequence's drawn transition (the one SAC learns from) it reports

- ``z1_posterior_std``: the posterior's standard deviation of z1, averaged over dimensions;
- ``z1_mean_spread``: the standard deviation across transitions of the posterior's mean of z1, the
  part of the latent that tells transitions apart;
- ``q_std_over_samples``: the standard deviation of min(Q1, Q2) over ``--samples`` filter samples of
  the very same sequences (the critics' input noise, in Q's units);
- ``q_spread_over_transitions``: the standard deviation across transitions of the mean Q.

    python benchmarks/slac_latent_noise.py runs/bench/sawyer-stationary-20k-slow-model/slac-s0 \\
        --out results/log/sawyer-stationary-20k-latent-noise.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import torch

import lilac  # noqa: F401  (registers the environments)
from lilac.checkpoint import CHECKPOINT_NAME, read_checkpoint
from lilac.io import atomic_write_bytes
from lilac.presets import algorithm
from lilac.runconfig import load_stored_run


def load_agent(run: Path):
    stored = load_stored_run(run)
    config = stored.config
    if config["algo"] != "slac":
        raise SystemExit(f"{run} is a {config['algo']} run; this measures SLAC runs")
    env = gym.make(config["env_id"], **config["env_kwargs"])
    hyper = stored.hyperparameters
    agent = algorithm("slac").agent(env.observation_space, env.action_space, hyper, config["seed"])
    state = read_checkpoint(run / CHECKPOINT_NAME)
    agent.load_state_dict(state["agent"])
    return agent, state["env_steps"]


def measure(run: Path, sequences: int, samples: int, seed: int) -> dict:
    agent, env_steps = load_agent(run)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        batch = agent.sampler.sample(sequences, generator)
        at = (torch.arange(sequences), batch.position)
        q_values = []
        for _ in range(samples):
            posterior = agent.model.filter(batch.obs, batch.action)
            q_values.append(agent.sac.critic(posterior.latent[at], batch.action[at]).min(0).values)
        q_values = torch.stack(q_values)
        z1 = posterior.z1_dist
    q_noise = q_values.std(0).mean().item()
    return {"run": str(run), "env_steps": env_steps, "sequences": sequences, "samples": samples,
            "z1_posterior_std": z1.log_std.exp()[at].mean().item(),
            "z1_mean_spread": z1.mean[at].std(0).mean().item(),
            "q_std_over_samples": q_noise, "q_spread_over_transitions": q_values.mean(0).std().item(),
            "q_mean": q_values.mean().item()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--sequences", type=int, default=512)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    report = {"command": " ".join(["python", "benchmarks/slac_latent_noise.py", *map(str, args.runs),
                                   "--sequences", str(args.sequences), "--samples", str(args.samples),
                                   "--seed", str(args.seed), "--out", str(args.out)]),
              "runs": [measure(run, args.sequences, args.samples, args.seed) for run in args.runs]}
    print(json.dumps(report, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
