"""The lifelong loop: act, store, update, log, checkpoint.

One run lives in one folder:

- ``config.json``: every resolved hyperparameter, the environment and its kwargs, the seed,
  the package versions.
- ``episodes.csv``: one row per episode (in the Open World, per 100-step segment).
- ``tb/``: TensorBoard scalars (losses, temperature, KL, beta weights, returns).
- ``checkpoint.pt``: everything needed to continue exactly, written atomically at episode
  boundaries every ``checkpoint_interval_s`` seconds and at the end, behind a SHA-256 digest of its
  contents (read it with ``read_checkpoint``).

A run stops after the episode in which ``total_steps`` is reached. A run killed at any moment
and resumed (``resume=True``) rewinds ``episodes.csv`` to the last checkpoint and reproduces,
on CPU, the rows an uninterrupted run with the same seed writes (apart from wall time). The
checkpoint holds the digest of the ``episodes.csv`` bytes it covers, so a log that lost or changed
rows since (a crash of the machine before the file reached the disk, an edit) is refused rather than
continued from.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import random
import shutil
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lilac.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    load_checkpoint,
    on_device,
    restore_rng_states,
    rng_states,
    write_checkpoint,
)
from lilac.io import WriteError, atomic_write_bytes
from lilac.machine import rounding_differences
from lilac.rollout import (
    env_state,
    first_reset,
    lifetime_holder,
    make_agent,
    make_env,
    parameters_finite,
    play_episode,
    restore_env_state,
)
from lilac.runconfig import (
    EnvFactory,
    RunError,
    RunSpec,
    build_config,
    check_identity,
    config_fingerprint,
    describe_differences,
    import_factory,
    load_stored_run,
    resolve_device,
    validate_spec,
)
from lilac.runlog import EpisodeLog, Scalars, task_columns


class NonFiniteLossError(RunError):
    pass


def prepare_run_dir(out: Path, resume: bool) -> None:
    if resume:
        if not (out / "config.json").exists():
            raise RunError(f"cannot resume: {out} holds no run (no config.json)")
        return
    if (out / "config.json").exists() or (out / CHECKPOINT_NAME).exists():
        raise RunError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise RunError(f"cannot write to output folder {out}: {error.strerror or error}") from None


def restore_run(folder: Path, scratch: Path, threads: int = 1, factory: EnvFactory | None = None,
                env_kwargs: Mapping[str, Any] | None = None, device: str = "cpu") -> Trainer:
    """A run's trainer restored from its last checkpoint without touching its folder: its config and log
    are copied under ``scratch`` (a resume rewinds the log) and its checkpoint is read in place. A run made
    from Python with a factory or objects JSON cannot hold needs them again (``factory``, ``env_kwargs``)."""
    folder = Path(folder)
    missing = [name for name in ("config.json", CHECKPOINT_NAME, "episodes.csv")
               if not (folder / name).is_file()]
    if missing:
        raise RunError(f"{folder} is not a run folder with a checkpoint (missing {', '.join(missing)}); "
                       f"pass a folder written by `lilac train` after its first checkpoint")
    copy = Path(scratch) / "run"   # not the folder's own name, which is empty for "."
    copy.mkdir(parents=True)
    shutil.copy2(folder / "config.json", copy / "config.json")
    shutil.copy2(folder / "episodes.csv", copy / "episodes.csv")
    (copy / CHECKPOINT_NAME).symlink_to((folder / CHECKPOINT_NAME).resolve())
    config = load_stored_run(copy).config
    # An object only Python could pass is recorded by its repr: without it again, the resume refuses.
    recorded = {k: v for k, v in config["env_kwargs"].items() if k not in config.get("python_objects", [])}
    env = factory or (import_factory(config["env_id"]) if config.get("env_factory") else config["env_id"])
    spec = RunSpec(env_id=env, algo=config["algo"], seed=config["seed"],
                   total_steps=config["total_steps"], out=copy, env_kwargs={**recorded, **(env_kwargs or {})},
                   overrides=config["hyperparameters"], threads=threads,
                   progress=False, tensorboard=False, imports=tuple(config.get("imports", [])),
                   segment_steps=config.get("segment_steps"), device=device)
    return Trainer.resume(spec)


class Trainer:
    """One run's state and loop. ``Trainer.start(spec)`` begins a run, ``Trainer.resume(spec)`` continues the
    one in ``spec.out`` from its checkpoint; the loop does not know which way it began."""

    def __init__(self, spec: RunSpec, config: dict[str, Any], hyper: Any, fingerprint: str):
        """The run's environment, agent and log, set up from its resolved ``config``; ``start`` and
        ``resume`` then give it its first state."""
        self.out = Path(spec.out)
        self.spec = spec
        self.fingerprint = fingerprint
        self.device = resolve_device(spec.device)
        config["device"] = self.device
        self.config = config
        torch.set_num_threads(spec.threads)
        self.matmul_precision = hyper.matmul_precision
        random.seed(spec.seed)
        np.random.seed(spec.seed)
        torch.manual_seed(spec.seed)
        self.env = make_env(config, factory=spec.env_id if callable(spec.env_id) else None,
                            env_kwargs=spec.env_kwargs)
        with self.on_device():
            self.agent = make_agent(spec, self.env, hyper)
        self.obs, self.info = first_reset(self.env, config, spec.seed)
        self.log = EpisodeLog(self.out / "episodes.csv")
        self.episode = 0
        self.env_steps = 0
        self.wall_time = 0.0
        self.needs_reset = False

    @classmethod
    def start(cls, spec: RunSpec) -> Trainer:
        """A new run in ``spec.out``, which must hold none."""
        validate_spec(spec)
        prepare_run_dir(Path(spec.out), resume=False)
        config, hyper = build_config(spec)
        trainer = cls(spec, config, hyper, config_fingerprint(config))
        # Written once the environment, the agent and the first task exist: a start that fails leaves no run
        # behind that would refuse the corrected command.
        atomic_write_bytes(trainer.out / "config.json", json.dumps(config, indent=2).encode())
        trainer.log.rewind(0, None)
        trainer.scalars = Scalars(trainer.out / "tb", spec.tensorboard, None)
        return trainer

    @classmethod
    def resume(cls, spec: RunSpec) -> Trainer:
        """The run in ``spec.out`` continued from its checkpoint, with the settings it was trained with (what
        ``spec`` leaves out, the run keeps) and ``spec``'s step budget; from the start if it has none yet."""
        if spec.preset != "default":
            raise RunError(f"preset {spec.preset!r} chooses a new run's hyperparameters; a resumed run keeps "
                           f"those it was trained with, so leave the preset out of a resume")
        out = Path(spec.out)
        prepare_run_dir(out, resume=True)
        run = load_stored_run(out)
        stored = run.written
        # The modules that register the run's environment, before its id is looked up.
        spec = dataclasses.replace(spec, imports=spec.imports or tuple(stored.get("imports", [])))
        if stored.get("env_factory") and spec.env_id == stored["env_id"]:
            spec = dataclasses.replace(spec, env_id=import_factory(stored["env_id"]))
        validate_spec(spec)
        check_identity(stored, spec)
        trained = run.config
        spec = dataclasses.replace(spec, overrides={**trained["hyperparameters"], **spec.overrides},
                                   env_kwargs={**stored["env_kwargs"], **spec.env_kwargs},
                                   segment_steps=spec.segment_steps or stored.get("segment_steps"))
        config, hyper = build_config(spec)
        if config_fingerprint(trained) != config_fingerprint(config):
            raise RunError(f"--resume with a configuration different from {out}/config.json "
                           f"({describe_differences(trained, config)}); "
                           f"pass the same environment, algorithm and seed, and no other hyperparameters")
        config["total_steps"] = spec.total_steps
        # The run keeps its own config.json and fingerprint, so that its checkpoints stay its own.
        trainer = cls(spec, config, hyper, config_fingerprint(stored))
        unlike = rounding_differences(stored.get("machine", {}))
        if unlike and (out / CHECKPOINT_NAME).exists():
            print(f"lilac: {out} was recorded on another instruction set ({'; '.join(unlike)}): the rows it "
                  f"writes from here on may round differently from an uninterrupted run's there",
                  file=sys.stderr)
        if (out / CHECKPOINT_NAME).exists():
            with trainer.on_device():
                trainer._restore(load_checkpoint(out / CHECKPOINT_NAME, trainer.fingerprint))
        else:
            print(f"lilac: {out} has no checkpoint yet (the run stopped before its first); "
                  f"starting it from the beginning", file=sys.stderr)
            trainer.log.rewind(0, None)
        trainer.scalars = Scalars(out / "tb", spec.tensorboard, trainer.env_steps)
        return trainer

    # -- checkpoints ---------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        self.log.sync()
        state = {"format": CHECKPOINT_FORMAT, "fingerprint": self.fingerprint, "episode": self.episode,
                 "env_steps": self.env_steps, "wall_time": self.wall_time, "csv_offset": self.log.offset(),
                 "csv_columns": self.log.columns, "csv_sha256": self.log.digest.hexdigest(),
                 "agent": self.agent.state_dict(), "env": env_state(self.env), "obs": self.obs,
                 "info": self.info, "needs_reset": self.needs_reset, "rng": rng_states()}
        path = self.out / CHECKPOINT_NAME
        try:
            write_checkpoint(path, state)
        except WriteError as error:
            kept = (f"the last checkpoint {path} is intact: free space, then --resume continues from it"
                    if path.exists() else "there is no checkpoint yet: --resume starts the run over")
            raise RunError(f"{error.strerror}, so episode {self.episode} was not checkpointed; "
                           f"{kept}") from None

    def on_device(self) -> contextlib.AbstractContextManager:
        """The run's device as torch's default inside the block (nothing to change on the CPU)."""
        return contextlib.nullcontext() if self.device == "cpu" else torch.device(self.device)

    def _restore(self, state: Mapping[str, Any]) -> None:
        try:
            self.agent.load_state_dict(state["agent"] if self.device == "cpu"
                                       else on_device(state["agent"], self.device))
            restore_env_state(self.env, state["env"])
            self.episode, self.env_steps, self.wall_time = (state["episode"], state["env_steps"],
                                                            state["wall_time"])
            self.obs, self.info, self.needs_reset = state["obs"], state["info"], state["needs_reset"]
            # An environment whose state the checkpoint cannot hold continues from a reset, not mid-stream:
            # one without a lifetime, or an episodic one cut mid-episode by segment_steps (only a never-ending
            # world, such as the Open World, keeps all of its state in its lifetime).
            holder = lifetime_holder(self.env)
            mid_stream = holder is not None and getattr(holder, "continues_mid_stream", False)
            self.needs_reset = self.needs_reset or not mid_stream
            restore_rng_states(state["rng"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as error:
            raise RunError(f"checkpoint {self.out / CHECKPOINT_NAME} does not hold the state this run needs "
                           f"({type(error).__name__}: {error}); refusing to resume") from None
        # Checkpoints written before the log's digest existed are checked by its length alone.
        self.log.rewind(state["csv_offset"], state["csv_columns"], state.get("csv_sha256"))

    # -- the loop ------------------------------------------------------------------------------
    def run_episode(self) -> dict[str, Any]:
        """Play one episode (an Open World segment), then let the agent learn from it, with the
        run's matrix-product precision (process-wide in torch, so set for the episode only)."""
        with matmul_precision(self.matmul_precision), self.on_device():
            return self._play_and_learn()

    def _play_and_learn(self) -> dict[str, Any]:
        played = play_episode(self.env, self.agent, self.obs, self.info, self.needs_reset, self.agent.act,
                              self.agent.record, episode=self.episode + 1,
                              segment_steps=self.spec.segment_steps)
        self.obs, self.info, self.needs_reset = played.obs, played.info, played.needs_reset
        self.episode += 1
        self.env_steps += played.length
        metrics = self.agent.end_episode(self.episode)
        bad = sorted(name for name, value in metrics.items() if not math.isfinite(value))
        # A step can have finite losses and non-finite gradients; its parameters must not be checkpointed.
        if not parameters_finite(self.agent.optimizer):
            bad.append("network parameters")
        if bad:
            raise NonFiniteLossError(
                f"non-finite {', '.join(bad)} after episode {self.episode}; stopping. The last good "
                f"checkpoint is kept at {self.out / CHECKPOINT_NAME}")
        logged = self.agent.episode_log()
        row = {"episode": self.episode, "env_steps": self.env_steps, "return": played.episode_return,
               "length": played.length, "task_index": played.task_index, **task_columns(played.task),
               **logged}
        return {"row": row, "metrics": metrics, "logged": logged}

    def run(self) -> Path:
        from tqdm import tqdm

        bar = tqdm(total=self.spec.total_steps, initial=min(self.env_steps, self.spec.total_steps),
                   disable=not self.spec.progress, unit="step", dynamic_ncols=True)
        last_checkpoint = time.monotonic()
        episodes_this_call = 0
        try:
            while self.env_steps < self.spec.total_steps:
                started = time.perf_counter()
                result = self.run_episode()
                elapsed = time.perf_counter() - started
                self.wall_time += elapsed
                row = result["row"]
                self.log.append({**row, "wall_time_s": round(self.wall_time, 3)})
                self.scalars.log({"episode/return": row["return"], "episode/length": row["length"],
                                  **{f"episode/{k}": v for k, v in result["logged"].items()},
                                  **{f"train/{k}": v for k, v in result["metrics"].items()}}, self.env_steps)
                bar.update(min(row["length"], self.spec.total_steps - bar.n))
                bar.set_postfix(ep=row["episode"], ret=f"{row['return']:.2f}",
                                sps=f"{row['length'] / elapsed:.0f}")
                episodes_this_call += 1
                done = self.env_steps >= self.spec.total_steps
                stop = (self.spec.stop_after_episodes is not None
                        and episodes_this_call >= self.spec.stop_after_episodes)
                if done or stop or time.monotonic() - last_checkpoint >= self.spec.checkpoint_interval_s:
                    self._checkpoint()
                    last_checkpoint = time.monotonic()
                if stop:
                    break
        finally:
            bar.close()
            self.scalars.close()
            self.env.close()
        return self.out


@contextlib.contextmanager
def matmul_precision(precision: str) -> Iterator[None]:
    """``torch.set_float32_matmul_precision(precision)`` inside the block, the caller's setting after it."""
    caller = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(caller)


def train(spec: RunSpec, resume: bool = False) -> Path:
    """Train (or continue) one run; returns its folder."""
    return (Trainer.resume(spec) if resume else Trainer.start(spec)).run()
