"""Gradient updates per second of our SAC beside Stable-Baselines3's SAC, and of LILAC; acting steps/s.

Same networks (2x256), batch (256) and environment (HalfCheetah-v5, random-action replay) for the
SAC comparison, in one process, rounds alternating between the two; LILAC on
lilac/HalfCheetahVel-v0 with its Appendix B preset (latent 40, 1x512 inference and decoder
networks), timed both in the preset's first 10,000 gradient steps (beta1 = beta2 = 0: no RL or KL
gradient into the encoder) and past its switches. Our SAC and LILAC are also timed with
``--matmul-precision medium`` (bfloat16-rounded product inputs; Stable-Baselines3 stays float32).
Torch threads are fixed (default 2, the machine's cores).

    python benchmarks/throughput.py --updates 300 --rounds 3 --threads 2 --out results/throughput.json

``--domains`` instead times, on every domain with its preset, our SAC beside LILAC as it runs in
training (the recommended configuration, and each ``--lilac NAME=JSON`` variant of it): an episode's
worth of updates at a time, with what the agent does before them (``before_updates``), over a replay of
``--episodes`` random-action episodes, rounds alternating between the agents:

    python benchmarks/throughput.py --domains --updates 300 --rounds 5 --threads 1 \
        --lilac acted='{"train_latent": "acted"}' --out results/throughput-domains.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import lilac  # noqa: F401
from lilac.io import atomic_write_bytes
from lilac.machine import machine_facts
from lilac.presets import algorithm, resolve_config
from lilac.train import matmul_precision

#: A gradient step past the HalfCheetahVel preset's beta switches (beta1 at 50,000, beta2 from 10,000).
LATE_GRADIENT_STEP = 60_000
#: The networks and batch of the SAC comparison.
HIDDEN, BATCH = [256, 256], 256


def random_episode(agent, env, obs, info, rng: np.random.Generator) -> tuple[np.ndarray, dict, bool]:
    """One episode of uniform random actions into ``agent``'s recorder (an Open World segment ends where the
    next begins, with no reset); where it left the environment and whether it ended."""
    agent.begin_episode(obs, info)
    while True:
        action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.record(obs, action, reward, next_obs, terminated, truncated, info)
        obs = next_obs
        if terminated or truncated or info.get("segment_start"):
            return obs, info, bool(terminated or truncated)


def fill_with_random_episodes(agent, env, episodes: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    for number in range(1, episodes + 1):
        obs, info, _ = random_episode(agent, env, obs, info, rng)
        agent.replay.add_episode(number, agent.recorder.arrays(),
                                 extras=_lstm_extras(agent))
        obs, info = env.reset()


def _lstm_extras(agent):
    if not hasattr(agent, "prior"):
        return None
    return {"h": torch.zeros(agent.config.prior_hidden), "c": torch.zeros(agent.config.prior_hidden)}


def ours(env_id: str, algo: str, overrides: dict, episodes: int):
    env = gym.make(env_id)
    # The paper's LILAC (the RL batch from the windows), as every recorded timing measured it.
    config = resolve_config(env_id, algo, overrides, preset="paper")
    agent = algorithm(algo).agent(env.observation_space, env.action_space, config, 0)
    fill_with_random_episodes(agent, env, episodes, 0)
    return agent, env


def stable_baselines(env_id: str, hidden: list[int], batch: int, fill: int):
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make(env_id), batch_size=batch, learning_starts=fill, seed=0, device="cpu",
                policy_kwargs={"net_arch": hidden}, verbose=0)
    model.learn(total_timesteps=fill)
    return model


def at_medium_precision(fn):
    def run(count: int) -> None:
        with matmul_precision("medium"):
            fn(count)
    return run


def rate(fn, count: int) -> float:
    start = time.perf_counter()
    fn(count)
    return count / (time.perf_counter() - start)


def acting_rate(agent, env, steps: int) -> float:
    """Policy forward plus environment step, the loop's acting path, after the random phase."""
    agent.env_steps = agent.config.random_steps
    obs, info = env.reset()
    agent.begin_episode(obs, info)
    start = time.perf_counter()
    for _ in range(steps):
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
            agent.begin_episode(obs, info)
    return steps / (time.perf_counter() - start)


