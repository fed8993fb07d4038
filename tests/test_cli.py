"""The lilac command: help, one-line errors for bad arguments, train and plot end to end."""

import subprocess
import sys

import pytest

from lilac.cli import build_parser, main

TINY = ["--random-steps", "20", "--learning-starts", "20", "--hidden", "[8]", "--batch-size", "8",
        "--env-kwargs", '{"episode_steps": 10}', "--no-progress", "--no-tensorboard"]


def test_help_lists_every_option_with_default(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for option in ["--algo", "--seed", "--total-steps", "--out", "--resume", "--latent-dim", "--beta1",
                   "--gamma", "--filter-within-episode"]:
        assert option in text
    assert "default" in text and "(default: None)" not in text


@pytest.mark.parametrize("command", ["train", "plot", "evaluate", "config", "envs", "sweep", "report"])
def test_help_prints_its_text_as_written(command, capsys):
    # argparse %-formats option help but prints a description verbatim: an escaped "%%" shows.
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "%%" not in capsys.readouterr().out


def test_config_help_and_unknown_environment(capsys):
    with pytest.raises(SystemExit):
        main(["config", "--help"])
    assert "--algo" in capsys.readouterr().out
    assert main(["config", "lilac/Nope-v0"]) == 2
    assert "unknown environment" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["train", "lilac/Nope-v0"], "unknown environment"),
    (["train", "lilac/PointReach-v0", "--algo", "dqn"], "unknown algorithm"),
    (["train", "lilac/PointReach-v0", "--total-steps", "-3"], "positive"),
    (["train", "lilac/PointReach-v0", "--algo", "sac", "--latent-dim", "4"], "does not apply"),
    (["train", "lilac/PointReach-v0", "--gamma", "high"], "expects float"),
    (["train", "lilac/PointReach-v0", "--env-kwargs", '{"rate": -1}'], "rate"),
    (["train", "lilac/PointReach-v0", "--env-kwargs", '{"schedule": {"kind": "walk"}}'],
     "schedule kind must be one of"),
    (["train", "lilac/PointReach-v0", "--hidden", "5"], "hidden must be a non-empty list"),
    (["train", "lilac/PointReach-v0", "--hidden", "[0]"], "hidden must be a non-empty list"),
    (["train", "lilac/PointReach-v0", "--batch-size", "0"], "batch_size must be a positive"),
    (["train", "lilac/PointReach-v0", "--gamma", "nan"], "gamma must be a number between 0 and 1"),
    (["train", "lilac/PointReach-v0", "--updates-per-step", "-1"], "updates_per_step must be a non-negative"),
    (["train", "CartPole-v1"], "Box of one dimension"),
])
def test_bad_arguments_get_one_line_errors(tmp_path, capsys, args, message):
    code = main(args + ["--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = main(["train", "lilac/PointReach-v0", "--out", str(blocker / "run"), *TINY])
    assert code == 2 and "cannot write" in capsys.readouterr().err


def test_train_existing_resume_and_plot(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "40", "--out", str(out),
                 *TINY]) == 0
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "40", "--out", str(out),
                 *TINY]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "60", "--out", str(out),
                 "--resume", *TINY]) == 0
    assert (out / "episodes.csv").read_text().count("\n") == 1 + 6
    # A resume needs no hyperparameter repeated; one given must agree with the run's.
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "70", "--out", str(out),
                 "--resume", "--no-progress", "--no-tensorboard"]) == 0
    assert (out / "episodes.csv").read_text().count("\n") == 1 + 7
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "80", "--out", str(out),
                 "--resume", "--batch-size", "16", "--no-progress", "--no-tensorboard"]) == 2
    assert "batch_size: 8 -> 16" in capsys.readouterr().err
    png = tmp_path / "curves.png"
    assert main(["plot", str(tmp_path), "-o", str(png)]) == 0
    assert png.stat().st_size > 1000


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "lilac.cli", "envs"], capture_output=True, text=True,
                            check=True)
    assert "lilac/SawyerReach-v0" in result.stdout


def test_parser_builds():
    assert build_parser().prog == "lilac"


def test_a_schedule_spec_from_the_command_line_drives_the_run_and_is_saved(tmp_path):
    import csv
    import json

    out = tmp_path / "run"
    spec = {"kind": "markov_jumps", "modes": [{"goal": [0.1, 0.0, 0.2]}, {"goal": [-0.1, 0.0, 0.2]}],
            "stay_probability": 0.5}
    args = [a if a != '{"episode_steps": 10}' else json.dumps({"episode_steps": 10, "schedule": spec})
            for a in TINY]
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "200", "--out", str(out),
                 *args]) == 0
    assert json.loads((out / "config.json").read_text())["env_kwargs"]["schedule"] == spec
    with open(out / "episodes.csv", newline="") as handle:
        goals = [float(row["task_goal_0"]) for row in csv.DictReader(handle)]
    assert len(goals) == 20 and set(goals) == {0.1, -0.1}
    assert main(["train", "lilac/PointReach-v0", "--algo", "sac", "--total-steps", "220", "--out", str(out),
                 "--resume", "--no-progress", "--no-tensorboard"]) == 0
