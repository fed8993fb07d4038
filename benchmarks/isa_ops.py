"""Which of the operations LILAC and SAC run round differently when the kernels' instruction set changes.

The same seed's LILAC rows differ between two processors that differ in their vector extensions (AVX2
against AVX-512), while SAC's, the oracle's, SLAC's and PPO's do not. This script runs each operation
of the agents' updates, forward and backward, on fixed inputs shaped as in the presets, and hashes the
bits of its outputs and gradients; it does so once per dispatch setting, each in a fresh process (the
libraries read their setting once), and lists the operations whose bits move:

- ``ATEN_CPU_CAPABILITY``: PyTorch's own vectorised kernels (element-wise functions, reductions,
  softmax, the LSTM cell's gates), compiled once per instruction set;
- ``ONEDNN_MAX_CPU_ISA``: oneDNN's kernels, which run PyTorch's CPU LSTM (its fused RNN) where oneDNN
  is enabled;
- ``MKL_ENABLE_INSTRUCTIONS``: MKL's, which run the matrix products.

    python benchmarks/isa_ops.py --out results/isa_ops.json

A setting can only lower the instruction set below the processor's, so the comparison on an AVX2 machine
is AVX2 against the generic kernels: it names the operations whose rounding depends on the kernel chosen,
which are those an AVX-512 processor may round differently.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from lilac.machine import machine_facts

#: Each dispatch setting, as the environment of the process that runs the operations.
SETTINGS: dict[str, dict[str, str]] = {
    "as found": {},
    "ATEN_CPU_CAPABILITY=avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "ATEN_CPU_CAPABILITY=default": {"ATEN_CPU_CAPABILITY": "default"},
    "ONEDNN_MAX_CPU_ISA=AVX2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "ONEDNN_MAX_CPU_ISA=SSE41": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "MKL_ENABLE_INSTRUCTIONS=AVX2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "MKL_ENABLE_INSTRUCTIONS=SSE4_2": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
    "all three at AVX2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2",
                          "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
}

BATCH, WIDTH, LATENT, CONTEXT, HIDDEN = 256, 256, 40, 32, 128


def digest(*tensors: torch.Tensor) -> str:
    """SHA-256 of the tensors' bits."""
    sha = hashlib.sha256()
    for tensor in tensors:
        sha.update(tensor.detach().contiguous().numpy().tobytes())
    return sha.hexdigest()[:16]


def seeded(*shape: int, seed: int = 0) -> torch.Tensor:
    """Inputs drawn by numpy: torch's own sampling kernels are vectorised too, and would move the inputs."""
    return torch.from_numpy(np.random.default_rng(seed).standard_normal(shape).astype(np.float32))


def through(op: Callable[[torch.Tensor], torch.Tensor], *shape: int) -> Callable[[], str]:
    """An element-wise or reducing ``op`` on seeded inputs of ``shape``: its output's and its input
    gradient's bits."""
    def run() -> str:
        x = seeded(*shape).requires_grad_()
        y = op(x)
        y.sum().backward()
        return digest(y, x.grad)
    return run


def module(build: Callable[[], nn.Module], *shape: int, mkldnn: bool = True) -> Callable[[], str]:
    """A seeded module's output, input gradient and parameter gradients on seeded inputs of ``shape``."""
    def run() -> str:
        net = build()
        with torch.no_grad():
            for seed, p in enumerate(net.parameters(), start=1):
                p.copy_(0.1 * seeded(*p.shape, seed=seed))
        x = seeded(*shape).requires_grad_()
        with torch.backends.mkldnn.flags(enabled=mkldnn):
            y = net(x)
            y = y[0] if isinstance(y, tuple) else y
            y.square().mean().backward()
        return digest(y, x.grad, *(p.grad for p in net.parameters()))
    return run


def adam_step() -> str:
    """One Adam step (the foreach kernel the agents use) on seeded parameters and gradients."""
    params = [seeded(WIDTH, WIDTH, seed=seed).requires_grad_() for seed in range(3)]
    for seed, p in enumerate(params, start=3):
        p.grad = seeded(WIDTH, WIDTH, seed=seed)
    optimizer = torch.optim.Adam(params, lr=3e-4)
    for _ in range(3):
        optimizer.step()
    return digest(*params)


def ensemble_product() -> str:
    """The twin critics' batched product, ``baddbmm``, as networks.EnsembleMLP runs it."""
    bias = seeded(2, 1, WIDTH, seed=0).requires_grad_()
    x = seeded(2, BATCH, WIDTH, seed=1).requires_grad_()
    w = seeded(2, WIDTH, WIDTH, seed=2).requires_grad_()
    y = torch.baddbmm(bias, x, w)
    y.sum().backward()
    return digest(y, bias.grad, x.grad, w.grad)


def sampler() -> str:
    """The reparameterised actions' and latents' noise, torch's normal sampler."""
    return digest(torch.randn(BATCH, 6, generator=torch.Generator().manual_seed(0)))


OPERATIONS: dict[str, Callable[[], str]] = {
    "randn (noise of actions and latents)": sampler,
    "linear (matrix product)": module(lambda: nn.Linear(WIDTH, WIDTH), BATCH, WIDTH),
    "baddbmm (twin critics)": ensemble_product,
    "relu": through(F.relu, BATCH, WIDTH),
    "tanh": through(torch.tanh, BATCH, WIDTH),
    "exp": through(torch.exp, BATCH, WIDTH),
    "log": through(lambda x: torch.log(x.abs() + 1e-3), BATCH, WIDTH),
    "softplus": through(F.softplus, BATCH, LATENT),
    "sigmoid": through(torch.sigmoid, BATCH, HIDDEN),
    "sum over a batch": through(lambda x: x.sum(0), BATCH, WIDTH),
    "mean over a context": through(lambda x: x.mean(1), 80, CONTEXT, WIDTH),
    "softmax over a context": through(lambda x: torch.softmax(x, dim=1), 80, CONTEXT),
    "mse": through(lambda x: F.mse_loss(x, torch.ones_like(x)), BATCH, WIDTH),
    "LSTM (oneDNN enabled, as torch runs it)": module(lambda: nn.LSTM(LATENT, HIDDEN, batch_first=True),
                                                      16, 4, LATENT),
    "LSTM (oneDNN disabled)": module(lambda: nn.LSTM(LATENT, HIDDEN, batch_first=True), 16, 4, LATENT,
                                     mkldnn=False),
    "adam (foreach)": adam_step,
}


def fingerprints() -> dict[str, str]:
    torch.set_num_threads(1)
    return {name: run() for name, run in OPERATIONS.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="write the fingerprints and the moved operations here")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(fingerprints()))
        return
    runs = {}
    for name, setting in SETTINGS.items():
        child = subprocess.run([sys.executable, __file__, "--child"], env={**os.environ, **setting},
                               capture_output=True, text=True, check=True, timeout=600)
        runs[name] = json.loads(child.stdout)
    found = runs["as found"]
    moved = {name: [op for op in found if prints[op] != found[op]] for name, prints in runs.items()
             if name != "as found"}
    for name, ops in moved.items():
        print(f"{name}: {', '.join(ops) if ops else 'no operation moves'}")
    if args.out:
        record = {"command": shlex.join(["python", "benchmarks/isa_ops.py", *sys.argv[1:]]),
                  "machine": machine_facts(1), "moved": moved, "fingerprints": runs}
        args.out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
