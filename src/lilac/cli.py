"""The ``lilac`` command: train, resume, plot, evaluate, sweep a grid, report it, and inspect presets
and environments."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any

from lilac.agents.config import field_help, parse_value
from lilac.presets import ALGORITHMS, PRESETS, algorithm, resolve_config


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default unless it has none (the hyperparameters state their own)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def _field_table() -> dict[str, dict[str, tuple[str, Any]]]:
    """{field: {algorithm: (help, default)}} over every registered algorithm's config."""
    table: dict[str, dict[str, tuple[str, Any]]] = {}
    for algo, spec in ALGORITHMS.items():
        helps = field_help(spec.config)
        for f in dataclasses.fields(spec.config):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            table.setdefault(f.name, {})[algo] = (helps[f.name], default)
    return table


def _describe(per_algo: dict[str, tuple[str, Any]]) -> str:
    """One help line: the field's help, and its default for each algorithm that has it."""
    texts = list(dict.fromkeys(text for text, _ in per_algo.values()))
    defaults: dict[str, list[str]] = {}
    for algo, (_, default) in per_algo.items():
        defaults.setdefault(json.dumps(default), []).append(algo)
    shown = "; ".join(f"{', '.join(algos)}: default {value}" for value, algos in defaults.items())
    return f"{' / '.join(texts)} [{shown}]"