def alternating_rates(runs: dict, rounds: int,
                      updates: int) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Updates per second of each of ``runs`` (name -> a function of an update count), rounds alternating
    between them after a warm-up (allocator, first-call dispatch): every round's rate and their medians."""
    for fn in runs.values():
        fn(20)
    rates: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(rounds):
        for name, fn in runs.items():
            rates[name].append(rate(fn, updates))
    return rates, {name: round(statistics.median(values), 1) for name, values in rates.items()}


def timing_arguments(description: str, updates: int, rounds: int, out: str,
                     parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """The command line of a timing benchmark; fixes the torch threads and seeds torch."""
    parser = parser or argparse.ArgumentParser(description=description,
                                               formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=updates, help="gradient updates per round")
    parser.add_argument("--rounds", type=int, default=rounds)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(out))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    return args


def compared_agents():
    """Our SAC and Stable-Baselines3's on HalfCheetah-v5 (2x256, batch 256), and LILAC with its
    HalfCheetahVel preset, each with a replay of random-action episodes: (ours, its env, SB3's,
    LILAC, its env)."""
    sac, sac_env = ours("HalfCheetah-v5", "sac", {"hidden": HIDDEN, "batch_size": BATCH}, 20)
    sb3 = stable_baselines("HalfCheetah-v5", HIDDEN, BATCH, 1000)
    lilac_agent, lilac_env = ours("lilac/HalfCheetahVel-v0", "lilac", {}, 40)
    return sac, sac_env, sb3, lilac_agent, lilac_env


#: The five domains of Figure 4.
DOMAINS = ("lilac/SawyerReach-v0", "lilac/HalfCheetahVel-v0", "lilac/HalfCheetahWindVel-v0",
           "lilac/MinitaurMass-v0", "lilac/OpenWorld-v0")


def filled_agent(env_id: str, algo: str, overrides: dict, episodes: int):
    """An agent of the domain's preset (``lilac train``'s resolution) over a replay of random episodes, stored
    as the loop stores them, and the length of the domain's episodes."""
    env = gym.make(env_id)
    agent = algorithm(algo).agent(env.observation_space, env.action_space,
                                  resolve_config(env_id, algo, overrides), 0)
    obs, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    lengths = []
    for number in range(1, episodes + 1):
        obs, info, ended = random_episode(agent, env, obs, info, rng)
        lengths.append(len(agent.recorder))
        agent.store_episode(number, agent.episode_extras())
        if ended:
            obs, info = env.reset()
    env.close()
    return agent, int(np.median(lengths))


def episode_updates(agent, episode_length: int):
    """``count`` updates as the loop runs them: before each episode's worth, what precedes its updates."""
    def run(count: int) -> None:
        done = 0
        while done < count:
            chunk = min(episode_length, count - done)
            # What acting at the next episode's start costs an agent that recomputes its latents there.
            if hasattr(agent, "sync_prior"):
                agent.begin_episode(np.zeros(agent.obs_dim, np.float32), {})
            agent.before_updates(chunk)
            for _ in range(chunk):
                agent.update()
            done += chunk
    return run


