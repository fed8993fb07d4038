"""lilac.migrations and load_stored_run: a stored run reads one way, strictly, in today's version."""

import dataclasses
import json

import pytest

from lilac import migrations, presets
from lilac.checkpoint import CHECKPOINT_NAME
from lilac.migrations import CONFIG_VERSION, migrate, rewrite, stored_hyperparameters
from lilac.presets import resolve_config
from lilac.runconfig import RunError, load_stored_run
from lilac.train import train
from tests.runs import point_reach_spec, tiny_overrides


def unversioned(algo="lilac", **hyperparameters):
    """A config.json as a version before ``config_version`` wrote it, naming only ``hyperparameters``."""
    return {"env_id": "lilac/PointReach-v0", "env_kwargs": {}, "algo": algo, "seed": 0,
            "hyperparameters": hyperparameters}


def test_a_new_run_writes_todays_version_complete_and_it_loads_as_written(tmp_path):
    folder = train(point_reach_spec(tmp_path, "lilac", "run", tiny_overrides("lilac"), total_steps=50))
    written = json.loads((folder / "config.json").read_text())
    assert written["config_version"] == CONFIG_VERSION
    run = load_stored_run(folder)
    assert run.written == written and run.config == written
    assert dataclasses.asdict(run.hyperparameters) == written["hyperparameters"]


def test_an_unversioned_file_takes_the_values_its_run_trained_with():
    config = migrate(unversioned())
    assert config["config_version"] == CONFIG_VERSION
    assert config["imports"] == [] and config["segment_steps"] is None and config["env_factory"] is False
    hyper = config["hyperparameters"]
    # The switches the defaults turn on today were Algorithm 1's then; every other field is version 1's.
    assert {k: hyper[k] for k in migrations.PREDATED_IN_1["lilac"]} == migrations.PREDATED_IN_1["lilac"]
    recommended = dataclasses.asdict(resolve_config("lilac/PointReach-v0", "lilac"))
    assert {k: v for k, v in hyper.items() if k not in migrations.PREDATED_IN_1["lilac"]} == {
        k: v for k, v in recommended.items() if k not in migrations.PREDATED_IN_1["lilac"]}
    # A value the file holds is kept.
    assert migrate(unversioned(rl_episodes=16))["hyperparameters"]["rl_episodes"] == 16
    # SLAC learned its decoder's spread before ``decoder_std`` existed; new runs fix it at 0.1.
    assert migrate(unversioned("slac"))["hyperparameters"]["decoder_std"] == 0.0
    assert resolve_config("lilac/PointReach-v0", "slac").decoder_std == 0.1


def test_an_unversioned_file_does_not_follow_later_edits_of_the_defaults(monkeypatch):
    before = migrate(unversioned("sac"))["hyperparameters"]
    edited = {**presets.PAPER_PRESETS, "lilac/PointReach-v0": {**presets.PAPER_PRESETS["lilac/PointReach-v0"],
                                                               "hidden": [7, 7]}}
    monkeypatch.setattr(presets, "PAPER_PRESETS", edited)
    assert resolve_config("lilac/PointReach-v0", "sac").hidden == [7, 7]
    assert migrate(unversioned("sac"))["hyperparameters"] == before


def test_renamed_and_retired_fields_of_an_unversioned_file():
    hyper = migrate(unversioned(standardize_rl_obs=True))["hyperparameters"]
    assert hyper["standardize_obs"] is True and "standardize_rl_obs" not in hyper
    # A retired option at the value that trains as today's code does leaves; one that was used is refused.
    neutral = migrate(unversioned(predict_weight=0.0, predict_trains_decoder=True))["hyperparameters"]
    assert neutral == migrate(unversioned())["hyperparameters"]
    with pytest.raises(ValueError, match=r"trained with predict_weight=1\.0, an option .* no longer has"):
        migrate(unversioned(predict_weight=1.0))


def test_todays_files_load_strictly_naming_what_is_wrong(tmp_path, capsys):
    folder = train(point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"), total_steps=50))
    path = folder / "config.json"
    written = json.loads(path.read_text())
    unknown = {**written, "hyperparameters": {**written["hyperparameters"], "hiden": [8]}}
    with pytest.raises(ValueError, match=r"unknown: \['hiden'\]"):
        stored_hyperparameters(unknown)
    missing = json.loads(path.read_text())
    del missing["hyperparameters"]["batch_size"]
    path.write_text(json.dumps(missing))
    with pytest.raises(RunError, match=r"config.json does not load: .*missing: \['batch_size'\]"):
        load_stored_run(folder)
    # So does a resume, in one line.
    from lilac.cli import main

    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--out", str(folder), "--resume",
                 "--total-steps", "100"]) == 2
    err = capsys.readouterr().err
    assert "missing: ['batch_size']" in err and len(err.strip().splitlines()) == 1
    newer = {**written, "config_version": CONFIG_VERSION + 1}
    with pytest.raises(ValueError, match=f"written by a newer lilac \\(config_version {CONFIG_VERSION + 1}"):
        migrate(newer)


def test_rewrite_brings_stored_files_to_todays_version_except_those_it_must_keep(tmp_path):
    older = tmp_path / "grid/a/s0"
    older.mkdir(parents=True)
    (older / "config.json").write_text(json.dumps(unversioned(rl_episodes=16)))
    retired = tmp_path / "grid/b/s0"
    retired.mkdir(parents=True)
    (retired / "config.json").write_text(json.dumps(unversioned(predict_weight=1.0)))
    checkpointed = tmp_path / "grid/c/s0"
    checkpointed.mkdir(parents=True)
    (checkpointed / "config.json").write_text(json.dumps(unversioned()))
    (checkpointed / CHECKPOINT_NAME).write_bytes(b"")
    changed, kept = rewrite(tmp_path / "grid")
    assert changed == [older / "config.json"]
    assert json.loads((older / "config.json").read_text()) == migrate(unversioned(rl_episodes=16))
    assert set(kept) == {retired / "config.json", checkpointed / "config.json"}
    assert "predict_weight" in kept[retired / "config.json"]
    assert "checkpoint" in kept[checkpointed / "config.json"]
    # A second pass finds nothing to do.
    assert rewrite(tmp_path / "grid")[0] == []


def test_version_2_gives_observation_standardisation_one_name():
    slac = migrate({**unversioned("slac"), "config_version": 1, "hyperparameters": {
        **migrations.version_1_defaults("slac", "lilac/PointReach-v0"), "standardize_observations": False}})
    assert slac["hyperparameters"]["standardize_obs"] is False
    assert "standardize_observations" not in slac["hyperparameters"]
    stored_hyperparameters(slac)
    ppo = migrate({**unversioned("ppo"), "config_version": 1, "hyperparameters": {
        **migrations.version_1_defaults("ppo", "lilac/PointReach-v0"), "normalize_obs": False}})
    assert ppo["hyperparameters"]["standardize_obs"] is False
    assert "normalize_obs" not in ppo["hyperparameters"]
    stored_hyperparameters(ppo)
    # Unversioned files pass through both steps.
    assert migrate(unversioned("slac"))["hyperparameters"]["standardize_obs"] is True
    assert all(resolve_config("lilac/PointReach-v0", algo).standardize_obs == on
               for algo, on in (("slac", True), ("ppo", True), ("sac", False), ("lilac", True)))