def _owners(name: str) -> list[str]:
    return [a for a, spec in ALGORITHMS.items() if name in spec.config.__dataclass_fields__]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lilac",
        description="Deep RL amidst lifelong non-stationarity: train LILAC and baselines on DP-MDPs.",
        formatter_class=_HelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train (or --resume) one run",
                                formatter_class=_HelpFormatter)
    train.add_argument("env_id", help="environment id: lilac/SawyerReach-v0 (see `lilac envs`), any "
                                      "registered Gymnasium id with Box spaces (Pendulum-v1), or MODULE:ID")
    train.add_argument("--algo", default="lilac", help=f"algorithm: {', '.join(sorted(ALGORITHMS))}")
    train.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                       help="import MODULE first, e.g. the package that registers ENV_ID (repeatable)")
    train.add_argument("--segment-steps", type=int, default=None, metavar="N",
                       help="cut a never-ending environment into episodes of N steps")
    train.add_argument("--seed", type=int, default=0, help="random seed")
    train.add_argument("--total-steps", type=int, default=100_000,
                       help="environment steps; the run stops after the episode that reaches it")
    train.add_argument("--out", type=Path, default=None,
                       help="run folder (default: runs/<env>-<algo>-s<seed>)")
    train.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    train.add_argument("--env-kwargs", type=json.loads, default={},
                       help='JSON keyword arguments for the environment, e.g. \'{"rate": 0.2}\'')
    train.add_argument("--checkpoint-interval", type=float, default=120.0, help="seconds between checkpoints")
    train.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    train.add_argument("--device", default="cpu", choices=["cpu", "cuda", "auto"],
                       help="where the networks and the replay live (auto: CUDA when there is a GPU)")
    train.add_argument("--preset", default="default", choices=sorted(PRESETS),
                       help="default: the recommended configuration; paper: Appendix B and Algorithm 1 as "
                            "the paper reads (LILAC's switches off). A resumed run keeps its own")
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.add_argument("--no-tensorboard", action="store_true", help="write no TensorBoard scalars")
    hyper = train.add_argument_group(
        "hyperparameters", "defaults are the algorithm's, then the environment's Appendix B entry, then "
                           "--preset (print them with `lilac config ENV --algo ALGO`)")
    for name, per_algo in _field_table().items():
        hyper.add_argument(f"--{name.replace('_', '-')}", dest=f"hp_{name}", default=None, metavar="V",
                           help=_describe(per_algo))

    plot = commands.add_parser("plot", help="learning curves of one or more runs",
                               formatter_class=_HelpFormatter)
    plot.add_argument("runs", nargs="+", type=Path, help="run folders, or folders containing run folders")
    plot.add_argument("-o", "--output", type=Path, default=Path("learning_curves.png"), help="PNG to write")
    plot.add_argument("--smooth", type=int, default=10, help="moving-average window, in episodes")
    plot.add_argument("--title", default=None, help="figure title (default: the environment id)")

    evaluate = commands.add_parser(
        "evaluate",
        help="play a run's agent on the episodes that come next in its lifetime, learning nothing",
        formatter_class=_HelpFormatter,
        description="Restores the run from its last checkpoint (the folder is only read) and plays the "
                    "episodes that follow, acting as in training but with the policy's mean action; "
                    "no episode is stored and nothing is learned, so a checkpoint always evaluates the same.")
    evaluate.add_argument("run", type=Path, help="a run folder written by `lilac train`")
    evaluate.add_argument("--episodes", type=int, default=10, help="coming episodes to play")
    evaluate.add_argument("--stochastic", action="store_true",
                          help="sample the policy's actions instead of taking their mean (LILAC's latent is "
                               "the prior's mean or a sample as the run's --act-latent says, either way)")
    evaluate.add_argument("--out", type=Path, default=None, help="CSV of the episodes (default: none)")
    evaluate.add_argument("--video", type=Path, default=None,
                          help="GIF of the first --video-episodes episodes")
    evaluate.add_argument("--video-episodes", type=int, default=1, help="episodes the video shows")
    evaluate.add_argument("--threads", type=int, default=1, help="torch threads")

    config = commands.add_parser("config", help="print the resolved hyperparameters for an environment",
                                 formatter_class=_HelpFormatter)
    config.add_argument("env_id", help="environment id, e.g. lilac/SawyerReach-v0 (see `lilac envs`)")
    config.add_argument("--algo", default="lilac", help=f"algorithm: {', '.join(sorted(ALGORITHMS))}")
    config.add_argument("--preset", default="default", choices=sorted(PRESETS),
                        help="default: the recommended configuration; paper: Appendix B as the paper reads")

    commands.add_parser("envs", help="list the registered lilac environments")

    sweep = commands.add_parser(
        "sweep", help="train every cell of an experiment grid (environments x methods x seeds)",
        formatter_class=_HelpFormatter,
        description="Trains each cell of the grid in FILE as a run folder "
                    "OUT/<environment>/<method>/s<seed>. Finished cells are skipped, interrupted ones "
                    "resumed, failing ones recorded in OUT/sweep.json while the others go on: the same "
                    "command again finishes the grid.")
    sweep.add_argument("file", nargs="?", default=None,
                       help="experiment file (TOML), or the name of a grid that ships with lilac: figure4, "
                            "figure5 (see --list)")
    sweep.add_argument("--list", action="store_true", help="list the shipped grids and their scales")
    sweep.add_argument("--out", type=Path, default=None, help="folder of the grid's run folders (required)")
    sweep.add_argument("--scale", default=None, help="budget scale named in the file (default: the file's)")
    sweep.add_argument("--jobs", type=int, default=0, help="cells at a time (0: one per core)")
    sweep.add_argument("--backend", default="local", choices=["local", "ray"],
                       help="local: a pool of processes; ray: one Ray task per cell "
                            "(pip install 'lilac[ray]')")
    sweep.add_argument("--ray-address", default=None,
                       help="Ray cluster to join ('auto', or HOST:PORT of `ray start --head`); "
                            "default: a local Ray")
    sweep.add_argument("--only", action="append", default=[], metavar="GLOB",
                       help="only cells whose ENVIRONMENT/METHOD/sSEED matches, "
                            "e.g. '*/lilac/*' (repeatable)")
    sweep.add_argument("--seeds", default=None, metavar="SEEDS",
                       help="seeds to run in place of the file's, e.g. '0-4' or '3,4' "
                            "(default: the file's)")
    sweep.add_argument("--threads", type=int, default=1, help="torch threads per cell")
    sweep.add_argument("--checkpoint-interval", type=float, default=120.0,
                       help="seconds between a cell's checkpoints")
    sweep.add_argument("--dry-run", action="store_true",
                       help="print the cells, their state and commands; run nothing")

    report = commands.add_parser(
        "report", help="statistics and figures of a folder of runs (a sweep's, or any)",
        formatter_class=_HelpFormatter,
        description="IQM of the final returns with 95% stratified-bootstrap intervals (rliable), "
                    "the normalised score (LILAC - SAC) / (oracle - SAC), the probability that LILAC "
                    "improves on each baseline, and learning curves with interval bands: report.md, "
                    "report.json and figures.")
    report.add_argument("runs", type=Path, help="folder of run folders, e.g. the --out of `lilac sweep`")
    report.add_argument("--out", type=Path, default=None, help="report folder (default: RUNS/report)")
    report.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    return parser


def hyperparameter_overrides(args: argparse.Namespace) -> dict[str, Any]:
    spec = algorithm(args.algo)
    fields = spec.config.__dataclass_fields__
    overrides = {}
    for key, text in vars(args).items():
        if not key.startswith("hp_") or text is None:
            continue
        name = key[3:]
        if name not in fields:
            raise ValueError(f"--{name.replace('_', '-')} does not apply to --algo {args.algo} "
                             f"(it belongs to {', '.join(_owners(name))})")
        overrides[name] = parse_value(spec.config, name, text)
    return overrides


