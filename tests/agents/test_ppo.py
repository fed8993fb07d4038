"""PPO: advantages, the clipped objective, normalisation, rollouts across episodes, determinism, resume."""

import io
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from lilac.agents.normalization import PRIOR_COUNT, RunningMeanStd
from lilac.agents.ppo import PPOAgent, PPOConfig, clipped_surrogate_loss, generalized_advantages
from lilac.checkpoint import CHECKPOINT_NAME, read_checkpoint
from lilac.presets import resolve_config
from lilac.train import train
from tests.runs import point_reach_spec, rows

SMALL = {"hidden": [16, 16], "n_steps": 64, "batch_size": 16, "n_epochs": 3}


def _space(dim, bound=1.0):
    return gym.spaces.Box(-bound, bound, shape=(dim,), dtype=np.float32)


def _agent(seed=0, obs_dim=3, action_dim=2, **overrides):
    config = PPOConfig(**{"hidden": [8], "n_steps": 64, "batch_size": 16, **overrides})
    return PPOAgent(_space(obs_dim, 10.0), _space(action_dim), config, seed)


def _step(agent, obs, reward, next_obs, terminated=False, truncated=False):
    action = agent.act(obs)
    agent.record(obs, action, reward, next_obs, terminated, truncated, {})
    return action


# -- advantages ---------------------------------------------------------------------------------
def test_gae_by_hand_across_truncation_termination_and_rollout_end():
    # Steps 0-1: an episode truncated after step 1, whose next state is worth 6 (bootstrapped).
    # Steps 2-3: an episode that terminates after step 3 (nothing follows: 0, not values[4]).
    # Step 4: a trajectory cut by the end of the rollout, its next state worth 2.
    rewards = np.array([1.0, 0.0, 2.0, 1.0, 0.0])
    values = np.array([1.0, 2.0, 0.0, 2.0, 3.0])
    bootstrap = np.array([0.0, 6.0, 0.0, 0.0, 2.0])
    ends = np.array([False, True, False, True, True])
    advantages, returns = generalized_advantages(rewards, values, bootstrap, ends, gamma=0.5, lam=0.5)
    # deltas: d4 = 0 + .5*2 - 3 = -2;  d3 = 1 + 0 - 2 = -1;  d2 = 2 + .5*2 - 0 = 3;
    #         d1 = 0 + .5*6 - 2 = 1;   d0 = 1 + .5*2 - 1 = 1.  gamma * lambda = 0.25, chained within episodes:
    # A4 = -2;  A3 = -1;  A2 = 3 + .25*(-1) = 2.75;  A1 = 1;  A0 = 1 + .25*1 = 1.25.
    np.testing.assert_allclose(advantages, [1.25, 1.0, 2.75, -1.0, -2.0])
    np.testing.assert_allclose(returns, [2.25, 3.0, 2.75, 1.0, 1.0])


def test_gae_refuses_a_rollout_whose_last_step_is_open():
    with pytest.raises(ValueError, match="last step"):
        generalized_advantages(np.zeros(2), np.zeros(2), np.zeros(2), np.array([False, False]), 0.9, 0.9)


def test_agent_bootstraps_truncation_not_termination_and_runs_through_segments():
    agent = _agent(n_steps=7, standardize_obs=False, normalize_reward=False)
    rollouts = []
    agent.update = lambda: rollouts.append({k: v.copy() for k, v in agent.rollout.data.items()})
    o = [np.full(3, float(i)) for i in range(10)]
    agent.begin_episode(o[0], {})
    _step(agent, o[0], 1.0, o[1])
    _step(agent, o[1], 2.0, o[2], truncated=True)
    truncated_value = agent.value_of(o[2])
    agent.end_episode(1)
    agent.begin_episode(o[3], {})
    _step(agent, o[3], 3.0, o[4])
    _step(agent, o[4], 4.0, o[5], terminated=True)
    agent.end_episode(2)
    # An Open World segment: the loop ends an episode without any flag; the trajectory goes on.
    agent.begin_episode(o[6], {})
    _step(agent, o[6], 5.0, o[7])
    agent.end_episode(3)
    agent.begin_episode(o[7], {})
    _step(agent, o[7], 6.0, o[8])
    last_value = agent.value_of(o[9])
    _step(agent, o[8], 7.0, o[9])
    assert len(rollouts) == 1 and agent.rollout.pos == 0
    data = rollouts[0]
    assert data["ends"].tolist() == [False, True, False, True, False, False, True]
    np.testing.assert_allclose(data["bootstrap"], [0, truncated_value, 0, 0, 0, 0, last_value], rtol=1e-6)
    assert truncated_value != 0.0
    np.testing.assert_allclose(data["reward"], [1, 2, 3, 4, 5, 6, 7])
    np.testing.assert_allclose(data["obs"][:, 0], [0, 1, 3, 4, 6, 7, 8])


