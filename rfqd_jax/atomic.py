"""Files that are either absent, as before, or complete: never half-written.

A run killed at any moment (or on a disk that fills up) must not leave a ``config.yaml`` or a
digest list that resumes wrongly. The text goes to a temporary file beside the target, is
flushed to the disk, and then renamed over it: a rename within one directory is atomic on
POSIX file systems, and the directory is synced so that the rename itself is durable.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def write_atomic(path: Path, data: str | bytes) -> None:
    """Replace ``path`` by a file holding ``data`` (text as UTF-8, no newline translation) in one
    step; a failure leaves ``path`` as it was."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial")
    try:
        with partial.open("wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(OSError):
            partial.unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
