"""Does a LILAC lifetime stay flat? Time per episode and resident memory around episode 100 and 5,000.

A long PointReach lifetime through the real training loop (acting, storing, updating, logging).
The replay holds 50,000 transitions, so from episode 2,500 on the oldest episodes leave it; the
prior is carried one step per episode and trains on fixed windows, so neither the cost of an
episode nor memory should grow with the number of episodes lived.

    python benchmarks/scale.py --episodes 5100 --out results/scale.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from lilac.machine import machine_facts
from lilac.runconfig import RunSpec
from lilac.train import Trainer

SETTINGS = {"hidden": [64, 64], "random_steps": 400, "learning_starts": 400, "updates_per_step": 0.25,
            "replay_capacity": 50_000}


def resident_mib() -> float:
    with open("/proc/self/statm") as handle:
        pages = int(handle.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def window(samples: dict[int, tuple[float, float, float]], centre: int, half: int) -> dict[str, float]:
    chosen = [samples[e] for e in range(centre - half, centre + half + 1) if e in samples]
    return {"episodes": f"{centre - half}-{centre + half}",
            "cpu_seconds_per_episode": statistics.fmean(c[0] for c in chosen),
            "wall_seconds_per_episode": statistics.fmean(c[1] for c in chosen),
            "resident_mib": statistics.fmean(c[2] for c in chosen)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=5100)
    parser.add_argument("--episode-steps", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("results/scale.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        spec = RunSpec(env_id="lilac/PointReach-v0", algo="lilac", seed=0, total_steps=10**9,
                       out=Path(folder) / "run", env_kwargs={"episode_steps": args.episode_steps},
                       overrides=SETTINGS, preset="paper", progress=False, tensorboard=False)
        trainer = Trainer.start(spec)
        samples: dict[int, tuple[float, float, float]] = {}
        for _ in range(args.episodes):
            cpu, wall = time.process_time(), time.perf_counter()
            result = trainer.run_episode()
            trainer.log.append({**result["row"], "wall_time_s": 0.0})
            # CPU time of this single-threaded process does not depend on what else the machine runs.
            samples[trainer.episode] = (time.process_time() - cpu, time.perf_counter() - wall, resident_mib())
    early, late = window(samples, 100, 50), window(samples, args.episodes - 100, 50)
    report = {"command": f"python benchmarks/scale.py --episodes {args.episodes} --episode-steps "
                         f"{args.episode_steps} --out {args.out}",
              "settings": {**SETTINGS, "episode_steps": args.episode_steps},
              "machine": machine_facts(1),
              "early": early, "late": late,
              "cpu_time_ratio_late_over_early":
                  late["cpu_seconds_per_episode"] / early["cpu_seconds_per_episode"],
              "memory_ratio_late_over_early": late["resident_mib"] / early["resident_mib"]}
    print(json.dumps(report, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
