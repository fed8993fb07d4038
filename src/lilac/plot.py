"""Learning curves: return per episode against environment steps, mean and spread across seeds."""

from __future__ import annotations

import csv
import json
import textwrap
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: A fixed colour per algorithm so figures agree with each other.
COLORS = {"lilac": "tab:purple", "sac": "tab:blue", "oracle": "tab:gray", "slac": "tab:green",
          "ppo": "tab:orange"}


def find_runs(paths: Iterable[Path]) -> list[Path]:
    """Run folders (those with a config.json and an episodes.csv) at or below ``paths``."""
    runs = []
    for path in paths:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no such run folder: {path}")
        candidates = ([path] if (path / "config.json").exists()
                      else sorted(p.parent for p in path.rglob("config.json")))
        runs += [c for c in candidates if (c / "episodes.csv").exists()]
    if not runs:
        raise FileNotFoundError(f"no runs (config.json with episodes.csv) under {[str(p) for p in paths]}")
    return runs


def read_curve(run: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(run / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    steps = np.array([float(r["env_steps"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    return steps, returns


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start)."""
    if window <= 1 or len(values) == 0:
        return values
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(1, len(values) + 1) - counts]) / counts


def curves_by_algorithm(runs: Sequence[Path], smooth: int) -> dict[str, dict[str, list]]:
    """{env_id: {algo: [(steps, smoothed returns), ...]}}"""
    grouped: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        try:
            config = json.loads((run / "config.json").read_text())
            env_id, algo = config["env_id"], config["algo"]
            steps, returns = read_curve(run)
        except (json.JSONDecodeError, KeyError, ValueError) as error:
            raise ValueError(f"cannot read the run in {run} ({type(error).__name__}: {error})") from None
        if len(steps):
            grouped[env_id][algo].append((steps, moving_average(returns, smooth)))
    if not grouped:
        raise ValueError(f"no episodes logged yet in {[str(r) for r in runs]}")
    return grouped


def mean_and_spread(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 200):
    """Interpolate each seed's curve onto a shared step grid; mean and standard deviation across seeds."""
    end = min(c[0][-1] for c in curves)
    start = max(c[0][0] for c in curves)
    grid = np.linspace(start, end, points) if end > start else np.array([end])
    values = np.stack([np.interp(grid, s, r) for s, r in curves])
    return grid, values.mean(0), values.std(0)


def save_figure(fig: Any, output: Path) -> Path:
    """Write a matplotlib figure as a PNG atomically (a temporary file renamed over ``output``)."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.stem}.tmp.png")
    fig.savefig(tmp, dpi=120)
    tmp.replace(output)
    return output


#: Characters per line of a plot's title, about what a 6-inch-wide axes holds at the medium font size.
TITLE_WIDTH = 70


def plot_runs(paths: Iterable[Path], output: Path, smooth: int = 10, title: str | None = None) -> Path:
    from matplotlib.figure import Figure

    grouped = curves_by_algorithm(find_runs(paths), smooth)
    envs = sorted(grouped)
    # A Figure of its own, not pyplot's: plotting leaves the caller's backend and open figures alone.
    fig = Figure(figsize=(6 * len(envs), 4))
    axes = fig.subplots(1, len(envs), squeeze=False)
    for ax, env_id in zip(axes[0], envs):
        for algo in sorted(grouped[env_id]):
            curves = grouped[env_id][algo]
            grid, mean, spread = mean_and_spread(curves)
            color = COLORS.get(algo)
            ax.plot(grid, mean, label=f"{algo} ({len(curves)} seed{'s' if len(curves) > 1 else ''})",
                    color=color)
            ax.fill_between(grid, mean - spread, mean + spread, alpha=0.2, color=color)
        # Wrapped to the axes' width: a benchmark's title names its settings and runs long.
        ax.set_title(textwrap.fill(title or env_id, TITLE_WIDTH), fontsize="medium")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(f"episode return (moving average of {smooth})")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    return save_figure(fig, output)
