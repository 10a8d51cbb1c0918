"""What the console scripts (``slim-envs``, ``slim-policy``) share around their ``main``: output piped into
a reader that stops early (``slim-envs list | head -1``) ends the command quietly, as it does for
``ls | head -1``, instead of with a BrokenPipeError traceback."""
from __future__ import annotations

import os
import sys

# A shell's status for a process ended by SIGPIPE (128 + 13): the output was cut short, quietly.
BROKEN_PIPE_EXIT = 141


def _flush_stdout() -> None:
    if sys.stdout is not None:
        sys.stdout.flush()


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the flush Python makes at exit cannot fail again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):   # no real file descriptor (a test's captured stdout)
        sys.stdout = open(os.devnull, "w")
    finally:
        os.close(devnull)


def quiet_broken_pipe(main, argv=None) -> int:
    """``main(argv)``'s exit code; BROKEN_PIPE_EXIT, with nothing on stderr, if the reader of stdout left.
    stdout is flushed inside the guard (also after argparse's ``--help``), so a pipe that closed while
    output was still buffered is caught here rather than in the interpreter's last flush."""
    try:
        try:
            code = main(argv)
        except SystemExit:
            _flush_stdout()
            raise
        _flush_stdout()
        return code
    except BrokenPipeError:
        _silence_stdout()
        return BROKEN_PIPE_EXIT
