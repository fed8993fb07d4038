"""`lilac evaluate`: a run's coming episodes, played from its checkpoint without learning."""

import copy
import dataclasses
import hashlib
import shutil

import numpy as np
import pytest
import torch

from lilac.cli import main
from lilac.evaluate import EvaluationSpec, evaluate
from lilac.presets import ALGORITHMS
from lilac.rollout import play_episode
from lilac.runconfig import RunError
from lilac.train import restore_run, train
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


#: Every algorithm on PointReach, and the never-ending Open World, whose episodes go on without a reset.
CASES = [("lilac/PointReach-v0", algo) for algo in sorted(ALGORITHMS)] + [("lilac/OpenWorld-v0", "sac")]


def trained(tmp_path, env_id, algo):
    kwargs = {} if env_id == "lilac/PointReach-v0" else {"env_id": env_id, "env_kwargs": {}}
    spec = point_reach_spec(tmp_path, algo, "run", tiny_overrides(algo), **kwargs)
    train(spec)
    return spec


@pytest.mark.parametrize("env_id, algo", CASES)
def test_evaluation_plays_the_coming_episodes_and_leaves_the_run_alone(tmp_path, monkeypatch, env_id, algo):
    spec = trained(tmp_path, env_id, algo)
    lived, before = rows(spec.out), folder_digest(spec.out)
    # The same run trained three episodes further: the lifetime it would have lived next.
    continued = dataclasses.replace(spec, out=tmp_path / "continued", total_steps=spec.total_steps + 300)
    shutil.copytree(spec.out, continued.out)
    train(dataclasses.replace(continued, stop_after_episodes=3), resume=True)
    coming = rows(continued.out)[len(lived):]

    refuse_to_learn(monkeypatch)
    played = evaluate(EvaluationSpec(run=spec.out, episodes=3))
    assert [r["episode"] for r in played] == [len(lived) + k for k in (1, 2, 3)]
    for row, expected in zip(played, coming):
        assert row["length"] == int(expected["length"])
        for column in (c for c in expected if c.startswith("task_")):
            assert float(row[column]) == pytest.approx(float(expected[column]))
    assert folder_digest(spec.out) == before
    # A checkpoint always evaluates the same.
    assert evaluate(EvaluationSpec(run=spec.out, episodes=3)) == played
    sampled = evaluate(EvaluationSpec(run=spec.out, episodes=3, stochastic=True))
    assert [r["task_index"] for r in sampled] == [r["task_index"] for r in played]
    if algo != "ppo":
        # Sampling as training does, the first coming episode is the continued run's to the last bit
        # (a continued PPO run also moves its observation statistics during the episode).
        assert sampled[0]["return"] == float(coming[0]["return"])
    if algo == "lilac":
        # The latent comes from the restored prior, and each episode's posterior is inferred anew.
        for column in (c for c in coming[0] if c.startswith("prior_mean_")):
            assert played[0][column] == pytest.approx(float(coming[0][column]), abs=1e-6)
        posterior = [c for c in coming[0] if c.startswith("posterior_mean_")]
        assert [played[0][c] for c in posterior] != [pytest.approx(float(lived[-1][c])) for c in posterior]


def flat_state(state, prefix=""):
    """A state dict as {path: value}, nested dicts and lists walked."""
    if isinstance(state, dict):
        return {k: v for key, value in state.items() for k, v in flat_state(value, f"{prefix}/{key}").items()}
    if isinstance(state, (list, tuple)):
        return {k: v for i, value in enumerate(state) for k, v in flat_state(value, f"{prefix}/{i}").items()}
    return {prefix: state.clone() if isinstance(state, torch.Tensor) else copy.deepcopy(state)}


def same(a, b):
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


#: What acting itself moves from episode to episode: the prior's running state, the history, and
#: the generator PPO's sampled actions draw from.
ACTING_STATE = ("/prior_state", "/previous_posterior", "/past_obs", "/past_actions", "/generator")


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_an_evaluation_episode_moves_nothing_but_the_acting_state(tmp_path, algo):
    spec = trained(tmp_path, "lilac/PointReach-v0", algo)
    trainer = restore_run(spec.out, tmp_path / "scratch")
    agent = trainer.agent
    before = flat_state(agent.state_dict())
    for stochastic in (False, True):
        played = play_episode(trainer.env, agent, trainer.obs, trainer.info, True,
                              lambda o, s=stochastic: agent.evaluation_action(o, not s), agent.observe)
        agent.end_evaluation_episode()
        assert played.length == EPISODE_STEPS
    after = flat_state(agent.state_dict())
    trainer.env.close()
    assert after.keys() == before.keys()
    moved = sorted(k for k in before if not same(before[k], after[k]))
    assert all(k.startswith(ACTING_STATE) for k in moved), moved
    if algo == "lilac":
        assert "/previous_posterior" in moved


def test_video_shows_the_first_episodes(tmp_path):
    from PIL import Image

    spec = trained(tmp_path, "lilac/PointReach-v0", "sac")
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
    assert "mean return" in printed and \
        out.read_text().splitlines()[0].startswith("episode,task_index,return")
    assert len(out.read_text().splitlines()) == 3


@pytest.mark.parametrize("args, message", [
    (["--episodes", "0"], "episodes must be a positive integer"),
    (["--video", "eval.mp4"], "must end in .gif"),
    (["--episodes", "2", "--video", "eval.gif", "--video-episodes", "3"], "video episodes"),
    (["--out", "{run}/episodes.csv"], "inside the run folder"),
    (["--video", "{run}/eval.gif"], "inside the run folder"),
    (["--out", "{tmp}"], "is a folder"),
])
def test_cli_evaluate_refuses_bad_arguments(tmp_path, capsys, args, message):
    spec = point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"), total_steps=50)
    train(spec)
    before = folder_digest(spec.out)
    args = [a.format(run=spec.out, tmp=tmp_path) for a in args]
    assert main(["evaluate", str(spec.out), *args]) == 2
    error = capsys.readouterr().err
    assert message in error and len(error.strip().splitlines()) == 1
    assert folder_digest(spec.out) == before


def test_evaluate_refuses_a_folder_without_a_checkpoint(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nothing")]) == 2
    assert "not a run folder with a checkpoint" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match="missing config.json, checkpoint.pt, episodes.csv"):
        evaluate(EvaluationSpec(run=tmp_path / "empty"))
