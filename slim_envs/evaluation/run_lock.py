"""One eval run at a time per output directory: an advisory lock on ``OUT/.lock`` holding the owner's pid.

``flock`` is released by the kernel when its holder exits, however it exits (a SIGKILL, a crash), so a
stale lock never outlives its run and needs no clean-up; the pid in the file only names the holder.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

LOCK_NAME = ".lock"


class RunDirectoryBusy(RuntimeError):
    """Another process is running an evaluation into the same directory."""


@contextlib.contextmanager
def hold_run_directory(out: Path):
    """Hold ``out`` for this process, or raise RunDirectoryBusy naming the process that holds it."""
    path = Path(out) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise RunDirectoryBusy(f"{out} is in use by another eval run (pid {holder}); wait for it to finish "
                                   "or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)   # closing the descriptor releases the lock
