"""Learning benchmark: several algorithms x seeds on one environment, then curves and a table.

Runs ``lilac train`` for each (algorithm, seed), ``--jobs`` at a time with one torch thread each,
resuming runs that already exist (so a killed benchmark continues) and leaving finished ones alone
(a run folder whose ``episodes.csv`` has reached ``--total-steps`` needs no checkpoint, so the
committed ``config.json`` and ``episodes.csv`` of earlier seeds can be copied in and a benchmark
extended by more seeds). Then writes, under ``--out``:

- ``summary.json`` / ``summary.md``: mean return over the last 10% of each run's episodes, mean and
  standard deviation across seeds, and the normalised score (LILAC - SAC) / (oracle - SAC);
- ``learning_curves.png``;
- ``runs/<algo>-s<seed>/``: each run's ``config.json`` and ``episodes.csv``.

    python benchmarks/learning.py --env lilac/PointReach-v0 --total-steps 30000 --out results/log/pointreach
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
import time
from pathlib import Path
from typing import Any

from lilac.agents.lilac import LILACConfig
from lilac.agents.sac import SACConfig
from lilac.sweep import steps_logged

FINAL_FRACTION = 0.1
#: Settings given without an owner go to LILAC alone when only LILAC's config has them (SLAC takes its
#: own model sizes from its presets).
LILAC_ONLY = set(LILACConfig.__dataclass_fields__) - set(SACConfig.__dataclass_fields__)


def run_command(args: argparse.Namespace, algo: str, seed: int, folder: Path) -> list[str]:
    command = [sys.executable, "-m", "lilac.cli", "train", args.env, "--algo", algo, "--seed", str(seed),
               "--total-steps", str(args.total_steps), "--out", str(folder), "--threads", "1",
               "--no-progress"]
    if args.env_kwargs:
        command += ["--env-kwargs", args.env_kwargs]
    for assignment in args.set:
        key, _, value = assignment.partition("=")
        owner, _, name = key.rpartition(":")
        name = name.replace("-", "_")
        if owner and algo not in owner.split(","):
            continue
        if name in LILAC_ONLY and algo != "lilac":
            continue
        command += [f"--{name.replace('_', '-')}", value]
    if (folder / "config.json").exists():
        command.append("--resume")
    elif algo == "lilac" and args.preset != "default":
        command += ["--preset", args.preset]
    return command


def run_pool(jobs: list[tuple[list[str], Path]], width: int) -> None:
    """Run each (command, run folder), ``width`` at a time, each logging to ``<folder>.log`` beside it."""
    jobs = list(jobs)
    running: list[tuple[subprocess.Popen, Path, Any]] = []
    failures = []
    while jobs or running:
        while jobs and len(running) < width:
            command, folder = jobs.pop(0)
            folder.parent.mkdir(parents=True, exist_ok=True)
            log = open(folder.parent / f"{folder.name}.log", "a")  # noqa: SIM115  (closed when the run ends)
            running.append((subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), folder, log))
            print(f"started {folder}", flush=True)
        time.sleep(2.0)
        for entry in list(running):
            process, folder, log = entry
            if process.poll() is not None:
                running.remove(entry)
                log.close()
                print(f"finished {folder} (exit {process.returncode})", flush=True)
                if process.returncode != 0:
                    failures.append(str(folder))
    if failures:
        raise SystemExit(f"runs failed: {failures}; see their logs beside them")


def run_folders(args: argparse.Namespace) -> dict[tuple[str, int], Path]:
    """Each (algorithm, seed)'s run folder under ``args.runs_dir``."""
    return {(algo, seed): args.runs_dir / f"{algo}-s{seed}" for algo in args.algos for seed in args.seeds}


def pending_runs(args: argparse.Namespace) -> list[tuple[list[str], Path]]:
    """The (command, folder) of every run of ``args`` that has not reached ``args.total_steps``."""
    return [(run_command(args, algo, seed, folder), folder)
            for (algo, seed), folder in run_folders(args).items()
            if steps_logged(folder) < args.total_steps]


