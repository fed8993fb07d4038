"""Experiment files: a grid of environments × methods × seeds, read from TOML and checked before
anything runs.

A file (see ``experiments/figure4.toml``) has these keys; anything else is refused, naming the key:

- ``description``: one line of what the grid measures (optional).
- ``seeds``: the seeds every (environment, method) pair runs.
- ``default_scale``: the scale ``lilac sweep`` uses without ``--scale``.
- ``[environments.NAME]``: ``id`` (a registered Gymnasium id), ``kwargs`` (the environment's keyword
  arguments, as ``--env-kwargs`` takes them), ``steps`` (environment steps per run, one entry per scale,
  e.g. ``{quick = 30000, paper = 1000000}``), and optionally ``imports`` (modules that register the id,
  as ``--import``), ``segment_steps`` (episodes cut from a never-ending environment, as
  ``--segment-steps``) and ``overrides`` (hyperparameters every method on this environment takes where
  its algorithm has them, under the method's own: network sizes for a cheap task). ``NAME`` is the
  folder the cells go in.
- ``[methods.NAME]``: ``algo`` (one of ``lilac train --algo``), ``preset`` (as ``--preset``: ``default``
  or ``paper``), ``overrides`` (hyperparameters over the algorithm's defaults, the environment's
  Appendix B entry and the preset), and optionally ``steps`` (per scale, replacing every environment's
  budget: PPO's on-policy budget), ``environments`` (the environment names it runs on; default all) and
  ``overrides_by_environment`` (a table per environment name of hyperparameters laid over the method's
  ``overrides`` on that environment alone: a method whose Appendix B sizes make one domain's runs too
  long).

Each cell of the grid is an ordinary run folder, ``OUT/<environment>/<method>/s<seed>``.
"""

from __future__ import annotations

import importlib
import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym

from lilac.presets import ALGORITHMS, PRESETS, known_hyperparameters, resolve_config, taken_by

TOP_KEYS = {"description", "seeds", "default_scale", "environments", "methods"}
ENVIRONMENT_KEYS = {"id", "kwargs", "steps", "imports", "segment_steps", "overrides"}
METHOD_KEYS = {"algo", "preset", "overrides", "steps", "environments", "overrides_by_environment"}
#: Folder names of environments and methods: a path component that every shell and filesystem takes.
NAME_CHARACTERS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


class ExperimentError(ValueError):
    """An experiment file that cannot run, with a one-line message naming what is wrong."""


@dataclass(frozen=True)
class Cell:
    """One run of a grid."""

    environment: str
    method: str
    seed: int
    env_id: str
    env_kwargs: Mapping[str, Any]
    algo: str
    overrides: Mapping[str, Any]
    total_steps: int
    imports: tuple[str, ...] = ()
    segment_steps: int | None = None
    preset: str = "default"

    @property
    def key(self) -> str:
        """The cell's path below the sweep's folder, also its name in ``sweep.json``."""
        return f"{self.environment}/{self.method}/s{self.seed}"

    def folder(self, root: Path) -> Path:
        return Path(root) / self.environment / self.method / f"s{self.seed}"

    def command(self, root: Path, resume: bool = False) -> str:
        """The ``lilac train`` command that trains (or, with ``resume``, continues) this cell alone; a resumed
        run keeps the hyperparameters it was trained with, so its command names no preset."""
        import shlex

        parts = ["lilac", "train", self.env_id, "--algo", self.algo, "--seed", str(self.seed),
                 "--total-steps", str(self.total_steps), "--out", str(self.folder(root))]
        if self.preset != "default" and not resume:
            parts += ["--preset", self.preset]
        if self.env_kwargs:
            parts += ["--env-kwargs", json.dumps(dict(self.env_kwargs))]
        for module in self.imports:
            parts += ["--import", module]
        if self.segment_steps is not None:
            parts += ["--segment-steps", str(self.segment_steps)]
        for name, value in self.overrides.items():
            text = value if isinstance(value, str) else json.dumps(value)
            parts += [f"--{name.replace('_', '-')}", text]
        if resume:
            parts.append("--resume")
        return shlex.join(parts)


@dataclass(frozen=True)
class Experiment:
    path: Path
    description: str
    seeds: tuple[int, ...]
    default_scale: str
    scales: tuple[str, ...]
    environments: Mapping[str, Mapping[str, Any]]
    methods: Mapping[str, Mapping[str, Any]]

    def cells(self, scale: str | None = None) -> list[Cell]:
        """Every cell at ``scale`` (the file's default when None), environment by environment."""
        scale = scale or self.default_scale
        if scale not in self.scales:
            raise ExperimentError(f"unknown scale {scale!r} in {self.path}; the file's scales: "
                                  f"{list(self.scales)}")
        cells = []
        for env_name, env in self.environments.items():
            for method_name, method in self.methods.items():
                if env_name not in method.get("environments", self.environments):
                    continue
                steps = method.get("steps", env["steps"])[scale]
                cells += [Cell(env_name, method_name, seed, env["id"], env.get("kwargs", {}), method["algo"],
                               cell_overrides(env_name, env, method), steps, tuple(env.get("imports", [])),
                               env.get("segment_steps"), method.get("preset", "default"))
                          for seed in self.seeds]
        return cells


