"""Train -> checkpoint -> policy, end to end: Stage 1, Stage 2 from it, the `slim:` spec on the run
directory acting on a real observation, and `slim-policy serve` answering the benchmark's remote client."""
import json
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import test_slim_train_support as sup
import slim_envs
from slim_envs.policies.base import validate_chunk
from slim_envs.policies.remote import RemotePolicy
from slim_policy.adapter import SlimPolicy, policy_from_spec
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.state import EMA, OPTIMIZER, RNG, STATE

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("e2e")
    with torch_threads(1):
        train(sup.options(base / "s1", steps=3, plots=True))
        # seed 1: a fresh model would differ everywhere from the Stage-1 weights it must start from.
        train(sup.options(base / "s2", stage=2, steps=3, seed=1, init=str(base / "s1"), plots=True))
    return base / "s1", base / "s2"


@pytest.fixture(scope="module")
def observation():
    env = slim_envs.make(sup.TASK)          # the benchmark's real 224 px observation
    try:
        return env.reset().observation
    finally:
        env.close()


def test_run_directories(runs):
    s1, s2 = runs
    for run, pngs in ((s1, ("loss.png", "diagnostics.png")), (s2, ("loss.png",))):
        for name in ("run.json", "norm_stats.json", "metrics.jsonl", *pngs):
            assert (run / name).is_file(), run / name
    c1, c2 = resolve_checkpoint(s1), resolve_checkpoint(s2)
    for f in (OPTIMIZER, RNG, STATE, "model.safetensors", "config.json", "norm_stats.json"):
        assert (c1 / f).is_file() and (c2 / f).is_file()
    assert (c1 / EMA).is_file() and not (c2 / EMA).is_file()     # the EMA target is not kept after Stage 1
    # Nothing that is loaded back is a pickle: only safetensors and JSON.
    assert {p.suffix for p in c2.iterdir()} == {".safetensors", ".json"}
    ident = json.loads((s2 / "run.json").read_text())["identity"]
    assert ident["stage"] == 2 and ident["init"] == str(s1.resolve()) and ident["ablation"] is None
    stats = json.loads((s2 / "norm_stats.json").read_text())
    assert stats["action"]["percentiles"] == [1.0, 99.0] and len(stats["proprio"]["low"]) == 17
    assert json.loads((c2 / "norm_stats.json").read_text()) == stats
    lines = [json.loads(x) for x in (s2 / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines] == [1, 2, 3] and "policy" in lines[0] and "diagnostics" not in lines[0]
    assert set(lines[0]["lr"]) == {f"{c}/{d}" for c in ("action", "vision") for d in ("decay", "no_decay")}


def test_stage2_starts_from_stage1_weights(runs):
    s1, s2 = runs
    w1 = load_file(str(resolve_checkpoint(s1) / "model.safetensors"))
    w2 = load_file(str(resolve_checkpoint(s2) / "model.safetensors"))
    # Three warmup steps move a weight by at most ~3 x lr_peak x (step/warmup) ~ 1e-3; a fresh seed-1
    # model would be O(0.02) away everywhere.
    assert max((w1[k] - w2[k]).abs().max().item() for k in w1) < 5e-3
    torch.testing.assert_close(w2["future_head.fc1.weight"], w1["future_head.fc1.weight"], rtol=0, atol=0)


def test_policy_from_run_dir_acts_on_a_real_observation(runs, observation):
    _, s2 = runs
    policy = policy_from_spec(str(s2))
    assert isinstance(policy, SlimPolicy) and policy.source == str(resolve_checkpoint(s2))
    policy.reset(observation["instruction"])
    chunk = policy.act(observation)
    assert chunk.shape == (8, 7) and chunk.dtype == np.float32 and np.isfinite(chunk).all()
    validate_chunk(chunk)


def _read_lines(stream, out: queue.Queue) -> None:
    for line in stream:
        out.put(line)


def test_serve_answers_a_remote_client(runs, observation):
    _, s2 = runs
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "slim_policy.cli", "serve", "--checkpoint", str(s2),
                             "--port", "0", "--device", "cpu"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_read_lines, args=(proc.stdout, lines), daemon=True).start()
    try:
        uri = None
        while uri is None:
            line = lines.get(timeout=120)
            if line.startswith("serving "):
                uri = line.split(" at ", 1)[1].split()[0]
        with RemotePolicy(uri) as remote:
            remote.reset(observation["instruction"], seed=0)
            chunk = remote.act(observation)
            meta = remote.server_metadata
        assert chunk.shape == (8, 7) and chunk.dtype == np.float32
        assert meta["policy"]["name"] == "slim" and meta["policy"]["preset"] == "tiny"
        # Same checkpoint, seed and observation in-process: the served actions are the same actions.
        local = policy_from_spec(f"{s2}?device=cpu&seed=0")
        local.reset(observation["instruction"])
        np.testing.assert_allclose(chunk, local.act(observation), rtol=1e-5, atol=1e-6)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
