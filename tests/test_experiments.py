"""Experiment files: the shipped grids parse, and every kind of mistake is refused naming the key."""

from pathlib import Path

import pytest

from lilac.experiments import ExperimentError, load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[1]


def grid(**changes):
    data = {"seeds": [0, 1], "default_scale": "quick",
            "environments": {"reach": {"id": "lilac/PointReach-v0", "kwargs": {"episode_steps": 25},
                                       "steps": {"quick": 300, "paper": 1000}}},
            "methods": {"sac": {"algo": "sac", "overrides": {"hidden": [16, 16]}},
                        "ppo": {"algo": "ppo", "steps": {"quick": 600, "paper": 5000}}}}
    data.update(changes)
    return data


def test_figure4_is_the_papers_grid():
    experiment = load_experiment(ROOT / "experiments/figure4.toml")
    cells = experiment.cells("quick")
    assert len(cells) == 5 * 5 * 3
    assert {c.environment for c in cells} == {"SawyerReaching", "HalfCheetahVel", "HalfCheetahWindVel",
                                              "MinitaurMass", "OpenWorld"}
    assert {c.algo for c in cells} == {"lilac", "sac", "oracle", "slac", "ppo"}
    assert min(c.total_steps for c in cells) >= 30_000
    assert {c.total_steps for c in experiment.cells("paper") if c.algo == "ppo"} == {10_000_000}


def test_figure5_sweeps_the_rate_on_sawyer():
    cells = load_experiment(ROOT / "experiments/figure5.toml").cells()
    assert {c.env_kwargs["rate"] for c in cells} == {0.0, 0.2, 0.4, 0.6, 0.8}
    assert {c.algo for c in cells} == {"lilac", "sac"} and {c.seed for c in cells} == {0, 1, 2}


def test_cells_folders_and_commands():
    experiment = parse_experiment(grid())
    cells = experiment.cells()
    assert [c.key for c in cells] == ["reach/sac/s0", "reach/sac/s1", "reach/ppo/s0", "reach/ppo/s1"]
    assert [c.total_steps for c in cells] == [300, 300, 600, 600]
    assert cells[0].folder(Path("out")) == Path("out/reach/sac/s0")
    assert cells[0].command(Path("out")) == ("lilac train lilac/PointReach-v0 --algo sac --seed 0 "
                                             "--total-steps 300 --out out/reach/sac/s0 "
                                             "--env-kwargs '{\"episode_steps\": 25}' --hidden '[16, 16]'")
    assert [c.total_steps for c in experiment.cells("paper")] == [1000, 1000, 5000, 5000]


@pytest.mark.parametrize("change, message", [
    ({"budget": 3}, "unknown key 'budget'"),
    ({"seeds": [0, 0]}, "seeds must be"),
    ({"seeds": [0.5]}, "seeds must be"),
    ({"default_scale": "huge"}, "default_scale 'huge'"),
    ({"methods": {"x": {"algo": "dqn"}}}, "unknown algorithm 'dqn' in methods.x.algo"),
    ({"methods": {"x": {"algo": "sac", "overrides": {"hiden": [4]}}}}, "unknown hyperparameter(s) ['hiden']"),
    ({"methods": {"x": {"algo": "sac", "overrides": {"batch_size": 0}}}},
     "batch_size must be a positive number"),
    ({"methods": {"x": {"algo": "sac", "learning_rate": 1}}}, "unknown key 'learning_rate' in methods.x"),
    ({"methods": {"x": {"algo": "sac", "steps": {"quick": 10}}}}, "every budget must give each scale"),
    ({"methods": {"x": {"algo": "sac", "environments": ["moon"]}}}, "names 'moon'"),
    ({"methods": {"a/b": {"algo": "sac"}}}, "method name 'a/b'"),
    ({"environments": {"r": {"id": "lilac/Nope-v0", "steps": {"quick": 1}}}},
     "unknown environment 'lilac/Nope-v0'"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "kwargs": {"speed": 1}, "steps": {"quick": 1}}}},
     "environments.r.kwargs: lilac/PointReach-v0 got unknown keyword argument(s) ['speed']"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": -1}}}},
     "must be a positive whole number"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0"}}}, "lacks 'steps'"),
    ({"environments": {"r": {"id": 5, "steps": {"quick": 1}}}}, "environments.r.id must be a registered"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "steps": {}}}}, "steps names no scale"),
    ({"environments": {"r": {"id": "CartPole-v1", "steps": {"quick": 1, "paper": 2}}}}, "space Discrete(2)"),
    ({"environments": {"r": {"id": "Pendulum-v1", "steps": {"quick": 1, "paper": 2}}},
      "methods": {"o": {"algo": "oracle"}}}, "the oracle needs an environment that takes oracle=True"),
    ({"methods": {"x": {"algo": ["sac"]}}}, "unknown algorithm ['sac']"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": 1, "paper": 2},
                             "overrides": {"hiden": [4]}}}},
     "environments.r.overrides names hyperparameters no algorithm has: ['hiden']"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": 1, "paper": 2},
                             "overrides": {"batch_size": 0}}}},
     "methods.sac.overrides (with environments.r.overrides and methods.sac.overrides_by_environment) on r: "
     "batch_size must be a positive"),
    ({"environments": {"r": {"id": "lilac/PointReach-v0", "steps": {"quick": 1, "paper": 2},
                             "overrides": 3}}},
     "environments.r.overrides must be a table"),
    ({"methods": {"x": {"algo": "sac", "overrides_by_environment": {"moon": {"hidden": [4]}}}}},
     "methods.x.overrides_by_environment names 'moon', which is not one of the environments the method"),
    ({"methods": {"x": {"algo": "sac", "overrides_by_environment": {"reach": [4]}}}},
     "methods.x.overrides_by_environment.reach must be a table"),
    ({"methods": {"x": {"algo": "sac", "overrides_by_environment": {"reach": {"hiden": [4]}}}}},
     "unknown hyperparameter(s) ['hiden']"),
    ({"seeds": [[0]]}, "seeds must be"),
    ({"default_scale": ["quick"]}, "default_scale ['quick']"),
])
def test_mistakes_are_refused_naming_the_key(change, message):
    with pytest.raises(ExperimentError) as error:
        parse_experiment(grid(**change))
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_environment_overrides_apply_to_every_method_under_its_own():
    cells = parse_experiment(grid(environments={"reach": {
        "id": "lilac/PointReach-v0", "steps": {"quick": 300, "paper": 1000},
        "overrides": {"hidden": [8, 8], "batch_size": 32}}})).cells()
    assert {c.method: dict(c.overrides) for c in cells} == {"sac": {"hidden": [16, 16], "batch_size": 32},
                                                            "ppo": {"hidden": [8, 8], "batch_size": 32}}
    # An algorithm without a field (PPO has no random phase) runs without it, as with Appendix B's entries.
    cells = parse_experiment(grid(environments={"reach": {
        "id": "lilac/PointReach-v0", "steps": {"quick": 300, "paper": 1000},
        "overrides": {"random_steps": 100, "encoder_pool": "mean"}}})).cells()
    assert {c.method: dict(c.overrides) for c in cells} == {"sac": {"random_steps": 100, "hidden": [16, 16]},
                                                            "ppo": {}}


