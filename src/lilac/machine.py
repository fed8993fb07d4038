"""What a run or a timing benchmark ran on, written into its config.json or report.

The same code's timings differ severalfold between the processors this project has been measured on
(docs/performance.md), so a figure is comparable only with figures of the same processor; and the same
seed's run rounds differently on another processor from its first gradient step on, which the record lets a
reader tell apart from a change of code.
"""

from __future__ import annotations

import functools
import os
import platform
import re
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

import torch

#: The vector and matrix extensions that decide which kernels PyTorch and oneDNN run, by /proc/cpuinfo's name.
VECTOR_EXTENSIONS = ("avx2", "avx_vnni", "avx512f", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile",
                     "amx_bf16", "amx_int8")
#: A tensor moved into oneDNN's layout, the first use of oneDNN, after which its verbose mode names its ISA.
ONEDNN_PROBE = "import torch; torch.ones(1, 16, 8, 8).to_mkldnn()"


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The processor's model name, and whether it has the AMX-BF16 matrix units that bfloat16 products
    use (``platform.processor()`` where ``/proc/cpuinfo`` cannot be read)."""
    try:
        lines = cpuinfo.read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    flags = next((line for line in lines if line.startswith("flags")), "")
    model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), "")
    return f"{model or platform.machine()} ({'with' if 'amx_bf16' in flags.split() else 'without'} AMX-BF16)"


def vector_extensions(cpuinfo: Path = Path("/proc/cpuinfo")) -> list[str]:
    """Which of ``VECTOR_EXTENSIONS`` the processor has (empty where ``/proc/cpuinfo`` cannot be read)."""
    try:
        flags = next((line for line in cpuinfo.read_text().splitlines() if line.startswith("flags")), "")
    except OSError:
        return []
    present = set(flags.partition(":")[2].split())
    return [name for name in VECTOR_EXTENSIONS if name in present]


@functools.cache
def onednn_isa() -> str:
    """The instruction set oneDNN dispatches to on this machine, as its verbose mode names it (read in a
    child process, since oneDNN reads the setting once per process): "unknown" where it says nothing."""
    try:
        probe = subprocess.run([sys.executable, "-c", ONEDNN_PROBE], capture_output=True, text=True,
                               timeout=120, env={**os.environ, "ONEDNN_VERBOSE": "1"})
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    found = re.search(r"info,cpu,isa:([^\n]+)", probe.stdout)
    return found.group(1).strip() if found else "unknown"


def machine_facts(torch_threads: int | None = None) -> dict[str, object]:
    """The processor, core count, platform and torch build, the torch threads the timings used (default: the
    current setting), and what decides the rounding of a run's rows: the processor's vector extensions, the
    kernels PyTorch picked for them (``ATEN_CPU_CAPABILITY`` overrides) and oneDNN's instruction set."""
    return {"processor": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads() if torch_threads is None else torch_threads,
            "vector_extensions": vector_extensions(),
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "onednn_isa": onednn_isa()}


#: The facts of ``machine_facts`` that decide how a run's rows round.
ROUNDING_FACTS = ("processor", "vector_extensions", "torch_cpu_capability", "onednn_isa")


def rounding_differences(recorded: Mapping[str, object]) -> list[str]:
    """How the machine that ``recorded`` describes differs from this one in what decides a run's rows, one
    phrase a fact (empty if alike); a fact the record predates is not compared."""
    here = machine_facts()
    return [f"{key} {recorded[key]!r} there, {here[key]!r} here" for key in ROUNDING_FACTS
            if key in recorded and recorded[key] != here[key]]
