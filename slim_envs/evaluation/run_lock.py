"""One eval run at a time per output directory: an advisory lock on ``OUT/.lock`` holding the owner's pid.

``flock`` is released by the kernel when its holder exits, however it exits (a SIGKILL, a crash), so a
stale lock never outlives its run and needs no clean-up; the pid in the file only names the holder.

A lock on a file that someone deletes (or replaces) during the run no longer keeps a second run out: that
one would create and lock a new file of the same name. ``RunLock.check`` notices (the name no longer
points at the locked file) and takes the lock again on the new file, or says that another process got
there first. ``hold_lock`` is the same lock for writers other than eval (``demos export``).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import Callable

LOCK_NAME = ".lock"


class RunDirectoryBusy(RuntimeError):
    """Another process is running an evaluation into the same directory."""


class RunLock:
    """An exclusive flock on ``path``, held by this process."""

    def __init__(self, path: Path, busy: Callable[[str], str]) -> None:
        self.path, self.busy = Path(path), busy
        self.fd = self._take()

    def _take(self) -> int:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunDirectoryBusy(self.busy(holder)) from None
            if self._names(fd):
                break
            os.close(fd)   # the file was removed (by its last holder) after we opened it: take the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        return fd

    def _names(self, fd: int) -> bool:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return False
        held = os.fstat(fd)
        return (st.st_ino, st.st_dev) == (held.st_ino, held.st_dev)

    def intact(self) -> bool:
        """Whether the lock's name still points at the file this process holds locked."""
        return self._names(self.fd)

    def check(self) -> bool:
        """Retake the lock if its file was deleted or replaced; returns whether it had to. Raises
        RunDirectoryBusy when another process locked the new file first."""
        if self.intact():
            return False
        old, self.fd = self.fd, self._take()
        os.close(old)
        return True

    def release(self) -> None:
        os.close(self.fd)   # closing the descriptor releases the lock


@contextlib.contextmanager
def hold_run_directory(out: Path):
    """Hold ``out`` for this process (yields the RunLock), or raise RunDirectoryBusy naming the process
    that holds it."""
    lock = RunLock(Path(out) / LOCK_NAME, lambda pid: f"{out} is in use by another eval run (pid {pid}); wait for "
                                                      "it to finish or use another --out")
    try:
        yield lock
    finally:
        lock.release()


@contextlib.contextmanager
def hold_lock(path: Path, busy: Callable[[str], str]):
    """An exclusive lock on the file ``path`` for the length of a ``with`` block (``busy(pid)``: the
    one-sentence error naming the holder). The file is removed at the end: it lives beside the output."""
    lock = RunLock(path, busy)
    try:
        yield lock
    finally:
        if lock.intact():   # unlinked while still held, so a waiting process cannot lock a stale inode
            Path(path).unlink(missing_ok=True)
        lock.release()
