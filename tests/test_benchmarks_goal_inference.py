"""benchmarks/goal_inference.py: offline fits of inference networks on a run's stored episodes."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from lilac.agents.replay import EpisodeReplay
from lilac.train import train
from tests.runs import point_reach_spec, tiny_overrides

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import goal_inference  # noqa: E402
from goal_inference import GoalInferenceVariant, evaluate_run, held_out_goal_error  # noqa: E402

METRICS = ("goal_error", "goal_error_train", "decoder_reward_error", "decoder_reward_error_off_path")


def tiny(**fields) -> GoalInferenceVariant:
    """A variant of the tiny run's sizes."""
    return GoalInferenceVariant(**{"encoder_hidden": [8], "decoder_hidden": [8], "latent_dim": 3,
                                   "context_steps": 8, "episodes_per_step": 4, **fields})


@pytest.fixture(scope="module")
def lilac_run(tmp_path_factory):
    """A finished tiny LILAC run on PointReach (25-step episodes, a drifting 2-D goal): 24 episodes."""
    spec = point_reach_spec(tmp_path_factory.mktemp("goal-inference"), "lilac", "run",
                            tiny_overrides("lilac"), total_steps=600)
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


@pytest.mark.parametrize("text, named", [
    ("{", "JSON object"), ('{"widht": 3}', "widht"), ("[1, 2]", "[1, 2]"),
    ('{"objective": "oracle"}', "'oracle'"),
    ('{"objective": "true_goal", "supervised_warm_start": true}', "'true_goal'"),
    ('{"scored_episode_offset": -1}', "-1"),
    ('{"pool": "max"}', "'max'"), ('{"encoder_hidden": []}', "encoder_hidden"),
    ('{"episodes_per_step": 0}', "episodes_per_step"),
    ('{"context_steps": 2.5}', "2.5"), ('{"kl_weight": -1}', "kl_weight")])
def test_bad_variants_are_refused_with_what_was_wrong(text, named):
    with pytest.raises(SystemExit, match=named.replace("[", r"\[").replace("]", r"\]")):
        GoalInferenceVariant.from_json(text)


def test_every_objective_fits_and_reports_its_errors(lilac_run):
    variants = [tiny(name=o, objective=o) for o in goal_inference.OBJECTIVES]
    variants += [tiny(name=name, **extra) for name, extra in (
        ("warm", {"supervised_warm_start": True}), ("next", {"scored_episode_offset": 1}),
        ("autoencoder", {"kl_weight": 0.0, "sample_latent": False}),
        ("reward-only", {"decode_state": False}))]
    result = evaluate_run(lilac_run, variants, steps=20, seed=0)
    assert result["episodes"] == 24 and result["held_out"] == 6
    fitted = {v["name"]: v for v in result["variants"]}
    for name in ("elbo", "warm", "next", "autoencoder", "reward-only"):
        assert set(fitted[name]) >= set(METRICS), name
    assert "decoder_reward_error" not in fitted["supervised"] and "goal_error" in fitted["supervised"]
    assert "goal_error" not in fitted["true_goal"] and "decoder_reward_error_off_path" in fitted["true_goal"]
    # The objectives other than the ELBO's have a latent of the goal's size, whatever latent_dim says.
    assert (fitted["elbo"]["latent_dim"], fitted["supervised"]["latent_dim"],
            fitted["true_goal"]["latent_dim"]) == (3, 2, 2)
    values = [v[k] for v in fitted.values() for k in METRICS if k in v]
    assert values and all(math.isfinite(x) and x >= 0 for x in values)
    assert result["goal_error_of_the_mean_goal"] > 0


def test_the_flags_change_the_fit(lilac_run):
    variants = [tiny(name="base"), tiny(name="autoencoder", kl_weight=0.0, sample_latent=False),
                tiny(name="reward-only", decode_state=False), tiny(name="warm", supervised_warm_start=True),
                tiny(name="next", scored_episode_offset=1)]
    errors = [v["goal_error"] for v in evaluate_run(lilac_run, variants, steps=20, seed=0)["variants"]]
    assert len(set(errors)) == len(errors)


def test_the_supervised_fit_learns_the_goal(lilac_run):
    result = evaluate_run(lilac_run, [tiny(objective="supervised", encoder_hidden=[32], lr=3e-3)],
                          steps=1500, seed=0)
    assert result["variants"][0]["goal_error_train"] < 0.5 * result["goal_error_of_the_mean_goal"]


@pytest.mark.parametrize("variant", [tiny(), tiny(scored_episode_offset=2), tiny(supervised_warm_start=True),
                                     tiny(objective="true_goal")])
def test_no_held_out_episode_is_ever_read_in_fitting(lilac_run, monkeypatch, variant):
    read: list[int] = []
    gather = EpisodeReplay.gather_episodes

    def spy(self, positions, steps=None, generator=None):
        if steps is not None:       # draws of context steps are the fit's; whole episodes are the measures'
            read.extend(positions)
        return gather(self, positions, steps, generator)

    monkeypatch.setattr(EpisodeReplay, "gather_episodes", spy)
    evaluate_run(lilac_run, [variant], steps=15, seed=5)
    _, held_out = goal_inference.split(24, 5)
    assert read and not set(read) & set(held_out.tolist())


def test_same_seed_same_fit_and_the_run_folder_untouched(lilac_run):
    before = {p: p.read_bytes() for p in lilac_run.rglob("*") if p.is_file()}

    def fitted():
        result = evaluate_run(lilac_run, [tiny()], steps=10, seed=4)
        for variant in result["variants"]:
            del variant["cpu_s"]
        return json.dumps(result)

    assert fitted() == fitted()
    assert {p: p.read_bytes() for p in lilac_run.rglob("*") if p.is_file()} == before


def test_an_offset_past_every_training_episode_is_refused(lilac_run):
    with pytest.raises(SystemExit, match="1000 places later"):
        evaluate_run(lilac_run, [tiny(scored_episode_offset=1000)], steps=5, seed=0)


def test_a_warm_start_needs_a_latent_as_large_as_the_goal(lilac_run):
    with pytest.raises(SystemExit, match="latent_dim 1 is too small"):
        evaluate_run(lilac_run, [tiny(latent_dim=1, supervised_warm_start=True)], steps=5, seed=0)


def test_too_few_episodes_to_hold_a_quarter_out_are_refused():
    with pytest.raises(SystemExit, match="stores 5 episodes"):
        goal_inference.split(5, 0)
