"""lilac/MinitaurMass-v0 against PyBullet's own view of the robot and the appendix's formulas."""

import math

import gymnasium as gym
import numpy as np
import pybullet
import pytest

from lilac.envs.schedules import FunctionSchedule
from tests.envs.formulas import minitaur_mass

DIRECTION = np.array([-1, -1, -1, -1, 1, 1, 1, 1], dtype=float)


def make(**kwargs):
    return gym.make("lilac/MinitaurMass-v0", **kwargs).unwrapped


def stock_leg_model(action):
    """pybullet_envs' Minitaur.ConvertFromLegModel, written out motor by motor."""
    angles = np.empty(8)
    for i in range(8):
        extension = -math.pi / 4 * (action[i // 2 + 4] + 1.5)
        swing = (-1) ** i * math.pi / 4 * action[i // 2]
        angles[i] = math.pi + extension + (-swing if i >= 4 else swing)
    return angles


def stock_motor_model(desired, angle, velocity):
    """pybullet_envs' MotorModel with the stock env's gains (kp 1.0, kd 0.02): (applied, observed)."""
    pwm = np.clip(-1.0 * (angle - desired) - 0.02 * velocity, -1.0, 1.0)
    observed = np.clip(0.0954 * pwm * 16.0 / 0.186, -5.7, 5.7)
    current = np.clip(pwm * 16.0 - 0.0954 * velocity, -50.0, 50.0) / 0.186
    applied = np.sign(current) * np.interp(np.abs(current), [0, 10, 20, 30, 40, 50, 60],
                                           [0, 1, 1.9, 2.45, 3.0, 3.25, 3.5])
    return applied, observed


def trot(t):
    """A fixed open-loop gait: diagonal legs swing together."""
    phase = 0.6 * t + np.array([0.0, math.pi, math.pi, 0.0])
    return np.concatenate([0.6 * np.sin(phase), 0.5 + 0.3 * np.cos(phase)]).astype(np.float32)


def base_velocity(env):
    return env._client.getBaseVelocity(env.robot)[0][0]


def test_base_mass_is_nominal_times_schedule_factor():
    env = make()
    assert env.nominal_base_mass == pytest.approx(3.0)
    env.reset(seed=0)
    for index in (1, 5, 11):
        _, info = env.reset(options={"task_index": index})
        mass = float(minitaur_mass(index)["mass"])
        assert float(info["task"]["mass"]) == pytest.approx(mass)
        assert env._client.getDynamicsInfo(env.robot, -1)[0] == pytest.approx(3.0 * mass)
    env.close()
    env.close()


def test_non_positive_mass_is_refused():
    env = make(schedule=FunctionSchedule(lambda i: {"mass": 0.0}))
    with pytest.raises(ValueError, match="mass"):
        env.reset(seed=0)
    env.close()


def test_heavier_base_changes_the_motion():
    env = make(schedule=FunctionSchedule(lambda i: {"mass": 0.25 if i == 1 else 1.75}))
    traces = []
    for seed in (0, None):
        env.reset(seed=seed)
        trace = []
        for t in range(30):
            env.step(trot(t))
            position, _ = env._client.getBasePositionAndOrientation(env.robot)
            trace.append([position[0], position[2], base_velocity(env)])
        traces.append(np.array(trace))
    light, heavy = traces
    assert np.mean(light[:, 1] - heavy[:, 1]) > 0.005, "a heavier base should ride lower"
    assert np.mean(np.abs(light[:, 2] - heavy[:, 2])) > 0.05, "and move at another speed"
    env.close()


def test_reward_is_the_appendix_formula_of_velocity_and_clipped_actions():
    env = make()
    rng = np.random.default_rng(1)
    for episode in range(2):
        env.reset(seed=3 if episode == 0 else None)
        history = [np.zeros(8), np.zeros(8)]
        for _ in range(25):
            action = rng.uniform(-1.3, 1.3, 8).astype(np.float32)
            _, reward, terminated, truncated, _ = env.step(action)
            clipped = np.clip(action.astype(np.float64), -1.0, 1.0)
            v = base_velocity(env)
            expected = 0.3 - abs(0.3 - v) - 0.01 * np.abs(clipped - 2 * history[-1] + history[-2]).sum()
            assert reward == pytest.approx(expected, rel=1e-9, abs=1e-9)
            assert not terminated and not truncated
            history.append(clipped)
    env.close()


class _Recorder:
    """Passes calls through to a client, remembering each joint-state read and motor command."""

    def __init__(self, client):
        self.client = client
        self.calls = []

    def __getattr__(self, name):
        function = getattr(self.client, name)
        if name not in ("getJointStates", "setJointMotorControlArray"):
            return function

        def recorded(*args, **kwargs):
            result = function(*args, **kwargs)
            self.calls.append((name, args, kwargs, result))
            return result
        return recorded


def test_observation_is_motor_angles_velocities_and_sensed_torques():
    env = make()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (24,)
    client = env._client
    env._client = _Recorder(client)
    for t in range(10):
        env._client.calls.clear()
        action = trot(t)
        obs, *_ = env.step(action)
        states = client.getJointStates(env.robot, env.motor_ids)
        np.testing.assert_allclose(obs[:8], DIRECTION * [s[0] for s in states], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs[8:16], DIRECTION * [s[1] for s in states], rtol=1e-6, atol=1e-5)

        # 5 substeps, each commanding torques from the joint state read before it.
        commands = [c for c in env._client.calls if c[0] == "setJointMotorControlArray"]
        assert len(commands) == 5
        reads = [c for c in env._client.calls if c[0] == "getJointStates"]
        before_last = reads[-2][3]
        angle = DIRECTION * [s[0] for s in before_last]
        velocity = DIRECTION * [s[1] for s in before_last]
        applied, observed = stock_motor_model(stock_leg_model(action.astype(np.float64)), angle, velocity)
        _, args, kwargs, _ = commands[-1]
        assert args[2] == pybullet.TORQUE_CONTROL
        np.testing.assert_allclose(kwargs["forces"], DIRECTION * applied, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(obs[16:], observed, rtol=1e-6, atol=1e-6)
    env._client = client
    env.close()


def test_private_clients_let_environments_coexist():
    first, second = make(), make()
    first.reset(seed=0)
    second.reset(seed=0)
    for t in range(5):
        a, *_ = first.step(trot(t))
        b, *_ = second.step(trot(t))
        np.testing.assert_array_equal(a, b)
    ids = (first._client._client, second._client._client)
    assert ids[0] != ids[1]
    first.close()
    assert not pybullet.isConnected(physicsClientId=ids[0]) and pybullet.isConnected(physicsClientId=ids[1])
    second.close()


def test_making_a_minitaur_prints_nothing_on_standard_output_but_the_callers_own():
    import subprocess
    import sys

    script = ("print('before', flush=True)\nimport gymnasium as gym\nimport lilac\n"
              "env = gym.make('lilac/MinitaurMass-v0')\nenv.reset(seed=0)\nprint('after')\nenv.close()\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          check=True)
    assert done.stdout == "before\nafter\n"