def test_a_methods_overrides_by_environment_apply_on_that_environment_alone():
    environments = {name: {"id": "lilac/PointReach-v0", "steps": {"quick": 300, "paper": 1000},
                           "overrides": {"batch_size": 32}} for name in ("near", "far")}
    methods = {"sac": {"algo": "sac", "overrides": {"hidden": [16, 16]},
                       "overrides_by_environment": {"far": {"hidden": [8], "batch_size": 64}}}}
    cells = parse_experiment(grid(environments=environments, methods=methods)).cells()
    assert {c.environment: dict(c.overrides) for c in cells} == {
        "near": {"hidden": [16, 16], "batch_size": 32}, "far": {"hidden": [8], "batch_size": 64}}
    assert cells[-1].command(Path("out")).endswith("--out out/far/sac/s1 --batch-size 64 --hidden '[8]'")


def test_unknown_scale_and_unreadable_files(tmp_path):
    with pytest.raises(ExperimentError, match="unknown scale 'huge'"):
        parse_experiment(grid()).cells("huge")
    with pytest.raises(ExperimentError, match="no such experiment file"):
        load_experiment(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seeds = [0,\n")
    with pytest.raises(ExperimentError, match="is not valid TOML"):
        load_experiment(bad)


def test_a_users_environment_enters_a_grid_by_its_imports():
    experiment = parse_experiment(grid(environments={"drift": {
        "id": "custom/Drift-v0", "imports": ["tests.custom_envs"], "kwargs": {"endless": True},
        "segment_steps": 20, "steps": {"quick": 100, "paper": 1000}}}))
    cell = experiment.cells()[0]
    assert cell.imports == ("tests.custom_envs",) and cell.segment_steps == 20
    assert "--import tests.custom_envs --segment-steps 20" in cell.command(Path("out"))
    with pytest.raises(ExperimentError, match="environments.x: cannot import 'nowhere'"):
        parse_experiment(grid(environments={"x": {"id": "a/B-v0", "imports": ["nowhere"],
                                                  "steps": {"quick": 1}}}))


def test_the_candidates_grid_parses_with_its_schedules():
    cells = load_experiment(ROOT / "experiments/lilac-candidates.toml").cells("screen")
    assert len(cells) == 6 * 5 * 3 + 5 * 3  # the filter on five tasks
    walk = next(c for c in cells if c.environment == "PointReach-25-walk")
    assert walk.env_kwargs["schedule"]["step_std"]["goal"] == [0.02, 0.02, 0.0]
    assert {c.overrides["beta2"] for c in cells if c.method == "lilac-r2"} == {"constant:1"}
    filtered = [c for c in cells if c.method == "lilac-r1-filter"]
    assert {c.environment for c in filtered} == {"SawyerReaching", "HalfCheetahVel", "PointReach-25",
                                                 "PointReach-25-walk", "PointReach-25-jumps"}
    assert all(c.overrides["filter_within_episode"] and c.overrides["filter_every"] == 5 for c in filtered)
    assert {c.total_steps for c in cells if c.environment == "SawyerReaching"} == {30_000}