def domain_costs(args: argparse.Namespace) -> None:
    """Per domain: updates/s of our SAC and of each LILAC, and each LILAC's cost in SAC updates."""
    named = [item.split("=", 1) for item in args.lilac]
    variants = {"lilac": {}, **{name: json.loads(text) for name, text in named}}
    command = (["python benchmarks/throughput.py --domains", f"--updates {args.updates}",
                f"--rounds {args.rounds}", f"--threads {args.threads}", f"--episodes {args.episodes}"]
               + ([f"--envs {' '.join(args.envs)}"] if args.envs else [])
               + [f"--lilac {name}='{text}'" for name, text in named] + [f"--out {args.out}"])
    report = {"command": " ".join(command),
              "machine": machine_facts(args.threads), "episodes": args.episodes, "variants": variants,
              "domains": {}}
    for env_id in args.envs or DOMAINS:
        agents = {"sac": filled_agent(env_id, "sac", {}, args.episodes)}
        agents.update({name: filled_agent(env_id, "lilac", overrides, args.episodes)
                       for name, overrides in variants.items()})
        runs = {name: episode_updates(agent, length) for name, (agent, length) in agents.items()}
        rates, medians = alternating_rates(runs, args.rounds, args.updates)
        report["domains"][env_id] = {
            "episode_length": agents["sac"][1], "updates_per_s": medians, "updates_per_s_rounds": rates,
            "cost_over_sac": {name: round(medians["sac"] / medians[name], 2) for name in variants}}
        print(env_id, json.dumps(report["domains"][env_id]["cost_over_sac"]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domains", action="store_true", help="time SAC and LILAC on every domain's preset")
    parser.add_argument("--lilac", action="append", default=[], metavar="NAME=JSON",
                        help="with --domains: a LILAC variant, the recommended one's overrides (repeatable)")
    parser.add_argument("--episodes", type=int, default=100, help="with --domains: random episodes stored")
    parser.add_argument("--envs", nargs="+", default=None, metavar="ID",
                        help=f"with --domains: these environments only (default: {', '.join(DOMAINS)})")
    args = timing_arguments(__doc__, 300, 3, "results/throughput.json", parser)
    if args.domains:
        domain_costs(args)
        return
    sac, sac_env, sb3, lilac_agent, lilac_env = compared_agents()
    # The preset's beta1 and beta2 are 0 for the first 50,000 and 10,000 gradient steps, when J_Q and
    # J_KL send no gradient into the encoder; a second agent is timed past both switches.
    lilac_late, _ = ours("lilac/HalfCheetahVel-v0", "lilac", {}, 40)
    lilac_late.gradient_steps = LATE_GRADIENT_STEP
    # --matmul-precision medium: the same updates with bfloat16-rounded inputs to every product.
    sac_medium, _ = ours("HalfCheetah-v5", "sac", {"hidden": HIDDEN, "batch_size": BATCH}, 20)
    lilac_medium, _ = ours("lilac/HalfCheetahVel-v0", "lilac", {}, 40)
    runs = {"ours_sac": lambda n: [sac.update() for _ in range(n)],
            "sb3_sac": lambda n: sb3.train(gradient_steps=n, batch_size=BATCH),
            "ours_lilac": lambda n: [lilac_agent.update() for _ in range(n)],
            "ours_lilac_late": lambda n: [lilac_late.update() for _ in range(n)],
            "ours_sac_medium": at_medium_precision(lambda n: [sac_medium.update() for _ in range(n)]),
            "ours_lilac_medium": at_medium_precision(lambda n: [lilac_medium.update() for _ in range(n)])}
    rates, medians = alternating_rates(runs, args.rounds, args.updates)
    acting = {"ours_sac_halfcheetah": round(acting_rate(sac, sac_env, 2000), 1),
              "ours_lilac_halfcheetahvel": round(acting_rate(lilac_agent, lilac_env, 2000), 1)}
    report = {
        "command": f"python benchmarks/throughput.py --updates {args.updates} --rounds {args.rounds} "
                   f"--threads {args.threads} --out {args.out}",
        "machine": machine_facts(args.threads),
        "updates_per_s": medians, "updates_per_s_rounds": rates,
        "ratios": {"ours_sac_over_sb3_sac": round(medians["ours_sac"] / medians["sb3_sac"], 2),
                   "lilac_update_cost_over_ours_sac": round(medians["ours_sac"] / medians["ours_lilac"], 2),
                   "lilac_late_update_cost_over_ours_sac":
                       round(medians["ours_sac"] / medians["ours_lilac_late"], 2),
                   "ours_sac_medium_over_sb3_sac": round(medians["ours_sac_medium"] / medians["sb3_sac"], 2),
                   "lilac_medium_update_cost_over_ours_sac_medium":
                       round(medians["ours_sac_medium"] / medians["ours_lilac_medium"], 2)},
        "lilac_late_gradient_step": LATE_GRADIENT_STEP,
        "acting_steps_per_s": acting}
    print(json.dumps(report, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
