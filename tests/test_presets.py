"""The named presets: ``paper`` gives LILAC as Appendix B and Algorithm 1 read, on every environment, and
every way of asking for a preset refuses an unknown one."""

import dataclasses
import json
from pathlib import Path

import pytest

from lilac.cli import main
from lilac.experiments import ExperimentError, parse_experiment
from lilac.migrations import PREDATED_IN_1, migrate
from lilac.presets import PRESETS, resolve_config
from lilac.runconfig import RunError, RunSpec, build_config, validate_spec

#: ``lilac config ENV --algo lilac`` of every environment as Appendix B and Algorithm 1 read, recorded before
#: the recommended configuration became the default.
#: Fields added since the record, each at the value under which LILAC trains as it did before the field.
LATER_FIELDS = {"freeze_scales": False, "model_every": 1, "posterior_fraction": 0.0,
                "portable_kernels": False}
PAPER = {env_id: {**recorded, **LATER_FIELDS} for env_id, recorded in json.loads(
    (Path(__file__).parent / "data/lilac_paper_configs.json").read_text()).items()}


@pytest.mark.parametrize("env_id", sorted(PAPER))
def test_the_paper_preset_is_appendix_b_as_recorded(env_id):
    assert dataclasses.asdict(resolve_config(env_id, "lilac", preset="paper")) == PAPER[env_id]


@pytest.mark.parametrize("algo", ["sac", "oracle", "slac", "ppo"])
def test_the_other_algorithms_defaults_are_already_the_papers(algo):
    assert (resolve_config("lilac/SawyerReach-v0", algo, preset="paper")
            == resolve_config("lilac/SawyerReach-v0", algo))


def test_overrides_apply_over_the_preset():
    config = resolve_config("lilac/PointReach-v0", "lilac", {"encoder_pool": "attention"}, preset="paper")
    assert config.encoder_pool == "attention" and config.train_latent == "sample"


def test_an_unknown_preset_is_refused_everywhere(capsys):
    with pytest.raises(ValueError, match=r"unknown preset 'fast'; available: \['default', 'paper'\]"):
        resolve_config("lilac/PointReach-v0", "lilac", preset="fast")
    with pytest.raises(RunError, match="unknown preset 'fast'"):
        validate_spec(RunSpec(env_id="lilac/PointReach-v0", algo="lilac", preset="fast"))
    grid = {"seeds": [0], "environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": 100}}},
            "methods": {"m": {"algo": "lilac", "preset": "fast"}}}
    with pytest.raises(ExperimentError, match=r"unknown preset 'fast' in methods.m.preset"):
        parse_experiment(grid)
    assert set(PRESETS) == {"default", "paper"}


def test_a_grid_method_and_a_run_take_the_preset(tmp_path):
    grid = {"seeds": [0], "environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": 100}}},
            "methods": {"paper": {"algo": "lilac", "preset": "paper"}, "lilac": {"algo": "lilac"}}}
    cells = {c.method: c for c in parse_experiment(grid).cells()}
    assert cells["paper"].preset == "paper" and cells["lilac"].preset == "default"
    assert "--preset paper" in cells["paper"].command(tmp_path)
    assert "--preset" not in cells["lilac"].command(tmp_path)
    config, _ = build_config(RunSpec(env_id="lilac/PointReach-v0", algo="lilac", preset="paper"))
    assert config["hyperparameters"] == PAPER["lilac/PointReach-v0"]


def test_lilac_config_shows_the_preset(capsys):
    assert main(["config", "lilac/SawyerReach-v0", "--algo", "lilac", "--preset", "paper"]) == 0
    assert json.loads(capsys.readouterr().out) == PAPER["lilac/SawyerReach-v0"]


def test_a_resume_refuses_a_preset(tmp_path, capsys):
    code = main(["train", "lilac/PointReach-v0", "--resume", "--preset", "paper", "--out",
                 str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "a resumed run keeps those it was trained with" in err and len(err.splitlines()) == 1


def test_a_lilac_run_older_than_the_recommended_defaults_reads_as_it_was_trained():
    # A config.json from before the switches existed names none of them: it trained with Algorithm 1's.
    older = {"env_id": "lilac/SawyerReach-v0", "algo": "lilac", "hyperparameters": {}}
    hyper = migrate(older)["hyperparameters"]
    assert hyper == PAPER["lilac/SawyerReach-v0"]
    recommended = dataclasses.asdict(resolve_config("lilac/SawyerReach-v0", "lilac"))
    assert {k: recommended[k] for k in PREDATED_IN_1["lilac"]} == {
        "standardize_obs": True, "rl_episodes": 64, "encoder_pool": "attention", "train_latent": "mean",
        "freeze_scales": False, "model_every": 1, "posterior_fraction": 0.0, "portable_kernels": True}


def test_a_resume_from_python_refuses_a_preset_too(tmp_path):
    from lilac.train import train

    with pytest.raises(RunError, match="a resumed run keeps those it was trained with"):
        train(RunSpec(env_id="lilac/PointReach-v0", algo="lilac", out=tmp_path / "run", preset="paper"),
              resume=True)