def launch_all(args: argparse.Namespace) -> dict[tuple[str, int], Path]:
    run_pool(pending_runs(args), args.jobs)
    return run_folders(args)


def final_episodes(count: int, fraction: float = FINAL_FRACTION) -> int:
    """How many of a run's ``count`` episodes its final score averages: ``fraction`` of them, at least one."""
    return max(1, int(round(fraction * count)))


def final_return(folder: Path) -> float:
    with open(folder / "episodes.csv", newline="") as handle:
        returns = [float(row["return"]) for row in csv.DictReader(handle)]
    return statistics.fmean(returns[-final_episodes(len(returns)):])


def summarise(args: argparse.Namespace, folders: dict[tuple[str, int], Path]) -> dict:
    per_algo: dict[str, dict] = {}
    for algo in args.algos:
        values = [final_return(folders[(algo, seed)]) for seed in args.seeds]
        per_algo[algo] = {"per_seed": values, "mean": statistics.fmean(values),
                          "std": statistics.pstdev(values) if len(values) > 1 else 0.0}
    summary = {"env": args.env, "env_kwargs": args.env_kwargs, "total_steps": args.total_steps,
               "seeds": args.seeds, "settings": args.set, "final_fraction": FINAL_FRACTION,
               "command": shlex.join(["python", "benchmarks/learning.py", *sys.argv[1:]]),
               "algorithms": per_algo}
    if {"lilac", "sac", "oracle"} <= set(per_algo):
        lilac, sac, oracle = (per_algo[a]["mean"] for a in ("lilac", "sac", "oracle"))
        summary["normalised_score"] = (lilac - sac) / (oracle - sac) if oracle != sac else None
    return summary


def write_outputs(args: argparse.Namespace, folders: dict[tuple[str, int], Path], summary: dict) -> None:
    from lilac.plot import plot_runs

    args.out.mkdir(parents=True, exist_ok=True)
    for (algo, seed), folder in folders.items():
        target = args.out / "runs" / f"{algo}-s{seed}"
        target.mkdir(parents=True, exist_ok=True)
        for name in ("config.json", "episodes.csv"):
            shutil.copy2(folder / name, target / name)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    lines = [f"# {args.env}: mean return over the last {int(FINAL_FRACTION * 100)}% of episodes", "",
             f"`{summary['command']}`", "", "| algorithm | mean | std across seeds | per seed |",
             "|---|---|---|---|"]
    for algo, row in summary["algorithms"].items():
        lines.append(f"| {algo} | {row['mean']:.3f} | {row['std']:.3f} | "
                     f"{', '.join(f'{v:.3f}' for v in row['per_seed'])} |")
    if summary.get("normalised_score") is not None:
        lines += ["", f"Normalised score (LILAC − SAC) / (oracle − SAC): "
                      f"**{summary['normalised_score']:.2f}**"]
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    plot_runs([args.out / "runs"], args.out / "learning_curves.png", smooth=args.smooth, title=args.title)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True)
    parser.add_argument("--algos", nargs="+", default=["lilac", "sac", "oracle"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--total-steps", type=int, required=True)
    parser.add_argument("--env-kwargs", default="")
    parser.add_argument("--set", nargs="*", default=[],
                        help="hyperparameters as name=value, "
                             "or algo[,algo...]:name=value for those algorithms only")
    parser.add_argument("--preset", default="paper", choices=["default", "paper"],
                        help="LILAC's preset: the research log's commands ran before the recommended LILAC "
                             "became the default, so they reproduce with 'paper'")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    parser.add_argument("--runs-dir", type=Path, default=None,
                        help="where the full runs go (default runs/bench/<out>)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--smooth", type=int, default=10)
    parser.add_argument("--title", default=None)
    args = parser.parse_args()
    for assignment in args.set:
        if "=" not in assignment:
            parser.error(f"--set takes name=value, got {assignment!r}")
    args.runs_dir = args.runs_dir or Path("runs/bench") / args.out.name
    folders = launch_all(args)
    summary = summarise(args, folders)
    write_outputs(args, folders, summary)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
