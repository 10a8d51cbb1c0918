"""The same episodes whatever runs them: Ray actors, a remote policy server; and a server that dies."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from slim_envs.evaluation.runner import EvalConfig, run_eval

REPO = Path(__file__).resolve().parents[1]


def _cfg(out, policy, trials=1, **kw):
    return EvalConfig(policy=policy, tasks=("carrot_in_bowl",), conditions=("nominal",), trials=trials, out=str(out),
                      figures=False, **kw)


def _stable(records):
    return [{k: v for k, v in r.items() if not k.endswith("time_s")} for r in records]


def test_ray_backend_matches_local_workers(tmp_path):
    pytest.importorskip("ray")
    local = run_eval(_cfg(tmp_path / "local", "random", trials=2), show_progress=False)
    on_ray = run_eval(_cfg(tmp_path / "ray", "random", trials=2, backend="ray", workers=2), show_progress=False)
    assert _stable(on_ray["per_episode"]) == _stable(local["per_episode"])


class _Server:
    """`slim-envs serve-policy SPEC --port 0` in a subprocess; knows its port once it prints it."""

    def __init__(self, spec: str):
        env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "slim_envs.cli", "serve-policy", spec, "--port", "0"],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO)
        deadline = time.time() + 60
        lines = []
        while time.time() < deadline:
            line = self.proc.stdout.readline()
            lines.append(line)
            m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
            if m:
                self.url = f"ws://127.0.0.1:{m.group(1)}"
                return
            if self.proc.poll() is not None:
                break
        self.proc.kill()
        raise RuntimeError("policy server did not start: " + "".join(lines))

    def kill(self):
        self.proc.kill()
        self.proc.wait(10)


def test_remote_expert_scores_like_the_in_process_expert(tmp_path):
    server = _Server("expert")
    try:
        remote = run_eval(_cfg(tmp_path / "remote", server.url), show_progress=False)
    finally:
        server.kill()
    local = run_eval(_cfg(tmp_path / "local", "expert"), show_progress=False)
    assert remote["per_episode"][0]["error"] is None
    assert _stable(remote["per_episode"]) == _stable(local["per_episode"])
    assert remote["policy"]["uses_privileged"] is True


def test_a_server_that_dies_mid_run_errors_those_episodes_and_the_run_finishes(tmp_path):
    server = _Server("tests.helpers.bad_policies:slow_noop")
    import threading
    import time
    stop = threading.Event()

    def kill_once_running():
        # Mid-run: after the policy has loaded and its metadata is read (run.json is written then), not
        # at a fixed time, which on a loaded machine could fall before the policy process is up.
        while not stop.is_set() and not (tmp_path / "run.json").exists():
            time.sleep(0.05)
        time.sleep(0.5)
        server.kill()

    killer = threading.Thread(target=kill_once_running, daemon=True)
    killer.start()
    try:
        res = run_eval(_cfg(tmp_path, server.url, trials=2, policy_timeout_s=5.0), show_progress=False)
    finally:
        stop.set()
        server.kill()
    assert len(res["per_episode"]) == 2
    assert all(r["error"] and r["score"] == 0.0 for r in res["per_episode"])
    assert res["aggregate"]["errored_episodes"] == 2
