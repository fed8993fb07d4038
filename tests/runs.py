"""Shared helpers for tests that go through the training loop."""

import csv

from lilac.presets import ALGORITHMS, algorithm
from lilac.runconfig import RunSpec

# Tiny settings, applied to the fields each algorithm's config has.
TINY = {"hidden": [16, 16], "batch_size": 16, "random_steps": 100, "learning_starts": 100, "latent_dim": 2,
        "encoder_hidden": [8], "decoder_hidden": [8], "prior_hidden": 8, "episode_windows": 2,
        "window_length": 1, "context_steps": 8, "n_steps": 64, "n_epochs": 1, "pretrain_steps": 5,
        "z1_dim": 4, "z2_dim": 2}


def tiny_overrides(algo):
    """TINY's settings that ``algo``'s config has; a setting no algorithm has is a mistake, not dropped."""
    known = set().union(*(spec.config.__dataclass_fields__ for spec in ALGORITHMS.values()))
    if set(TINY) - known:
        raise ValueError(f"TINY names settings no algorithm has: {sorted(set(TINY) - known)}")
    fields = algorithm(algo).config.__dataclass_fields__
    return {k: v for k, v in TINY.items() if k in fields}


def point_reach_spec(tmp_path, algo, name, overrides, **kwargs):
    """A tiny PointReach run (25-step episodes), without progress bar or TensorBoard."""
    defaults = dict(env_id="lilac/PointReach-v0", algo=algo, seed=3, total_steps=300, out=tmp_path / name,
                    env_kwargs={"episode_steps": 25}, overrides=overrides, progress=False, tensorboard=False)
    defaults.update(kwargs)
    return RunSpec(**defaults)


def rows(folder):
    """episodes.csv without its wall-time column, the part a same-seed run reproduces."""
    with open(folder / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(handle)]
