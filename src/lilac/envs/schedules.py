"""Task schedules: how the hidden task parameters z move over an agent's lifetime.

A schedule maps a task index (the episode index i, counted from 1, or the Open World's
segment index k) to the task's parameters, a dict of float arrays. Deterministic schedules are
functions of the index (the paper's sinusoids); stochastic ones draw a path from p(z'|z) with
their own generator, seeded when the environment's lifetime restarts. A stochastic path is a pure
function of (seed, index), so any task can be revisited (``reset(options={"task_index": k})``)
and a checkpoint needs only the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

Task = dict[str, np.ndarray]


@runtime_checkable
class Schedule(Protocol):
    """What an environment asks of a schedule."""

    def reseed(self, seed: int) -> None:
        """Restart the lifetime: a stochastic schedule draws a fresh path from ``seed``."""

    def task(self, index: int) -> Mapping[str, np.ndarray | float]:
        """The task parameters at ``index``."""


#: What an environment's ``schedule=`` takes: a schedule, or a spec for ``schedule_from_spec``.
ScheduleLike = Schedule | Mapping


def as_task(values: Mapping[str, np.ndarray | float | Sequence[float]]) -> Task:
    """Copy a mapping of parameters into float64 arrays."""
    return {name: np.array(value, dtype=np.float64) for name, value in values.items()}


class FunctionSchedule:
    """A deterministic schedule ``z = fn(index)``, e.g. the paper's sinusoids."""

    def __init__(self, fn: Callable[[int], Mapping[str, np.ndarray | float]], description: str = ""):
        self.fn = fn
        self.description = description

    def reseed(self, seed: int) -> None:
        """Deterministic: nothing to reseed."""

    def task(self, index: int) -> Task:
        return as_task(self.fn(index))

    def __repr__(self) -> str:
        return f"FunctionSchedule({self.description or self.fn!r})"


class ConstantSchedule(FunctionSchedule):
    """A stationary task: the same parameters at every index."""

    def __init__(self, values: Mapping[str, np.ndarray | float]):
        fixed = as_task(values)
        super().__init__(lambda index: fixed, description=f"constant {fixed}")


class _CachedPath:
    """A lazily extended, seeded path z^first, z^first+1, ... of a Markov chain."""

    def __init__(self, first_index: int):
        self.first_index = first_index
        self._seed = 0
        self._rng = np.random.default_rng(0)
        self._path: list[np.ndarray] = []

    def reseed(self, seed: int) -> None:
        self._seed = int(seed)
        self._rng = np.random.default_rng(self._seed)
        self._path = []

    def value(self, index: int, initial: Callable[[np.random.Generator], np.ndarray],
              step: Callable[[np.ndarray, np.random.Generator], np.ndarray]) -> np.ndarray:
        if index < self.first_index:
            raise ValueError(f"task index must be >= {self.first_index} (the schedule's first_index), "
                             f"got {index}; the Open World's segments count from 0, so give its schedules "
                             f"first_index=0")
        position = index - self.first_index
        if not self._path:
            self._path.append(initial(self._rng))
        while len(self._path) <= position:
            self._path.append(step(self._path[-1], self._rng))
        return self._path[position]


