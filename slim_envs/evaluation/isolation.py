"""A policy in a process of its own, so that its death costs one episode and never the run.

``IsolatedPolicy(spec)`` starts a fresh interpreter (multiprocessing's spawn context: nothing inherited
from the worker's GL or h5py state), builds the policy there from its spec and forwards ``reset``,
``act``, ``metadata`` and ``close`` over a pipe. The full observation dict travels (the expert reads
``observation["privileged"]``); pickling two 224 px views is ~300 KB and well under a millisecond.

What a policy can do to its process, and what the runner sees (always a PolicyFailure, so the episode
is recorded as errored with this text and the grid goes on):

- raises anything, SystemExit and KeyboardInterrupt included: ``PolicyRaised`` with the policy's own
  exception and the last frames of its traceback;
- ends its process (``os._exit``, a segfault, the OOM killer): ``PolicyProcessDied`` naming the exit
  code or the signal;
- hangs past the per-call timeout: ``PolicyTimeout``; the process is killed, which an in-process
  thread cannot be.

After any failure the object is dead; the runner builds a fresh one (a new process) for the next episode.

The policy process leads a process group of its own and, once built, works in a private temporary
folder (not the run's working directory) with an empty command line (it is not told where OUT is).
Whenever the process is stopped (closed, failed, killed, or its worker exiting), the whole group is
killed: a child the policy forked does not outlive the policy. Building the policy is bounded by the same
timeout as every call (``--policy-timeout``).
"""
from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import traceback
import weakref
from typing import Any, Mapping

from slim_envs.evaluation.episode import PolicyTimeout
from slim_envs.policies.base import PolicyFailure, PolicyMetadataError, adapt, validate_chunk
from slim_envs.process_guard import die_with_parent
from slim_envs.policies.spec import load_policy

# How long a policy may take to build when no timeout is given (the runner passes --policy-timeout).
LOAD_TIMEOUT_S = 600.0
# How long a fresh interpreter may take to start and import this module (a busy machine): not the policy's
# time, so not bounded by --policy-timeout, which starts when the policy's own factory does.
START_TIMEOUT_S = 600.0
# A process asked to close gets this long to release its resources before it is killed.
CLOSE_GRACE_S = 5.0


class PolicyRaised(PolicyFailure):
    """The policy raised in its process: ``exc_type`` and ``message`` are its exception's, ``tail`` the
    last frames of its traceback."""

    def __init__(self, exc_type: str, message: str, tail: str) -> None:
        super().__init__(f"{exc_type}: {message}")
        self.exc_type, self.message, self.tail = exc_type, message, tail

    def describe(self) -> str:
        return f"{self}\n{self.tail}"


class PolicyProcessDied(PolicyFailure):
    """The policy's process ended without answering (os._exit, a signal, the OOM killer)."""


