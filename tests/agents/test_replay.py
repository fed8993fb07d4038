import numpy as np
import pytest
import torch

from lilac.agents.replay import EpisodeReplay


def episode(length, value, obs_dim=2, action_dim=1):
    return {"obs": np.full((length, obs_dim), value, np.float32),
            "action": np.full((length, action_dim), value),
            "reward": np.full(length, value), "next_obs": np.full((length, obs_dim), value + 0.5),
            "terminated": np.zeros(length)}


def test_capacity_in_transitions_evicts_oldest_episodes_first():
    replay = EpisodeReplay(25, 2, 1)
    for number in range(1, 6):
        replay.add_episode(number, episode(10, number))
    # 5 episodes of 10 do not fit in 25: only the two newest remain.
    assert replay.num_episodes == 2 and len(replay) == 20
    assert replay.episode_numbers([0, 1]) == [4, 5]
    batch = replay.gather_episodes([0, 1])
    assert batch.reward[0, 0].item() == 4 and batch.reward[1, -1].item() == 5


def test_windows_are_consecutive_episodes_in_order():
    replay = EpisodeReplay(1000, 2, 1)
    for number in range(1, 31):
        replay.add_episode(number, episode(5 + number % 3, number))
    generator = torch.Generator().manual_seed(0)
    batch, span = replay.sample_windows(8, 4, generator)
    assert span == 5
    first_rewards = batch.reward[:, 0].reshape(8, span)
    assert torch.all(first_rewards[:, 1:] - first_rewards[:, :-1] == 1), \
        "episodes within a window are consecutive"


def test_padding_is_masked():
    replay = EpisodeReplay(100, 2, 1)
    replay.add_episode(1, episode(3, 1.0))
    replay.add_episode(2, episode(7, 2.0))
    batch = replay.gather_episodes([0, 1])
    assert batch.obs.shape == (2, 7, 2)
    assert batch.mask.tolist() == [[1, 1, 1, 0, 0, 0, 0], [1] * 7]


def test_episodes_must_arrive_in_order_and_fit():
    replay = EpisodeReplay(10, 2, 1)
    replay.add_episode(1, episode(4, 1.0))
    with pytest.raises(ValueError, match="in order"):
        replay.add_episode(5, episode(4, 1.0))
    with pytest.raises(ValueError, match="capacity"):
        replay.add_episode(2, episode(11, 1.0))


def test_ring_wraps_and_state_round_trips():
    replay = EpisodeReplay(16, 2, 1, episode_extras={"h": 3})
    for number in range(1, 9):
        replay.add_episode(number, episode(5, number), extras={"h": torch.full((3,), float(number))})
    assert replay.episode_numbers(list(range(replay.num_episodes))) == [6, 7, 8]
    restored = EpisodeReplay(16, 2, 1, episode_extras={"h": 3})
    restored.load_state_dict(replay.state_dict())
    for a, b in [(replay.gather_episodes([0, 1, 2]), restored.gather_episodes([0, 1, 2]))]:
        torch.testing.assert_close(a.obs, b.obs)
        torch.testing.assert_close(a.extras["h"], b.extras["h"])
    generator_a, generator_b = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    torch.testing.assert_close(replay.sample_transitions(32, generator_a)["reward"],
                               restored.sample_transitions(32, generator_b)["reward"])
    # Uniform transitions come only from stored episodes.
    assert set(replay.sample_transitions(500, generator_a)["reward"].tolist()) == {6.0, 7.0, 8.0}


def numbered_episode(number, length):
    """Transition t of episode n carries 100 n + t in every field, to tell transitions apart."""
    values = 100.0 * number + np.arange(length, dtype=np.float32)
    return {"obs": np.stack([values, values], 1), "action": values[:, None], "reward": values,
            "next_obs": np.stack([values, values], 1) + 0.5, "terminated": np.zeros(length)}


def test_steps_drawn_from_each_episode_are_its_own_whole_transitions():
    # A ring of 12 slots: episode 3 (7 transitions) wraps around its end.
    replay = EpisodeReplay(12, 2, 1)
    for number, length in [(1, 5), (2, 5), (3, 7), (4, 5)]:
        replay.add_episode(number, numbered_episode(number, length))
    assert replay.episode_numbers([0, 1]) == [3, 4]
    generator = torch.Generator().manual_seed(0)
    batch = replay.gather_episodes([0, 1] * 20, steps=4, generator=generator)
    assert batch.obs.shape == (40, 4, 2) and batch.mask.eq(1).all()
    assert batch.lengths.tolist() == [7.0, 5.0] * 20
    for row, (number, length) in enumerate([(3, 7), (4, 5)] * 20):
        step = batch.reward[row] - 100.0 * number
        assert ((step >= 0) & (step < length)).all()
        for field in (batch.obs[row, :, 0], batch.obs[row, :, 1], batch.action[row, :, 0]):
            torch.testing.assert_close(field, batch.reward[row])
        torch.testing.assert_close(batch.next_obs[row, :, 0], batch.reward[row] + 0.5)
    # The draws are those of one uniform number per drawn step, from the agent's generator.
    uniform = torch.rand(40, 4, generator=torch.Generator().manual_seed(0))
    offsets = (uniform * batch.lengths.unsqueeze(1)).long()
    torch.testing.assert_close(batch.reward, offsets + torch.tensor([300.0, 400.0] * 20).unsqueeze(1))
    # Every transition of each episode turns up.
    assert set((batch.reward[0::2] - 300).flatten().tolist()) == set(range(7))
    assert set((batch.reward[1::2] - 400).flatten().tolist()) == set(range(5))
    # Episodes no longer than ``steps`` come whole, padded.
    whole = replay.gather_episodes([0, 1], steps=7, generator=generator)
    assert whole.mask.tolist() == [[1] * 7, [1] * 5 + [0] * 2]
    assert whole.reward[1].tolist() == [400, 401, 402, 403, 404, 404, 404]
    with pytest.raises(ValueError, match="generator"):
        replay.gather_episodes([0, 1], steps=4)
