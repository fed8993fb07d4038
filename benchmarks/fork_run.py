"""Fork a run from its checkpoint with changed hyperparameters: the controlled experiment on one event.

A run that does something late (a LILAC run that learns the reach and then falls) is rerun to a checkpoint
before the event; each fork continues from that same state with one hyperparameter changed, so whatever the
forks do differently after it is that change's doing, not another seed's. The fork is a new run in its own
folder: the source's config.json with the changes, its episodes.csv and its checkpoint, rebound to the new
configuration. ``lilac train ENV --resume --out FORK --total-steps N`` then continues it.

    lilac train lilac/SawyerReach-v0 --seed 3 --env-kwargs '{"rate": 0.4}' --total-steps 12000 \\
        --out runs/r04s3
    python benchmarks/fork_run.py runs/r04s3 runs/r04s3-acted --set train_latent=acted
    lilac train lilac/SawyerReach-v0 --resume --out runs/r04s3-acted --total-steps 30000

Only a change the checkpoint's state still fits can be forked: options that add networks or stored state
cannot. The replay, the optimiser's moments and every random generator continue as they were.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from lilac.agents.config import parse_value
from lilac.checkpoint import CHECKPOINT_NAME, read_checkpoint, write_checkpoint
from lilac.io import atomic_write_bytes
from lilac.presets import algorithm, resolve_config
from lilac.runconfig import RunError, config_fingerprint, read_config


def parse_changes(algo: str, settings: list[str]) -> dict[str, object]:
    """``name=value`` settings, each parsed by its field's type in the algorithm's config."""
    config_class = algorithm(algo).config
    changes = {}
    for setting in settings:
        name, sep, text = setting.partition("=")
        if not sep or name not in config_class.__dataclass_fields__:
            raise RunError(f"--set {setting!r}: expected NAME=VALUE with NAME a field of the {algo} config")
        changes[name] = parse_value(config_class, name, text)
    return changes


def fork(source: Path, destination: Path, changes: dict[str, object]) -> dict[str, object]:
    """Write the fork of ``source`` with ``changes`` into ``destination``; its config."""
    if (destination / "config.json").exists():
        raise RunError(f"{destination} already holds a run")
    config = read_config(source / "config.json")
    hyper = {**config["hyperparameters"], **changes}
    # Resolving checks the changed configuration as a new run's would be checked.
    resolve_config(config["env_id"], config["algo"], hyper)
    forked = {**config, "hyperparameters": hyper, "forked_from": {"run": str(source), "changes": changes}}
    state = read_checkpoint(source / CHECKPOINT_NAME)
    if state.get("fingerprint") != config_fingerprint(config):
        raise RunError(f"{source / CHECKPOINT_NAME} does not belong to {source / 'config.json'}")
    state["fingerprint"] = config_fingerprint(forked)
    destination.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source / "episodes.csv", destination / "episodes.csv")
    write_checkpoint(destination / CHECKPOINT_NAME, state)
    atomic_write_bytes(destination / "config.json", json.dumps(forked, indent=2).encode())
    return forked


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="run folder with a checkpoint")
    parser.add_argument("destination", type=Path, help="folder for the fork")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE",
                        help="hyperparameter to change (repeatable)")
    args = parser.parse_args()
    try:
        config = read_config(args.source / "config.json")
        forked = fork(args.source, args.destination, parse_changes(config["algo"], args.settings))
    except RunError as error:
        raise SystemExit(f"fork_run: {error}") from None
    print(f"forked {args.source} into {args.destination} with {forked['forked_from']['changes']}")


if __name__ == "__main__":
    main()
