"""Steps per second of every lilac environment beside the raw simulator underneath it.

Both sides step the same random actions and reset at the same episode length; rounds alternate
between them and the median of the rounds is reported, by wall clock and by process CPU time
(the fairer figure on a shared machine). Our layer (task schedule, reward, info, oracle, checks)
should cost at most 10% over the raw simulator.

    python benchmarks/env_speed.py --steps 3000 --rounds 5 --out results/env_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import lilac  # noqa: E402,F401
from lilac.envs.reaching import ACTION_SCALE, HAND_START, WORKSPACE_HIGH, WORKSPACE_LOW  # noqa: E402
from lilac.machine import machine_facts  # noqa: E402

Stepper = Callable[[np.ndarray], None]


def ours(env_id: str) -> tuple[Callable[[], None], Stepper, int]:
    env = gym.make(env_id)
    env.reset(seed=0)
    length = env.unwrapped.episode_steps
    never_ending = env_id == "lilac/OpenWorld-v0"

    def step(action: np.ndarray) -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    return env.close, step, (0 if never_ending else length)


def raw_point() -> tuple[Callable[[], None], Stepper, int]:
    state = {"p": HAND_START.copy(), "t": 0}

    def step(action: np.ndarray) -> None:
        state["p"] = np.clip(state["p"] + ACTION_SCALE * np.clip(action, -1, 1),
                             WORKSPACE_LOW, WORKSPACE_HIGH)
        state["t"] += 1
        if state["t"] == 150:
            state["p"], state["t"] = HAND_START.copy(), 0

    return (lambda: None), step, 150


def raw_sawyer() -> tuple[Callable[[], None], Stepper, int]:
    env = gym.make("lilac/SawyerReach-v0").unwrapped
    env.reset(seed=0)
    sim, buffer, count = env.sim, np.array([0.0, 0.0, 0.0, -1.0]), [0]

    def step(action: np.ndarray) -> None:
        buffer[:3] = action
        sim.step(buffer)
        count[0] += 1
        if count[0] == 150:
            sim.reset()
            count[0] = 0

    return env.close, step, 150


def raw_cheetah(windy: bool = False) -> tuple[Callable[[], None], Stepper, int]:
    """HalfCheetah-v5; ``windy`` pushes the torso with the paper's wind of each episode, as the
    Wind+Vel task does, since the force changes the simulator's contact work."""
    from lilac.envs.half_cheetah import wind_force

    env = gym.make("HalfCheetah-v5")
    torso = env.unwrapped.model.body("torso").id
    state = {"t": 0, "episode": 1}

    def start_episode() -> None:
        if windy:
            env.unwrapped.data.xfrc_applied[torso, 0] = wind_force(state["episode"])

    env.reset(seed=0)
    start_episode()

    def step(action: np.ndarray) -> None:
        env.step(action)
        state["t"] += 1
        if state["t"] == 50:
            env.reset()
            state["t"], state["episode"] = 0, state["episode"] + 1
            start_episode()

    return env.close, step, 50


def raw_minitaur() -> tuple[Callable[[], None], Stepper, int]:
    from lilac.envs.minitaur import SUBSTEPS, leg_model

    env = gym.make("lilac/MinitaurMass-v0").unwrapped
    env.reset(seed=0)
    task, count = dict(env.lifetime.task), [0]

    def step(action: np.ndarray) -> None:
        # The simulator's own work per step: the leg model, 5 motor-model substeps, the base velocity.
        env._drive(leg_model(np.clip(action, -1, 1)), SUBSTEPS)
        env._client.getBaseVelocity(env.robot)
        count[0] += 1
        if count[0] == 100:
            env._reset_sim(task)
            count[0] = 0

    return env.close, step, 100


RAW = {"lilac/PointReach-v0": ("numpy point mass", raw_point),
       "lilac/SawyerReach-v0": ("Meta-World SawyerReachEnvV3.step", raw_sawyer),
       "lilac/HalfCheetahVel-v0": ("gymnasium HalfCheetah-v5", raw_cheetah),
       "lilac/HalfCheetahWindVel-v0": ("gymnasium HalfCheetah-v5 with the same wind",
                                       lambda: raw_cheetah(windy=True)),
       "lilac/MinitaurMass-v0": ("pybullet Minitaur (motor model + 5 substeps)", raw_minitaur),
       "lilac/OpenWorld-v0": (None, None)}


def timed(stepper: Stepper, actions: np.ndarray) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    for action in actions:
        stepper(action)
    return len(actions) / (time.perf_counter() - wall), len(actions) / max(time.process_time() - cpu, 1e-9)


def measure(env_id: str, steps: int, rounds: int) -> dict:
    close_ours, step_ours, _ = ours(env_id)
    label, raw_factory = RAW[env_id]
    close_raw, step_raw = (None, None)
    if raw_factory is not None:
        close_raw, step_raw, _ = raw_factory()
    shape = gym.make(env_id).action_space.shape
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *shape)).astype(np.float32)
    results = {"ours_wall": [], "ours_cpu": [], "raw_wall": [], "raw_cpu": []}
    for _ in range(rounds):
        wall, cpu = timed(step_ours, actions)
        results["ours_wall"].append(wall)
        results["ours_cpu"].append(cpu)
        if step_raw is not None:
            wall, cpu = timed(step_raw, actions)
            results["raw_wall"].append(wall)
            results["raw_cpu"].append(cpu)
    close_ours()
    if close_raw is not None:
        close_raw()
    row = {"env_id": env_id, "raw": label, "steps_per_round": steps, "rounds": rounds}
    for key, values in results.items():
        row[f"{key}_steps_per_s"] = round(statistics.median(values), 1) if values else None
    if row["raw_cpu_steps_per_s"]:
        row["overhead_cpu_pct"] = round(
            100 * (row["raw_cpu_steps_per_s"] / row["ours_cpu_steps_per_s"] - 1), 1)
        row["overhead_wall_pct"] = round(
            100 * (row["raw_wall_steps_per_s"] / row["ours_wall_steps_per_s"] - 1), 1)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="steps per round (Minitaur uses a tenth)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("results/env_speed.json"))
    args = parser.parse_args()
    rows = []
    for env_id in RAW:
        steps = max(args.steps // 10, 300) if "Minitaur" in env_id else args.steps
        row = measure(env_id, steps, args.rounds)
        rows.append(row)
        print(json.dumps(row))
    report = {"command": "python benchmarks/env_speed.py " + " ".join(
        f"--{k} {v}" for k, v in (("steps", args.steps), ("rounds", args.rounds), ("out", args.out))),
        "machine": machine_facts(),
        "results": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
