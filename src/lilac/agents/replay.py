"""Replay of whole episodes, in order, indexed by episode number.

Transitions live in one ring of ``capacity`` slots; an episode occupies consecutive slots (modulo
the ring) and the oldest episodes are evicted first when a new one needs room. Episodes are stored
whole, when they end, so that a window of consecutive episodes can be drawn for the LILAC prior.
Everything is a CPU tensor so that sampling and indexing cost no host-device conversions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from lilac.agents.device import random_draw

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


@dataclass
class EpisodeBatch:
    """A batch of episodes padded to a common length: tensors (episodes, time, ...) and a mask."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    mask: torch.Tensor
    lengths: torch.Tensor
    extras: dict[str, torch.Tensor]
    #: Each episode's position in the FIFO when it was drawn (0 = oldest).
    positions: torch.Tensor | None = None


class EpisodeReplay:
    """A FIFO of whole episodes with a capacity counted in transitions."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int,
                 episode_extras: dict[str, int] | None = None):
        if capacity <= 0:
            raise ValueError(f"replay capacity must be a positive number of transitions, got {capacity}")
        self.capacity = int(capacity)
        self.data = {
            "obs": torch.zeros(capacity, obs_dim),
            "action": torch.zeros(capacity, action_dim),
            "reward": torch.zeros(capacity),
            "next_obs": torch.zeros(capacity, obs_dim),
            "terminated": torch.zeros(capacity),
        }
        # Per-episode values (e.g. the LSTM state the agent acted with), one row per stored episode.
        self.extras_dim = dict(episode_extras or {})
        # Lists, not deques: windows index episodes at random, which a deque does in linear time;
        # evicting from a list's front moves a few thousand pointers once per episode.
        self.episodes: list[tuple[int, int, int]] = []  # (episode number, start slot, length)
        self.episode_extras: list[dict[str, torch.Tensor]] = []
        self.size = 0
        self._start_of_free = 0

    def __len__(self) -> int:
        return self.size

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    def add_episode(self, number: int, transitions: dict[str, np.ndarray],
                    extras: dict[str, torch.Tensor] | None = None) -> None:
        """Store one episode's transitions (arrays with a leading time axis)."""
        length = len(transitions["reward"])
        if length == 0:
            return
        if length > self.capacity:
            raise ValueError(f"an episode of {length} transitions exceeds the replay capacity "
                             f"{self.capacity}")
        if self.episodes and number != self.episodes[-1][0] + 1:
            raise ValueError(f"episodes must be added in order: got {number} after {self.episodes[-1][0]}")
        while self.capacity - self.size < length:
            _, _, old_length = self.episodes.pop(0)
            self.episode_extras.pop(0)
            self.size -= old_length
        slots = (self._start_of_free + torch.arange(length)) % self.capacity
        for name in FIELDS:
            self.data[name][slots] = torch.as_tensor(np.asarray(transitions[name]), dtype=torch.float32)
        self.episodes.append((number, self._start_of_free, length))
        self.episode_extras.append({k: v.detach().clone() for k, v in (extras or {}).items()})
        self._start_of_free = (self._start_of_free + length) % self.capacity
        self.size += length

    def stored(self, name: str) -> torch.Tensor:
        """Field ``name`` of every stored transition, oldest first."""
        first_slot = self.episodes[0][1] if self.episodes else 0
        return self.data[name][(first_slot + torch.arange(self.size)) % self.capacity]

    def sample_transitions(self, batch_size: int, generator: torch.Generator,
                           with_episodes: bool = False) -> dict[str, torch.Tensor]:
        """Uniform transitions from everything stored; with ``with_episodes``, also ``"episode"``, the FIFO
        position (0 = oldest) of the episode each came from."""
        first_slot = self.episodes[0][1]
        drawn = random_draw(torch.randint, self.size, (batch_size,), generator=generator)
        batch = {name: self.data[name][(first_slot + drawn) % self.capacity] for name in FIELDS}
        if with_episodes:
            ends = torch.tensor([length for _, _, length in self.episodes]).cumsum(0)
            batch["episode"] = torch.searchsorted(ends, drawn.to(ends.device), right=True).to(drawn.device)
        return batch

    def sample_windows(self, windows: int, length: int, generator: torch.Generator,
                       steps: int | None = None) -> tuple[EpisodeBatch, int]:
        """``windows`` runs of ``length + 1`` consecutive stored episodes.

        Returns the episodes ordered (window, position) as a batch of ``windows * (length + 1)``, whole
        or ``steps`` transitions of each as ``gather_episodes`` gives them, and the number of episodes
        per window: position 0 is the episode before each window, whose posterior feeds the prior of
        the window's first episode.
        """
        span = length + 1
        if self.num_episodes < span:
            raise ValueError(f"need {span} stored episodes for a window, have {self.num_episodes}")
        starts = random_draw(torch.randint, self.num_episodes - span + 1, (windows,), generator=generator)
        positions = (starts.unsqueeze(1) + torch.arange(span)).reshape(-1)
        return self.gather_episodes(positions.tolist(), steps, generator), span

    def gather_episodes(self, positions: list[int], steps: int | None = None,
                        generator: torch.Generator | None = None) -> EpisodeBatch:
        """Episodes at the given positions in the FIFO (0 = oldest), padded to the longest.

        With ``steps``, once the longest of them is longer than that, every episode is instead
        ``steps`` of its transitions drawn uniformly with replacement by ``generator``: with a
        permutation-invariant episode encoder, an unbiased sample of its context at a cost that does
        not depend on the episode length. Only the drawn transitions are read.
        """
        if steps is not None and generator is None:
            raise ValueError("drawing steps from episodes needs the agent's generator")
        chosen = [self.episodes[p] for p in positions]
        lengths = torch.tensor([c[2] for c in chosen])
        starts = torch.tensor([c[1] for c in chosen]).unsqueeze(1)
        longest = int(lengths.max())
        if steps is not None and longest > steps:
            offsets = (random_draw(torch.rand, len(chosen), steps, generator=generator)
                       * lengths.unsqueeze(1)).long()
            mask = torch.ones(len(chosen), steps)
        else:
            # Padding repeats the episode's last transition; the mask removes it from every loss.
            offsets = torch.arange(longest).unsqueeze(0)
            mask = (offsets < lengths.unsqueeze(1)).float()
            offsets = torch.minimum(offsets, lengths.unsqueeze(1) - 1)
        slots = (starts + offsets) % self.capacity
        fields = {name: self.data[name][slots] for name in FIELDS}
        extras = {}
        if self.extras_dim:
            rows = [self.episode_extras[p] for p in positions]
            extras = {k: torch.stack([r[k] for r in rows]) for k in self.extras_dim}
        return EpisodeBatch(mask=mask, lengths=lengths.float(), extras=extras,
                            positions=torch.tensor(positions), **fields)

    def episode_numbers(self, positions: list[int]) -> list[int]:
        return [self.episodes[p][0] for p in positions]

    def state_dict(self) -> dict[str, Any]:
        # Only the occupied slots travel: a young run's checkpoint stays small.
        order = [(start + torch.arange(length)) % self.capacity for _, start, length in self.episodes]
        slots = torch.cat(order) if order else torch.zeros(0, dtype=torch.long)
        return {"capacity": self.capacity, "data": {k: v[slots].clone() for k, v in self.data.items()},
                "episodes": [(n, length) for n, _, length in self.episodes],
                "episode_extras": list(self.episode_extras)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"replay capacity mismatch: checkpoint {state['capacity']}, "
                             f"config {self.capacity}")
        for tensor in self.data.values():
            tensor.zero_()
        self.episodes.clear()
        self.episode_extras = list(state["episode_extras"])
        start = 0
        for number, length in state["episodes"]:
            self.episodes.append((number, start, length))
            start += length
        for name, values in state["data"].items():
            self.data[name][:start] = values
        self.size = start
        self._start_of_free = start % self.capacity
