"""Progress bars: one helper, so every bar of slim_envs and slim_policy behaves the same.

On a terminal a bar redraws in place as tqdm does by default. When its stream is not a terminal (a log
file, CI, ``2>&1 | tee run.log``) every redraw is kept in the output, so there the bar updates at most
once a second (``NOT_A_TERMINAL_INTERVAL_S``) and does not query a terminal width that is not there.
"""
from __future__ import annotations

import sys

NOT_A_TERMINAL_INTERVAL_S = 1.0


def is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):   # no isatty, or a closed stream
        return False


def progress_bar(iterable=None, **kwargs):
    """``tqdm(iterable, **kwargs)`` writing to stderr unless ``file`` is given, redrawn at most once a
    second when that stream is not a terminal."""
    from tqdm import tqdm   # local: start-up cost
    stream = kwargs.setdefault("file", sys.stderr)
    if is_terminal(stream):
        kwargs.setdefault("dynamic_ncols", True)
    else:
        kwargs["mininterval"] = max(float(kwargs.get("mininterval") or 0.0), NOT_A_TERMINAL_INTERVAL_S)
        kwargs["dynamic_ncols"] = False
    return tqdm(iterable, **kwargs)
