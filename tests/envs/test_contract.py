"""The interface every lilac environment shares (see lilac.envs.core)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lilac.envs import ENVIRONMENTS
from lilac.envs.schedules import ConstantSchedule, FunctionSchedule, GaussianRandomWalk
from tests.envs.formulas import EPISODIC, open_world

ALL_IDS = sorted(ENVIRONMENTS)


def make(env_id, **kwargs):
    return gym.make(env_id, **kwargs)


def assert_task_equal(task, expected):
    assert set(task) == set(expected)
    for name in expected:
        np.testing.assert_allclose(task[name], expected[name], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("oracle", [False, True])
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env(env_id, oracle):
    env = make(env_id, oracle=oracle)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(EPISODIC))
def test_schedule_matches_appendix_formula(env_id):
    env = make(env_id)
    formula = EPISODIC[env_id]
    _, info = env.reset(seed=3)
    for i in range(1, 51):
        if i > 1:
            _, info = env.reset()
        assert info["task_index"] == i
        assert_task_equal(info["task"], formula(i))
        _, _, terminated, truncated, step_info = env.step(env.action_space.sample())
        assert step_info["task_index"] == i
        assert_task_equal(step_info["task"], formula(i))
    env.close()


@pytest.mark.parametrize("env_id", sorted(EPISODIC))
def test_episode_length_and_truncation(env_id):
    env = make(env_id)
    length = env.unwrapped.episode_steps
    env.reset(seed=0)
    for t in range(1, length + 1):
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert np.isfinite(reward)
        if terminated:
            break
        assert truncated == (t == length)
    env.close()


def test_open_world_schedule_matches_formula():
    env = make("lilac/OpenWorld-v0")
    _, info = env.reset(seed=0)
    assert info["task_index"] == 0 and info["segment_start"]
    for t in range(1, 50 * 100):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and not truncated
        k = t // 100
        assert info["task_index"] == k
        assert info["segment_start"] == (t % 100 == 0)
        if t % 100 == 0:
            assert_task_equal(info["task"], open_world(k))
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_task_index_option(env_id):
    env = make(env_id)
    env.reset(seed=0)
    _, info = env.reset(options={"task_index": 17})
    assert info["task_index"] == 17
    expected = open_world(17) if env_id == "lilac/OpenWorld-v0" else EPISODIC[env_id](17)
    assert_task_equal(info["task"], expected)
    with pytest.raises(ValueError, match="task_index"):
        env.reset(options={"task_index": -3})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"bogus": 1})
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_reset_restarts_lifetime_and_reproduces(env_id):
    def rollout(env, seed):
        obs, info = env.reset(seed=seed)
        trace = [obs]
        env.action_space.seed(seed)
        for _ in range(2):
            for _ in range(20):
                obs, reward, *_ = env.step(env.action_space.sample())
                trace += [obs, np.array([reward])]
            obs, info = env.reset()
            trace.append(obs)
        return np.concatenate([np.ravel(x) for x in trace]), info["task_index"]

    env = make(env_id)
    first, index_a = rollout(env, 5)
    second, index_b = rollout(env, 5)
    np.testing.assert_array_equal(first, second)
    assert index_a == index_b
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_oracle_appends_task(env_id):
    plain, oracle = make(env_id), make(env_id, oracle=True)
    size = plain.unwrapped.spec_of_task.size
    assert oracle.observation_space.shape[0] == plain.observation_space.shape[0] + size
    obs, info = oracle.reset(seed=0)
    flat = np.concatenate([np.ravel(v) for v in info["task"].values()])
    np.testing.assert_allclose(obs[-size:], flat, rtol=1e-6)
    plain.close()
    oracle.close()


def test_oracle_noise_is_fixed_per_task_and_leaves_the_lifetime_alone():
    exact, noisy = (make("lilac/PointReach-v0", oracle=True),
                    make("lilac/PointReach-v0", oracle=True, oracle_noise=0.05))
    errors = []
    for episode in range(40):
        seed = 7 if episode == 0 else None
        (obs_exact, _), (obs_noisy, _) = exact.reset(seed=seed), noisy.reset(seed=seed)
        episode_errors = []
        for _ in range(3):
            # The states are the exact oracle's: the noise draws nothing from the environment's generator.
            np.testing.assert_array_equal(obs_noisy[:3], obs_exact[:3])
            episode_errors.append(obs_noisy[3:] - obs_exact[3:])
            action = exact.action_space.sample()
            obs_exact, obs_noisy = exact.step(action)[0], noisy.step(action)[0]
        np.testing.assert_array_equal(episode_errors[0], episode_errors[-1])
        errors.append(episode_errors[0])
    errors = np.array(errors)
    assert 0.035 < errors.std() < 0.065
    assert np.abs(errors[1:] - errors[:-1]).min() > 0  # drawn anew for each task
    noisy.reset(seed=7)
    np.testing.assert_array_equal(noisy.step(np.zeros(3, np.float32))[0][3:] - exact.reset(seed=7)[0][3:],
                                  errors[0])


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_noisy_oracle(env_id):
    env = make(env_id, oracle=True, oracle_noise=0.1)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_noisy_oracle_at_the_task_bounds_stays_in_its_space():
    env = make("lilac/PointReach-v0", oracle=True, oracle_noise=[0.05, 0.0, 0.0],
               schedule=ConstantSchedule({"goal": np.array([0.5, 0.0, 0.2])}))
    for episode in range(10):
        obs, _ = env.reset(seed=0 if episode == 0 else None)
        assert env.observation_space.contains(obs)
    assert np.isinf(env.observation_space.high[3]) and env.observation_space.high[4] == 0.5


def test_oracle_noise_per_task_entry():
    env = make("lilac/PointReach-v0", oracle=True, oracle_noise=[0.05, 0.05, 0.0])
    errors = []
    for episode in range(20):
        obs, info = env.reset(seed=1 if episode == 0 else None)
        errors.append(obs[3:] - info["task"]["goal"])
    errors = np.array(errors)
    assert np.all(np.abs(errors[:, 2]) < 1e-6)  # float32 rounding only
    assert np.all(errors[:, :2].std(0) > 0.02)


@pytest.mark.parametrize("kwargs, message", [({"oracle_noise": 0.1}, "needs oracle=True"),
                                             ({"oracle": True, "oracle_noise": -0.1}, ">= 0"),
                                             ({"oracle": True, "oracle_noise": float("nan")}, ">= 0"),
                                             ({"oracle": True, "oracle_noise": [0.1, 0.1]}, "list of 3"),
                                             ({"oracle": True, "oracle_noise": "0.1"}, "list of 3"),
                                             ({"oracle": True, "oracle_noise": [[0.1, 0.1, 0.1]]},
                                              "list of 3")])
def test_bad_oracle_noise_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make("lilac/PointReach-v0", **kwargs)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_custom_schedule(env_id):
    spec = gym.make(env_id).unwrapped.spec_of_task
    values = {name: np.full(shape, 0.02) for name, shape in spec.shapes.items()}
    env = make(env_id, schedule=ConstantSchedule(values))
    _, info = env.reset(seed=0)
    assert_task_equal(info["task"], values)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_bad_kwargs_raise_value_error(env_id):
    with pytest.raises(ValueError, match="bogus"):
        make(env_id, bogus=1)
    with pytest.raises(ValueError, match="schedule"):
        make(env_id, schedule=lambda i: i)
    with pytest.raises(ValueError, match="render_mode"):
        make(env_id, render_mode="human-eyes")
    wrong_shape = FunctionSchedule(lambda i: {name: np.zeros((7, 7)) for name in
                                               gym.make(env_id).unwrapped.spec_of_task.shapes})
    env = make(env_id, schedule=wrong_shape)
    with pytest.raises(ValueError, match="shape"):
        env.reset(seed=0)
    env.close()


@pytest.mark.parametrize("env_id", ["lilac/SawyerReach-v0", "lilac/PointReach-v0"])
@pytest.mark.parametrize("rate", [-0.5, float("nan"), float("inf"), "fast"])
def test_bad_rate(env_id, rate):
    with pytest.raises(ValueError, match="rate"):
        make(env_id, rate=rate)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_render_rgb_array(env_id):
    env = make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 1.0, "the frame should show something"
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_lifetime_state_round_trip(env_id):
    unwrapped = gym.make(env_id).unwrapped
    schedule = GaussianRandomWalk(**_walk_for(unwrapped.spec_of_task), first_index=unwrapped.first_task_index)
    env = make(env_id, schedule=schedule)
    env.reset(seed=11)
    env.reset()
    saved = env.unwrapped.lifetime_state()
    after = [env.reset()[1]["task"] for _ in range(3)]
    env.unwrapped.restore_lifetime_state(saved)
    again = [env.reset()[1]["task"] for _ in range(3)]
    for a, b in zip(after, again):
        assert_task_equal(a, b)
    env.close()


def _walk_for(spec):
    return {"initial": {n: np.full(s, 0.01) for n, s in spec.shapes.items()},
            "step_std": {n: 0.001 for n in spec.shapes},
            "low": {n: 0.0 for n in spec.shapes}, "high": {n: 0.02 for n in spec.shapes}}


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_stable_baselines3_sac_runs(env_id):
    from stable_baselines3 import SAC

    env = make(env_id)
    model = SAC("MlpPolicy", env, learning_starts=100, batch_size=32, train_freq=1, gradient_steps=1,
                policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(total_timesteps=300)
    env.close()
