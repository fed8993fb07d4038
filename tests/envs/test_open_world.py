"""The 2D Open World's dynamics, world, sensing and checkpoints (lilac/OpenWorld-v0).

The tests sit in one class so that ``-k OpenWorld`` selects them along with the contract tests.
"""

import copy
import math

import gymnasium as gym
import numpy as np
import pytest

from lilac.envs.open_world import (
    AGENT_RADIUS,
    CELL,
    DISPLACEMENT_SCALE,
    NUM_SECTORS,
    PELLET_RADIUS,
    SENSING_RANGE,
)
from lilac.envs.schedules import ConstantSchedule
from tests.envs.formulas import open_world

ENV_ID = "lilac/OpenWorld-v0"


def make(**kwargs):
    return gym.make(ENV_ID, **kwargs).unwrapped


def still_air(scale=0.03):
    return ConstantSchedule({"wind": np.zeros(2), "action_scale": scale})


def towards(env, target, scale):
    """The action moving the agent straight at ``target``, at most ``scale`` per step, in still air."""
    delta = np.asarray(target) - env.position
    length = np.linalg.norm(delta)
    return delta / length * min(length, scale) / scale if length > 0 else np.zeros(2)


def displacement(obs):
    return obs[3 * NUM_SECTORS:3 * NUM_SECTORS + 2] * DISPLACEMENT_SCALE


def in_cells_around(points, position):
    """Which points lie in the 3 x 3 cells around ``position``'s cell, those the world stores."""
    return np.all(np.abs(np.floor(points / CELL) - np.floor(position / CELL)) <= 1, axis=1)


def brute_force_sensing(env):
    """Per type and sector, 1 - d / range for the nearest sampled point of any object's outline, where
    the nearest point of a disc within a sector always lies."""
    angles = np.linspace(0, 2 * math.pi, 4000, endpoint=False)
    circle = np.exp(1j * angles)
    objects = env.objects()
    agent = complex(*env.position)
    nearest = np.full((3, NUM_SECTORS), np.inf)
    for kind, (centres, radii) in enumerate([
            (objects["red"], np.full(len(objects["red"]), PELLET_RADIUS)),
            (objects["blue"], np.full(len(objects["blue"]), PELLET_RADIUS)),
            (objects["obstacles"][:, :2], objects["obstacles"][:, 2])]):
        outline = (centres[:, 0] + 1j * centres[:, 1] - agent)[:, None] + radii[:, None] * circle
        sector = np.floor(np.angle(outline) / (2 * math.pi / NUM_SECTORS)).astype(int) % NUM_SECTORS
        np.minimum.at(nearest[kind], sector.ravel(), np.abs(outline).ravel())
    return np.clip(1 - nearest / SENSING_RANGE, 0, 1).ravel()


def rollout(env, actions):
    trace = []
    for action in actions:
        obs, reward, _, _, info = env.step(action)
        trace.append((obs, reward, info["task_index"], info["segment_start"], env.position))
    return trace


