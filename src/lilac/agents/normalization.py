"""Running statistics for normalising inputs and targets."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

#: The statistics start as a pseudo-sample of this weight with mean 0 and variance 1, so that the first
#: real samples are not divided by a zero spread.
PRIOR_COUNT = 1e-4
NORM_EPS = 1e-8


class RunningMeanStd:
    """Running mean and population variance of a stream of samples (Welford's and Chan's updates)."""

    def __init__(self, shape: tuple[int, ...] = ()):
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = PRIOR_COUNT

    def update(self, sample: np.ndarray | float) -> None:
        """Add one sample."""
        sample = np.asarray(sample, np.float64)
        count = self.count + 1.0
        delta = sample - self.mean
        self.mean = self.mean + delta / count
        self.var = (self.var * self.count + delta * (sample - self.mean)) / count
        self.count = count

    def update_batch(self, samples: np.ndarray) -> None:
        """Add a batch of samples along the first axis (the parallel combination of two moment sets)."""
        samples = np.asarray(samples, np.float64)
        n = samples.shape[0]
        if n == 0:
            return
        batch_mean, batch_var = samples.mean(0), samples.var(0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def std(self) -> np.ndarray:
        return np.sqrt(self.var + NORM_EPS)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.var, self.count = state["mean"].copy(), state["var"].copy(), state["count"]


class RunningStandardizer:
    """Rows in units of the running mean and spread of the rows seen so far, as float32 tensors."""

    def __init__(self, dim: int):
        self.stats = RunningMeanStd((dim,))
        self._refresh()

    def _refresh(self) -> None:
        self.mean, self.std = (torch.as_tensor(x, dtype=torch.float32)
                               for x in (self.stats.mean, self.stats.std()))

    def update(self, rows: np.ndarray | torch.Tensor) -> None:
        """Add a batch of rows (N, dim) to the statistics."""
        self.stats.update_batch(rows.detach().cpu().numpy() if isinstance(rows, torch.Tensor)
                                else np.asarray(rows))
        self._refresh()

    def __call__(self, raw: torch.Tensor) -> torch.Tensor:
        return (raw - self.mean) / self.std

    def state_dict(self) -> dict[str, Any]:
        return self.stats.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stats.load_state_dict(state)
        self._refresh()


def standardized(obs: torch.Tensor, scale: RunningStandardizer, enabled: bool) -> torch.Tensor:
    """What an actor and critic read of s with the ``standardize_obs`` option: ``obs`` in units of the running
    statistics of the observations lived so far, or as it is."""
    return scale(obs) if enabled else obs
