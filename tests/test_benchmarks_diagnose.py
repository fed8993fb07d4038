"""benchmarks/diagnose_lilac.py: the analyses it reads from a run's episodes.csv and replay."""

import csv
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from lilac.agents.lilac import LILACAgent, LILACConfig, transition_rows
from lilac.agents.replay import EpisodeBatch
from lilac.train import train
from tests.runs import point_reach_spec, tiny_overrides

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import diagnose_lilac


def lifetime_rows(episodes: int, seed: int = 0) -> list[dict[str, str]]:
    """Rows whose posterior is a linear image of the goal in the first half of training and noise
    in the second, and whose prior predicts the posterior throughout."""
    rng = np.random.default_rng(seed)
    goals = rng.uniform(-1, 1, (episodes, 2))
    mixing = rng.normal(size=(2, 3))
    posterior = np.where(np.arange(episodes)[:, None] < episodes // 2, goals @ mixing,
                         rng.normal(size=(episodes, 3)))
    prior = posterior + 0.01 * rng.normal(size=posterior.shape)
    rows = []
    for i in range(episodes):
        row = {"episode": str(i + 1), "return": str(-float(i)), "task_index": str(i + 1),
               "task_goal_0": str(goals[i, 0]), "task_goal_1": str(goals[i, 1]), "task_goal_2": "0.2"}
        row.update({f"prior_mean_{k}": str(prior[i, k]) for k in range(3)})
        row.update({f"posterior_mean_{k}": str(posterior[i, k]) for k in range(3)})
        rows.append(row)
    return rows


def test_phases_tell_a_posterior_that_stopped_carrying_the_task():
    phases = diagnose_lilac.prior_r2_by_phase(lifetime_rows(80), 2)
    assert [(p["first_episode"], p["last_episode"]) for p in phases] == [(1, 40), (41, 80)]
    early, late = phases
    assert early["posterior_task_probe_r2"] > 0.99 and early["prior_task_probe_r2"] > 0.99
    assert late["posterior_task_probe_r2"] < 0.2 and late["prior_task_probe_r2"] < 0.2
    # The prior keeps predicting the posterior in both: only the probes see the loss of the task.
    assert early["prior_r2"] > 0.99 and late["prior_r2"] > 0.99
    assert early["mean_return"] == -np.arange(40).mean()


def test_cross_validated_probe_scores_out_of_fold_predictions():
    rng = np.random.default_rng(1)
    features = rng.normal(size=(30, 4))
    targets = features @ rng.normal(size=(4, 2)) + 3.0
    assert diagnose_lilac.cross_validated_linear_r2(features, targets) > 0.999
    # Noise it cannot fit in-sample is scored below zero out of fold, as a held-out probe must be.
    assert diagnose_lilac.cross_validated_linear_r2(rng.normal(size=(30, 4)), targets) < 0.0


def test_a_phase_whose_task_stands_still_has_no_probe():
    rows = lifetime_rows(80)
    for row in rows[:40]:
        row["task_goal_0"], row["task_goal_1"] = "0.1", "0.1"
    still, moving = diagnose_lilac.prior_r2_by_phase(rows, 2)
    assert still["posterior_task_probe_r2"] is None and still["prior_task_probe_r2"] is None
    assert moving["posterior_task_probe_r2"] is not None