def _train(args: argparse.Namespace) -> int:
    from lilac.runconfig import RunSpec
    from lilac.train import train

    algorithm(args.algo)
    out = args.out or Path("runs") / f"{args.env_id.replace('/', '_')}-{args.algo}-s{args.seed}"
    spec = RunSpec(env_id=args.env_id, algo=args.algo, seed=args.seed, total_steps=args.total_steps, out=out,
                   env_kwargs=args.env_kwargs, overrides=hyperparameter_overrides(args),
                   checkpoint_interval_s=args.checkpoint_interval, threads=args.threads,
                   progress=not args.no_progress, tensorboard=not args.no_tensorboard,
                   imports=tuple(args.imports), segment_steps=args.segment_steps, device=args.device,
                   preset=args.preset)
    folder = train(spec, resume=args.resume)
    print(f"run written to {folder}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from lilac.plot import plot_runs

    path = plot_runs(args.runs, args.output, smooth=args.smooth, title=args.title)
    print(f"wrote {path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from lilac.evaluate import EvaluationSpec, evaluate, summary

    rows = evaluate(EvaluationSpec(run=args.run, episodes=args.episodes, stochastic=args.stochastic,
                                   out=args.out, video=args.video, video_episodes=args.video_episodes,
                                   threads=args.threads))
    for row in rows:
        print(f"episode {row['episode']} (task {row['task_index']}): return {row['return']:.3f}")
    print(summary(rows))
    for path in (args.out, args.video):
        if path:
            print(f"wrote {path}")
    return 0


def _config(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from lilac.envs import ENVIRONMENTS

    if args.env_id not in gym.registry:
        raise ValueError(f"unknown environment {args.env_id!r}; lilac environments: {list(ENVIRONMENTS)}")
    print(json.dumps(dataclasses.asdict(resolve_config(args.env_id, args.algo, preset=args.preset)),
                     indent=2))
    return 0


def _envs(args: argparse.Namespace) -> int:
    from lilac.envs import ENVIRONMENTS

    for env_id in ENVIRONMENTS:
        print(env_id)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from lilac.experiments import load_experiment, parse_seeds, shipped_grids
    from lilac.sweep import SweepOptions, dry_run, failed_cells, selected_cells, summary_line, sweep

    if args.list:
        for name, path in shipped_grids().items():
            grid = load_experiment(path)
            print(f"{name}: {grid.description} (scales: {', '.join(grid.scales)}; "
                  f"default {grid.default_scale})")
        return 0
    if args.file is None or args.out is None:
        raise ValueError("lilac sweep needs an experiment (a file, or a shipped grid's name: see --list) and "
                         "--out FOLDER")
    experiment = load_experiment(args.file)
    options = SweepOptions(out=args.out, scale=args.scale, jobs=args.jobs, backend=args.backend,
                           ray_address=args.ray_address, only=tuple(args.only),
                           seeds=parse_seeds(args.seeds) if args.seeds is not None else (),
                           threads=args.threads, checkpoint_interval_s=args.checkpoint_interval)
    if args.dry_run:
        dry_run(selected_cells(experiment, options), args.out)
        return 0
    states = sweep(experiment, options)
    print(summary_line(states, args.out), file=sys.stderr if failed_cells(states) else sys.stdout)
    return 1 if failed_cells(states) else 0


def _report(args: argparse.Namespace) -> int:
    from lilac.report import write_report

    out = write_report(args.runs, args.out or args.runs / "report", reps=args.reps)
    print(f"wrote {out / 'report.md'}, {out / 'report.json'} and the figures beside them")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from lilac.runconfig import RunError
    from lilac.sweep import SweepError

    handlers = {"train": _train, "plot": _plot, "evaluate": _evaluate, "config": _config, "envs": _envs,
                "sweep": _sweep, "report": _report}
    try:
        return handlers[args.command](args)
    except (RunError, SweepError, ValueError, FileNotFoundError) as error:
        print(f"lilac {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        advice = {"train": "; resume with --resume",
                  "sweep": "; the same command finishes the grid"}.get(args.command, "")
        print(f"lilac {args.command}: interrupted{advice}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output (e.g. `| head`) left early; before OSError, its base
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:  # a full disk, a folder that became unwritable
        print(f"lilac {args.command}: error: {error.strerror or error}"
              f"{f' ({error.filename})' if error.filename else ''}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
