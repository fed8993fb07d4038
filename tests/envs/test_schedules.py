"""Stochastic schedules: reproducible by seed, revisitable by index, with the intended statistics."""

import gymnasium as gym
import numpy as np
import pytest

from lilac.envs.schedules import ConstantSchedule, GaussianRandomWalk, MarkovJumps, check_rate


def walk(**kwargs):
    defaults = dict(initial={"v": 0.5}, step_std={"v": 0.02}, low={"v": 0.0}, high={"v": 1.0})
    defaults.update(kwargs)
    return GaussianRandomWalk(**defaults)


def path(schedule, indices, name="v"):
    return np.array([schedule.task(i)[name] for i in indices])


def test_random_walk_reproduces_by_seed_and_index():
    a, b = walk(), walk()
    a.reseed(7)
    b.reseed(7)
    forward = path(a, range(1, 200))
    np.testing.assert_array_equal(forward, path(b, range(1, 200)))
    # Revisiting an index (in any order) gives the same value.
    np.testing.assert_array_equal(path(a, [150, 3, 77]), forward[[149, 2, 76]])
    b.reseed(8)
    assert not np.array_equal(forward, path(b, range(1, 200)))


def test_random_walk_increments_and_bounds():
    schedule = walk(step_std={"v": 0.01})
    schedule.reseed(0)
    values = path(schedule, range(1, 20001))
    assert values[0] == 0.5 and values.min() >= 0.0 and values.max() <= 1.0
    steps = np.diff(values)
    # Away from the walls the increments are N(0, 0.01^2).
    inside = (values[:-1] > 0.05) & (values[:-1] < 0.95)
    assert abs(steps[inside].mean()) < 0.0005
    assert steps[inside].std() == pytest.approx(0.01, rel=0.05)


def test_reflected_walk_is_uniform_in_the_long_run():
    schedule = walk(step_std={"v": 0.1})
    schedule.reseed(1)
    values = path(schedule, range(1, 50001))
    counts, _ = np.histogram(values, bins=5, range=(0.0, 1.0))
    np.testing.assert_allclose(counts / counts.sum(), 0.2, atol=0.03)


def test_vector_walk_keeps_shapes():
    schedule = GaussianRandomWalk(initial={"goal": [0.0, 0.0, 0.2]}, step_std={"goal": 0.01},
                                  low={"goal": -0.1}, high={"goal": 0.3})
    schedule.reseed(0)
    assert schedule.task(5)["goal"].shape == (3,)


def test_markov_jumps_stay_probability_and_reproduction():
    modes = [{"v": 0.0}, {"v": 1.0}, {"v": 2.0}]
    schedule = MarkovJumps(modes, stay_probability=0.9)
    schedule.reseed(3)
    states = np.array([schedule.mode(i) for i in range(1, 20001)])
    assert states[0] == 0
    stays = (states[1:] == states[:-1]).mean()
    assert stays == pytest.approx(0.9, abs=0.01)
    # Leaving a mode, the other two are equally likely; in the long run each mode holds a third.
    np.testing.assert_allclose(np.bincount(states, minlength=3) / len(states), 1 / 3, atol=0.03)
    again = MarkovJumps(modes, stay_probability=0.9)
    again.reseed(3)
    assert [again.task(i)["v"] for i in (1, 500, 20000)] == [float(modes[states[i - 1]]["v"])
                                                             for i in (1, 500, 20000)]


def test_markov_jumps_custom_transition():
    schedule = MarkovJumps([{"v": 0.0}, {"v": 1.0}], transition=np.array([[0.0, 1.0], [1.0, 0.0]]))
    schedule.reseed(0)
    assert [schedule.mode(i) for i in range(1, 7)] == [0, 1, 0, 1, 0, 1]


@pytest.mark.parametrize("kwargs,message", [
    ({"step_std": {"v": -1.0}}, "step_std"),
    ({"low": {"v": 2.0}}, "low <= high"),
    ({"low": {"v": 1.0}, "high": {"v": 1.0}, "initial": {"v": 1.0}}, "step_std must be 0 there"),
    ({"initial": {"v": 5.0}}, "outside"),
    ({"step_std": {"w": 0.1}}, "must name"),
])
def test_bad_random_walk(kwargs, message):
    with pytest.raises(ValueError, match=message):
        walk(**kwargs)


@pytest.mark.parametrize("kwargs,message", [
    ({"modes": [{"v": 0.0}]}, "at least 2"),
    ({"stay_probability": 1.5}, "stay_probability"),
    ({"transition": np.ones((2, 2))}, "row-stochastic"),
    ({"initial_mode": 4}, "initial_mode"),
])
def test_bad_markov_jumps(kwargs, message):
    arguments = {"modes": [{"v": 0.0}, {"v": 1.0}], **kwargs}
    with pytest.raises(ValueError, match=message):
        MarkovJumps(**arguments)


def test_stochastic_schedule_through_an_environment_reproduces_by_seed():
    def goals(seed):
        schedule = GaussianRandomWalk(initial={"goal": [0.1, 0.0, 0.2]}, step_std={"goal": 0.01},
                                      low={"goal": -0.2}, high={"goal": 0.3})
        env = gym.make("lilac/PointReach-v0", schedule=schedule)
        _, info = env.reset(seed=seed)
        seen = [info["task"]["goal"]]
        for _ in range(20):
            seen.append(env.reset()[1]["task"]["goal"])
        return np.array(seen)

    np.testing.assert_array_equal(goals(4), goals(4))
    assert not np.array_equal(goals(4), goals(5))


def test_check_rate():
    assert check_rate(0) == 0.0
    with pytest.raises(ValueError, match="rate"):
        check_rate(-1)


