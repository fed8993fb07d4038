"""The rate experiment (the paper's Figure 5): final return against the rate at which the goal moves.

The goal of a reaching task moves ``rate`` radians along its circle between episodes; ``rate`` 0 is the
stationary task. For each rate, every (algorithm, seed) runs as in ``benchmarks/learning.py`` (same
run command, same resuming, same summary of each rate under ``--out/rate-<rate>/``), all runs of all
rates sharing one pool of ``--jobs`` processes. Then writes, under ``--out``:

- ``summary.json`` / ``summary.md``: mean return over the last 10% of episodes per rate and algorithm,
  mean and standard deviation across seeds, and each rate's normalised score when the oracle ran;
- ``final_return_by_rate.png``: that mean against the rate, one line per algorithm, spread across seeds.

    python benchmarks/rate.py --env lilac/PointReach-v0 --rates 0 0.2 0.4 0.6 0.8 --total-steps 20000 \\
        --out results/pointreach-rate
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from learning import FINAL_FRACTION, pending_runs, run_folders, run_pool, summarise, write_outputs
from lilac.io import atomic_write_bytes
from lilac.plot import COLORS, save_figure


def rate_args(args: argparse.Namespace, rate: float) -> argparse.Namespace:
    """The ``benchmarks/learning.py`` arguments of one rate."""
    kwargs = {**json.loads(args.env_kwargs or "{}"), "rate": rate}
    name = f"rate-{rate:g}"
    return argparse.Namespace(env=args.env, algos=args.algos, seeds=args.seeds, total_steps=args.total_steps,
                              env_kwargs=json.dumps(kwargs), set=args.set, preset=args.preset,
                              runs_dir=args.runs_dir / name,
                              out=args.out / name, smooth=args.smooth,
                              title=f"{args.env}, rate {rate:g} rad per episode")


def plot_by_rate(summaries: dict[float, dict], output: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = sorted(summaries)
    fig, ax = plt.subplots(figsize=(6, 4))
    for algo in summaries[rates[0]]["algorithms"]:
        means = [summaries[r]["algorithms"][algo]["mean"] for r in rates]
        spreads = [summaries[r]["algorithms"][algo]["std"] for r in rates]
        ax.errorbar(rates, means, yerr=spreads, marker="o", capsize=3, label=algo, color=COLORS.get(algo))
    ax.set_xlabel("rate of change (radians per episode; 0: stationary)")
    ax.set_ylabel(f"mean return, last {int(FINAL_FRACTION * 100)}% of episodes")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, output)


def write_summary(args: argparse.Namespace, summaries: dict[float, dict], command: str) -> dict:
    report = {"env": args.env, "total_steps": args.total_steps, "seeds": args.seeds, "settings": args.set,
              "final_fraction": FINAL_FRACTION, "command": command,
              "by_rate": {f"{rate:g}": {"algorithms": s["algorithms"],
                                        "normalised_score": s.get("normalised_score")}
                          for rate, s in sorted(summaries.items())}}
    lines = [f"# {args.env}: mean return over the last {int(FINAL_FRACTION * 100)}% of episodes, by rate", "",
             f"`{report['command']}`", "", "| rate | " + " | ".join(args.algos) + " | score |",
             "|---|" + "---|" * (len(args.algos) + 1)]
    for rate, entry in report["by_rate"].items():
        cells = [f"{entry['algorithms'][a]['mean']:.3f} ± {entry['algorithms'][a]['std']:.3f}"
                 for a in args.algos]
        score = entry["normalised_score"]
        lines.append(f"| {rate} | " + " | ".join(cells) + f" | {'' if score is None else f'{score:.2f}'} |")
    atomic_write_bytes(args.out / "summary.json", json.dumps(report, indent=2).encode())
    atomic_write_bytes(args.out / "summary.md", ("\n".join(lines) + "\n").encode())
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="lilac/PointReach-v0")
    parser.add_argument("--rates", nargs="+", type=float, default=[0.0, 0.2, 0.4, 0.6, 0.8])
    parser.add_argument("--algos", nargs="+", default=["lilac", "sac", "oracle"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--total-steps", type=int, required=True)
    parser.add_argument("--env-kwargs", default="", help="JSON environment arguments besides the rate")
    parser.add_argument("--set", nargs="*", default=[], help="as in benchmarks/learning.py")
    parser.add_argument("--preset", default="paper", choices=["default", "paper"],
                        help="LILAC's preset, as in benchmarks/learning.py")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    parser.add_argument("--runs-dir", type=Path, default=None,
                        help="where the full runs go (default runs/bench/<out>)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--smooth", type=int, default=10)
    args = parser.parse_args()
    if any(rate < 0 for rate in args.rates):
        parser.error(f"rates must be non-negative radians per episode, got {args.rates}")
    if "rate" in json.loads(args.env_kwargs or "{}"):
        parser.error("give the rates with --rates, not in --env-kwargs")
    args.runs_dir = args.runs_dir or Path("runs/bench") / args.out.name
    per_rate = {rate: rate_args(args, rate) for rate in args.rates}
    run_pool([job for a in per_rate.values() for job in pending_runs(a)], args.jobs)
    command = shlex.join(["python", "benchmarks/rate.py", *sys.argv[1:]])
    summaries = {}
    for rate, a in per_rate.items():
        folders = run_folders(a)
        summaries[rate] = {**summarise(a, folders), "command": command}
        write_outputs(a, folders, summaries[rate])
    args.out.mkdir(parents=True, exist_ok=True)
    plot_by_rate(summaries, args.out / "final_return_by_rate.png", f"{args.env}, {args.total_steps} steps")
    print(json.dumps(write_summary(args, summaries, command), indent=2))


if __name__ == "__main__":
    main()
