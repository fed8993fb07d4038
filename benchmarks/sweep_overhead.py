"""What `lilac sweep` costs over the same runs started by hand.

A grid of ``--cells`` short PointReach cells (SAC and LILAC, 25-step episodes) is trained twice per round:
by hand, as that many ``lilac train`` commands run ``--jobs`` at a time (what a user would type, each a
fresh process), and by ``lilac sweep --jobs`` over a grid file of the same cells. Rounds alternate the two
and each starts from empty folders; the report gives each round's wall times and the median ratio
(sweep / by hand, below 1 when the sweep is faster). Both arms must write the same ``episodes.csv``.

    python benchmarks/sweep_overhead.py --cells 8 --steps 1500 --rounds 3 --out results/sweep_overhead.json
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lilac  # noqa: F401
from lilac.experiments import load_experiment
from lilac.io import atomic_write_bytes
from lilac.machine import machine_facts

SETTINGS = {"hidden": [64, 64], "random_steps": 500, "learning_starts": 500}


def grid_file(folder: Path, cells: int, steps: int) -> Path:
    """A grid of ``cells`` cells: SAC and LILAC, ``cells // 2`` seeds each."""
    settings = "{" + ", ".join(f"{k} = {json.dumps(v)}" for k, v in SETTINGS.items()) + "}"
    text = [f"seeds = {list(range(cells // 2))}", "[environments.PointReach]", 'id = "lilac/PointReach-v0"',
            "kwargs = { episode_steps = 25 }", f"steps = {{ quick = {steps} }}"]
    for algo in ("sac", "lilac"):
        text += [f"[methods.{algo}]", f'algo = "{algo}"', f"overrides = {settings}"]
    path = folder / "grid.toml"
    path.write_text("\n".join(text) + "\n")
    return path


def by_hand(grid: Path, out: Path, jobs: int) -> float:
    """Wall seconds of the grid's `lilac train` commands, ``jobs`` at a time."""
    commands = [shlex.split(cell.command(out)) + ["--no-progress"] for cell in load_experiment(grid).cells()]
    started = time.perf_counter()
    running: list[subprocess.Popen] = []
    while commands or running:
        while commands and len(running) < jobs:
            command = commands.pop(0)
            running.append(subprocess.Popen([sys.executable, "-m", "lilac.cli", *command[1:]],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(0.05)
        for process in [p for p in running if p.poll() is not None]:
            if process.returncode != 0:
                raise SystemExit(f"a hand-started run failed: {shlex.join(process.args)}")
            running.remove(process)
    return time.perf_counter() - started


def by_sweep(grid: Path, out: Path, jobs: int) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lilac.cli", "sweep", str(grid), "--out", str(out),
                    "--jobs", str(jobs)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(handle)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1500, help="environment steps per cell")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="JSON report")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="sweep-overhead-"))
    try:
        grid = grid_file(scratch, args.cells, args.steps)
        rounds = []
        for k in range(args.rounds):
            hand_out, sweep_out = scratch / f"hand-{k}", scratch / f"sweep-{k}"
            # Alternate which arm goes first, so that a drift of the machine's speed favours neither.
            if k % 2 == 0:
                hand, swept = by_hand(grid, hand_out, args.jobs), by_sweep(grid, sweep_out, args.jobs)
            else:
                swept, hand = by_sweep(grid, sweep_out, args.jobs), by_hand(grid, hand_out, args.jobs)
            for cell in load_experiment(grid).cells():
                if rows(cell.folder(hand_out)) != rows(cell.folder(sweep_out)):
                    raise SystemExit(f"{cell.key}: the sweep's episodes.csv differs "
                                     "from the hand-started run's")
            rounds.append({"by_hand_s": round(hand, 2), "sweep_s": round(swept, 2),
                           "ratio": round(swept / hand, 4)})
            print(json.dumps(rounds[-1]), flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    report = {"command": shlex.join(["python", "benchmarks/sweep_overhead.py", *sys.argv[1:]]),
              "cells": args.cells, "steps_per_cell": args.steps, "jobs": args.jobs, "settings": SETTINGS,
              "rounds": rounds, "median_ratio": statistics.median(r["ratio"] for r in rounds),
              "machine": machine_facts(torch_threads=1)}
    print(json.dumps(report, indent=2))
    if args.out:
        atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
