"""What a run is: its spec, the configuration it records in ``config.json``, and its identity.

Two runs are the same run when their environment (id or factory, and keyword arguments), algorithm, seed and
resolved hyperparameters agree (``config_fingerprint``); a resume is refused otherwise, naming what differs.
A stored run is read once, by ``load_stored_run``: its ``config.json`` brought to today's
``config_version`` (``lilac.migrations``) and its hyperparameters loaded strictly.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import platform
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

import lilac
from lilac.agents.config import to_dict
from lilac.machine import machine_facts
from lilac.migrations import CONFIG_VERSION, LATER_IDENTITY, migrate, stored_hyperparameters
from lilac.presets import PRESETS, algorithm, resolve_config


class RunError(RuntimeError):
    """A run that cannot start or continue, with a message for the user."""


#: An environment factory: a callable that returns an environment, given the run's environment kwargs.
EnvFactory = Callable[..., gym.Env]


@dataclass
class RunSpec:
    """What to train, where, and for how long.

    ``env_id`` is a registered Gymnasium id (``"module:Env-v0"`` imports ``module`` first, as
    ``gym.make`` does) or a factory called with ``env_kwargs``, for environments and schedules that
    JSON cannot describe.
    """

    env_id: str | EnvFactory
    algo: str
    seed: int = 0
    total_steps: int = 100_000
    out: Path = Path("runs/run")
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    checkpoint_interval_s: float = 120.0
    threads: int = 1
    progress: bool = True
    tensorboard: bool = True
    #: Stop after this many episodes of this invocation (None: run to total_steps); for tests and demos.
    stop_after_episodes: int | None = None
    #: Modules imported before the environment is made (those that register it with Gymnasium).
    imports: tuple[str, ...] = ()
    #: Cut a never-ending environment into episodes of this many steps (None: its own episodes).
    segment_steps: int | None = None
    #: Where the networks and the replay live: "cpu", "cuda" or "auto" (CUDA when there is a GPU).
    device: str = "cpu"
    #: The named preset under ``overrides`` (``lilac.presets.PRESETS``): "default", or "paper" for Appendix B
    #: and Algorithm 1 as the paper reads. A resumed run keeps the hyperparameters it was trained with.
    preset: str = "default"


def package_versions() -> dict[str, str]:
    names = ["torch", "numpy", "gymnasium", "mujoco", "metaworld", "pybullet"]
    versions = {"lilac": lilac.__version__, "python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


#: What makes two runs the same run, besides their hyperparameters.
RUN_IDENTITY = ("env_id", "env_kwargs", "algo", "seed")


def config_fingerprint(config: Mapping[str, Any]) -> str:
    identity = {k: config[k] for k in (*RUN_IDENTITY, "hyperparameters")}
    identity.update({k: config[k] for k, unset in LATER_IDENTITY.items() if config.get(k, unset) != unset})
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def env_name(env: str | EnvFactory) -> str:
    """A registered id as it is; a factory by its qualified name, ``module:qualname``."""
    if isinstance(env, str):
        return env
    return f"{getattr(env, '__module__', '?')}:{getattr(env, '__qualname__', type(env).__qualname__)}"


def recordable(env_kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """The kwargs as config.json can hold them, and the names of those that only Python can: an object
    that JSON cannot hold (a schedule of one's own) is recorded by its ``repr``, less any memory address,
    so that the same object's record is the same in every process."""
    recorded, objects = {}, []
    for name, value in env_kwargs.items():
        try:
            json.dumps(value)
            recorded[name] = value
        except (TypeError, ValueError):
            recorded[name] = re.sub(r" at 0x[0-9a-fA-F]+", "", repr(value))
            objects.append(name)
    return recorded, sorted(objects)


def import_modules(names: Sequence[str], source: str = "given to --import") -> None:
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise RunError(f"cannot import {name!r} ({source}): {error}") from None


def import_factory(name: str) -> EnvFactory:
    """The factory a run's config names, ``module:qualname``, if it can be imported."""
    module, _, qualname = name.partition(":")
    try:
        target: Any = importlib.import_module(module)
        for part in qualname.split("."):
            target = getattr(target, part)
    except (ImportError, AttributeError, ValueError):
        raise RunError(f"the run's environment came from the factory {name}, which cannot be imported "
                       f"(a function defined inside another cannot); rebuild it from Python with "
                       f"RunSpec(env_id=<the factory>, ...)") from None
    return target


@dataclass(frozen=True)
class StoredRun:
    """A run folder's configuration as its ``config.json`` has it (``written``: its checkpoints carry that
    file's fingerprint) and in today's version (``config``), with its hyperparameters loaded strictly."""

    folder: Path
    written: dict[str, Any]
    config: dict[str, Any]
    hyperparameters: Any


def load_stored_run(folder: Path | str) -> StoredRun:
    """The run in ``folder``, as resume, ``lilac sweep``, ``lilac report``, ``lilac evaluate`` and
    ``lilac.load`` read it; a ``RunError`` naming the file if it cannot be."""
    path = Path(folder) / "config.json"
    written = read_config(path)
    try:
        config = migrate(written)
        hyper = stored_hyperparameters(config)
    except (ValueError, TypeError) as error:
        raise RunError(f"{path} does not load: {error}") from None
    return StoredRun(Path(folder), written, config, hyper)


def describe_differences(stored: Mapping[str, Any], given: Mapping[str, Any]) -> str:
    """What a resume's configuration changes: 'name: stored -> given' for each differing entry."""
    def flat(config: Mapping[str, Any]) -> dict[str, Any]:
        later = {k: config.get(k, unset) for k, unset in LATER_IDENTITY.items()}
        return {**{k: config[k] for k in RUN_IDENTITY}, **later, **config["hyperparameters"]}

    before, after = flat(stored), flat(given)
    names = sorted(n for n in before.keys() | after.keys() if before.get(n) != after.get(n))
    return ", ".join(f"{n}: {before.get(n)!r} -> {after.get(n)!r}" for n in names)


def validate_spec(spec: RunSpec) -> None:
    algorithm(spec.algo)
    if spec.preset not in PRESETS:
        raise RunError(f"unknown preset {spec.preset!r}; available: {sorted(PRESETS)}")
    if isinstance(spec.env_id, str):
        import_modules(spec.imports)
        module, _, registered = spec.env_id.rpartition(":")
        if module:
            import_modules([module], f"the module of the id {spec.env_id!r}")
        if registered not in gym.registry:
            lilac_ids = sorted(k for k in gym.registry if k.startswith("lilac/"))
            raise RunError(f"unknown environment {spec.env_id!r}; lilac environments: {lilac_ids}; "
                           f"another package's needs --import MODULE (the module that registers it) or "
                           f"the id MODULE:ID")
    elif not callable(spec.env_id):
        raise RunError(f"env_id must be a registered environment id or a callable that returns an "
                       f"environment, got {spec.env_id!r}")
    if spec.segment_steps is not None and (isinstance(spec.segment_steps, bool)
                                           or not isinstance(spec.segment_steps, int)
                                           or spec.segment_steps <= 0):
        raise RunError(f"segment steps must be a positive integer, got {spec.segment_steps!r}")
    if isinstance(spec.total_steps, bool) or not isinstance(spec.total_steps, int) or spec.total_steps <= 0:
        raise RunError(f"total steps must be a positive integer, got {spec.total_steps!r}")
    if isinstance(spec.seed, bool) or not isinstance(spec.seed, int) or spec.seed < 0:
        raise RunError(f"seed must be a non-negative integer, got {spec.seed!r}")
    if spec.threads <= 0:
        raise RunError(f"threads must be positive, got {spec.threads}")


def read_config(path: Path) -> dict[str, Any]:
    """A run's stored config.json, or a ``RunError`` naming the file."""
    try:
        config = json.loads(path.read_text())
        missing = [k for k in (*RUN_IDENTITY, "hyperparameters") if k not in config]
    except (OSError, json.JSONDecodeError, TypeError) as error:
        raise RunError(f"cannot read {path}: {error}") from None
    if missing:
        raise RunError(f"{path} is not a lilac run configuration (it lacks {missing})")
    return config


def check_identity(stored: Mapping[str, Any], spec: RunSpec) -> None:
    """Refuse to resume a run as another environment, algorithm or seed than its own, before its
    hyperparameters are compared (another algorithm's would all differ)."""
    if stored.get("env_factory", False) != callable(spec.env_id) or (
            callable(spec.env_id) and stored["env_id"] != env_name(spec.env_id)):
        kind = "the environment factory" if stored.get("env_factory") else "the environment id"
        raise RunError(f"{spec.out} was trained on {kind} {stored['env_id']}, not {env_name(spec.env_id)}; "
                       f"resume it with the same one")
    missing = [k for k in stored.get("python_objects", []) if k not in spec.env_kwargs]
    if missing:
        raise RunError(f"{spec.out} was made from Python with env_kwargs {missing} that JSON cannot hold "
                       f"({', '.join(repr(stored['env_kwargs'][k]) for k in missing)}); "
                       f"resume it from Python, passing the same objects")
    given = {"env_id": env_name(spec.env_id), "algo": spec.algo, "seed": spec.seed}
    if any(stored[name] != value for name, value in given.items()):
        raise RunError(f"{spec.out} holds the run of {stored['algo']} on {stored['env_id']} with seed "
                       f"{stored['seed']}, not {spec.algo} on {spec.env_id} with seed {spec.seed}; "
                       f"pass --algo {stored['algo']} --seed {stored['seed']} and {stored['env_id']} "
                       f"to resume it")


def build_config(spec: RunSpec) -> tuple[dict[str, Any], Any]:
    name = env_name(spec.env_id)
    env_kwargs, objects = recordable(spec.env_kwargs)
    hyper = resolve_config(name, spec.algo, spec.overrides, spec.preset)
    oracle = algorithm(spec.algo).oracle
    config = {"config_version": CONFIG_VERSION, "env_id": name, "env_kwargs": env_kwargs, "algo": spec.algo,
              "seed": spec.seed, "total_steps": spec.total_steps, "hyperparameters": to_dict(hyper),
              "oracle": oracle, "torch_threads": spec.threads,
              "versions": package_versions(), "machine": machine_facts(spec.threads),
              "imports": list(spec.imports), "segment_steps": spec.segment_steps,
              "env_factory": callable(spec.env_id), "python_objects": objects}
    return config, hyper


DEVICES = ("cpu", "cuda", "auto")


def resolve_device(name: str) -> str:
    """'cpu' or 'cuda' for a run's ``device`` ('auto': CUDA when torch sees a GPU)."""
    if name not in DEVICES:
        raise RunError(f"device must be one of {list(DEVICES)}, got {name!r}")
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise RunError(f"--device cuda, but torch {torch.__version__} sees no CUDA GPU; "
                       f"use --device cpu or auto")
    return name
