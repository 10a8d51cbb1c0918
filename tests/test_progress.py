"""Progress bars come from one helper: redrawn at most once a second when the stream is not a terminal."""
from __future__ import annotations

import io
import re
import time
from pathlib import Path

from slim_envs.progress import NOT_A_TERMINAL_INTERVAL_S, progress_bar

REPO = Path(__file__).resolve().parents[1]


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_not_a_terminal_redraws_at_most_once_a_second():
    stream = io.StringIO()
    bar = progress_bar(total=1000, file=stream, mininterval=0.1)   # asks for tqdm's terminal rate
    assert bar.mininterval == NOT_A_TERMINAL_INTERVAL_S and not bar.dynamic_ncols
    started = time.monotonic()
    while time.monotonic() - started < 1.3:   # ~130 updates: 13 redraws at 0.1 s, at most 2 at 1 s
        bar.update(1)
        time.sleep(0.01)
    elapsed = time.monotonic() - started
    bar.close()
    redraws = stream.getvalue().count("\r")
    # The first draw, the last (close) and at most one per second of updating in between.
    assert redraws <= 2 + int(elapsed / NOT_A_TERMINAL_INTERVAL_S) + 1, (redraws, elapsed)


def test_a_terminal_keeps_tqdms_redraw():
    bar = progress_bar(total=3, file=_Terminal())
    assert bar.mininterval < NOT_A_TERMINAL_INTERVAL_S and bar.dynamic_ncols
    bar.close()


def test_every_bar_goes_through_the_helper():
    direct = []
    for package in ("slim_envs", "slim_policy"):
        for path in sorted((REPO / package).rglob("*.py")):
            if path.name == "progress.py" and path.parent.name == "slim_envs":
                continue
            for n, line in enumerate(path.read_text().splitlines(), 1):
                if re.search(r"\btqdm\(|tqdm\.(auto|std|rich)|trange\(", line):
                    direct.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert direct == [], "use slim_envs.progress.progress_bar:\n" + "\n".join(direct)
