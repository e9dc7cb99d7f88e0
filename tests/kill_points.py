"""``rfqd_jax.train`` that SIGKILLs itself at one chosen moment: the child process of the kill test.

``python -m tests.kill_points MOMENT [train arguments]``, MOMENT one of

- ``before-checkpoint:N``: as checkpoint N begins to be saved (for N = 0: the run's settings
  files are written, nothing else);
- ``before-digests:N``: once orbax has committed checkpoint N, before its file digests are written;
- ``after-row:N``: once the metrics row of evaluation N is written.

A timer could not hit these moments (a few milliseconds each); a real SIGKILL at them leaves
exactly what a kill there leaves.
"""

import os
import signal
import sys

from rfqd_jax import checkpoint, run_log, train


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def arm(moment: str) -> None:
    """Make this process kill itself at ``moment``."""
    kind, n = moment.split(":")
    at = int(n)
    if kind == "before-checkpoint":
        save = checkpoint.RunCheckpoints.save

        def saving(self, runner):
            if runner.evaluation == at:
                _die()
            save(self, runner)

        checkpoint.RunCheckpoints.save = saving
    elif kind == "before-digests":
        write = checkpoint.RunCheckpoints._write_file_digests

        def writing(self, step):
            if step == at:
                _die()
            write(self, step)

        checkpoint.RunCheckpoints._write_file_digests = writing
    elif kind == "after-row":
        append = run_log.MetricsLog.append

        def appending(self, row, *rest):
            append(self, row, *rest)
            if row["evaluation"] == at:
                _die()

        run_log.MetricsLog.append = appending
    else:
        raise SystemExit(f"unknown moment {moment!r}")


if __name__ == "__main__":
    arm(sys.argv[1])
    sys.exit(train.main(sys.argv[2:]))
