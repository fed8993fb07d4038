"""`lilac evaluate`: a run's coming episodes, played from its checkpoint without learning."""

import dataclasses
import hashlib
import shutil

import pytest

from lilac.cli import main
from lilac.evaluate import EvaluationSpec, evaluate
from lilac.presets import ALGORITHMS
from lilac.train import RunError, train
from tests.runs import point_reach_spec, rows, tiny_overrides

EPISODE_STEPS = 25  # point_reach_spec's episodes


def folder_digest(folder):
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(folder)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def refuse_to_learn(monkeypatch):
    """Any gradient step during the evaluation fails the test."""
    def update(self, *args, **kwargs):
        raise AssertionError("evaluation took a gradient step")

    for spec in ALGORITHMS.values():
        monkeypatch.setattr(spec.agent, "update", update)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_evaluation_plays_the_coming_episodes_and_leaves_the_run_alone(tmp_path, monkeypatch, algo):
    spec = point_reach_spec(tmp_path, algo, "run", tiny_overrides(algo))
    train(spec)
    lived, before = rows(spec.out), folder_digest(spec.out)
    # The same run trained three episodes further: the lifetime it would have lived next.
    continued = dataclasses.replace(spec, out=tmp_path / "continued", total_steps=spec.total_steps + 3 * EPISODE_STEPS)
    shutil.copytree(spec.out, continued.out)
    train(continued, resume=True)
    coming = rows(continued.out)[len(lived):]

    refuse_to_learn(monkeypatch)
    played = evaluate(EvaluationSpec(run=spec.out, episodes=3))
    assert [r["episode"] for r in played] == [len(lived) + k for k in (1, 2, 3)]
    for row, expected in zip(played, coming):
        assert row["length"] == EPISODE_STEPS
        for column in (c for c in expected if c.startswith("task_")):
            assert float(row[column]) == pytest.approx(float(expected[column]))
    if algo == "lilac":
        # The first coming episode's latent comes from the restored prior and posterior, as in training.
        for column in (c for c in coming[0] if c.startswith("prior_mean_")):
            assert played[0][column] == pytest.approx(float(coming[0][column]), abs=1e-6)
    assert folder_digest(spec.out) == before
    # A checkpoint always evaluates the same; sampled actions change the returns, not the tasks.
    assert evaluate(EvaluationSpec(run=spec.out, episodes=3)) == played
    sampled = evaluate(EvaluationSpec(run=spec.out, episodes=3, stochastic=True))
    assert [r["task_index"] for r in sampled] == [r["task_index"] for r in played]
    assert [r["return"] for r in sampled] != [r["return"] for r in played]


def test_video_shows_the_first_episodes(tmp_path):
    from PIL import Image

    spec = point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"))
    train(spec)
    video = tmp_path / "videos" / "eval.gif"
    evaluate(EvaluationSpec(run=spec.out, episodes=2, video=video, video_episodes=2))
    with Image.open(video) as gif:
        # Two episodes of 25 steps, each state rendered (identical consecutive frames may merge).
        assert 2 < gif.n_frames <= 2 * (EPISODE_STEPS + 1)
        assert gif.size == (512, 256)   # PointReach's top view beside its side view


def test_cli_evaluate_writes_the_episodes(tmp_path, capsys):
    spec = point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"))
    train(spec)
    out = tmp_path / "eval.csv"
    assert main(["evaluate", str(spec.out), "--episodes", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "mean return" in printed and out.read_text().splitlines()[0].startswith("episode,task_index,return")
    assert len(out.read_text().splitlines()) == 3


@pytest.mark.parametrize("args, message", [
    (["--episodes", "0"], "episodes must be a positive integer"),
    (["--video", "eval.mp4"], "must end in .gif"),
    (["--episodes", "2", "--video-episodes", "3"], "video episodes"),
])
def test_cli_evaluate_refuses_bad_arguments(tmp_path, capsys, args, message):
    spec = point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"), total_steps=50)
    train(spec)
    assert main(["evaluate", str(spec.out), *args]) == 2
    error = capsys.readouterr().err
    assert message in error and len(error.strip().splitlines()) == 1


def test_evaluate_refuses_a_folder_without_a_checkpoint(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nothing")]) == 2
    assert "not a run folder with a checkpoint" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match="missing config.json, checkpoint.pt, episodes.csv"):
        evaluate(EvaluationSpec(run=tmp_path / "empty"))