JUMPS_SPEC = {"kind": "markov_jumps", "modes": [{"goal": [0.1, 0.0, 0.2]}, {"goal": [-0.1, 0.0, 0.2]},
                                                 {"goal": [0.0, 0.1, 0.2]}], "stay_probability": 0.7}
WALK_SPEC = {"kind": "random_walk", "initial": {"goal": [0.0, 0.0, 0.2]},
             "step_std": {"goal": [0.02, 0.02, 0.0]},
             "low": {"goal": [-0.1, -0.1, 0.19]}, "high": {"goal": [0.1, 0.1, 0.21]}}


@pytest.mark.parametrize("spec,built", [
    (JUMPS_SPEC, lambda: MarkovJumps(JUMPS_SPEC["modes"], stay_probability=0.7)),
    (WALK_SPEC, lambda: GaussianRandomWalk(WALK_SPEC["initial"], WALK_SPEC["step_std"], WALK_SPEC["low"],
                                           WALK_SPEC["high"])),
    ({"kind": "constant", "values": {"goal": [0.05, 0.0, 0.2]}},
     lambda: ConstantSchedule({"goal": [0.05, 0.0, 0.2]})),
])
def test_a_spec_gives_the_schedule_its_class_gives(spec, built):
    env = gym.make("lilac/PointReach-v0", schedule=spec)
    reference = built()
    _, info = env.reset(seed=4)
    reference.reseed(env.unwrapped.lifetime.seed)
    goals = []
    for index in range(1, 41):
        assert info["task_index"] == index
        np.testing.assert_array_equal(info["task"]["goal"], reference.task(index)["goal"])
        goals.append(info["task"]["goal"])
        _, info = env.reset()
    moved = len({tuple(g) for g in goals})
    assert moved == 1 if spec["kind"] == "constant" else moved > 1


def test_a_spec_in_the_open_world_starts_at_segment_zero():
    spec = {"kind": "markov_jumps", "modes": [{"wind": [0.0, 0.0], "action_scale": 0.2},
                                              {"wind": [0.02, 0.0], "action_scale": 0.1}]}
    env = gym.make("lilac/OpenWorld-v0", schedule=spec)
    _, info = env.reset(seed=0)
    assert info["task_index"] == 0 and info["task"]["action_scale"] == 0.2


@pytest.mark.parametrize("spec,message", [
    ({"kind": "walk"},
     "schedule kind must be one of ['constant', 'markov_jumps', 'random_walk'], got 'walk'"),
    ({"modes": []}, "got None"),
    ({"kind": ["markov_jumps"]}, "got ['markov_jumps']"),
    ({**JUMPS_SPEC, "stay": 0.5}, "got unknown ['stay']"),
    ({"kind": "random_walk", "initial": {"goal": [0, 0, 0.2]}}, "needs ['step_std', 'low', 'high']"),
    ({**WALK_SPEC, "initial": [0, 0, 0.2]},
     "initial must map task parameter names to values, got [0, 0, 0.2]"),
    ({"kind": "constant"}, "needs ['values']"),
    ({"kind": "constant", "values": 5}, "values must map task parameter names to values, got 5"),
    ({"kind": "constant", "values": {"goal": {"a": 1}}}, "schedule {'kind': 'constant'"),
    ({"kind": "markov_jumps", "modes": 5}, "modes must be a list of tasks, got 5"),
    ({"kind": "markov_jumps", "modes": "ab"}, "modes must be a list of tasks, got 'ab'"),
    ({"kind": "markov_jumps", "modes": [[0.1, 0, 0.2], [0, 0, 0.2]]},
     "each mode must map task parameter names"),
    ({"kind": "markov_jumps", "modes": [{"g": [0.0]}, {"g": [1.0]}]},
     "must yield the task parameters ['goal']"),
    ({**JUMPS_SPEC, "modes": [{"goal": [0.1, 0, 0.2]}, {"goal": [0, 0, float("nan")]}]}, "non-finite 'goal'"),
    ({**WALK_SPEC, "high": {"goal": [0.1, 0.1]}}, "schedule {'kind': 'random_walk'"),
    ({**JUMPS_SPEC, "stay_probability": 1.5}, "stay_probability must lie in [0, 1]"),
    ({**JUMPS_SPEC, "stay_probability": "high"}, "stay_probability must be a number, got 'high'"),
    ({**JUMPS_SPEC, "initial_mode": 1.5}, "initial_mode must be an integer, got 1.5"),
    ({**JUMPS_SPEC, "initial_mode": True}, "initial_mode must be an integer, got True"),
    ({**JUMPS_SPEC, "transition": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
     "either transition or stay_probability"),
])
def test_a_bad_spec_is_refused_when_the_environment_is_made(spec, message):
    with pytest.raises(ValueError) as error:
        gym.make("lilac/PointReach-v0", schedule=spec)
    assert message in str(error.value)


def test_a_rate_and_a_schedule_together_are_refused():
    with pytest.raises(ValueError, match="rate=0.2 sets the paper's circle schedule"):
        gym.make("lilac/PointReach-v0", rate=0.2, schedule=JUMPS_SPEC)


def test_a_random_walk_can_hold_a_coordinate_fixed():
    """A goal wandering in its plane at a fixed height: low == high with step 0 on that coordinate."""
    schedule = GaussianRandomWalk(initial={"goal": [0.0, 0.0, 0.2]}, step_std={"goal": [0.03, 0.03, 0.0]},
                                  low={"goal": [-0.1, -0.1, 0.2]}, high={"goal": [0.1, 0.1, 0.2]})
    schedule.reseed(4)
    goals = np.array([schedule.task(i)["goal"] for i in range(1, 400)])
    assert np.all(goals[:, 2] == 0.2)
    assert np.all(np.abs(goals[:, :2]) <= 0.1) and goals[:, :2].std(axis=0).min() > 0.03
