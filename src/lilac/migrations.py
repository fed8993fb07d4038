"""How a ``config.json`` written by an earlier lilac reads today.

Every ``config.json`` names its ``config_version``. A file of today's version is complete: it holds every
hyperparameter of its algorithm under today's name, at the value the run trained with, so a stored run is
loaded strictly (``stored_hyperparameters``: a field unknown to its algorithm, or one it lacks, is an error
that names it) and never through today's defaults, whose later edits cannot reach it.

A file of an earlier version is brought to today's by the steps of ``MIGRATIONS``, in order, each from one
version to the next and naming what changed. A change that leaves today's files incomplete or misnamed (a
field added, renamed or retired) raises ``CONFIG_VERSION`` and adds its step here; a moved default needs
none, since every file of version 1 or later names the value its run trained with.

    python -m lilac.migrations results/     # rewrite every config.json below a folder in today's version
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lilac.io import atomic_write_bytes

CONFIG_VERSION = 2

#: Parts of a run's identity added after the first runs, with the value every run had before they existed:
#: a fingerprint counts one only where a run differs from it, so that a run written before keeps its
#: fingerprint and resumes from its checkpoints.
LATER_IDENTITY: dict[str, Any] = {"imports": [], "segment_steps": None, "env_factory": False}

#: Version 1's defaults, per algorithm and Appendix B entry ("*": an environment without one), as
#: ``lilac.presets.resolve_config`` gave them when version 1 was made: what an unversioned file's missing
#: fields trained with, whatever the defaults become.
VERSION_1_DEFAULTS = Path(__file__).parent / "data" / "config-v1-defaults.json"
#: Version 0's field names that version 1 renamed.
RENAMED_IN_1 = {"lilac": {"standardize_rl_obs": "standardize_obs"}}
#: Version 0's fields that left the code, each with the value under which its run trained as version 1
#: trains: J_pred, measured worse on every domain it ran on (docs/experiments.md; its last code is 4d25254).
RETIRED_IN_1 = {"lilac": {"predict_weight": 0.0, "predict_trains_decoder": True}}
#: Fields whose default moved after they were added, at the value a version-0 file that lacks them trained
#: with: LILAC's recommended switches (Algorithm 1's values until the switches existed) and SLAC's decoder
#: noise.
PREDATED_IN_1 = {"lilac": {"standardize_obs": False, "rl_episodes": 0, "encoder_pool": "mean",
                           "train_latent": "sample", "freeze_scales": False, "model_every": 1,
                           "posterior_fraction": 0.0, "portable_kernels": False},
                 "slac": {"decoder_std": 0.0}}


@functools.cache
def version_1_table() -> dict[str, dict[str, dict[str, Any]]]:
    return json.loads(VERSION_1_DEFAULTS.read_text())


def version_1_defaults(algo: str, env_id: str) -> dict[str, Any]:
    table = version_1_table()
    if algo not in table:
        raise ValueError(f"unknown algorithm {algo!r}; available: {sorted(table)}")
    return copy.deepcopy(table[algo].get(env_id, table[algo]["*"]))


def to_version_1(stored: dict[str, Any]) -> dict[str, Any]:
    """Unversioned (every file before ``config_version``) to 1: renamed fields take today's names; retired
    ones leave, refused if the run used them; each missing field takes the value the run trained with
    (``PREDATED_IN_1`` where the default has moved, else version 1's default); the later identity fields
    take their earlier value."""
    algo = stored["algo"]
    renamed = RENAMED_IN_1.get(algo, {})
    hyper = {renamed.get(name, name): value for name, value in stored["hyperparameters"].items()}
    for name, neutral in RETIRED_IN_1.get(algo, {}).items():
        used = hyper.pop(name, neutral)
        if used != neutral:
            raise ValueError(f"the run was trained with {name}={used!r}, an option this version of lilac no "
                             f"longer has (it trains as {name}={neutral!r})")
    filled = {**version_1_defaults(algo, stored["env_id"]), **PREDATED_IN_1.get(algo, {}), **hyper}
    # In the order of the file's own fields, then those it lacked: a rewritten file differs where it changed.
    stored["hyperparameters"] = {**{name: filled[name] for name in hyper}, **filled}
    for name, earlier in LATER_IDENTITY.items():
        stored.setdefault(name, copy.deepcopy(earlier))
    return stored


#: Observation standardisation's one name in every algorithm, from version 2: SLAC's model input and PPO's
#: running normaliser had names of their own.
RENAMED_IN_2 = {"slac": {"standardize_observations": "standardize_obs"},
                "ppo": {"normalize_obs": "standardize_obs"}}


def to_version_2(stored: dict[str, Any]) -> dict[str, Any]:
    """1 to 2: SLAC's ``standardize_observations`` and PPO's ``normalize_obs`` become ``standardize_obs``.
    SLAC had SAC's ``standardize_obs`` as well, always false (it refused true), which leaves first."""
    renamed = RENAMED_IN_2.get(stored["algo"], {})
    hyper = dict(stored["hyperparameters"])
    if stored["algo"] == "slac":
        if hyper.pop("standardize_obs", False):
            raise ValueError("a SLAC run with SAC's standardize_obs true, which no version could train")
    stored["hyperparameters"] = {renamed.get(name, name): value for name, value in hyper.items()}
    return stored


@dataclass(frozen=True)
class Migration:
    version: int                                        # the version it produces
    what: str
    apply: Callable[[dict[str, Any]], dict[str, Any]]


MIGRATIONS = [
    Migration(1, "complete hyperparameters in today's names; the identity fields imports, segment_steps and "
                 "env_factory", to_version_1),
    Migration(2, "SLAC's standardize_observations and PPO's normalize_obs renamed standardize_obs",
              to_version_2),
]


def stored_version(stored: Mapping[str, Any]) -> int:
    version = stored.get("config_version", 0)
    if not isinstance(version, int) or isinstance(version, bool) or version < 0:
        raise ValueError(f"config_version must be a whole number of at least 0, got {version!r}")
    if version > CONFIG_VERSION:
        raise ValueError(f"written by a newer lilac (config_version {version}; this one reads up to "
                         f"{CONFIG_VERSION}): upgrade lilac to read it")
    return version


def migrate(stored: Mapping[str, Any]) -> dict[str, Any]:
    """``stored`` in today's version: each step of ``MIGRATIONS`` past its version, in order."""
    version = stored_version(stored)
    config = copy.deepcopy(dict(stored))
    for step in MIGRATIONS:
        if step.version > version:
            config = step.apply(config)
    # Today's version first, as a new run's file has it.
    return {"config_version": CONFIG_VERSION, **{k: v for k, v in config.items() if k != "config_version"}}


def stored_hyperparameters(config: Mapping[str, Any]) -> Any:
    """The config dataclass of a file in today's version, built from exactly its fields: a field its
    algorithm does not have, or one it lacks, is an error naming them."""
    from lilac.presets import algorithm

    config_class = algorithm(config["algo"]).config
    names = {field.name for field in dataclasses.fields(config_class)}
    given = set(config["hyperparameters"])
    if given != names:
        unknown, missing = sorted(given - names), sorted(names - given)
        raise ValueError(f"its hyperparameters do not match {config_class.__name__}'s fields"
                         + (f"; unknown: {unknown}" if unknown else "")
                         + (f"; missing: {missing}" if missing else ""))
    return config_class(**config["hyperparameters"])


def rewrite(root: Path) -> tuple[list[Path], dict[Path, str]]:
    """Every run's ``config.json`` at or below ``root`` rewritten in today's version (atomically) where it
    was not already: the files rewritten, and those left as written, with why (a run of a retired option
    stays the record of what it ran; a run with a checkpoint keeps the file its checkpoints name)."""
    changed, kept = [], {}
    for path in sorted(Path(root).rglob("config.json")):
        stored = json.loads(path.read_text())
        if "hyperparameters" not in stored:
            continue  # not a run's configuration
        if (path.parent / "checkpoint.pt").exists():
            # Its checkpoints carry the fingerprint of the file as written; it is migrated as it is read.
            kept[path] = "its folder holds a checkpoint of the file as written"
            continue
        try:
            current = migrate(stored)
            stored_hyperparameters(current)
        except (ValueError, TypeError) as error:
            kept[path] = str(error)
            continue
        if current != stored:
            atomic_write_bytes(path, json.dumps(current, indent=2).encode())
            changed.append(path)
    return changed, kept


def main() -> None:
    parser = argparse.ArgumentParser(description="Rewrite every run's config.json below a folder in today's "
                                                 "config_version.")
    parser.add_argument("root", type=Path)
    args = parser.parse_args()
    changed, kept = rewrite(args.root)
    print(f"{len(changed)} config.json rewritten in config_version {CONFIG_VERSION}")
    for path, why in kept.items():
        print(f"kept as written: {path}: {why}")


if __name__ == "__main__":
    main()
