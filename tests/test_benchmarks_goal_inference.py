"""benchmarks/goal_inference.py: offline fits of inference networks on a run's stored episodes."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from lilac.train import train
from tests.runs import point_reach_spec, tiny_overrides

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import goal_inference  # noqa: E402
from goal_inference import GoalInferenceVariant, evaluate_run, held_out_goal_error  # noqa: E402


@pytest.fixture(scope="module")
def lilac_run(tmp_path_factory):
    """A finished tiny LILAC run on PointReach (25-step episodes, a drifting 2-D goal)."""
    spec = point_reach_spec(tmp_path_factory.mktemp("goal-inference"), "lilac", "run", tiny_overrides("lilac"),
                            total_steps=600)
    train(spec)
    return spec.out


def test_linear_read_out_of_an_affine_image_of_the_goal_is_exact():
    goals = np.random.default_rng(0).normal(size=(40, 2))
    means = np.c_[goals @ np.array([[1.0, 2.0, 0.0], [-1.0, 0.5, 3.0]]) + 4.0]
    train_rows, test_rows = np.arange(30), np.arange(30, 40)
    errors = held_out_goal_error(means, goals, train_rows, test_rows)
    assert errors["goal_error"] < 1e-9 and errors["goal_error_train"] < 1e-9


def test_read_out_of_latents_that_carry_nothing_is_the_distance_to_the_mean_goal():
    goals = np.random.default_rng(1).normal(size=(40, 2))
    means = np.zeros((40, 3))
    train_rows, test_rows = np.arange(30), np.arange(30, 40)
    expected = np.linalg.norm(goals[test_rows] - goals[train_rows].mean(0), axis=1).mean()
    assert held_out_goal_error(means, goals, train_rows, test_rows)["goal_error"] == pytest.approx(expected)


@pytest.mark.parametrize("text, named", [("{", "JSON object"), ('{"widht": 3}', "widht"), ("[1, 2]", "[1, 2]"),
                                         ('{"objective": "oracle"}', "'oracle'"),
                                         ('{"objective": "true_goal", "supervised_warm_start": true}', "'true_goal'"),
                                         ('{"scored_episode_offset": -1}', "-1")])
def test_bad_variants_are_refused_with_what_was_wrong(text, named):
    with pytest.raises(SystemExit, match=named.replace("[", r"\[").replace("]", r"\]")):
        GoalInferenceVariant.from_json(text)


def test_every_objective_fits_and_reports_its_errors(lilac_run):
    variants = [GoalInferenceVariant(name=o, objective=o, encoder_hidden=[8], decoder_hidden=[8], latent_dim=2,
                                     context_steps=8, episodes_per_step=4) for o in goal_inference.OBJECTIVES]
    variants += [GoalInferenceVariant(name=name, encoder_hidden=[8], decoder_hidden=[8], latent_dim=3, context_steps=8,
                                      episodes_per_step=4, **extra)
                 for name, extra in (("warm", {"supervised_warm_start": True}), ("next", {"scored_episode_offset": 1}))]
    result = evaluate_run(lilac_run, variants, steps=20, seed=0)
    assert result["episodes"] == 24 and result["held_out"] == 6
    fitted = {v["name"]: v for v in result["variants"]}
    assert set(fitted["elbo"]) >= {"goal_error", "decoder_reward_error", "decoder_reward_error_off_path"}
    assert "decoder_reward_error" not in fitted["supervised"] and "goal_error" in fitted["supervised"]
    assert "goal_error" not in fitted["true_goal"] and "decoder_reward_error_off_path" in fitted["true_goal"]
    assert set(fitted["warm"]) >= {"goal_error", "decoder_reward_error"}
    assert set(fitted["next"]) >= {"goal_error", "decoder_reward_error"}
    metrics = ("goal_error", "goal_error_train", "decoder_reward_error", "decoder_reward_error_off_path")
    values = [v[k] for v in fitted.values() for k in metrics if k in v]
    assert values and all(math.isfinite(x) and x >= 0 for x in values)
    assert result["goal_error_of_the_mean_goal"] > 0


def test_same_seed_same_fit_and_the_run_folder_untouched(lilac_run, tmp_path):
    before = {p: p.read_bytes() for p in lilac_run.rglob("*") if p.is_file()}
    variant = GoalInferenceVariant(encoder_hidden=[8], decoder_hidden=[8], latent_dim=2, context_steps=8,
                                   episodes_per_step=4)
    first, second = (evaluate_run(lilac_run, [variant], steps=10, seed=4) for _ in range(2))
    assert json.dumps(first) == json.dumps(second)
    assert {p: p.read_bytes() for p in lilac_run.rglob("*") if p.is_file()} == before


def test_an_offset_past_every_training_episode_is_refused(lilac_run):
    variant = GoalInferenceVariant(encoder_hidden=[8], decoder_hidden=[8], latent_dim=2, context_steps=8,
                                   episodes_per_step=4, scored_episode_offset=1000)
    with pytest.raises(SystemExit, match="1000 places later"):
        evaluate_run(lilac_run, [variant], steps=5, seed=0)
