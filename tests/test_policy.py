"""lilac.load: a trained agent in a loop of one's own, acting as `lilac evaluate` does."""

import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import lilac
from lilac.checkpoint import CHECKPOINT_NAME, read_checkpoint, write_checkpoint
from lilac.evaluate import EvaluationSpec, evaluate
from lilac.runconfig import RunError
from lilac.train import train
from tests.runs import point_reach_spec, tiny_overrides


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("policy")
    return {algo: train(point_reach_spec(folder, algo, algo, tiny_overrides(algo)))
            for algo in ("lilac", "sac")}


def play(agent, env, episodes, hand_over=False):
    returns = []
    for _ in range(episodes):
        obs, info = env.reset()
        agent.start_episode(obs, info)
        steps, done = [], False
        while not done:
            action, state = agent.predict(obs)
            assert state is None and agent.action_space.contains(action)
            next_obs, reward, terminated, truncated, info = env.step(action)
            if not hand_over:
                agent.observe(obs, action, reward, next_obs, terminated, truncated, info)
            steps.append((obs, action, reward, next_obs, terminated, truncated))
            obs, done = next_obs, terminated or truncated
        fields = ("obs", "action", "reward", "next_obs", "terminated", "truncated")
        agent.end_episode({name: np.array([s[k] for s in steps]) for k, name in enumerate(fields)}
                          if hand_over else None)
        returns.append(sum(s[2] for s in steps))
    return returns


@pytest.mark.parametrize("algo", ["lilac", "sac"])
def test_a_loaded_agent_plays_the_returns_lilac_evaluate_plays(trained, algo):
    agent = lilac.load(trained[algo])
    first = agent.episode
    returns = play(agent, agent.make_env(), 4)
    assert agent.episode == first + 4
    assert returns == pytest.approx([row["return"] for row in evaluate(EvaluationSpec(trained[algo], 4))])


def test_an_episode_handed_over_whole_carries_the_prior_as_one_observed_step_by_step(trained):
    stepped, handed = lilac.load(trained["lilac"]), lilac.load(trained["lilac"])
    assert play(stepped, stepped.make_env(), 3) == play(handed, handed.make_env(), 3, hand_over=True)
    torch.testing.assert_close(stepped.agent.prior_state, handed.agent.prior_state)


def test_misuse_and_foreign_runs_get_one_line_errors(trained, tmp_path):
    agent = lilac.load(trained["lilac"])
    with pytest.raises(RunError, match=r"predict\(\) outside an episode"):
        agent.predict(np.zeros(3, np.float32))
    with pytest.raises(RunError, match=r"observation of shape \(5,\)"):
        agent.start_episode(np.zeros(5, np.float32))
    with pytest.raises(RunError, match="observation space .* is not the run's"):
        agent.check_env(gym.make("Pendulum-v1"))
    agent.check_env(agent.make_env())
    agent.start_episode(np.zeros(3, np.float32))
    with pytest.raises(RunError, match="missing \\['truncated'\\]"):
        agent.end_episode({"obs": [], "action": [], "reward": [], "next_obs": [], "terminated": []})
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RunError, match="not a run folder with a checkpoint"):
        lilac.load(empty)
    newer = tmp_path / "newer"
    shutil.copytree(trained["sac"], newer)
    state = read_checkpoint(newer / CHECKPOINT_NAME)
    write_checkpoint(newer / CHECKPOINT_NAME, {**state, "format": state["format"] + 1})
    with pytest.raises(RunError, match="written by a newer lilac"):
        lilac.load(newer)
