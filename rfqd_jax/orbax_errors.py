"""How orbax and tensorstore report a failed checkpoint write, turned into one line for the user.

A full disk or a read-only directory must end a run with one line naming the problem
(:mod:`rfqd_jax.checkpoint`), not with the tracebacks orbax's writer threads log, nor with
tensorstore's message in which the operating system's error is buried.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Iterator


@contextlib.contextmanager
def orbax_errors_unlogged() -> Iterator[None]:
    """Orbax's writer threads log a failed write with its traceback (``absl`` ERROR) before the
    save raises it: the save's caller reports the error (a full disk in one line), so not twice."""
    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


_TENSORSTORE_OS_ERROR = re.compile(r"\[os_error_code='(\d+)'\]")
_TENSORSTORE_FILE = re.compile(r'Failed (?:writing|to open): "([^"]+)"')


def tensorstore_os_error(err: BaseException) -> OSError | None:
    """The file system error that tensorstore (orbax's array writer) reports in its message, e.g.
    ``Failed writing: "PATH": ... No space left on device [os_error_code='28']``, as an :class:`OSError`."""
    code = _TENSORSTORE_OS_ERROR.search(str(err))
    if code is None:
        return None
    number = int(code.group(1))
    path = _TENSORSTORE_FILE.search(str(err))
    return OSError(number, os.strerror(number), path.group(1) if path else None)