def assert_same(a, b):
    for (obs_a, *rest_a, position_a), (obs_b, *rest_b, position_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(position_a, position_b)
        assert rest_a == rest_b


class TestOpenWorld:
    def test_segments_every_segment_length(self):
        env = make(segment_length=7)
        obs, info = env.reset(seed=0)
        assert (info["task_index"], info["segment_start"], env.t, obs[-1]) == (0, True, 0, 0.0)
        for t in range(1, 40):
            obs, _, terminated, truncated, info = env.step(env.action_space.sample())
            assert not terminated and not truncated
            assert env.t == t and info["task_index"] == t // 7 and info["segment_start"] == (t % 7 == 0)
            assert obs[-1] == pytest.approx((t % 7) / 7)
            np.testing.assert_allclose(info["task"]["wind"], open_world(t // 7)["wind"], rtol=1e-12)

    def test_wind_alone_moves_the_agent(self):
        env = make(max_obstacles_per_cell=0)
        env.reset(seed=1)
        for t in range(350):
            before = env.position
            obs, *_ = env.step(np.zeros(2))
            wind = open_world(t // 100)["wind"]
            np.testing.assert_allclose(env.position - before, wind, atol=1e-12)
            np.testing.assert_allclose(displacement(obs), wind, atol=1e-7)

    @pytest.mark.parametrize("scale", [0.015, 0.045])
    def test_action_scale_scales_the_displacement(self, scale):
        env = make(max_obstacles_per_cell=0, schedule=still_air(scale))
        env.reset(seed=2)
        clipped = {(0.5, -1.0): (0.5, -1.0), (3.0, -7.0): (1.0, -1.0), (0.0, 0.25): (0.0, 0.25)}
        for action, applied in clipped.items():
            before = env.position
            env.step(np.array(action))
            np.testing.assert_allclose(env.position - before, scale * np.array(applied), atol=1e-12)

    def test_paper_dynamics_add_the_scaled_action_and_the_wind(self):
        env = make(max_obstacles_per_cell=0)
        env.reset(seed=3, options={"task_index": 9})
        task = open_world(9)
        before = env.position
        env.step(np.array([0.4, -0.8]))
        np.testing.assert_allclose(env.position - before,
                                   task["action_scale"] * np.array([0.4, -0.8]) + task["wind"], atol=1e-12)

    @pytest.mark.parametrize("colour, reward, kwargs", [("red", 1.0, {"blue_per_cell": 0}),
                                                         ("blue", -1.0, {"red_per_cell": 0})])
    def test_eating_a_pellet_rewards_and_respawns_it(self, colour, reward, kwargs):
        env = make(max_obstacles_per_cell=0, schedule=still_air(), **kwargs)
        env.reset(seed=4)
        pellets = env.objects()[colour]
        target = pellets[np.argmin(np.linalg.norm(pellets - env.position, axis=1))]
        for _ in range(100):
            before, start = env.objects()[colour], env.position
            _, r, *_ = env.step(towards(env, target, 0.03))
            if r != 0:
                break
        assert r == reward
        after = env.objects()[colour]
        assert len(after) == len(before)
        # Compare the cells stored both before and after the step.
        before = before[in_cells_around(before, env.position)]
        after = after[in_cells_around(after, start)]
        gone = [p for p in before if np.min(np.linalg.norm(after - p, axis=1)) > 0]
        new = [p for p in after if np.min(np.linalg.norm(before - p, axis=1)) > 0]
        assert len(gone) == 1 and len(new) == 1
        # Eaten where the agent is; reborn in the same cell, out of the agent's reach.
        assert np.linalg.norm(gone[0] - env.position) <= AGENT_RADIUS + PELLET_RADIUS + 0.03
        np.testing.assert_array_equal(np.floor(gone[0] / CELL), np.floor(new[0] / CELL))
        assert np.linalg.norm(new[0] - env.position) > AGENT_RADIUS + PELLET_RADIUS

    @pytest.mark.parametrize("scale", [0.03, 0.2])
    def test_obstacles_block_the_agent(self, scale):
        # At 0.2 a step is longer than any obstacle is wide: only the swept check keeps the agent out.
        env = make(red_per_cell=0, blue_per_cell=0, schedule=still_air(scale))
        env.reset(seed=5)
        obstacles = env.objects()["obstacles"]
        gaps = np.linalg.norm(obstacles[:, :2] - env.position, axis=1) - obstacles[:, 2]
        x, y, radius = obstacles[np.argmin(gaps)]
        centre = np.array([x, y])
        heading = (centre - env.position) / np.linalg.norm(centre - env.position)
        beyond = centre + 2 * radius * heading
        for _ in range(60):
            obs, *_ = env.step(towards(env, beyond, scale))
            for ox, oy, r in env.objects()["obstacles"]:
                assert np.linalg.norm(env.position - [ox, oy]) >= r + AGENT_RADIUS - 1e-12
        assert np.linalg.norm(env.position - centre) == pytest.approx(radius + AGENT_RADIUS, abs=1e-6)
        assert np.dot(env.position - centre, heading) < 0, "stopped on the near side"
        np.testing.assert_allclose(displacement(obs), 0.0, atol=1e-6)

    def test_world_never_empties_and_storage_stays_bounded(self):
        env = make()
        env.reset(seed=6)
        actions = np.random.default_rng(6).uniform(-1, 1, (20_000, 2))
        cells, red_in_range, rewards = set(), [], []
        for t, action in enumerate(actions):
            obs, reward, *_ = env.step(action)
            rewards.append(reward)
            if t % 10 == 0:
                cells.add(tuple(np.floor(env.position / CELL)))
            if t % 200 == 0:
                assert env.observation_space.contains(obs)
                objects = env.objects()
                assert len(objects["red"]) == len(objects["blue"]) == 9 * 4
                assert len(objects["obstacles"]) <= 9 * 3
                red_in_range.append(np.any(obs[:NUM_SECTORS] > 0))
        assert len(cells) > 50, "the walk should have crossed many cells"
        assert np.mean(red_in_range) > 0.9
        assert rewards.count(1.0) > 20 and rewards.count(-1.0) > 20

    def test_sensing_reports_the_nearest_point_per_sector(self):
        env = make()
        env.reset(seed=7)
        rng = np.random.default_rng(7)
        for _ in range(5):
            for _ in range(37):
                obs, *_ = env.step(rng.uniform(-1, 1, 2))
            sensed = obs[:3 * NUM_SECTORS]
            assert np.count_nonzero(sensed) > 5
            np.testing.assert_allclose(sensed, brute_force_sensing(env), atol=1e-3)

    def test_checkpoint_at_a_segment_boundary_continues_identically(self):
        env = make()
        env.reset(seed=8)
        rng = np.random.default_rng(8)
        rollout(env, rng.uniform(-1, 1, (300, 2)))
        saved = copy.deepcopy(env.lifetime_state())
        actions = rng.uniform(-1, 1, (250, 2))
        first = rollout(env, actions)
        assert any(step[1] != 0 for step in first) and first[99][3]
        env.restore_lifetime_state(saved)
        assert_same(first, rollout(env, actions))
        other = make()
        other.reset(seed=123)
        other.restore_lifetime_state(saved)
        assert_same(first, rollout(other, actions))
        with pytest.raises(ValueError, match="red_per_cell"):
            make(red_per_cell=2).restore_lifetime_state(saved)

    def test_reset_semantics(self):
        env = make()
        obs_a, _ = env.reset(seed=9)
        world_a = env.objects()
        lifetime_seed = env.lifetime.seed
        obs_b, _ = env.reset(seed=9)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(world_a["red"], env.objects()["red"])
        for _ in range(150):
            env.step(env.action_space.sample())
        _, info = env.reset()
        assert info["task_index"] == 0 and env.t == 0 and env.lifetime.seed == lifetime_seed
        np.testing.assert_array_equal(env.position, [0.0, 0.0])
        assert not np.array_equal(world_a["red"], env.objects()["red"]), "reset() draws a fresh world"
        _, info = env.reset(options={"task_index": 3})
        assert info["task_index"] == 3 and info["segment_start"] and env.t == 300
        for _ in range(100):
            _, _, _, _, info = env.step(np.zeros(2))
        assert info["task_index"] == 4 and info["segment_start"]

    def test_oracle_and_time_limit(self):
        env = gym.make(ENV_ID, oracle=True, max_episode_steps=150)
        env.reset(seed=10)
        for t in range(1, 151):
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            task = open_world(t // 100)
            np.testing.assert_allclose(obs[-3:], [*task["wind"], task["action_scale"]], rtol=1e-6)
            assert not terminated and truncated == (t == 150)
        env.close()

    @pytest.mark.parametrize("kwargs, name", [
        ({"segment_length": 0}, "segment_length"), ({"segment_length": -100}, "segment_length"),
        ({"segment_length": 2.5}, "segment_length"), ({"segment_length": True}, "segment_length"),
        ({"red_per_cell": -1}, "red_per_cell"), ({"blue_per_cell": 1.5}, "blue_per_cell"),
        ({"max_obstacles_per_cell": 6}, "max_obstacles_per_cell"), ({"oracle": "yes"}, "oracle"),
    ])
    def test_bad_kwargs(self, kwargs, name):
        with pytest.raises(ValueError, match=name):
            make(**kwargs)

    def test_bad_schedule_and_actions(self):
        with pytest.raises(ValueError, match="action_scale"):
            make(schedule=still_air(0.5)).reset(seed=0)
        env = make()
        env.reset(seed=0)
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(3))
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([np.nan, 0.0]))

    def test_render_shows_the_agent_at_the_centre(self):
        env = make(render_mode="rgb_array")
        env.reset(seed=11)
        env.step(np.array([1.0, 0.0]))
        frame = env.render()
        assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
        assert tuple(frame[128, 128]) == (130, 60, 170)
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 5
        assert make().render() is None
