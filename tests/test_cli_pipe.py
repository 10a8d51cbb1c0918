"""Output piped into a reader that stops early (`slim-envs list | head -1`) ends both console scripts
quietly: no BrokenPipeError traceback, exit status 141 (SIGPIPE's, as for `yes | head -1`) or 0."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from helpers.cli import REPO, env
from slim_envs.console import BROKEN_PIPE_EXIT, quiet_broken_pipe


def _into_closed_pipe(module: str, *args: str) -> subprocess.CompletedProcess:
    """Run ``python -m module args`` with stdout a pipe whose reader has already gone: every write fails."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run([sys.executable, "-m", module, *args], cwd=REPO, env=env(), stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)


# argparse's --help swallows the failed write itself (then exits 0): quiet either way.
@pytest.mark.parametrize("module, args, codes", [("slim_envs.cli", ("list",), (BROKEN_PIPE_EXIT,)),
                                                 ("slim_envs.cli", ("--help",), (0, BROKEN_PIPE_EXIT)),
                                                 ("slim_policy.cli", ("params", "--config", "tiny"), (BROKEN_PIPE_EXIT,))])
def test_a_reader_that_left_ends_the_command_quietly(module, args, codes):
    proc = _into_closed_pipe(module, *args)
    assert proc.stderr == "" and proc.returncode in codes, (proc.returncode, proc.stderr)


def test_list_piped_into_head():
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", f"{sys.executable} -m slim_envs.cli list | head -1"],
                          cwd=REPO, env=env(), capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
    assert proc.stdout.startswith("protocol v") and proc.stdout.count("\n") == 1
    assert proc.returncode in (0, BROKEN_PIPE_EXIT)


def test_the_guard_passes_exit_codes_and_other_errors_through():
    assert quiet_broken_pipe(lambda argv: 3) == 3
    with pytest.raises(SystemExit):
        quiet_broken_pipe(lambda argv: sys.exit(2))
    with pytest.raises(ValueError):
        quiet_broken_pipe(lambda argv: (_ for _ in ()).throw(ValueError("x")))