def cell_overrides(env_name: str, env: Mapping[str, Any], method: Mapping[str, Any]) -> dict[str, Any]:
    """The environment's overrides that the method's algorithm has (as an Appendix B entry serves each
    algorithm), under the method's own, under the method's own on this environment: the narrowest wins."""
    return {**taken_by(method["algo"], env.get("overrides", {})), **method.get("overrides", {}),
            **method.get("overrides_by_environment", {}).get(env_name, {})}


def _refuse_unknown(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ExperimentError(f"unknown key {unknown[0]!r} in {where}; allowed: {sorted(allowed)}")


def _table(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ExperimentError(f"{where} must be a table, got {value!r}")
    return value


def _check_name(name: str, where: str) -> None:
    if not name or not set(name) <= NAME_CHARACTERS or name in (".", ".."):
        raise ExperimentError(f"{where} name {name!r} must be letters, digits, '-', '_' or '.' "
                              f"(it names a folder)")


def _check_steps(steps: Any, scales: set[str] | None, where: str) -> set[str]:
    steps = _table(steps, f"{where}.steps")
    if not steps:
        raise ExperimentError(f"{where}.steps names no scale; give steps per scale, e.g. {{quick = 30000}}")
    for scale, value in steps.items():
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ExperimentError(f"{where}.steps.{scale} must be a positive whole number, got {value!r}")
    if scales is not None and set(steps) != scales:
        raise ExperimentError(f"{where}.steps names the scales {sorted(steps)}, but the file's are "
                              f"{sorted(scales)}: every budget must give each scale")
    return set(steps)


def _check_environment(name: str, env: Mapping[str, Any]) -> None:
    where = f"environments.{name}"
    if not isinstance(env.get("id"), str):
        raise ExperimentError(f"{where}.id must be a registered environment id, "
                              f"e.g. \"lilac/SawyerReach-v0\", got {env.get('id')!r}")
    imports = env.get("imports", [])
    if not isinstance(imports, list) or not all(isinstance(m, str) for m in imports):
        raise ExperimentError(f"{where}.imports must be a list of module names, got {imports!r}")
    for module in [*imports, *([env["id"].rpartition(":")[0]] if ":" in env["id"] else [])]:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise ExperimentError(f"{where}: cannot import {module!r}: {error}") from None
    if env["id"].rpartition(":")[2] not in gym.registry:
        lilac_ids = sorted(k for k in gym.registry if k.startswith("lilac/"))
        raise ExperimentError(f"unknown environment {env['id']!r} in {where}.id; "
                              f"lilac environments: {lilac_ids}")
    kwargs = dict(_table(env.get("kwargs", {}), f"{where}.kwargs"))
    unknown = sorted(set(_table(env.get("overrides", {}), f"{where}.overrides")) - known_hyperparameters())
    if unknown:
        raise ExperimentError(f"{where}.overrides names hyperparameters no algorithm has: {unknown}")
    segment = env.get("segment_steps")
    if segment is not None and (isinstance(segment, bool) or not isinstance(segment, int) or segment <= 0):
        raise ExperimentError(f"{where}.segment_steps must be a positive whole number, got {segment!r}")
    try:
        made = gym.make(env["id"], **kwargs)
    except (ValueError, TypeError, gym.error.Error) as error:
        raise ExperimentError(f"{where}.kwargs: {error}") from None
    spaces = {"observation": made.observation_space, "action": made.action_space}
    made.close()
    for name, space in spaces.items():
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ExperimentError(f"{where}: {env['id']} has the {name} space {space}; the agents need flat "
                                  f"continuous ones (Box of one dimension)")


def _check_method(name: str, method: Mapping[str, Any],
                  environments: Mapping[str, Mapping[str, Any]]) -> None:
    env_ids = {env_name: env["id"] for env_name, env in environments.items()}
    where = f"methods.{name}"
    algo = method.get("algo")
    if not isinstance(algo, str) or algo not in ALGORITHMS:
        raise ExperimentError(f"unknown algorithm {algo!r} in {where}.algo; available: {sorted(ALGORITHMS)}")
    _table(method.get("overrides", {}), f"{where}.overrides")
    by_environment = _table(method.get("overrides_by_environment", {}), f"{where}.overrides_by_environment")
    preset = method.get("preset", "default")
    if preset not in PRESETS:
        raise ExperimentError(f"unknown preset {preset!r} in {where}.preset; available: {sorted(PRESETS)}")
    runs_on = method.get("environments", list(env_ids))
    if not isinstance(runs_on, list) or not all(isinstance(e, str) for e in runs_on):
        raise ExperimentError(f"{where}.environments must be a list of environment names, got {runs_on!r}")
    for env_name in runs_on:
        if env_name not in env_ids:
            raise ExperimentError(f"{where}.environments names {env_name!r}, which is not one of the file's "
                                  f"environments {sorted(env_ids)}")
    for env_name, overrides in by_environment.items():
        if env_name not in runs_on:
            raise ExperimentError(f"{where}.overrides_by_environment names {env_name!r}, which is not one of "
                                  f"the environments the method runs on {sorted(runs_on)}")
        _table(overrides, f"{where}.overrides_by_environment.{env_name}")
    for env_name in runs_on:
        try:
            resolve_config(env_ids[env_name], algo, cell_overrides(env_name, environments[env_name], method),
                           preset)
        except (ValueError, TypeError) as error:
            raise ExperimentError(f"{where}.overrides (with environments.{env_name}.overrides and "
                                  f"{where}.overrides_by_environment) on {env_name}: {error}") from None
        if ALGORITHMS[algo].oracle:
            environment = environments[env_name]
            try:
                gym.make(environment["id"], **dict(environment.get("kwargs", {})), oracle=True).close()
            except (ValueError, TypeError, gym.error.Error):
                raise ExperimentError(f"{where}: the oracle needs an environment that takes oracle=True, and "
                                      f"{environment['id']} ({env_name}) does not") from None


def parse_experiment(data: Mapping[str, Any], path: Path = Path("<experiment>")) -> Experiment:
    """An experiment from a parsed TOML document, every key and value checked."""
    _refuse_unknown(data, TOP_KEYS, str(path))
    environments = dict(_table(data.get("environments", {}), "environments"))
    methods = dict(_table(data.get("methods", {}), "methods"))
    if not environments or not methods:
        raise ExperimentError(f"{path} needs at least one [environments.NAME] and one [methods.NAME] table")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ExperimentError(f"seeds must be a non-empty list of distinct non-negative whole numbers, "
                              f"got {seeds!r}")
    scales: set[str] | None = None
    for name, env in environments.items():
        _check_name(name, "environment")
        env = _table(env, f"environments.{name}")
        _refuse_unknown(env, ENVIRONMENT_KEYS, f"environments.{name}")
        if "steps" not in env:
            raise ExperimentError(f"environments.{name} lacks 'steps' (environment steps per scale, "
                                  f"e.g. {{quick = 30000}})")
        scales = _check_steps(env["steps"], scales, f"environments.{name}")
        _check_environment(name, env)
    assert scales is not None
    for name, method in methods.items():
        _check_name(name, "method")
        method = _table(method, f"methods.{name}")
        _refuse_unknown(method, METHOD_KEYS, f"methods.{name}")
        if "steps" in method:
            _check_steps(method["steps"], scales, f"methods.{name}")
        _check_method(name, method, environments)
    default_scale = data.get("default_scale", sorted(scales)[0])
    if not isinstance(default_scale, str) or default_scale not in scales:
        raise ExperimentError(f"default_scale {default_scale!r} is not one of the file's scales "
                              f"{sorted(scales)}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ExperimentError(f"description must be a string, got {description!r}")
    return Experiment(path, description, tuple(seeds), default_scale, tuple(sorted(scales)), environments,
                      methods)


def shipped_grids() -> dict[str, Path]:
    """The experiment files that ship with the package (``lilac/grids``), by name: ``figure4`` and so on."""
    folder = Path(str(resources.files("lilac") / "grids"))
    return {path.stem: path for path in sorted(folder.glob("*.toml"))}


def find_experiment(name_or_path: str | Path) -> Path:
    """An experiment file given by its path, or a shipped grid given by its name (``figure4``)."""
    path = Path(name_or_path)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path
    grids = shipped_grids()
    if str(name_or_path) not in grids:
        raise ExperimentError(f"no experiment file {str(name_or_path)!r} and no shipped grid of that name; "
                              f"the shipped grids: {', '.join(grids)} (`lilac sweep --list` describes them)")
    return grids[str(name_or_path)]


def load_experiment(path: str | Path) -> Experiment:
    """Read and check an experiment file (a path, or a shipped grid's name); an ``ExperimentError`` names
    what is wrong."""
    path = find_experiment(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ExperimentError(f"no such experiment file: {path}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ExperimentError(f"cannot read {path}: {error}") from None
    except tomllib.TOMLDecodeError as error:
        raise ExperimentError(f"{path} is not valid TOML: {error}") from None
    return parse_experiment(data, path)


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds written as comma-separated numbers and inclusive ranges, e.g. ``"0-4"`` or ``"0,1,5-7"``."""
    seeds: list[int] = []
    for part in text.split(","):
        bounds = [bound.strip() for bound in part.split("-")]
        if len(bounds) > 2 or not all(b.isdecimal() for b in bounds) or int(bounds[0]) > int(bounds[-1]):
            raise ExperimentError(f"seeds {text!r}: write non-negative whole numbers and ranges, e.g. '0-4' "
                                  f"or '0,1,5-7'")
        seeds += range(int(bounds[0]), int(bounds[-1]) + 1)
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"seeds {text!r} name a seed twice")
    return tuple(seeds)
