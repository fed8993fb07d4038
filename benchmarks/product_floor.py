"""How fast an update could be if it did nothing but its matrix products.

Records every matrix product (``mm``, ``addmm``, ``bmm``, ``baddbmm``: forward and backward, as the
dispatcher sees them) of one gradient update of our SAC, of Stable-Baselines3's SAC (HalfCheetah-v5,
2x256 networks, batch 256) and of LILAC (its lilac/HalfCheetahVel-v0 preset, past the beta
switches), the updates of ``benchmarks/throughput.py``. It then times those products alone, replayed
back to back on tensors of the same shapes, strides and dtype, against the whole update, in rounds
that alternate between the two, with the torch threads fixed.

The products' time is a floor under any implementation of the same update in the same arithmetic:
fewer operators, fused kernels or a compiler can remove the rest of an update's time, not this.
So Stable-Baselines3's update time over our products' time bounds the speed-up over it that any
float32 SAC with these networks can reach on this machine.

    python benchmarks/product_floor.py --updates 100 --rounds 5 --threads 2 --out results/product_floor.json
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from typing import Any, NamedTuple

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from lilac.io import atomic_write_bytes
from lilac.machine import machine_facts
from throughput import BATCH, LATE_GRADIENT_STEP, compared_agents, rate, timing_arguments

PRODUCTS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default,
            torch.ops.aten.baddbmm.default}


class TensorLayout(NamedTuple):
    shape: tuple[int, ...]
    stride: tuple[int, ...]
    dtype: torch.dtype

    def random(self, generator: torch.Generator) -> torch.Tensor:
        """A tensor of this layout (a transposed view stays transposed) with normal entries."""
        size = 1 + sum((n - 1) * s for n, s in zip(self.shape, self.stride)) if all(self.shape) else 0
        return torch.as_strided(torch.randn(size, generator=generator, dtype=self.dtype),
                                self.shape, self.stride)


class RecordProducts(TorchDispatchMode):
    """Keeps each matrix product's operator and its arguments' layout (tensors as shape, stride, dtype)."""

    def __init__(self):
        super().__init__()
        self.calls: list[tuple[Any, tuple, dict]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in PRODUCTS:
            layout = tuple(TensorLayout(tuple(a.shape), a.stride(), a.dtype)
                           if isinstance(a, torch.Tensor) else a
                           for a in args)
            self.calls.append((func, layout, dict(kwargs)))
        return func(*args, **kwargs)


def record(update: Callable[[], Any]) -> tuple[list[tuple[Any, tuple, dict]], int]:
    """The matrix products of one call of ``update`` and its floating-point operations (FlopCounterMode)."""
    counter, recorder = FlopCounterMode(display=False), RecordProducts()
    with counter, recorder:
        update()
    return recorder.calls, counter.get_total_flops()


def materialise(calls: list[tuple[Any, tuple, dict]]) -> list[tuple[Any, list, dict]]:
    """The recorded products with random tensors of the recorded layouts in place of the arguments."""
    generator = torch.Generator().manual_seed(0)
    return [(func, [a.random(generator) if isinstance(a, TensorLayout) else a for a in layout], kwargs)
            for func, layout, kwargs in calls]


def main() -> None:
    args = timing_arguments(__doc__, 100, 5, "results/product_floor.json")
    sac, _, sb3, lilac_agent, _ = compared_agents()
    lilac_agent.gradient_steps = LATE_GRADIENT_STEP
    updates = {"ours_sac": sac.update, "sb3_sac": lambda: sb3.train(gradient_steps=1, batch_size=BATCH),
               "ours_lilac_late": lilac_agent.update}

    report: dict[str, Any] = {"updates": {}}
    runs: dict[str, Callable[[int], Any]] = {}
    for name, update in updates.items():
        for _ in range(20):  # first calls: allocator, dispatch caches
            update()
        calls, flops = record(update)
        replay = materialise(calls)

        def products(count: int, replay=replay) -> None:
            with torch.no_grad():
                for _ in range(count):
                    for func, call_args, kwargs in replay:
                        func(*call_args, **kwargs)

        runs[name] = lambda count, update=update: [update() for _ in range(count)]
        runs[f"{name}_products"] = products
        report["updates"][name] = {"products_per_update": len(calls),
                                   "mflop_per_update": round(flops / 1e6, 1)}
    for fn in runs.values():
        fn(5)
    seconds: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, fn in runs.items():
            seconds[name].append(1.0 / rate(fn, args.updates))
    ms = {name: statistics.median(values) * 1e3 for name, values in seconds.items()}
    for name, entry in report["updates"].items():
        entry.update(update_ms=round(ms[name], 3), products_ms=round(ms[f"{name}_products"], 3),
                     products_share=round(ms[f"{name}_products"] / ms[name], 2),
                     products_gflop_per_s=round(entry["mflop_per_update"] / ms[f"{name}_products"], 1))
    report["bounds"] = {
        "ours_sac_over_sb3_sac_now": round(ms["sb3_sac"] / ms["ours_sac"], 2),
        "any_sac_over_sb3_sac_at_most": round(ms["sb3_sac"] / ms["ours_sac_products"], 2),
        "lilac_over_ours_sac_now": round(ms["ours_lilac_late"] / ms["ours_sac"], 2),
        "lilac_products_over_ours_sac_products": round(ms["ours_lilac_late_products"]
                                                       / ms["ours_sac_products"], 2)}
    report.update(
        command=f"python benchmarks/product_floor.py --updates {args.updates} --rounds {args.rounds} "
                f"--threads {args.threads} --out {args.out}",
        machine={**machine_facts(args.threads),
                 "float32_matmul_precision": torch.get_float32_matmul_precision()},
        ms_rounds={name: [round(s * 1e3, 3) for s in values] for name, values in seconds.items()})
    print(json.dumps({"updates": report["updates"], "bounds": report["bounds"]}, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
