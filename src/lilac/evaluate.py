"""Evaluate a run where its lifetime stopped: the agent plays the episodes that come next, learning nothing.

The run is restored from its last checkpoint into a scratch copy (the run folder is only read), and
its agent acts as it does in training (LILAC with the prior's latent for each coming episode, its
LSTM carried forward with each episode's posterior; SLAC with its history of the episode) but with
the policy's mean action unless ``stochastic``. No episode is stored, no statistic updated, no
gradient step taken, so the same checkpoint gives the same evaluation every time.

    lilac evaluate runs/sawyer-lilac-s0 --episodes 20 --out eval.csv --video eval.gif
"""

from __future__ import annotations

import csv
import io
import shutil
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lilac.train import (
    CHECKPOINT_NAME,
    RunError,
    RunSpec,
    Trainer,
    atomic_write_bytes,
    make_env,
    matmul_precision,
    play_episode,
    read_config,
    task_columns,
    with_current_defaults,
)

#: What a run folder must hold to be evaluated.
RUN_FILES = ("config.json", CHECKPOINT_NAME, "episodes.csv")


@dataclass
class EvaluationSpec:
    """Which run to evaluate, on how many of its coming episodes, and what to write."""

    run: Path
    episodes: int = 10
    stochastic: bool = False
    #: A GIF of the first ``video_episodes`` episodes (None: no video).
    video: Path | None = None
    video_episodes: int = 1
    threads: int = 1


def validate(spec: EvaluationSpec) -> None:
    if not isinstance(spec.episodes, int) or spec.episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {spec.episodes!r}")
    if not isinstance(spec.video_episodes, int) or not 1 <= spec.video_episodes <= spec.episodes:
        raise ValueError(f"video episodes must be an integer from 1 to the {spec.episodes} episodes evaluated, "
                         f"got {spec.video_episodes!r}")
    if spec.video is not None and Path(spec.video).suffix.lower() != ".gif":
        raise ValueError(f"the video is written as a GIF: its name must end in .gif, got {str(spec.video)!r}")
    missing = [name for name in RUN_FILES if not (Path(spec.run) / name).is_file()]
    if missing:
        raise RunError(f"{spec.run} is not a run folder with a checkpoint (missing {', '.join(missing)}); "
                       f"evaluate a folder written by `lilac train` after its first checkpoint")


def restore(run: Path, scratch: Path, threads: int) -> Trainer:
    """The run's trainer, restored from its checkpoint in a copy of its files under ``scratch``."""
    copy = scratch / "run"
    copy.mkdir()
    for name in RUN_FILES:
        shutil.copy2(run / name, copy / name)
    config = read_config(copy / "config.json")
    spec = RunSpec(env_id=config["env_id"], algo=config["algo"], seed=config["seed"],
                   total_steps=config["total_steps"], out=copy, env_kwargs=config["env_kwargs"],
                   overrides=with_current_defaults(config)["hyperparameters"], threads=threads,
                   progress=False, tensorboard=False)
    return Trainer(spec, resume=True)


def evaluate(spec: EvaluationSpec) -> list[dict[str, Any]]:
    """One row per evaluated episode: its number in the lifetime, its task, return and length (and,
    for LILAC, the latent means it acted with and inferred). Writes the video if asked for."""
    validate(spec)
    with tempfile.TemporaryDirectory() as scratch:
        trainer = restore(Path(spec.run), Path(scratch), spec.threads)
        lifetime = trainer.env.unwrapped.lifetime_state()
        trainer.env.close()
        # A fresh environment, rendering if asked, continues the restored lifetime.
        env = make_env(trainer.config, render_mode="rgb_array" if spec.video else None)
        env.reset(seed=trainer.config["seed"])
        env.unwrapped.restore_lifetime_state(lifetime)
        agent, obs, info, needs_reset = trainer.agent, trainer.obs, trainer.info, trainer.needs_reset
        rows, frames = [], []
        try:
            with matmul_precision(trainer.matmul_precision):
                for k in range(spec.episodes):
                    if needs_reset:
                        obs, info = env.reset()
                    task, task_index = info["task"], info["task_index"]
                    agent.begin_episode(obs, info)
                    played = play_episode(env, obs, lambda o: agent.evaluation_action(o, not spec.stochastic),
                                          agent.observe, frames if spec.video and k < spec.video_episodes else None)
                    agent.end_evaluation_episode()
                    obs, info, needs_reset = played.obs, played.info, played.needs_reset
                    rows.append({"episode": trainer.episode + k + 1, "task_index": task_index,
                                 "return": played.episode_return, "length": played.length,
                                 **task_columns(task), **agent.episode_log()})
        finally:
            env.close()
    if spec.video:
        write_gif(Path(spec.video), frames, env.metadata.get("render_fps", 20))
    return rows


def write_gif(path: Path, frames: list[np.ndarray], fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue().encode())


def summary(rows: list[dict[str, Any]]) -> str:
    returns = [row["return"] for row in rows]
    spread = statistics.pstdev(returns) if len(returns) > 1 else 0.0
    return (f"episodes {rows[0]['episode']}-{rows[-1]['episode']} of the lifetime: "
            f"mean return {statistics.fmean(returns):.3f} (std {spread:.3f}, min {min(returns):.3f}, "
            f"max {max(returns):.3f})")
