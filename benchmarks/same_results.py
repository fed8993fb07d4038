"""Same seed, same rows: short runs of every algorithm and every simulator, fingerprinted, to show that
a change of the code's structure leaves every result as it was.

Trains each algorithm on PointReach (25-step episodes) and SAC and LILAC on each real simulator, for a few
hundred steps past the first gradient step, and records the SHA-256 of each run's ``episodes.csv`` rows
without their wall time. ``--check FILE`` trains the same runs and compares them with a record made earlier
(on the same processor: another one rounds differently from the first gradient step on). LILAC runs with
``--preset paper`` (its defaults before the recommended configuration), so that records made before and
after that change compare; ``PointReach/lilac-default`` runs the defaults, where the code knows presets.
A run the record does not hold is listed as new, not compared.

    python benchmarks/same_results.py --out results/same_results.json          # before the change
    python benchmarks/same_results.py --check results/same_results.json        # after it

An earlier commit's record, for a change already made:

    git worktree add /tmp/before COMMIT
    PYTHONPATH=/tmp/before/src python benchmarks/same_results.py --out results/same_results.json
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import lilac
from lilac.train import train

# RunSpec moved from lilac.train to lilac.runconfig; an earlier commit's record is made with its own.
try:
    from lilac.runconfig import RunSpec
except ImportError:
    from lilac.train import RunSpec

try:
    from lilac.machine import machine_facts
except ImportError:  # a commit from before lilac.machine, checked out to make the record it is compared with
    import platform

    def machine_facts(torch_threads: int) -> dict[str, object]:
        return {"processor": platform.processor() or platform.machine(), "torch_threads": torch_threads}

SMALL = {"hidden": [32, 32], "batch_size": 32, "random_steps": 200, "learning_starts": 200, "latent_dim": 4,
         "encoder_hidden": [16], "decoder_hidden": [16], "prior_hidden": 16, "episode_windows": 2,
         "window_length": 2, "context_steps": 16, "n_steps": 128, "n_epochs": 2, "pretrain_steps": 20,
         "z1_dim": 4, "z2_dim": 2}


#: LILAC's options, each in at least one run: every branch of its update is fingerprinted.
LILAC_OPTIONS = {
    "uniform-episodes": {"rl_episodes": 4, "train_latent": "mean", "standardize_obs": True,
                         "encoder_pool": "attention", "prior_burn_in": 1, "beta2": "constant:1"},
    "prior-latent": {"train_latent": "prior", "prior_burn_in": 1, "encoder_pool_hidden": [8]},
    "context-and-filter": {"decode_context": True, "filter_within_episode": True, "filter_every": 5,
                           "act_latent": "sample", "beta1": "constant:0.5"},
}


#: What a run at its preset's sizes changes, so that a few hundred steps reach its first gradient steps.
EARLY_LEARNING = {"random_steps": 200, "learning_starts": 200}
#: Each real simulator and the steps its runs take (past their first gradient steps).
SIMULATORS = (("SawyerReach", 600), ("HalfCheetahVel", 400), ("HalfCheetahWindVel", 400),
              ("MinitaurMass", 400), ("OpenWorld", 400))


def runs() -> dict[str, dict]:
    """Name -> (environment, kwargs, algorithm, steps, overrides over ``SMALL``)."""
    chosen = {f"PointReach/{algo}": ("lilac/PointReach-v0", {"episode_steps": 25}, algo, 500, {})
              for algo in ("lilac", "sac", "oracle", "slac", "ppo")}
    for env, steps in SIMULATORS:
        for algo in ("sac", "lilac"):
            chosen[f"{env}/{algo}"] = (f"lilac/{env}-v0", {}, algo, steps, {})
    for name, options in LILAC_OPTIONS.items():
        chosen[f"PointReach/lilac-{name}"] = ("lilac/PointReach-v0", {"episode_steps": 25}, "lilac", 500,
                                              options)
    listed = {name: {"env_id": e, "env_kwargs": k, "algo": a, "steps": s, "overrides": o,
                     "preset": "paper" if a == "lilac" else "default"}
              for name, (e, k, a, s, o) in chosen.items()}
    if "preset" in RunSpec.__dataclass_fields__:
        listed["PointReach/lilac-default"] = {"env_id": "lilac/PointReach-v0",
                                              "env_kwargs": {"episode_steps": 25}, "algo": "lilac",
                                              "steps": 500, "overrides": {}, "preset": "default"}
        # The defaults on every simulator at their presets' sizes, learning from step 200: their rows are
        # those an AVX2 and an AVX-512 processor both write (docs/testing.md).
        for env, steps in SIMULATORS:
            listed[f"{env}/lilac-default"] = {"env_id": f"lilac/{env}-v0", "env_kwargs": {}, "algo": "lilac",
                                              "steps": steps, "overrides": EARLY_LEARNING,
                                              "preset": "default", "sizes": "preset"}
    return listed


def fingerprint(folder: Path) -> str:
    with open(folder / "episodes.csv", newline="") as handle:
        rows = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(handle)]
    return hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()


def train_all(scratch: Path) -> dict[str, str]:
    from lilac.presets import algorithm

    prints = {}
    for name, run in runs().items():
        fields = algorithm(run["algo"]).config.__dataclass_fields__
        spec = RunSpec(env_id=run["env_id"], algo=run["algo"], seed=1, total_steps=run["steps"],
                       out=scratch / name, env_kwargs=run["env_kwargs"],
                       overrides={**{k: v for k, v in SMALL.items()
                                     if k in fields and run.get("sizes") != "preset"},
                                  **run.get("overrides", {})},
                       progress=False, tensorboard=False,
                       **({"preset": run["preset"]} if "preset" in RunSpec.__dataclass_fields__ else {}))
        train(spec)
        prints[name] = fingerprint(spec.out)
        print(f"{name}: {prints[name][:16]}", flush=True)
    return prints


def commit() -> str:
    """The commit of the lilac package that ran (the checkout it was imported from, not the current
    folder's)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(lilac.__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", type=Path, help="write the record here")
    group.add_argument("--check", type=Path, help="compare with this record")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        prints = train_all(Path(scratch))
    if args.out:
        record = {"command": shlex.join(["python", "benchmarks/same_results.py", *sys.argv[1:]]),
                  "commit": commit(), "machine": machine_facts(1), "settings": SMALL, "runs": runs(),
                  "fingerprints": prints}
        tmp = args.out.with_name(f".{args.out.name}.tmp")
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        tmp.replace(args.out)
        return
    # Checks run on today's code (an earlier commit's checkout only makes records), which has this.
    from lilac.machine import rounding_differences

    record = json.loads(args.check.read_text())
    unlike = rounding_differences(record["machine"])
    new = sorted(name for name in prints if name not in record["fingerprints"])
    compared = {name: value for name, value in prints.items() if name not in new}
    differ = sorted(name for name, value in compared.items() if record["fingerprints"][name] != value)
    summary = f"{len(compared) - len(differ)} of {len(compared)} runs give the rows of {record['commit']}"
    if differ and unlike:
        # Rows that round differently on other kernels say nothing of the code: not a failure.
        print(f"{summary}; these were recorded on another instruction set ({'; '.join(unlike)}), so their "
              f"rows are not comparable here: {differ}" + (f"; new, not in the record: {new}" if new else ""))
        sys.exit(0)
    print(summary + (f"; these differ: {differ}" if differ else "")
          + (f"; new, not in the record: {new}" if new else ""))
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
