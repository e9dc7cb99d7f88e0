"""Files that are either absent, as before, or complete: never half-written; and what a failed write says.

A run killed at any moment (or on a disk that fills up) must not leave a ``config.yaml`` or a
digest list that resumes wrongly. The text goes to a temporary file beside the target, is
flushed to the disk, and then renamed over it: a rename within one directory is atomic on
POSIX file systems, and the directory is synced so that the rename itself is durable.
"""

from __future__ import annotations

import contextlib
import errno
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


_REASONS = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
            errno.EACCES: "permission denied", errno.EPERM: "permission denied", errno.EROFS: "read-only file system"}


def os_error_in(err: BaseException) -> OSError | None:
    """The :class:`OSError` ``err`` is or was raised from (its ``__cause__``/``__context__`` chain), if any."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, OSError):
            return err
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return None


def describe_write_failure(err: OSError, fallback: Path | str) -> str:
    """``no space left on device writing PATH`` (or ``permission denied``, ...): one line for ``err``.

    ``fallback``: the path named when ``err`` names none.
    """
    reason = _REASONS.get(err.errno or -1) or err.strerror or str(err) or type(err).__name__
    return f"{reason} writing {err.filename or fallback}"
