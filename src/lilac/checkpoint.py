"""``checkpoint.pt``: everything a run needs to continue exactly, written whole and read back checked.

A checkpoint file is one header line, the SHA-256 digest of the rest, and a ``torch.save`` payload; a file
damaged in any byte, or one of another configuration, is refused with a message, never continued from.
"""

from __future__ import annotations

import hashlib
import io
import random
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lilac.io import atomic_write_bytes
from lilac.runconfig import RunError

CHECKPOINT_FORMAT = 1


CHECKPOINT_NAME = "checkpoint.pt"


#: A checkpoint file is this line, the SHA-256 digest of the rest, then a ``torch.save`` payload.
#: Files written before the digest existed are the bare payload and are read as before.
CHECKPOINT_MAGIC = b"lilac checkpoint sha256\n"


def rng_states() -> dict[str, Any]:
    states = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def restore_rng_states(states: Mapping[str, Any]) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def on_device(value: Any, device: str) -> Any:
    """``value`` with its floating-point tensors on ``device``: a checkpoint's state, read onto the CPU, for a
    run on another device. Integer and byte tensors (generator states among them) stay where they are."""
    if isinstance(value, torch.Tensor):
        return value.to(device) if value.is_floating_point() else value
    if isinstance(value, Mapping):
        return {key: on_device(item, device) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(on_device(item, device) for item in value)
    return value


def write_checkpoint(path: Path, state: Mapping[str, Any]) -> None:
    """``state`` to ``path`` atomically, behind the digest of its serialised bytes."""
    buffer = io.BytesIO()
    torch.save(dict(state), buffer)
    payload = buffer.getbuffer()
    atomic_write_bytes(path, CHECKPOINT_MAGIC, hashlib.sha256(payload).digest(), payload)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The state a checkpoint file holds; a ``RunError`` if the file is damaged in any byte."""
    corrupt = f"checkpoint {path} is corrupt or truncated"
    advice = "refusing to resume. Move it aside to start the run over."
    with open(path, "rb") as handle:
        start = 0
        if handle.read(len(CHECKPOINT_MAGIC)) == CHECKPOINT_MAGIC:
            stored = handle.read(hashlib.sha256().digest_size)
            start = handle.tell()
            # Hashed in chunks from the file: a checkpoint holds the replay, and need not sit in memory twice.
            if hashlib.file_digest(handle, "sha256").digest() != stored:
                raise RunError(f"{corrupt} (its contents do not match their digest); {advice}")
        handle.seek(start)
        try:
            return torch.load(handle, map_location="cpu", weights_only=False)
        except Exception as error:  # torch raises several types for a damaged zip or pickle
            raise RunError(f"{corrupt} ({type(error).__name__}: {error}); {advice}") from None


def load_checkpoint(path: Path, fingerprint: str) -> dict[str, Any]:
    """Read and check a checkpoint; refuse a corrupt, truncated or mismatched one."""
    state = read_checkpoint(path)
    found = state.get("format") if isinstance(state, dict) else None
    if isinstance(found, int) and found > CHECKPOINT_FORMAT:
        raise RunError(f"checkpoint {path} has format {found}, written by a newer lilac; this one reads "
                       f"format {CHECKPOINT_FORMAT}: upgrade lilac to read it")
    if found != CHECKPOINT_FORMAT:
        raise RunError(f"checkpoint {path} is not a lilac checkpoint of format {CHECKPOINT_FORMAT}")
    if state.get("fingerprint") != fingerprint:
        raise RunError(f"checkpoint {path} belongs to a different configuration than "
                       f"{path.parent}/config.json; refusing to resume")
    return state
