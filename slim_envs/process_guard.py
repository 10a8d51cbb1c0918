"""Child processes that do not outlive their parent.

A run's worker processes (and each worker's policy process) are spawned children. When the parent dies
without running its cleanup (``kill -9``, the OOM killer, a crashed terminal), nothing would stop them:
they would keep a core busy and the run directory locked by a dead pid's children. On Linux the kernel
can send a signal to a child when its parent dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere this is a
no-op and a parent's orderly exit still closes its pool.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

PR_SET_PDEATHSIG = 1   # linux/prctl.h


def die_with_parent(parent_pid: int) -> bool:
    """Ask the kernel to SIGKILL this process when its parent exits; exit at once if the parent (the
    process with ``parent_pid``) is already gone. Returns whether the guard is in place."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
        return False
    if os.getppid() != parent_pid:   # the parent died before the guard was set: nobody would signal us
        os._exit(1)
    return True