def test_stored_action_is_the_raw_sample_and_the_env_gets_it_clipped():
    agent = _agent(init_log_std=3.0)
    sent = np.stack([_step(agent, np.zeros(3), 0.0, np.zeros(3)) for _ in range(20)])
    stored = agent.rollout.data["action"][:20]
    assert np.all(np.abs(sent) <= 1.0) and np.abs(stored).max() > 1.0
    np.testing.assert_array_equal(sent, np.clip(stored, -1.0, 1.0))


# -- the clipped objective ----------------------------------------------------------------------
def test_clipped_surrogate_by_hand():
    ratio = torch.tensor([1.5, 0.5, 1.1, 0.7])
    advantages = torch.tensor([1.0, 1.0, -1.0, -1.0])
    log_prob = ratio.log().requires_grad_()
    loss = clipped_surrogate_loss(log_prob, torch.zeros(4), advantages, clip_range=0.2)
    # min(rho A, clip(rho) A): min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-1.1, -1.1) = -1.1;
    # min(-0.7, -0.8) = -0.8. Mean -0.05, so the loss is 0.05.
    torch.testing.assert_close(loss, torch.tensor(0.05))
    loss.backward()
    # Where the clipped term is the minimum, no gradient; elsewhere d(-rho A / 4)/d log rho = -rho A / 4.
    torch.testing.assert_close(log_prob.grad, torch.tensor([0.0, -0.125, 0.275, 0.0]))


# -- normalisation ------------------------------------------------------------------------------
def test_running_mean_std_matches_the_pooled_statistics():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=(50, 2))
    stats = RunningMeanStd((2,))
    for sample in x:
        stats.update(sample)
    # The prior is a pseudo-sample of weight PRIOR_COUNT with mean 0 and variance 1.
    n, c = len(x), PRIOR_COUNT
    mean = x.sum(0) / (n + c)
    var = (c * 1.0 + c * mean**2 + ((x - mean) ** 2).sum(0)) / (n + c)
    np.testing.assert_allclose(stats.mean, mean, rtol=1e-10)
    np.testing.assert_allclose(stats.var, var, rtol=1e-10)
    assert stats.count == pytest.approx(n + c)


