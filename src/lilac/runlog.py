"""What a run logs: ``episodes.csv`` (one row per episode, rewound to a checkpoint on resume) and
TensorBoard."""

from __future__ import annotations

import csv
import hashlib
import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lilac.runconfig import RunError


def task_columns(task: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Flatten the true task into CSV columns: ``task_<name>`` or ``task_<name>_<k>``."""
    columns = {}
    for name, value in task.items():
        flat = np.ravel(value)
        if flat.size == 1 and np.ndim(value) == 0:
            columns[f"task_{name}"] = float(flat[0])
        else:
            columns.update({f"task_{name}_{k}": float(v) for k, v in enumerate(flat)})
    return columns


class EpisodeLog:
    """episodes.csv, appended one row per episode; rewound to a checkpoint's byte offset on resume.

    It keeps the SHA-256 digest of every byte it holds, which a checkpoint stores beside the offset,
    so that a resume can tell that the file still holds the rows the checkpoint follows.
    """

    def __init__(self, path: Path):
        self.path = path
        self.columns: list[str] | None = None
        self.digest = hashlib.sha256()

    def rewind(self, offset: int, columns: list[str] | None, digest: str | None = None) -> None:
        """Cut the file back to its first ``offset`` bytes, which must have the ``digest`` given."""
        prefix = b""
        if offset:
            size = self.offset()
            if size < offset:
                raise RunError(f"{self.path} holds {size} bytes but the checkpoint follows its first "
                               f"{offset}: rows it covers are missing; refusing to resume. Restore the file, "
                               f"or move the run folder aside to start over.")
            with open(self.path, "rb") as handle:
                prefix = handle.read(offset)
            if digest is not None and hashlib.sha256(prefix).hexdigest() != digest:
                raise RunError(f"{self.path} no longer holds the rows its checkpoint covers (their digest "
                               f"differs); refusing to resume. Restore the file, or move the run folder "
                               f"aside to start over.")
        if self.path.exists():
            with open(self.path, "r+b") as handle:
                handle.truncate(offset)
        self.columns = columns
        self.digest = hashlib.sha256(prefix)

    def offset(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def sync(self) -> None:
        """Force the rows to the disk, so that a checkpoint never covers rows that are not on it."""
        if self.path.exists():
            with open(self.path, "rb") as handle:
                os.fsync(handle.fileno())

    def append(self, row: Mapping[str, Any]) -> None:
        new_file = self.columns is None
        if new_file:
            self.columns = list(row)
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self.columns, extrasaction="raise")
        if new_file:
            writer.writeheader()
        writer.writerow({k: _format(row.get(k, "")) for k in self.columns})
        data = buffer.getvalue().encode()
        with open(self.path, "ab") as handle:
            handle.write(data)
            handle.flush()
        self.digest.update(data)


def _format(value: Any) -> Any:
    return repr(value) if isinstance(value, float) else value


class Scalars:
    """TensorBoard scalars, or nothing when disabled."""

    def __init__(self, folder: Path, enabled: bool, purge_step: int | None):
        self.writer = None
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(folder), purge_step=purge_step)

    def log(self, values: Mapping[str, float], step: int) -> None:
        if self.writer is not None:
            for name, value in values.items():
                self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
