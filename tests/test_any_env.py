"""LILAC and the baselines on environments that are not lilac/ ones: any Gymnasium task with Box spaces,
environments from Python (factories, schedules JSON cannot hold), and DPMDPWrapper."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lilac.cli import main
from lilac.envs import DPMDPWrapper, FunctionSchedule, GaussianRandomWalk
from lilac.runconfig import RunError, RunSpec
from lilac.train import train
from tests.runs import rows, tiny_overrides

ALGOS = ("lilac", "sac", "slac", "ppo")


def tiny_cli(algo):
    arguments = []
    for name, value in tiny_overrides(algo).items():
        arguments += [f"--{name.replace('_', '-')}", json.dumps(value)]
    return arguments


@pytest.mark.parametrize("algo", ALGOS)
def test_pendulum_trains_with_every_algorithm(tmp_path, algo):
    out = tmp_path / algo
    assert main(["train", "Pendulum-v1", "--algo", algo, "--total-steps", "400", "--out", str(out),
                 "--no-progress", "--no-tensorboard", *tiny_cli(algo)]) == 0
    logged = rows(out)
    assert [r["task_index"] for r in logged] == ["1", "2"]  # no task_index in its info: the episode number
    assert not any(name.startswith("task_") and name != "task_index" for name in logged[0])


def test_import_registers_a_users_environment_and_segments_cut_an_endless_one(tmp_path, capsys):
    out = tmp_path / "drift"
    assert main(["train", "custom/Drift-v0", "--import", "tests.custom_envs", "--algo", "sac",
                 "--total-steps", "120", "--out", str(out), "--no-progress", "--no-tensorboard",
                 *tiny_cli("sac")]) == 0
    assert [r["length"] for r in rows(out)] == ["20"] * 6
    assert json.loads((out / "config.json").read_text())["imports"] == ["tests.custom_envs"]
    # Resuming needs no --import again: the run keeps its imports.
    assert main(["train", "custom/Drift-v0", "--algo", "sac", "--total-steps", "160", "--out", str(out),
                 "--resume", "--no-progress", "--no-tensorboard"]) == 0
    assert len(rows(out)) == 8
    endless = tmp_path / "endless"
    assert main(["train", "tests.custom_envs:custom/Drift-v0", "--env-kwargs", '{"endless": true}',
                 "--segment-steps", "30", "--algo", "lilac", "--total-steps", "150", "--out", str(endless),
                 "--no-progress", "--no-tensorboard", *tiny_cli("lilac")]) == 0
    assert [r["length"] for r in rows(endless)] == ["30"] * 5
    capsys.readouterr()


@pytest.mark.parametrize("env_id, space", [("CartPole-v1", "Discrete(2)"), ("custom/Pixels-v0", "(8, 8, 3)")])
def test_unsupported_spaces_are_refused_before_the_run_starts(tmp_path, capsys, env_id, space):
    code = main(["train", env_id, "--import", "tests.custom_envs", "--algo", "lilac",
                 "--out", str(tmp_path / "r")])
    message = capsys.readouterr().err
    assert code == 2 and message.count("\n") == 1
    assert space in message and "Box of one dimension" in message
    assert not (tmp_path / "r/config.json").exists()


def test_unknown_ids_and_modules_are_one_line(tmp_path, capsys):
    assert main(["train", "Nope-v9", "--out", str(tmp_path / "r")]) == 2
    assert "needs --import MODULE" in capsys.readouterr().err
    assert main(["train", "nomodule:Nope-v9", "--out", str(tmp_path / "r")]) == 2
    assert "cannot import 'nomodule'" in capsys.readouterr().err


class Wobble:
    """A user's schedule: an object JSON cannot hold."""

    def reseed(self, seed):
        self.rng = np.random.default_rng(seed)

    def task(self, index):
        return {"goal": np.array([0.1 * np.cos(0.4 * index), 0.1 * np.sin(0.4 * index), 0.2])}


def point_reach(**kwargs):
    return gym.make("lilac/PointReach-v0", episode_steps=25, **kwargs)


def other_factory(**kwargs):
    return point_reach(**kwargs)


def python_spec(tmp_path, name="run", **changes):
    spec = dict(env_id=point_reach, algo="lilac", seed=1, total_steps=250, out=tmp_path / name,
                env_kwargs={"schedule": Wobble()}, overrides=tiny_overrides("lilac"), progress=False,
                tensorboard=False)
    spec.update(changes)
    return RunSpec(**spec)


