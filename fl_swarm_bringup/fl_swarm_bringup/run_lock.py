"""One process at a time per run directory.

``fl-swarm train`` and ``fl-swarm evaluate`` hold an advisory lock on ``<run>/train.lock`` while
they write the run; it ends with the process, however that dies. A second command on the same
run is refused with the holder's pid, and ``fl-swarm experiment`` leaves a run alone while
another process holds it: resuming it (which cuts its logs back to the snapshot) or setting it
aside would wreck a run that is still training.
"""

from __future__ import annotations

import fcntl
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO

LOCK_FILE = "train.lock"


class RunBusyError(RuntimeError):
    """Another live process is writing this run."""


@dataclass
class RunClaim:
    """This process's hold on a run directory; ends at :meth:`release` or process exit."""

    run_dir: Path
    _lock_file: IO[str]

    def release(self) -> None:
        if not self._lock_file.closed:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()


def _holder_pid(lock_file: IO[str]) -> int | None:
    lock_file.seek(0)
    text = lock_file.read().strip()
    return int(text) if text.isdigit() else None


def claim_run(run_dir: Path) -> RunClaim:
    """Hold ``run_dir`` (created if missing) for this process; :class:`RunBusyError` if
    another process holds it."""
    run_dir.mkdir(parents=True, exist_ok=True)
    lock_file = open(run_dir / LOCK_FILE, "a+")  # noqa: SIM115 - held open on purpose
    try:
        fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid = _holder_pid(lock_file)
        lock_file.close()
        raise RunBusyError(
            f"{run_dir} is being written by process {pid if pid is not None else '?'}: "
            "wait for it to finish or stop it"
        ) from None
    lock_file.truncate(0)
    lock_file.write(f"{os.getpid()}\n")
    lock_file.flush()
    return RunClaim(run_dir, lock_file)


def run_holder(run_dir: Path) -> int | None:
    """The pid of the live process holding ``run_dir`` (0 if it is held but the pid is not
    written yet), or None if nobody holds it."""
    path = run_dir / LOCK_FILE
    if not path.is_file():
        return None
    with open(path) as lock_file:
        try:
            fcntl.flock(lock_file, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _holder_pid(lock_file) or 0
        fcntl.flock(lock_file, fcntl.LOCK_UN)
    return None