def _reflect(values: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Fold values back into [low, high] by mirror reflection at the bounds; a coordinate with
    low == high stays there."""
    width = high - low
    span = np.where(width > 0, 2.0 * width, 1.0)  # no division by a fixed coordinate's zero width
    folded = np.mod(values - low, span)
    return np.where(width > 0, low + np.where(folded > width, 2.0 * width - folded, folded), low)


class GaussianRandomWalk:
    """A bounded Gaussian random walk z' = reflect(z + N(0, step_std^2)) within [low, high].

    A coordinate with low == high (and step_std 0) is fixed: a goal that wanders in its plane at a
    constant height.

    Reflection at the bounds keeps the walk inside the box without piling mass on its faces
    (which clipping would); its stationary distribution is uniform on the box.
    """

    def __init__(self, initial: Mapping[str, np.ndarray | float], step_std: Mapping[str, np.ndarray | float],
                 low: Mapping[str, np.ndarray | float], high: Mapping[str, np.ndarray | float],
                 first_index: int = 1):
        self.initial = as_task(initial)
        self.names = list(self.initial)
        for label, given in (("step_std", step_std), ("low", low), ("high", high)):
            if set(given) != set(self.names):
                raise ValueError(f"GaussianRandomWalk {label} must name the parameters {self.names}, "
                                 f"got {sorted(given)}")
        self.step_std = {n: np.broadcast_to(np.asarray(step_std[n], float), self.initial[n].shape)
                         for n in self.names}
        self.low = {n: np.broadcast_to(np.asarray(low[n], float), self.initial[n].shape)
                    for n in self.names}
        self.high = {n: np.broadcast_to(np.asarray(high[n], float), self.initial[n].shape)
                     for n in self.names}
        for n in self.names:
            if np.any(self.step_std[n] < 0) or not np.all(np.isfinite(self.step_std[n])):
                raise ValueError(f"GaussianRandomWalk step_std[{n!r}] must be finite and >= 0, "
                                 f"got {self.step_std[n]}")
            if np.any(self.high[n] < self.low[n]):
                raise ValueError(f"GaussianRandomWalk needs low <= high for {n!r}, "
                                 f"got low={self.low[n]}, high={self.high[n]}")
            fixed = self.high[n] == self.low[n]
            if np.any(fixed & (self.step_std[n] != 0)):
                raise ValueError(f"GaussianRandomWalk holds {n!r} fixed where low == high, so its step_std "
                                 f"must be 0 there, got step_std={self.step_std[n]}")
            if np.any(self.initial[n] < self.low[n]) or np.any(self.initial[n] > self.high[n]):
                raise ValueError(f"GaussianRandomWalk initial[{n!r}]={self.initial[n]} lies outside "
                                 f"[{self.low[n]}, {self.high[n]}]")
        self._flat_low = np.concatenate([self.low[n].ravel() for n in self.names])
        self._flat_high = np.concatenate([self.high[n].ravel() for n in self.names])
        self._flat_std = np.concatenate([self.step_std[n].ravel() for n in self.names])
        self._path = _CachedPath(first_index)

    def reseed(self, seed: int) -> None:
        self._path.reseed(seed)

    def __repr__(self) -> str:
        def plain(values):
            return {n: np.asarray(v).tolist() for n, v in values.items()}
        return (f"GaussianRandomWalk(initial={plain(self.initial)}, step_std={plain(self.step_std)}, "
                f"low={plain(self.low)}, high={plain(self.high)})")

    def _start(self, rng: np.random.Generator) -> np.ndarray:
        return np.concatenate([self.initial[n].ravel() for n in self.names])

    def _step(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return _reflect(z + self._flat_std * rng.standard_normal(z.shape), self._flat_low, self._flat_high)

    def task(self, index: int) -> Task:
        flat = self._path.value(index, self._start, self._step)
        task, offset = {}, 0
        for n in self.names:
            size = self.initial[n].size
            task[n] = flat[offset:offset + size].reshape(self.initial[n].shape).copy()
            offset += size
        return task


class MarkovJumps:
    """Jumps among a few task modes: each index stays in its mode with ``stay_probability``,
    otherwise moves to another mode drawn uniformly, or by ``transition`` (rows sum to 1) if given."""

    def __init__(self, modes: Sequence[Mapping[str, np.ndarray | float]], stay_probability: float = 0.9,
                 transition: np.ndarray | None = None, initial_mode: int = 0, first_index: int = 1):
        if len(modes) < 2:
            raise ValueError(f"MarkovJumps needs at least 2 modes, got {len(modes)}")
        self.modes = [as_task(m) for m in modes]
        names = list(self.modes[0])
        for m in self.modes[1:]:
            if list(m) != names or any(m[n].shape != self.modes[0][n].shape for n in names):
                raise ValueError(f"MarkovJumps modes must share parameter names and shapes, got {names} "
                                 f"and {list(m)}")
        count = len(self.modes)
        if transition is None:
            if not 0.0 <= stay_probability <= 1.0:
                raise ValueError(f"MarkovJumps stay_probability must lie in [0, 1], got {stay_probability}")
            transition = np.full((count, count), (1.0 - stay_probability) / (count - 1))
            np.fill_diagonal(transition, stay_probability)
        transition = np.asarray(transition, dtype=np.float64)
        if transition.shape != (count, count) or np.any(transition < 0) or \
                not np.allclose(transition.sum(axis=1), 1.0):
            raise ValueError(f"MarkovJumps transition must be a {count}x{count} row-stochastic matrix, "
                             f"got {transition.tolist()}")
        if not 0 <= initial_mode < count:
            raise ValueError(f"MarkovJumps initial_mode must lie in [0, {count - 1}], got {initial_mode}")
        self.transition = transition
        self.initial_mode = initial_mode
        self._path = _CachedPath(first_index)

    def reseed(self, seed: int) -> None:
        self._path.reseed(seed)

    def __repr__(self) -> str:
        modes = [{n: v.tolist() for n, v in m.items()} for m in self.modes]
        return f"MarkovJumps(modes={modes}, transition={self.transition.tolist()})"

    def mode(self, index: int) -> int:
        """The mode the chain is in at ``index``."""
        return int(self._path.value(
            index, lambda rng: np.array(self.initial_mode),
            lambda m, rng: np.array(rng.choice(len(self.modes), p=self.transition[int(m)])))[()])

    def task(self, index: int) -> Task:
        return {n: v.copy() for n, v in self.modes[self.mode(index)].items()}


def sinusoid(offset: float, amplitude: float, rate: float) -> Callable[[int], float]:
    """``offset + amplitude * sin(rate * index)``, the paper's shape of schedule."""
    return lambda index: offset + amplitude * math.sin(rate * index)


def check_rate(rate: float, name: str = "rate") -> float:
    """A rate of change must be a finite number >= 0 (0 is the stationary case)."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number >= 0, got {rate!r}") from None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {rate!r}")
    return value


#: The schedules a JSON-like spec can name (``schedule_from_spec``): kind -> (required, optional keywords).
SPEC_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "constant": (("values",), ()),
    "random_walk": (("initial", "step_std", "low", "high"), ()),
    "markov_jumps": (("modes",), ("stay_probability", "transition", "initial_mode")),
}


def _task_mapping(value, what: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ValueError(f"{what} must map task parameter names to values, got {value!r}")
    return value


def _number(value, what: str, integer: bool = False):
    allowed = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, allowed):
        raise ValueError(f"{what} must be {'an integer' if integer else 'a number'}, got {value!r}")
    return value


def _schedule_from_keywords(kind: str, keywords: dict, first_index: int) -> Schedule:
    if kind == "constant":
        return ConstantSchedule(_task_mapping(keywords["values"], "values"))
    if kind == "random_walk":
        return GaussianRandomWalk(**{k: _task_mapping(v, k) for k, v in keywords.items()},
                                  first_index=first_index)
    modes = keywords["modes"]
    if isinstance(modes, (str, Mapping)) or not isinstance(modes, Sequence):
        raise ValueError(f"modes must be a list of tasks, got {modes!r}")
    if "transition" in keywords and "stay_probability" in keywords:
        raise ValueError("give either transition or stay_probability, not both")
    transition = keywords.get("transition")
    return MarkovJumps([_task_mapping(m, "each mode") for m in modes],
                       stay_probability=_number(keywords.get("stay_probability", 0.9), "stay_probability"),
                       transition=None if transition is None else np.asarray(transition, dtype=np.float64),
                       initial_mode=_number(keywords.get("initial_mode", 0), "initial_mode", integer=True),
                       first_index=first_index)


def schedule_from_spec(spec: Mapping, first_index: int = 1) -> Schedule:
    """A schedule from a plain mapping, as ``--env-kwargs`` JSON and ``config.json`` carry one:
    ``{"kind": K, ...}`` with the keywords of K's class, e.g.
    ``{"kind": "markov_jumps", "modes": [{"goal": [0.1, 0, 0.2]}, {"goal": [-0.1, 0, 0.2]}],
    "stay_probability": 0.8}``. ``first_index`` is the environment's (0 in the Open World)."""
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in SPEC_KINDS:
        raise ValueError(f"schedule kind must be one of {sorted(SPEC_KINDS)}, got {kind!r}")
    required, optional = SPEC_KINDS[kind]
    keywords = {key: value for key, value in spec.items() if key != "kind"}
    unknown = sorted(set(keywords) - set(required) - set(optional))
    if unknown:
        raise ValueError(f"schedule kind {kind!r} takes {list(required + optional)}, got unknown {unknown}")
    missing = [key for key in required if key not in keywords]
    if missing:
        raise ValueError(f"schedule kind {kind!r} needs {missing}")
    try:
        return _schedule_from_keywords(kind, keywords, first_index)
    except (TypeError, ValueError) as error:
        # numpy's conversions raise TypeError for values of the wrong type (a list where a number goes).
        raise ValueError(f"schedule {dict(spec)}: {error}") from None


def representative_tasks(schedule: Schedule, first_index: int) -> list[Mapping[str, np.ndarray]]:
    """Tasks that stand for every task a schedule can give, for checking it before a lifetime starts:
    every mode of Markov jumps, the start and the corners of a random walk's box, else the first."""
    if isinstance(schedule, MarkovJumps):
        return list(schedule.modes)
    if isinstance(schedule, GaussianRandomWalk):
        return [schedule.initial, schedule.low, schedule.high]
    return [schedule.task(first_index)]
