"""benchmarks/fidelity.py: its stationary HalfCheetah is HalfCheetah-v5, SB3's settings follow ours,
the within-spread rule, the monitor reader."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import fidelity  # noqa: E402
from lilac.agents.ppo import PPOConfig  # noqa: E402
from lilac.agents.sac import SACConfig  # noqa: E402


def test_stationary_half_cheetah_is_half_cheetah_v5_step_for_step():
    reference, ours = gym.make("HalfCheetah-v5"), fidelity.StationaryHalfCheetah()
    rng = np.random.default_rng(0)
    for seed in (3, None):  # a seeded reset, then the next episode's plain one
        expected, _ = reference.reset(seed=seed)
        observation, info = ours.reset(seed=seed)
        assert info["task"] == {} and info["task_index"] == (1 if seed is not None else 2)
        np.testing.assert_array_equal(observation, expected.astype(np.float32))
        for _ in range(fidelity.GYM_EPISODE_STEPS):
            action = rng.uniform(-1, 1, 6).astype(np.float32)
            expected, reward, terminated, truncated, _ = reference.step(action)
            observation, our_reward, our_terminated, our_truncated, _ = ours.step(action)
            np.testing.assert_array_equal(observation, expected.astype(np.float32))
            assert (our_reward, our_terminated, our_truncated) == (reward, terminated, truncated)
        assert truncated and not terminated
    assert set(ours.lifetime_state()) == {"np_random", "sim_rngs", "lifetime"}


def test_sb3_settings_follow_our_configs():
    sac = fidelity.sb3_sac_settings(SACConfig(random_steps=1000, learning_starts=1000))
    assert sac["learning_starts"] == 1000 and sac["ent_coef"] == "auto_0.1"
    assert (sac["train_freq"], sac["gradient_steps"]) == ([1, "episode"], -1)
    assert sac["policy_kwargs"] == {"net_arch": [256, 256]}
    with pytest.raises(ValueError, match="one learning rate"):
        fidelity.sb3_sac_settings(SACConfig(lr_actor=1e-4))
    with pytest.raises(ValueError, match="random_steps"):
        fidelity.sb3_sac_settings(SACConfig(random_steps=0))
    ppo = fidelity.sb3_ppo_settings(PPOConfig())
    assert ppo["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "vf": [256, 256]}
    assert ppo["vec_normalize"]["clip_obs"] == 10.0 and ppo["vec_normalize"]["norm_reward"]


def test_within_spread_rule():
    stats = fidelity.seed_statistics
    assert stats([1.0, 3.0]) == {"per_seed": [1.0, 3.0], "mean": 2.0, "std": 1.0}
    inside = fidelity.within_spread(stats([1.0, 3.0]), stats([2.5, 3.5]))  # |2 - 3| <= max(1, 0.5)
    assert inside == {"difference": 1.0, "tolerance": 1.0, "within_spread": True}
    assert fidelity.within_spread(stats([1.0, 1.2]), stats([2.0, 2.2]))["within_spread"] is False
    assert fidelity.within_spread(stats([1.0]), stats([1.0]))["within_spread"] is None


def test_episodes_from_monitor(tmp_path):
    path = tmp_path / "monitor.csv"
    path.write_text('#{"t_start": 0.0, "env_id": "HalfCheetah-v5"}\nr,l,t\n-1.5,1000,2.0\n3.25,1000,4.5\n')
    rows = fidelity.episodes_from_monitor(path)
    assert rows == [{"episode": 1, "env_steps": 1000, "return": -1.5, "length": 1000, "wall_time_s": 2.0},
                    {"episode": 2, "env_steps": 2000, "return": 3.25, "length": 1000, "wall_time_s": 4.5}]


def test_summary_markdown_starts_with_the_command_and_states_the_verdicts():
    stats = fidelity.seed_statistics
    results = {"sac": {"ours": {**stats([1.0, 3.0]), "episodes": [30, 30]},
                       "sb3": {**stats([2.5, 3.5]), "episodes": [30, 30]}},
               "ppo": {"ours": {**stats([1.0, 1.2]), "episodes": [30, 30]},
                       "sb3": {**stats([2.0, 2.2]), "episodes": [30, 30]}}}
    comparison = {algo: fidelity.within_spread(rows["ours"], rows["sb3"]) for algo, rows in results.items()}
    summary = {"env": "HalfCheetah-v5", "episode_steps": 1000, "seeds": [0, 1], "final_fraction": 0.1,
               "steps": {"sac": 30000, "ppo": 30000}, "command": "python benchmarks/fidelity.py --out x",
               "rule": fidelity.RULE, "results": results, "comparison": comparison}
    lines = fidelity.summary_markdown(summary).splitlines()
    assert lines[2] == "`python benchmarks/fidelity.py --out x`"
    assert "| sac | ours | 30000 | 30, 30 | 2.0 | 1.0 | 1.0, 3.0 |" in lines
    assert any(line.startswith("- sac:") and "**within**" in line for line in lines)
    assert any(line.startswith("- ppo:") and "**outside**" in line for line in lines)