def test_log_only_reads_a_folder_with_no_checkpoint(tmp_path, monkeypatch, capsys):
    """A committed run (its episodes.csv alone) gets the phase-by-phase probes, as JSON and one line."""
    rows = lifetime_rows(80)
    run = tmp_path / "committed"
    run.mkdir()
    with open(run / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "phases.json"
    monkeypatch.setattr(sys, "argv", ["diagnose_lilac.py", str(run), "--log-only", "--phases", "2",
                                      "--out", str(out)])
    diagnose_lilac.main()
    (result,) = json.loads(out.read_text())
    assert result["prior_r2_by_phase"] == diagnose_lilac.prior_r2_by_phase(rows, 2)
    assert set(result) == {"run", "prior_r2_by_phase"}
    assert "episodes 41-80: return -59.50" in capsys.readouterr().out


def constant_decoder_batch():
    """An agent whose decoder predicts the running mean reward whatever z, and a batch of three
    episodes whose last step is padding."""
    space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    agent = LILACAgent(space, space, LILACConfig(hidden=[8], latent_dim=2, encoder_hidden=[4],
                                                 decoder_hidden=[4], prior_hidden=4), 0)
    obs, next_obs = torch.randn(3, 4, 2), torch.randn(3, 4, 2)
    action, reward = torch.rand(3, 4, 2), torch.randn(3, 4)
    mask = torch.ones(3, 4)
    mask[2, 3] = 0.0
    reward[2, 3] = 1e6  # padding: must count for nothing
    transitions, targets = transition_rows(obs, action, reward, next_obs)
    agent.scales.update(transitions[mask.bool()], targets[mask.bool()])
    # A decoder that predicts 0 standardised units predicts the running mean of the reward, whatever z.
    torch.nn.init.zeros_(agent.decoder.net[-1].weight)
    torch.nn.init.zeros_(agent.decoder.net[-1].bias)
    batch = EpisodeBatch(obs=obs, action=action, reward=reward, next_obs=next_obs,
                         terminated=torch.zeros(3, 4), mask=mask, lengths=mask.sum(1), extras={})
    means = torch.as_tensor(np.random.default_rng(0).normal(size=(3, 2)), dtype=torch.float32)
    return agent, batch, transitions, means


def test_decoder_reward_error_is_in_reward_units_over_valid_steps():
    agent, batch, transitions, means = constant_decoder_batch()
    reward, mask = batch.reward, batch.mask
    errors = diagnose_lilac.decoder_reward_errors(agent.decoder, agent.scales, batch, transitions, means)
    expected = float((reward[mask.bool()] - agent.scales.targets.mean[-1]).abs().mean())
    assert errors["own_posterior"] == pytest.approx(expected, rel=1e-5)
    assert errors["other_episode"] == pytest.approx(expected, rel=1e-5)
    # The next episode's latent is scored on the episodes that have one: the first two.
    first_two = float((reward[:2] - agent.scales.targets.mean[-1]).abs().mean())
    assert errors["next_episode"] == pytest.approx(first_two, rel=1e-5)


def test_off_path_error_scores_another_episodes_states_against_the_own_goal():
    agent, batch, transitions, means = constant_decoder_batch()
    goals = np.array([[0.5, 0.0], [0.0, 0.5], [-0.5, -0.5]])
    centre = float(agent.scales.targets.mean[-1])
    # With three episodes the partner is one away: episode e is scored on episode e - 1's states.
    errors = []
    for e in range(3):
        states = batch.next_obs[e - 1][batch.mask[e - 1].bool()].numpy()
        errors += list(np.abs(centre + np.linalg.norm(states - goals[e], axis=1)))
    assert diagnose_lilac.decoder_off_path_error(agent.decoder, agent.scales, batch, transitions, means,
                                                 goals) == pytest.approx(np.mean(errors), rel=1e-5)


def test_a_last_row_still_being_written_is_left_out(tmp_path):
    (tmp_path / "episodes.csv").write_text("episode,return,task_index\n1,-3.0,1\n2,-2.5,2\n3,-2")
    assert [row["episode"] for row in diagnose_lilac.read_rows(tmp_path)] == ["1", "2"]


def test_an_open_world_run_is_refused_not_played_forever(tmp_path):
    spec = point_reach_spec(tmp_path, "lilac", "run", tiny_overrides("lilac"), env_id="lilac/OpenWorld-v0",
                            env_kwargs={}, total_steps=200)
    train(spec)
    with pytest.raises(SystemExit, match="never ends one"):
        diagnose_lilac.load_run(spec.out, tmp_path / "scratch")