def test_a_factory_and_a_schedule_object_train_from_python_and_resume_exactly(tmp_path):
    train(python_spec(tmp_path, "whole"))
    config = json.loads((tmp_path / "whole/config.json").read_text())
    assert config["env_id"] == "tests.test_any_env:point_reach" and config["env_factory"] is True
    assert config["env_kwargs"]["schedule"].startswith("<tests.test_any_env.Wobble object")
    assert " at 0x" not in config["env_kwargs"]["schedule"]
    goals = [float(r["task_goal_0"]) for r in rows(tmp_path / "whole")]
    assert goals[:2] == pytest.approx([0.1 * np.cos(0.4), 0.1 * np.cos(0.8)])
    train(python_spec(tmp_path, "split", stop_after_episodes=4))
    train(python_spec(tmp_path, "split"), resume=True)
    assert rows(tmp_path / "split") == rows(tmp_path / "whole")


def test_a_python_run_resumes_only_with_its_factory_and_objects(tmp_path, capsys):
    train(python_spec(tmp_path, stop_after_episodes=2))
    with pytest.raises(RunError, match="trained on the environment factory "
                                       "tests.test_any_env:point_reach, not "
                                       "tests.test_any_env:other_factory"):
        train(python_spec(tmp_path, env_id=other_factory), resume=True)
    with pytest.raises(RunError, match=r"env_kwargs \['schedule'\] that JSON cannot hold"):
        train(python_spec(tmp_path, env_kwargs={}), resume=True)
    assert main(["train", "tests.test_any_env:point_reach", "--out", str(tmp_path / "run"), "--resume"]) == 2
    # the factory is found by its name, the schedule not
    assert "that JSON cannot hold" in capsys.readouterr().err


def set_gravity(env, task):
    env.g = task["g"]


def pendulum(oracle=False):
    """The README's example: Pendulum whose gravity follows a sine over the lifetime."""
    return DPMDPWrapper(gym.make("Pendulum-v1"),
                        FunctionSchedule(lambda i: {"g": 10.0 + 2.0 * np.sin(0.5 * i)}),
                        set_gravity, oracle=oracle)


def test_the_wrapper_makes_a_dp_mdp_of_pendulum():
    env = pendulum()
    obs, info = env.reset(seed=0)
    assert info["task_index"] == 1 and info["task"] == {"g": pytest.approx(10 + 2 * np.sin(0.5))}
    assert env.unwrapped.g == pytest.approx(10 + 2 * np.sin(0.5))
    env.step(env.action_space.sample())
    _, info = env.reset()
    assert info["task_index"] == 2 and env.unwrapped.g == pytest.approx(10 + 2 * np.sin(1.0))
    _, info = env.reset(options={"task_index": 7})
    assert info["task_index"] == 7 and env.unwrapped.g == pytest.approx(10 + 2 * np.sin(3.5))
    oracle = pendulum(oracle=True)
    obs, info = oracle.reset(seed=0)
    assert oracle.observation_space.shape == (4,) and obs[-1] == pytest.approx(info["task"]["g"])
    check_env(pendulum(oracle=True), skip_render_check=True)


def test_the_wrapper_keeps_a_random_lifetime_across_a_checkpoint():
    walk = GaussianRandomWalk({"g": 10.0}, {"g": 0.5}, {"g": 8.0}, {"g": 12.0})
    env = DPMDPWrapper(gym.make("Pendulum-v1"), walk, set_gravity)
    env.reset(seed=3)
    env.reset()
    state = env.lifetime_state()
    expected = [(env.reset()[0], env.unwrapped.g) for _ in range(3)]
    twin = DPMDPWrapper(gym.make("Pendulum-v1"), walk, set_gravity)
    twin.reset(seed=99)
    twin.restore_lifetime_state(state)
    for obs, g in expected:
        again, _ = twin.reset()
        assert np.array_equal(again, obs) and twin.unwrapped.g == g


@pytest.mark.parametrize("algo", ["lilac", "sac", "oracle"])
def test_lilac_sac_and_the_oracle_train_on_the_wrapper_and_resume_exactly(tmp_path, algo):
    spec = RunSpec(env_id=pendulum, algo=algo, seed=0, total_steps=1000, out=tmp_path / "whole",
                   progress=False, tensorboard=False, overrides=tiny_overrides(algo))
    train(spec)
    logged = rows(tmp_path / "whole")
    assert [float(r["task_g"]) for r in logged] == pytest.approx([10 + 2 * np.sin(0.5 * i)
                                                                  for i in range(1, 6)])
    split = RunSpec(**{**spec.__dict__, "out": tmp_path / "split", "stop_after_episodes": 3})
    train(split)
    train(RunSpec(**{**split.__dict__, "stop_after_episodes": None}), resume=True)
    assert rows(tmp_path / "split") == logged
