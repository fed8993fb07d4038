"""Evaluate a run where its lifetime stopped: the agent plays the episodes that come next, learning nothing.

The run is restored from its last checkpoint (its folder is only read), and its agent acts as in
training: LILAC with the prior's latent for each coming episode (the mean or a sample, as its
``act_latent`` says) and its LSTM carried forward with each episode's posterior, SLAC with its
history of the episode. Actions are the policy's mean unless ``stochastic``. No episode is stored,
no gradient step taken and no running statistic updated (so LILAC encodes each episode with the
checkpoint's input scales, where a continued run would first add the episode to them): the same
checkpoint gives the same evaluation every time.

    lilac evaluate runs/sawyer-lilac-s0 --episodes 20 --out eval.csv --video eval.gif
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lilac.io import atomic_write_bytes
from lilac.rollout import env_state, make_env, play_episode, restore_env_state
from lilac.runlog import task_columns
from lilac.train import matmul_precision, restore_run

#: GIF viewers slow frames shorter than 20 ms down to 100 ms; faster renders are subsampled to this rate.
MAX_GIF_FPS = 50


@dataclass
class EvaluationSpec:
    """Which run to evaluate, on how many of its coming episodes, and what to write."""

    run: Path
    episodes: int = 10
    stochastic: bool = False
    #: A CSV of the evaluated episodes (None: none).
    out: Path | None = None
    #: A GIF of the first ``video_episodes`` episodes (None: no video).
    video: Path | None = None
    video_episodes: int = 1
    threads: int = 1


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_output(path: Path | None, run: Path, what: str, suffix: str) -> None:
    if path is None:
        return
    if Path(path).is_dir():
        raise ValueError(f"the {what} {str(path)!r} is a folder; give a file name")
    if Path(path).suffix.lower() != suffix:
        raise ValueError(f"the {what} is written as {suffix[1:].upper()}: its name must end in {suffix}, "
                         f"got {str(path)!r}")
    if Path(path).resolve().is_relative_to(Path(run).resolve()):
        raise ValueError(f"the {what} {str(path)!r} is inside the run folder {str(run)!r}, which evaluation "
                         f"only reads; write it elsewhere")


def validate(spec: EvaluationSpec) -> None:
    """Refuse what cannot be evaluated or written before anything is played."""
    if not _positive_int(spec.episodes):
        raise ValueError(f"episodes must be a positive integer, got {spec.episodes!r}")
    if spec.video is not None and not (_positive_int(spec.video_episodes)
                                       and spec.video_episodes <= spec.episodes):
        raise ValueError(f"video episodes must be an integer from 1 to the {spec.episodes} episodes "
                         f"evaluated, got {spec.video_episodes!r}")
    _check_output(spec.out, spec.run, "episode table", ".csv")
    _check_output(spec.video, spec.run, "video", ".gif")


def evaluate(spec: EvaluationSpec) -> list[dict[str, Any]]:
    """One row per evaluated episode: its number in the lifetime, its task, return and length (and,
    for LILAC, the latent means it acted with and inferred); writes the table and video if asked."""
    validate(spec)
    rows, frames = [], []
    with tempfile.TemporaryDirectory() as scratch:
        trainer = restore_run(Path(spec.run), Path(scratch), spec.threads)
        env = trainer.env
        if spec.video:
            # Rendering is fixed when an environment is made: a rendering twin continues the lifetime.
            lifetime = env_state(env)
            env.close()
            factory = trainer.spec.env_id if callable(trainer.spec.env_id) else None
            env = make_env(trainer.config, render_mode="rgb_array", factory=factory,
                           env_kwargs=trainer.spec.env_kwargs)
            env.reset(seed=trainer.config["seed"])
            restore_env_state(env, lifetime)
        agent, obs, info, needs_reset = trainer.agent, trainer.obs, trainer.info, trainer.needs_reset
        try:
            with matmul_precision(trainer.matmul_precision), trainer.on_device():
                for k in range(spec.episodes):
                    played = play_episode(env, agent, obs, info, needs_reset,
                                          lambda o: agent.evaluation_action(o, not spec.stochastic),
                                          agent.observe,
                                          frames if spec.video and k < spec.video_episodes else None,
                                          episode=trainer.episode + k + 1,
                                          segment_steps=trainer.spec.segment_steps)
                    agent.end_evaluation_episode()
                    obs, info, needs_reset = played.obs, played.info, played.needs_reset
                    rows.append({"episode": trainer.episode + k + 1, "task_index": played.task_index,
                                 "return": played.episode_return, "length": played.length,
                                 **task_columns(played.task), **agent.episode_log()})
        finally:
            env.close()
    if spec.out:
        write_csv(Path(spec.out), rows)
    if spec.video:
        write_gif(Path(spec.video), frames, env.metadata.get("render_fps", 20))
    return rows


def write_gif(path: Path, frames: list[np.ndarray], fps: float) -> None:
    from PIL import Image

    every = max(1, math.ceil(fps / MAX_GIF_FPS))
    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames[::every]]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000 * every / fps), loop=0)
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
    return (f"episodes {rows[0]['episode']}-{rows[-1]['episode']} of the lifetime: "
            f"mean return {statistics.fmean(returns):.3f} (std {statistics.pstdev(returns):.3f}, "
            f"min {min(returns):.3f}, max {max(returns):.3f})")
