"""A killed run leaves no worker processes behind (slim_envs.process_guard)."""
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in state   # a zombie has exited; only its parent's reaping is left


def _record_pid(directory):
    Path(directory, str(os.getpid())).touch()


def test_pool_workers_die_with_a_killed_parent(tmp_path):
    # The parent runs execute() with two spawned workers whose items never finish, then gets SIGKILL:
    # no cleanup runs in the parent, so only the kernel's parent-death signal can end the workers.
    script = textwrap.dedent(f"""
        import time
        from slim_envs.parallel import execute
        from tests.test_process_guard import _record_pid
        for _ in execute(_record_pid, ({str(tmp_path)!r},), time.sleep, [3600, 3600], workers=2):
            pass
    """)
    root = Path(__file__).resolve().parents[1]
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=root,
                              env={**os.environ, "PYTHONPATH": str(root)})
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        workers = [int(p.name) for p in tmp_path.iterdir()]
        assert len(workers) == 2 and all(_alive(w) for w in workers)
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    deadline = time.monotonic() + 30
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived their killed parent"
