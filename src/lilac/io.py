"""Files written whole or not at all."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


class WriteError(OSError):
    """A write that failed (a full disk, a folder that became read-only); the file it replaces is intact."""


def atomic_write_bytes(path: Path, *chunks: bytes | memoryview) -> None:
    """Write ``chunks`` to a temporary file in the same folder, fsync, then rename over ``path``.

    A failed write removes its temporary file (a full disk must not stay full of it) and raises a
    ``WriteError`` naming the file and the bytes it needed; whatever ``path`` held before is untouched.
    """
    path = Path(path)
    # Named by process, so that two processes writing the same file never share a temporary one.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            handle.writelines(chunks)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as error:
        with contextlib.suppress(OSError):
            tmp.unlink()
        needed = sum(len(chunk) for chunk in chunks)
        raise WriteError(error.errno,
                         f"cannot write {path} ({needed:,} bytes): {error.strerror or error}") from None
