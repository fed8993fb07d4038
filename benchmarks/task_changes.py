"""Returns split by whether the task just changed: for schedules that jump (``markov_jumps``).

A policy that acts on the prior's prediction cannot know of a jump before the episode shows it; one
that updates its latent within the episode (``--filter-within-episode``) can. For each run of one or
more ``benchmarks/learning.py`` results folders, this takes the last ``--final-fraction`` of its
episodes and averages the return separately over the episodes whose task differs from the episode
before's ("changed") and over those whose task is the same ("stayed"). Writes a JSON and a markdown
table, one row per (folder, algorithm), mean and spread across seeds.

    python benchmarks/task_changes.py results/log/pointreach-25-jumps results/log/pointreach-25-jumps-filter \
        --out results/pointreach-25-jumps-task-changes
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shlex
import statistics
import sys
from pathlib import Path

from learning import FINAL_FRACTION, final_episodes
from lilac.io import atomic_write_bytes

RUN_NAME = re.compile(r"^(?P<algo>.+)-s(?P<seed>\d+)$")


def returns_by_change(episodes_csv: Path, final_fraction: float) -> dict[str, float | int]:
    """Mean return over the final episodes whose task changed from the episode before, and over those
    whose task stayed, with the counts of each."""
    with open(episodes_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    task_columns = [c for c in (rows[0] if rows else {}) if c.startswith("task_") and c != "task_index"]
    if not task_columns:
        raise ValueError(f"{episodes_csv} has no task columns (task_<name>...)")
    start = len(rows) - final_episodes(len(rows), final_fraction)
    changed, stayed = [], []
    for i in range(max(start, 1), len(rows)):
        same = all(rows[i][c] == rows[i - 1][c] for c in task_columns)
        (stayed if same else changed).append(float(rows[i]["return"]))
    if not changed or not stayed:
        raise ValueError(f"{episodes_csv}: its final episodes need both changed and unchanged tasks "
                         f"(changed {len(changed)}, stayed {len(stayed)}); is the schedule one that jumps?")
    return {"changed": statistics.fmean(changed), "stayed": statistics.fmean(stayed),
            "changed_episodes": len(changed), "stayed_episodes": len(stayed)}


def summarise(folders: list[Path], final_fraction: float) -> list[dict]:
    """One row per (results folder, algorithm): per-seed splits and their means and spreads."""
    table = []
    for folder in folders:
        runs: dict[str, dict[int, dict]] = {}
        for run in sorted((folder / "runs").iterdir()):
            match = RUN_NAME.match(run.name)
            if match and (run / "episodes.csv").exists():
                runs.setdefault(match["algo"], {})[int(match["seed"])] = returns_by_change(
                    run / "episodes.csv", final_fraction)
        if not runs:
            raise ValueError(f"{folder / 'runs'} holds no <algo>-s<seed> run with an episodes.csv")
        for algo, seeds in runs.items():
            row = {"folder": str(folder), "algo": algo, "seeds": sorted(seeds),
                   "per_seed": [seeds[s] for s in sorted(seeds)]}
            for key in ("changed", "stayed"):
                values = [seeds[s][key] for s in sorted(seeds)]
                row[key] = {"mean": statistics.fmean(values),
                            "std": statistics.pstdev(values) if len(values) > 1 else 0.0}
            table.append(row)
    return table


def markdown(table: list[dict], command: str) -> str:
    lines = [f"`{command}`", "",
             "| folder | algorithm | seeds | return, task changed | return, task stayed |",
             "|---|---|---|---|---|"]
    for row in table:
        lines.append(f"| {Path(row['folder']).name} | {row['algo']} | {len(row['seeds'])} | "
                     f"{row['changed']['mean']:.3f} ± {row['changed']['std']:.3f} | "
                     f"{row['stayed']['mean']:.3f} ± {row['stayed']['std']:.3f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path, help="results folders of benchmarks/learning.py")
    parser.add_argument("--final-fraction", type=float, default=FINAL_FRACTION)
    parser.add_argument("--out", type=Path, required=True, help="output stem: writes OUT.json and OUT.md")
    args = parser.parse_args()
    if not 0.0 < args.final_fraction <= 1.0:
        parser.error(f"--final-fraction must lie in (0, 1], got {args.final_fraction}")
    try:
        table = summarise(args.folders, args.final_fraction)
    except (OSError, ValueError) as error:
        parser.exit(2, f"task_changes.py: error: {error}\n")
    command = shlex.join(["python", "benchmarks/task_changes.py", *sys.argv[1:]])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {"command": command, "final_fraction": args.final_fraction, "rows": table}
    atomic_write_bytes(args.out.with_suffix(".json"), json.dumps(record, indent=2).encode())
    atomic_write_bytes(args.out.with_suffix(".md"), markdown(table, command).encode())
    print(markdown(table, command))


if __name__ == "__main__":
    main()
