"""benchmarks/fork_run.py and benchmarks/latent_drift.py: a run forked from its checkpoint with one change,
and the distances the drift benchmark measures on a checkpoint."""

import json
import math
import sys
from pathlib import Path

import pytest

from lilac.runconfig import RunError
from lilac.train import train
from tests.runs import point_reach_spec, rows, tiny_overrides

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import fork_run
import latent_drift


def test_a_fork_continues_the_checkpoint_with_its_change_and_a_plain_fork_as_the_source(tmp_path):
    overrides = tiny_overrides("lilac")
    whole = rows(train(point_reach_spec(tmp_path, "lilac", "whole", overrides)))
    stopped = point_reach_spec(tmp_path, "lilac", "stopped", overrides, stop_after_episodes=6)
    train(stopped)
    # A fork that changes nothing continues as the uninterrupted run does.
    fork_run.fork(stopped.out, tmp_path / "same", {})
    train(point_reach_spec(tmp_path, "lilac", "same", overrides), resume=True)
    assert rows(tmp_path / "same") == whole
    changed = fork_run.fork(stopped.out, tmp_path / "acted", fork_run.parse_changes(
        "lilac", ["train_latent=acted", "freeze_scales=true"]))
    assert changed["forked_from"]["changes"] == {"train_latent": "acted", "freeze_scales": True}
    train(point_reach_spec(tmp_path, "lilac", "acted", {**overrides, "train_latent": "acted",
                                                          "freeze_scales": True}), resume=True)
    forked = rows(tmp_path / "acted")
    assert forked[:6] == whole[:6] and forked[6:] != whole[6:] and len(forked) == len(whole)
    config = json.loads((tmp_path / "acted" / "config.json").read_text())
    assert config["hyperparameters"]["train_latent"] == "acted"
    with pytest.raises(RunError, match="already holds a run"):
        fork_run.fork(stopped.out, tmp_path / "acted", {})
    with pytest.raises(RunError, match="NAME=VALUE"):
        fork_run.parse_changes("lilac", ["no_such_field=1"])
    with pytest.raises(ValueError, match="train_latent"):
        fork_run.fork(stopped.out, tmp_path / "bad", {"train_latent": "mode"})


def test_the_drift_measures_are_finite_distances_on_a_checkpoint(tmp_path):
    overrides = {**tiny_overrides("lilac"), "context_steps": 8}
    early = point_reach_spec(tmp_path, "lilac", "early", overrides, total_steps=250)
    train(early)
    late = point_reach_spec(tmp_path, "lilac", "late", overrides, total_steps=400)
    train(late)
    result = latent_drift.measure(late.out, early.out, seed=0)
    assert result["episode"] == 16
    numbers = [result["train_act_gap"]["distance"]["median"], result["context"]["distance"]["median"],
               result["stale_prior"]["stored_state"]["median"],
               result["moving_target"]["posterior"]["median"],
               result["overlap"]["held_out"], result["scales"]["posterior_under_other_scales"]["median"]]
    assert all(math.isfinite(x) and x >= 0 for x in numbers)
    # One episode's updates move the encoder, so the stored posteriors move.
    assert result["moving_target"]["posterior"]["median"] > 0
    # Against itself, the scales do not move anything.
    itself = latent_drift.measure(late.out, late.out, seed=0)
    assert itself["scales"]["posterior_under_other_scales"]["median"] == 0