def test_observation_and_reward_normalisation_and_round_trip():
    agent = _agent(n_steps=64, gamma=0.5)
    rng = np.random.default_rng(1)
    obs = rng.normal(5.0, 3.0, size=(6, 3))
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0]
    terminated = [False, False, True, False, False]
    for t in range(5):
        _step(agent, obs[t], rewards[t], obs[t + 1], terminated=terminated[t])
    # Every acted-on observation counts once; a termination restarts the discounted return. (The
    # tolerance is for the prior pseudo-count, a 2e-5 share of five samples.)
    np.testing.assert_allclose(agent.obs_normalizer.stats.mean, obs[:5].mean(0), rtol=2e-3)
    np.testing.assert_allclose(agent.obs_normalizer.stats.var, obs[:5].var(0), rtol=2e-3)
    returns = [1.0, 2.5, 4.25, 4.0, 7.0]
    reward_stats = agent.reward_scaler.stats
    np.testing.assert_allclose(reward_stats.mean, np.mean(returns), rtol=2e-3)
    np.testing.assert_allclose(reward_stats.var, np.var(returns), rtol=2e-3)
    assert agent.reward_scaler.discounted_return == 7.0
    np.testing.assert_allclose(agent.rollout.data["reward"][4], 5.0 / np.sqrt(reward_stats.var), rtol=1e-6)
    stats = agent.obs_normalizer.stats
    expected_obs = (obs[4] - stats.mean) / np.sqrt(stats.var)
    np.testing.assert_allclose(agent.rollout.data["obs"][4], expected_obs, rtol=1e-5)

    # Through serialisation, as the loop's checkpoint does: a fresh agent continues identically.
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    buffer.seek(0)
    copy = _agent(seed=99, n_steps=64, gamma=0.5)
    copy.load_state_dict(torch.load(buffer, weights_only=False))
    for name in ("mean", "var", "count"):
        np.testing.assert_array_equal(getattr(copy.obs_normalizer.stats, name), getattr(stats, name))
        np.testing.assert_array_equal(getattr(copy.reward_scaler.stats, name), getattr(reward_stats, name))
    assert copy.reward_scaler.discounted_return == 7.0 and copy.rollout.pos == 5
    for _ in range(5, 70):      # past a full rollout, so an update runs on both
        x = rng.normal(size=3)
        np.testing.assert_array_equal(_step(agent, obs[5], 1.0, x), _step(copy, obs[5], 1.0, x))
        obs[5] = x
    assert agent.updates == copy.updates == 1
    for a, b in zip(agent.model.parameters(), copy.model.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def _array_bytes(state: Any) -> int:
    """Bytes held by the tensors and arrays of a nested state."""
    if isinstance(state, (torch.Tensor, np.ndarray)):
        return state.nbytes
    if isinstance(state, dict):
        return sum(_array_bytes(v) for v in state.values())
    if isinstance(state, (list, tuple)):
        return sum(_array_bytes(v) for v in state)
    return 0


def test_checkpoint_size_does_not_grow():
    agent = _agent(n_steps=32)

    def run(steps):
        for _ in range(steps):
            _step(agent, np.ones(3), 1.0, np.ones(3))
        state = agent.state_dict()
        buffer = io.BytesIO()
        torch.save(state, buffer)
        return _array_bytes(state), len(buffer.getvalue())

    early_arrays, early_file = run(32 + 10)
    late_arrays, late_file = run(5 * 32)           # the same position in a later rollout
    assert agent.rollout.pos == 10 and agent.updates == 6
    assert late_arrays == early_arrays
    # The file also holds pickled scalars whose encoding varies by a few bytes, and torch.save
    # aligns each record to 64 bytes, so the file size is compared with a margin.
    assert abs(late_file - early_file) <= 256


def test_updates_report_finite_metrics_and_improve_a_bandit():
    # Reward -(a - 0.5)^2 on a constant observation: the policy mean should move towards 0.5.
    torch.manual_seed(0)
    agent = _agent(obs_dim=1, action_dim=1, n_steps=64, batch_size=32, n_epochs=5, lr=1e-2)
    metrics = {}
    for episode in range(1, 11):
        agent.begin_episode(np.zeros(1), {})
        for _ in range(64):
            action = agent.act(np.zeros(1))
            agent.record(np.zeros(1), action, -float((action[0] - 0.5) ** 2), np.zeros(1), False, True, {})
        metrics = agent.end_episode(episode)
    assert {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"} <= set(metrics)
    assert all(np.isfinite(v) for v in metrics.values())
    with torch.no_grad():
        mean = agent.model.actor(torch.zeros(1, 1)).item()
    assert abs(mean - 0.5) < 0.2


# -- through the lifelong loop ------------------------------------------------------------------
def test_presets_give_ppo_the_paper_network_sizes():
    assert resolve_config("lilac/SawyerReach-v0", "ppo").hidden == [256, 256, 256]
    assert resolve_config("lilac/HalfCheetahVel-v0", "ppo").hidden == [256, 256]


def small_spec(tmp_path, name, **kwargs):
    return point_reach_spec(tmp_path, "ppo", name, SMALL, **kwargs)


def test_same_seed_same_rows(tmp_path):
    first = rows(train(small_spec(tmp_path, "a")))
    assert len(first) == 12
    assert first == rows(train(small_spec(tmp_path, "b")))
    assert first != rows(train(small_spec(tmp_path, "c", seed=4)))


def test_resume_mid_rollout_reproduces_uninterrupted_run(tmp_path):
    whole = rows(train(small_spec(tmp_path, "whole")))
    spec = small_spec(tmp_path, "split", stop_after_episodes=5)
    train(spec)
    # 125 steps: one update (at step 64, mid-episode) and 61 steps of the next rollout in the checkpoint.
    state = read_checkpoint(spec.out / CHECKPOINT_NAME)["agent"]
    assert state["rollout"]["pos"] == 61 and state["updates"] == 1
    spec.stop_after_episodes = 3
    train(spec, resume=True)
    spec.stop_after_episodes = None
    train(spec, resume=True)
    assert rows(spec.out) == whole
