"""Fidelity benchmark: our SAC and PPO beside Stable-Baselines3's on the stationary HalfCheetah-v5.

Same environment, budget, seeds and hyperparameters for both implementations; each
(implementation, algorithm, seed) run is its own subprocess with one torch thread, ``--jobs`` at a
time. A finished run (``done.json`` for its budget) is skipped, an unfinished one of ours resumes
from its checkpoint and an unfinished SB3 run starts over (SB3 cannot resume a run exactly), so a
killed benchmark continues where it stopped. Then, under ``--out``:

- ``summary.json`` / ``summary.md``: for each implementation and algorithm, the mean return over the
  last 10% of each run's episodes, its mean and population standard deviation across seeds and the
  per-seed values; and whether ours lies within SB3's spread, by the rule
  |mean_ours - mean_sb3| <= max(std_ours, std_sb3) (undecided with a single seed);
- ``learning_curves.png``: return per episode against environment steps, mean and spread across seeds;
- ``runs/<impl>-<algo>-s<seed>/``: each run's ``episodes.csv`` and ``config.json``.

    python benchmarks/fidelity.py --total-steps 30000 --seeds 0 1 --out results/fidelity-halfcheetah

**The environment.** Our loop is the DP-MDP one: it reads ``info["task"]`` and ``info["task_index"]``
and checkpoints ``env.unwrapped.lifetime_state()``, which a plain ``gym.make("HalfCheetah-v5")`` lacks
(``lilac train HalfCheetah-v5`` stops with a KeyError on ``info["task"]``). ``lilac/HalfCheetahVel-v0``
is no substitute: its reward -|v - v_g| - 0.05 ||a||_2 is not HalfCheetah-v5's v - 0.1 ||a||^2 under any
schedule or keyword. So our runs use ``StationaryHalfCheetah`` below, a ``DPMDPEnv`` with a single task
without parameters around Gymnasium's own ``HalfCheetahEnv``: HalfCheetah-v5's observation, reward
and seeding, truncated at ``--episode-steps`` (1000, as ``gym.make`` does), and the same stream step
for step (``tests/test_benchmarks_fidelity.py`` checks this). It is registered as
``fidelity/StationaryHalfCheetah-v5`` in the worker process, which then runs ``lilac train`` through
``lilac.cli.main``. SB3 runs on ``gym.make("HalfCheetah-v5")`` itself, in a ``Monitor``.

**Matched hyperparameters.** SB3's settings are derived from our resolved configs (``lilac config``
prints them), so they cannot drift apart. Where they differ from SB3's defaults, and why:

- SAC ``learning_starts=5000`` (SB3: 100): our ``random_steps`` and ``learning_starts``, both 5000. SB3
  acts uniformly at random before ``learning_starts`` and first updates after it, as we do.
- SAC ``train_freq=(1, "episode")``, ``gradient_steps=-1`` (SB3: 1 and 1): we run one gradient step per
  environment step, all at the end of each episode (the paper's Algorithm 1); SB3 then does the same,
  with the first update after the same episode.
- SAC ``ent_coef="auto_0.1"`` (SB3: ``"auto"``, initial temperature 1.0): our initial temperature 0.1
  (README, "Hyperparameters where the paper is silent"). The temperature is learned in both.
- PPO ``net_arch=dict(pi=[256, 256], vf=[256, 256])`` (SB3: 64 x 64): ours uses Appendix B's widths.
- PPO inside ``VecNormalize(norm_obs=True, norm_reward=True, clip_obs=10, clip_reward=10, gamma=0.99)``
  (SB3 normalises nothing unless wrapped so): ours normalises observations by their running mean and
  variance and rewards by the running std of the discounted return, clipped at 10, the same way.

The rest are SB3's defaults and ours alike: SAC lr 3e-4, buffer 10^6, batch 256, tau 0.005, gamma
0.99, 2 x 256 ReLU networks, target entropy -dim(A); PPO n_steps 2048, batch 64, 10 epochs, lr 3e-4,
gamma 0.99, GAE lambda 0.95, clip 0.2, entropy coefficient 0, value coefficient 0.5, gradient norm
0.5, tanh, orthogonal initialisation, state-independent log-std from 0, per-minibatch advantage
normalisation, Adam's eps 1e-5, bootstrapping on truncation. What stays different: SB3's SAC steps
the temperature, then the critics, then the actor against the updated critics, where ours takes one
fused step from the same parameters; and the random streams differ for the same seed.

**Budget.** Both stop after the episode in which the budget is reached (``--total-steps`` for SAC,
``--ppo-steps`` for PPO): our loop's rule, and for SB3 ``StopTrainingOnMaxEpisodes`` with as many
episodes, HalfCheetah's episodes all having ``--episode-steps`` steps (it never terminates).
``--learning-starts`` moves SAC's random phase and first update in both, for short checks.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv

from learning import FINAL_FRACTION, final_return  # benchmarks/learning.py, beside this script
from lilac.envs.core import DPMDPEnv, TaskSpec
from lilac.envs.schedules import ConstantSchedule, Task

ENV_ID = "HalfCheetah-v5"
OURS_ENV_ID = "fidelity/StationaryHalfCheetah-v5"
GYM_EPISODE_STEPS = 1000
IMPLEMENTATIONS = ("ours", "sb3")
ALGORITHMS = ("sac", "ppo")
DONE_NAME = "done.json"
EPISODE_COLUMNS = ["episode", "env_steps", "return", "length", "wall_time_s"]
RULE = ("ours lies within SB3's spread when |mean_ours - mean_sb3| <= max(std_ours, std_sb3), "
        "std the population standard deviation across seeds of the per-seed means")


# -- the stationary environment for our loop ---------------------------------------------------
class StationaryHalfCheetah(DPMDPEnv):
    """HalfCheetah-v5 (observation, reward, seeding) behind the DP-MDP interface: one task, no parameters."""

    spec_of_task = TaskSpec(shapes={}, low={}, high={})

    def __init__(self, episode_steps: int = GYM_EPISODE_STEPS):
        self.cheetah = HalfCheetahEnv()
        inner = self.cheetah.observation_space
        self.observation_space = gym.spaces.Box(inner.low.astype(np.float32), inner.high.astype(np.float32),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(self.cheetah.action_space.low, self.cheetah.action_space.high,
                                           dtype=np.float32)
        self._init_lifetime(ConstantSchedule({}), False, episode_steps, None)
        self._cheetah_seed: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # A seeded reset seeds HalfCheetah's own generator with the same seed, as gym.make's env does.
        self._cheetah_seed = seed
        return super().reset(seed=seed, options=options)

    def _reset_sim(self, task: Task) -> np.ndarray:
        return self.cheetah.reset(seed=self._cheetah_seed)[0]

    def _step_sim(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        observation, reward, terminated, _, _ = self.cheetah.step(action)
        return observation, float(reward), bool(terminated)

    def _sim_rngs(self) -> list[np.random.Generator]:
        return [self.cheetah.np_random]

    def close(self) -> None:
        self.cheetah.close()


def register_stationary_env() -> None:
    if OURS_ENV_ID not in gym.registry:
        gym.register(id=OURS_ENV_ID, entry_point=StationaryHalfCheetah)


# -- matched hyperparameters -------------------------------------------------------------------
def our_overrides(algo: str, learning_starts: int | None) -> dict[str, Any]:
    """Our hyperparameters that the benchmark's options change (SAC's random phase and first update)."""
    if algo == "sac" and learning_starts is not None:
        return {"random_steps": learning_starts, "learning_starts": learning_starts}
    return {}


def our_config(algo: str, overrides: dict[str, Any]) -> Any:
    from lilac.presets import resolve_config

    return resolve_config(OURS_ENV_ID, algo, overrides)


def sb3_sac_settings(config: Any) -> dict[str, Any]:
    """SB3 SAC keyword arguments equal to our SAC config; refuses what SB3 cannot express."""
    if len({config.lr_actor, config.lr_critic, config.lr_alpha}) != 1:
        raise ValueError("SB3's SAC takes one learning rate for actor, critic and temperature")
    if config.random_steps != config.learning_starts:
        raise ValueError("SB3's SAC acts at random until learning_starts: random_steps must equal it")
    if config.updates_per_step != 1.0 or config.target_entropy_scale != 1.0:
        raise ValueError("the SB3 match assumes 1 update per step and the target entropy -dim(A)")
    return {"learning_rate": config.lr_actor, "buffer_size": config.replay_capacity,
            "learning_starts": config.learning_starts, "batch_size": config.batch_size, "tau": config.tau,
            "gamma": config.gamma, "train_freq": [1, "episode"], "gradient_steps": -1,
            "ent_coef": f"auto_{config.init_alpha}", "target_entropy": "auto",
            "policy_kwargs": {"net_arch": list(config.hidden)}}


def sb3_ppo_settings(config: Any) -> dict[str, Any]:
    """SB3 PPO keyword arguments and VecNormalize arguments equal to our PPO config."""
    from lilac.agents.normalization import NORM_EPS

    hidden = list(config.hidden)
    return {"n_steps": config.n_steps, "batch_size": config.batch_size, "n_epochs": config.n_epochs,
            "learning_rate": config.lr, "gamma": config.gamma, "gae_lambda": config.gae_lambda,
            "clip_range": config.clip_range, "ent_coef": config.ent_coef, "vf_coef": config.vf_coef,
            "max_grad_norm": config.max_grad_norm, "normalize_advantage": True,
            "policy_kwargs": {"net_arch": {"pi": hidden, "vf": hidden}, "activation_fn": config.activation,
                              "log_std_init": config.init_log_std, "ortho_init": True},
            "vec_normalize": {"norm_obs": config.standardize_obs, "norm_reward": config.normalize_reward,
                              "clip_obs": config.clip_obs, "clip_reward": config.clip_reward,
                              "gamma": config.gamma, "epsilon": NORM_EPS}}


def sb3_settings(algo: str, config: Any) -> dict[str, Any]:
    """JSON-able SB3 settings matched to ``config`` (our resolved config of ``algo``)."""
    return sb3_sac_settings(config) if algo == "sac" else sb3_ppo_settings(config)


# -- the workers: one run each -----------------------------------------------------------------
def mark_done(run_dir: Path, steps: int, started: float) -> None:
    """The run reached ``steps``; ``wall_s``: seconds the worker that finished it took (resumed: its part)."""
    wall_s = round(time.monotonic() - started, 1)
    (run_dir / DONE_NAME).write_text(json.dumps({"steps": steps, "wall_s": wall_s}))


def is_done(run_dir: Path, steps: int) -> bool:
    marker = run_dir / DONE_NAME
    return marker.exists() and json.loads(marker.read_text()).get("steps") == steps


def ours_worker(algo: str, seed: int, steps: int, run_dir: Path, episode_steps: int,
                overrides: dict[str, Any]) -> int:
    """``lilac train`` on the stationary HalfCheetah, resuming an unfinished run from its checkpoint."""
    started = time.monotonic()
    from lilac.cli import main as lilac_main

    register_stationary_env()
    argv = ["train", OURS_ENV_ID, "--algo", algo, "--seed", str(seed), "--total-steps", str(steps),
            "--out", str(run_dir), "--env-kwargs", json.dumps({"episode_steps": episode_steps}),
            "--threads", "1", "--no-progress"]
    for name, value in overrides.items():
        argv += [f"--{name.replace('_', '-')}", json.dumps(value)]
    if (run_dir / "config.json").exists():
        argv.append("--resume")
    code = lilac_main(argv)
    if code == 0:
        mark_done(run_dir, steps, started)
    return code


def episodes_from_monitor(path: Path) -> list[dict[str, Any]]:
    """Rows of our ``episodes.csv`` (episode, env_steps, return, length, wall_time_s) from SB3's monitor."""
    with open(path, newline="") as handle:
        handle.readline()  # Monitor's first line is a JSON comment (#{"t_start": ...})
        records = list(csv.DictReader(handle))
    rows, env_steps = [], 0
    for number, record in enumerate(records, start=1):
        env_steps += int(record["l"])
        rows.append({"episode": number, "env_steps": env_steps, "return": float(record["r"]),
                     "length": int(record["l"]), "wall_time_s": float(record["t"])})
    return rows


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else EPISODE_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def build_sb3_model(algo: str, settings: dict[str, Any], run_dir: Path, episode_steps: int, seed: int) -> Any:
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from lilac.agents.ppo import ACTIVATIONS

    def make_env() -> gym.Env:
        env = gym.make(ENV_ID, max_episode_steps=episode_steps)
        return Monitor(env, filename=str(run_dir / "monitor.csv"))

    kwargs = {k: v for k, v in settings.items() if k != "vec_normalize"}
    if algo == "sac":
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
        return SAC("MlpPolicy", DummyVecEnv([make_env]), seed=seed, device="cpu", verbose=0, **kwargs)
    policy_kwargs = dict(kwargs["policy_kwargs"])
    policy_kwargs["activation_fn"] = ACTIVATIONS[policy_kwargs["activation_fn"]]
    kwargs["policy_kwargs"] = policy_kwargs
    env = VecNormalize(DummyVecEnv([make_env]), **settings["vec_normalize"])
    return PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)


