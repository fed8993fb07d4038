"""Levers on our SAC update's speed, measured: torch.compile, bf16 autocast, bf16 matmuls, Adam kernels.

The same SAC update as ``benchmarks/throughput.py`` (HalfCheetah-v5, 2x256, batch 256, random-action
replay), timed in process CPU time with one torch thread, in rounds that alternate between variants
so that a busy machine weighs on them alike:

- ``eager``: the update as shipped (one backward, fused Adam);
- ``compile``: the losses through ``torch.compile`` (inductor, default mode), compile time reported;
- ``compile_cpp_wrapper``: the same with inductor's C++ wrapper (``cpp_wrapper``), which calls the
  generated kernels from C++ instead of Python;
- ``compile_max_autotune``: the same in ``mode="max-autotune-no-cudagraphs"`` (inductor benchmarks its
  own C++ GEMM templates against the library's products and keeps the faster);
- ``bf16``: the losses under ``torch.autocast("cpu", dtype=torch.bfloat16)`` (AMX matmuls where the
  CPU has them; parameters and optimizer stay float32);
- ``matmul_bf16``: ``torch.set_float32_matmul_precision("medium")`` around the update (float32
  tensors throughout, the products' inputs rounded to bf16 inside oneDNN);
- ``foreach_adam``: ``torch.optim.Adam(foreach=True)`` in place of the fused one (shipped before).

    python benchmarks/update_variants.py --updates 200 --rounds 3 --out results/log/update_variants.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import time
from pathlib import Path

import torch

from lilac.io import atomic_write_bytes
from lilac.machine import machine_facts
from lilac.train import matmul_precision
from throughput import ours


def make_update(agent, loss_fn):
    def update() -> None:
        batch = agent.replay.sample_transitions(agent.config.batch_size, agent.generator)
        agent.optimizer.zero_grad(set_to_none=True)
        loss_fn(batch["obs"], batch["action"], batch["reward"], batch["next_obs"],
                batch["terminated"]).backward()
        agent.optimizer.step()
        agent.model.update_targets()
    return update


def compiled(fn, name: str):
    if name == "compile_cpp_wrapper":
        # Passed with this compilation alone, not set in inductor's global config.
        return torch.compile(fn, fullgraph=True, dynamic=False, options={"cpp_wrapper": True})
    if name == "compile_max_autotune":
        return torch.compile(fn, fullgraph=True, dynamic=False, mode="max-autotune-no-cudagraphs")
    return torch.compile(fn)


def variant(name: str):
    """A fresh agent and its update function for one variant."""
    agent, _ = ours("HalfCheetah-v5", "sac", {"hidden": [256, 256], "batch_size": 256}, 20)
    if name == "foreach_adam":
        agent.optimizer = torch.optim.Adam([{"params": g["params"], "lr": g["lr"]}
                                            for g in agent.optimizer.param_groups], foreach=True)
    precision = ((lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if name == "bf16"
                 else contextlib.nullcontext)

    def total_loss(obs, action, reward, next_obs, terminated):
        with precision():
            losses = agent.model.losses(obs, action, reward, next_obs, terminated)
            return losses["critic_loss"] + losses["actor_loss"] + losses["alpha_loss"]

    update = make_update(agent, compiled(total_loss, name) if name.startswith("compile") else total_loss)
    if name != "matmul_bf16":
        return update

    def update_with_bf16_products() -> None:
        # The setting is global and read by the backward pass's products too, so it spans the update.
        with matmul_precision("medium"):
            update()
    return update_with_bf16_products


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=200, help="updates per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--variants", nargs="+",
                        default=["eager", "compile", "bf16", "matmul_bf16", "foreach_adam"])
    parser.add_argument("--out", type=Path, default=Path("results/log/update_variants.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    updates, warmup_s = {}, {}
    for name in args.variants:
        updates[name] = variant(name)
        start = time.perf_counter()
        for _ in range(20):  # first calls: compilation, allocator, dispatch caches
            updates[name]()
        warmup_s[name] = round(time.perf_counter() - start, 1)
    rates = {name: [] for name in args.variants}
    for _ in range(args.rounds):
        for name, update in updates.items():
            start = time.process_time()
            for _ in range(args.updates):
                update()
            rates[name].append(args.updates / (time.process_time() - start))
    medians = {name: round(statistics.median(values), 1) for name, values in rates.items()}
    report = {"command": f"python benchmarks/update_variants.py --updates {args.updates} "
                         f"--rounds {args.rounds} --variants {' '.join(args.variants)} --out {args.out}",
              "machine": machine_facts(1),
              "updates_per_cpu_s": medians, "rounds": rates, "warmup_20_updates_s": warmup_s,
              "over_eager": {name: round(medians[name] / medians["eager"], 2) for name in medians}
              if "eager" in medians else {}}
    print(json.dumps(report, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