def _describe_exit(code: int | None) -> str:
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _kill_group(pgid: int, workdir: str) -> None:
    """Kill what is left of a policy's process group (its forked children) and remove its folder."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):   # no member left (or the group was never made)
        pass
    shutil.rmtree(workdir, ignore_errors=True)


def _serve(spec: str, conn, parent_pid: int | None = None, workdir: str | None = None) -> None:
    """The policy process: build the policy, then answer (op, args) requests until told to close."""
    os.setpgid(0, 0)   # a group of its own: everything it forks dies with it (_kill_group)
    if parent_pid is not None:   # a killed worker takes its policy process with it
        die_with_parent(parent_pid)
    # Ctrl-C in a terminal reaches the whole process group; the run, not the policy, decides what it means.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    policy = None
    while True:
        try:
            op, args = conn.recv()
        except (EOFError, OSError):   # the worker went away: nothing left to serve
            break
        try:
            if op == "load":
                conn.send(("started", None))   # the interpreter is up: the policy's own time starts now
                policy = adapt(load_policy(spec), f"policy spec {spec!r}")   # relative paths: the run's cwd
                if workdir is not None:
                    os.chdir(workdir)
                sys.argv = sys.argv[:1]   # the runner's arguments (--out) are none of the policy's business
                result = None
            elif op == "act":
                # Validated here so that only a plain float32 array has to travel back.
                result = validate_chunk(policy.act(*args))
            elif op == "uses_privileged":
                result = policy.uses_privileged
            else:
                result = getattr(policy, op)(*args)
            reply = ("ok", result)
        except PolicyMetadataError as exc:   # the same type on the runner's side: it stops the run there
            reply = ("metadata", str(exc))
        except BaseException as exc:   # noqa: BLE001 - SystemExit and KeyboardInterrupt are the policy's too
            tail = "".join(traceback.format_exception(exc)[-3:]).rstrip()
            reply = ("error", (type(exc).__name__, str(exc), tail))
        conn.send(reply)
        if op == "close":
            break


class IsolatedPolicy:
    """The policy of ``spec`` in its own process, behind the full policy contract."""

    def __init__(self, spec: str, *, timeout_s: float | None = None, load_timeout_s: float | None = LOAD_TIMEOUT_S):
        self.spec = spec
        self.timeout_s = timeout_s
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        workdir = tempfile.mkdtemp(prefix="slim-policy-")
        self._proc = ctx.Process(target=_serve, args=(spec, child, os.getpid(), workdir), name="slim-policy",
                                 daemon=True)
        self._proc.start()
        # Runs once: at _stop, or when this process exits without closing the policy (a pool worker).
        self._reap = weakref.finalize(self, _kill_group, self._proc.pid, workdir)
        child.close()   # only the policy process holds its end: its death then reads as EOF here
        self._dead: str | None = None
        try:
            self._call("load", timeout_s=load_timeout_s)
        except BaseException:
            self._stop()   # a policy that cannot be built leaves no process behind
            raise

    # ----------------------------------------------------------------- the policy contract
    @property
    def uses_privileged(self) -> bool:
        return bool(self._call("uses_privileged"))

    def reset(self, instruction: str, seed: int | None = None) -> None:
        self._call("reset", instruction, seed)

    def act(self, observation: Mapping[str, Any]):
        return self._call("act", dict(observation))

    def metadata(self) -> dict[str, Any]:
        return self._call("metadata")

    def close(self) -> None:
        """Ask the process to release its policy, then make sure it is gone. Safe to call twice."""
        if self._dead is None and self._proc.is_alive():
            try:
                self._call("close", timeout_s=CLOSE_GRACE_S)
            except PolicyFailure:
                pass   # it failed or hung while closing: it is killed below all the same
        self._stop()

    # ----------------------------------------------------------------- the pipe
    def _call(self, op: str, *args: Any, timeout_s: float | None = -1.0) -> Any:
        if self._dead is not None:
            raise PolicyProcessDied(f"the policy process {self._dead} earlier; no call reaches it")
        timeout_s = self.timeout_s if timeout_s == -1.0 else timeout_s
        try:
            self._conn.send((op, args))
            if op == "load" and self._conn.poll(START_TIMEOUT_S):
                self._conn.recv()   # "started"
            if not self._conn.poll(timeout_s):
                self._dead = "was killed after a call timed out"
                self._stop()
                if op == "load":
                    raise PolicyTimeout(f"building the policy took longer than the --policy-timeout of "
                                        f"{timeout_s:g} s; its process was killed (raise --policy-timeout for a "
                                        "policy that loads slowly)")
                raise PolicyTimeout(f"policy call {op}() exceeded the per-call timeout of {timeout_s:g} s; "
                                    "its process was killed")
            status, value = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(CLOSE_GRACE_S)
            self._dead = _describe_exit(self._proc.exitcode)
            self._stop()
            raise PolicyProcessDied(f"the policy process {self._dead} during {op}()") from None
        if status == "metadata":
            raise PolicyMetadataError(value)
        if status == "error":
            raise PolicyRaised(*value)
        return value

    def _stop(self) -> None:
        self._conn.close()
        self._proc.join(0 if self._dead else CLOSE_GRACE_S)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._reap()   # the policy's forked children go with it
        if self._dead is None:
            self._dead = "was closed"
