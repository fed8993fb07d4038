"""Where an update's time goes: our SAC and LILAC updates under ``torch.profiler``, by part.

The updates of ``benchmarks/throughput.py`` (SAC on HalfCheetah-v5 with 2x256 networks and batch 256;
LILAC with its lilac/HalfCheetahVel-v0 preset, timed past the preset's beta switches), one torch
thread. Each top-level operator's time goes to the outermost network whose forward pass ran it
(actor, critics, encoder, decoder, prior), to the backward pass, to the optimizer (zero_grad and the
Adam step), or to the rest of the update (replay sampling, losses, the target network's averaging).
The parts count time inside operators; the time between them (Python, and the profiler's own
bookkeeping) is reported as one remainder. All of it is wall time: run it on a quiet machine.
Profiling slows every operator, so the parts are shares of a slowed update: compare them with one
another, and take updates per second from ``throughput.py``.

    python benchmarks/update_profile.py --updates 50 --out results/log/update_profile.json
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from lilac.io import atomic_write_bytes
from lilac.machine import machine_facts
from throughput import LATE_GRADIENT_STEP, ours

PARTS = {"TanhGaussianActor": "actor", "TwinQ": "critics", "EpisodeEncoder": "encoder", "Decoder": "decoder",
         "LatentPrior": "prior"}
#: Functions that run a network without calling its module (the decoder's likelihood calls its MLP).
FUNCTIONS = {"negative_log_likelihood": "decoder"}
REST = "rest of the update"


def part_of(event) -> tuple[str, str]:
    """The part an operator belongs to, from the chain of events that enclose it, and the innermost
    function of this package that ran it."""
    part, where = REST, ""
    parent = event.cpu_parent
    while parent is not None:
        name = parent.name
        if name.startswith("autograd::engine") or "run_backward" in name:
            return "backward", where
        if name.startswith("Optimizer."):
            return "optimizer", where
        if name.startswith("nn.Module: "):
            part = PARTS.get(name.removeprefix("nn.Module: ").rsplit("_", 1)[0], part)
        elif "lilac/agents/" in name:
            module, function = name.split("lilac/agents/", 1)[1].split(".py", 1)[0], name.rsplit(": ", 1)[-1]
            part = FUNCTIONS.get(function, part)
            if not function.startswith("<"):  # comprehensions: named by the function they run in
                where = where or f"{module}.{function}"
        parent = parent.cpu_parent
    return part, where


def profile_updates(agent, updates: int) -> dict[str, object]:
    """Microseconds per update by part (and the rest by function), and operators per update."""
    for _ in range(20):  # first calls: allocator, dispatch caches
        agent.update()
    with profile(activities=[ProfilerActivity.CPU], with_stack=True, with_modules=True) as prof:
        started = time.perf_counter()
        for _ in range(updates):
            agent.update()
        profiled_s = time.perf_counter() - started
    totals: dict[str, float] = collections.Counter()
    rest: dict[str, float] = collections.Counter()
    operators = 0
    for event in prof.events():
        enclosing = event.cpu_parent
        nested = enclosing is not None and enclosing.name.startswith("aten::")
        if not event.name.startswith("aten::") or nested:
            continue  # only top-level operators, each with its whole time
        part, where = part_of(event)
        totals[part] += event.cpu_time_total
        if part == REST:
            rest[where or "outside the package"] += event.cpu_time_total
        operators += 1

    def per_update(counter, top=None):
        return {k: round(v / updates, 1) for k, v in counter.most_common(top)}
    in_operators = sum(totals.values()) / updates
    return {"us_per_update": per_update(totals), "rest_by_function": per_update(rest, 8),
            "in_operators_us_per_update": round(in_operators, 1),
            # Python between operators, and the profiler's own bookkeeping.
            "outside_operators_us_per_update": round(profiled_s * 1e6 / updates - in_operators, 1),
            "top_level_operators_per_update": round(operators / updates, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=50, help="profiled updates per agent")
    parser.add_argument("--out", type=Path, default=Path("results/log/update_profile.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    sac, _ = ours("HalfCheetah-v5", "sac", {"hidden": [256, 256], "batch_size": 256}, 20)
    lilac_agent, _ = ours("lilac/HalfCheetahVel-v0", "lilac", {}, 40)
    lilac_agent.gradient_steps = LATE_GRADIENT_STEP
    report = {"command": f"python benchmarks/update_profile.py --updates {args.updates} --out {args.out}",
              "machine": machine_facts(1),
              "sac_halfcheetah": profile_updates(sac, args.updates),
              "lilac_halfcheetahvel_late": profile_updates(lilac_agent, args.updates)}
    parameters = {"sac_halfcheetah": sum(p.numel() for p in sac.model.parameters() if p.requires_grad),
                  "lilac_halfcheetahvel_late": sum(p.numel() for g in lilac_agent.optimizer.param_groups
                                                   for p in g["params"])}
    report["optimised_parameters"] = parameters
    print(json.dumps(report, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