def sb3_worker(algo: str, seed: int, steps: int, run_dir: Path, episode_steps: int,
               overrides: dict[str, Any]) -> int:
    """SB3's ``algo`` with settings matched to ours; an unfinished run starts over."""
    started = time.monotonic()
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    torch.set_num_threads(1)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    settings = sb3_settings(algo, our_config(algo, overrides))
    config = {"impl": "sb3", "env_id": ENV_ID, "episode_steps": episode_steps, "algo": algo, "seed": seed,
              "total_steps": steps, "settings": settings, "versions": {
                  "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                  "gymnasium": gym.__version__}}
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    model = build_sb3_model(algo, settings, run_dir, episode_steps, seed)
    episodes = math.ceil(steps / episode_steps)
    model.learn(total_timesteps=steps + episode_steps, callback=StopTrainingOnMaxEpisodes(episodes))
    model.get_env().close()
    write_rows(run_dir / "episodes.csv", episodes_from_monitor(run_dir / "monitor.csv"))
    mark_done(run_dir, steps, started)
    return 0


def worker_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fidelity.py worker", description="one run of the benchmark")
    parser.add_argument("impl", choices=IMPLEMENTATIONS)
    parser.add_argument("--algo", choices=ALGORITHMS, required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--episode-steps", type=int, default=GYM_EPISODE_STEPS)
    parser.add_argument("--overrides", type=json.loads, default={})
    args = parser.parse_args(argv)
    worker = ours_worker if args.impl == "ours" else sb3_worker
    return worker(args.algo, args.seed, args.steps, args.run_dir, args.episode_steps, args.overrides)


# -- launching ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    impl: str
    algo: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.impl}-{self.algo}-s{self.seed}"


def steps_of(args: argparse.Namespace, algo: str) -> int:
    return args.ppo_steps if algo == "ppo" else args.total_steps


def plan(args: argparse.Namespace) -> list[Run]:
    """Every run, ours beside SB3's for each (algorithm, seed), so that pairs share the machine."""
    return [Run(impl, algo, seed) for algo in args.algos for seed in args.seeds for impl in IMPLEMENTATIONS]


def worker_command(args: argparse.Namespace, run: Run, folder: Path) -> list[str]:
    return [sys.executable, str(Path(__file__).resolve()), "worker", run.impl, "--algo", run.algo,
            "--seed", str(run.seed), "--steps", str(steps_of(args, run.algo)), "--run-dir", str(folder),
            "--episode-steps", str(args.episode_steps),
            "--overrides", json.dumps(our_overrides(run.algo, args.learning_starts))]


def launch(commands: dict[str, list[str]], jobs: int, log_dir: Path) -> list[str]:
    """Run the named commands, ``jobs`` at a time, logging to ``<log_dir>/<name>.log``; the failed names."""
    log_dir.mkdir(parents=True, exist_ok=True)
    child_env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    pending = list(commands.items())
    running: list[tuple[str, subprocess.Popen, Any]] = []
    failures = []
    try:
        while pending or running:
            while pending and len(running) < jobs:
                name, command = pending.pop(0)
                log = open(log_dir / f"{name}.log", "a")
                process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=child_env)
                running.append((name, process, log))
                print(f"started {name}", flush=True)
            time.sleep(1.0)
            for entry in list(running):
                name, process, log = entry
                if process.poll() is None:
                    continue
                running.remove(entry)
                log.close()
                print(f"finished {name} (exit {process.returncode})", flush=True)
                if process.returncode != 0:
                    failures.append(name)
    finally:  # interrupted: stop our runs, so that a restarted benchmark does not race them
        for _name, process, log in running:
            process.terminate()
            process.wait()
            log.close()
    return failures


def run_all(args: argparse.Namespace) -> dict[Run, Path]:
    """Launch the runs not yet done for their budget; every run's folder."""
    folders = {run: args.runs_dir / run.name for run in plan(args)}
    todo = {run.name: worker_command(args, run, folder) for run, folder in folders.items()
            if not is_done(folder, steps_of(args, run.algo))}
    for run in folders:
        if run.name not in todo:
            print(f"skipping {run.name}: done", flush=True)
    failures = launch(todo, args.jobs, args.runs_dir)
    if failures:
        raise SystemExit(f"runs failed: {failures}; see the logs in {args.runs_dir}")
    return folders


# -- summary -----------------------------------------------------------------------------------
def seed_statistics(values: list[float]) -> dict[str, Any]:
    return {"per_seed": values, "mean": statistics.fmean(values),
            "std": statistics.pstdev(values) if len(values) > 1 else 0.0}


def within_spread(ours: dict[str, Any], sb3: dict[str, Any]) -> dict[str, Any]:
    """RULE applied to two ``seed_statistics``; ``within_spread`` is None with a single seed (no spread)."""
    difference = abs(ours["mean"] - sb3["mean"])
    tolerance = max(ours["std"], sb3["std"])
    decidable = min(len(ours["per_seed"]), len(sb3["per_seed"])) > 1
    return {"difference": difference, "tolerance": tolerance,
            "within_spread": difference <= tolerance if decidable else None}


def episode_count(folder: Path) -> int:
    with open(folder / "episodes.csv", newline="") as handle:
        return sum(1 for _ in csv.DictReader(handle))


def worker_wall_time(folder: Path) -> float:
    return float(json.loads((folder / DONE_NAME).read_text())["wall_s"])


def summarise(args: argparse.Namespace, folders: dict[Run, Path], command: str) -> dict[str, Any]:
    results: dict[str, dict[str, Any]] = {}
    comparison: dict[str, Any] = {}
    settings: dict[str, Any] = {}
    for algo in args.algos:
        results[algo] = {}
        for impl in IMPLEMENTATIONS:
            runs = [folders[Run(impl, algo, seed)] for seed in args.seeds]
            results[algo][impl] = {**seed_statistics([final_return(f) for f in runs]),
                                   "episodes": [episode_count(f) for f in runs],
                                   "worker_wall_s": [worker_wall_time(f) for f in runs]}
        comparison[algo] = within_spread(results[algo]["ours"], results[algo]["sb3"])
        config = our_config(algo, our_overrides(algo, args.learning_starts))
        settings[algo] = {"ours": dataclasses.asdict(config), "sb3": sb3_settings(algo, config)}
    return {"env": ENV_ID, "episode_steps": args.episode_steps, "seeds": args.seeds,
            "steps": {algo: steps_of(args, algo) for algo in args.algos}, "final_fraction": FINAL_FRACTION,
            "command": command, "rule": RULE, "results": results, "comparison": comparison,
            "settings": settings}


def _values(values: list[float]) -> str:
    return ", ".join(f"{v:.1f}" for v in values)


def verdict(row: dict[str, Any]) -> str:
    if row["within_spread"] is None:
        return "undecided (one seed, no spread)"
    return "**within** SB3's spread" if row["within_spread"] else "**outside** SB3's spread"


def summary_markdown(summary: dict[str, Any]) -> str:
    fraction = int(round(summary["final_fraction"] * 100))
    lines = [f"# Fidelity on {summary['env']}: our SAC and PPO beside Stable-Baselines3's", "",
             f"`{summary['command']}`", "",
             f"Mean return over the last {fraction}% of each run's episodes ({summary['episode_steps']}-step "
             f"episodes), mean and population standard deviation across seeds {summary['seeds']}.", "",
             "| algorithm | implementation | env steps | episodes per run | mean | std across seeds "
             "| per seed |",
             "|---|---|---|---|---|---|---|"]
    for algo, by_impl in summary["results"].items():
        for impl, row in by_impl.items():
            episodes = ", ".join(map(str, row["episodes"]))
            lines.append(f"| {algo} | {impl} | {summary['steps'][algo]} | {episodes} | {row['mean']:.1f} "
                         f"| {row['std']:.1f} | {_values(row['per_seed'])} |")
    lines += ["", f"Rule: {summary['rule']}.", ""]
    for algo, row in summary["comparison"].items():
        lines.append(f"- {algo}: |mean_ours - mean_sb3| = {row['difference']:.1f}, "
                     f"max(std_ours, std_sb3) = {row['tolerance']:.1f}: ours is {verdict(row)}.")
    return "\n".join(lines) + "\n"


def plot_curves(runs: dict[str, list[Path]], output: Path, smooth: int, title: str) -> None:
    """One line per ``runs`` key (``<impl>-<algo>``): mean and spread across its seeds' smoothed curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lilac.plot import COLORS, mean_and_spread, moving_average, read_curve

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, folders in runs.items():
        impl, algo = label.split("-")
        curves = [(steps, moving_average(returns, smooth)) for steps, returns in map(read_curve, folders)]
        curves = [c for c in curves if len(c[0])]
        if not curves:
            continue
        grid, mean, spread = mean_and_spread(curves)
        color = COLORS.get(algo)
        ax.plot(grid, mean, color=color, linestyle="-" if impl == "ours" else "--",
                label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
        ax.fill_between(grid, mean - spread, mean + spread, color=color, alpha=0.15)
    ax.set_title(title)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"episode return (moving average of {smooth})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(output, dpi=120)
    plt.close(fig)


def write_outputs(args: argparse.Namespace, folders: dict[Run, Path], summary: dict[str, Any]) -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    for run, folder in folders.items():
        target = args.out / "runs" / run.name
        target.mkdir(parents=True, exist_ok=True)
        for name in ("config.json", "episodes.csv"):
            shutil.copy2(folder / name, target / name)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    (args.out / "summary.md").write_text(summary_markdown(summary))
    curves = {f"{impl}-{algo}": [args.out / "runs" / Run(impl, algo, seed).name for seed in args.seeds]
              for algo in args.algos for impl in IMPLEMENTATIONS}
    plot_curves(curves, args.out / "learning_curves.png", args.smooth,
                f"{ENV_ID}: ours (solid) and SB3 (dashed)")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--total-steps", type=int, default=30_000, help="SAC's budget in environment steps")
    parser.add_argument("--ppo-steps", type=int, default=None, help="PPO's budget (default: --total-steps)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--algos", nargs="+", choices=ALGORITHMS, default=list(ALGORITHMS))
    parser.add_argument("--episode-steps", type=int, default=GYM_EPISODE_STEPS,
                        help="steps per episode (HalfCheetah-v5's TimeLimit is 1000)")
    parser.add_argument("--learning-starts", type=int, default=None,
                        help="SAC's random-action steps and first update, in both (default: ours, 5000)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    parser.add_argument("--runs-dir", type=Path, default=None,
                        help="where the full runs go (default runs/bench/<out>)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--smooth", type=int, default=3,
                        help="moving-average window of the curves, in episodes")
    args = parser.parse_args(argv)
    args.ppo_steps = args.ppo_steps or args.total_steps
    for name in ("total_steps", "ppo_steps", "episode_steps", "jobs"):
        if getattr(args, name) <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive")
    args.algos = list(dict.fromkeys(args.algos))
    args.runs_dir = args.runs_dir or Path("runs/bench") / args.out.name
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["worker"]:
        return worker_main(argv[1:])
    args = parse_args(argv)
    # A plain kill stops the runs too (through launch's finally), so a restart does not race them.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    folders = run_all(args)
    summary = summarise(args, folders, shlex.join(["python", "benchmarks/fidelity.py", *argv]))
    write_outputs(args, folders, summary)
    print(summary_markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
