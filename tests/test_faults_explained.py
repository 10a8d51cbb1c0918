"""Faults that say what happened, through the real command lines: bad demos and bad vision weights given
to `slim-policy train`, an oversize reply from a policy server, silent clients in front of a real one, a
partial results file's horizons, and Gymnasium ids after `import slim_envs`."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import test_slim_train_support as train_sup
from tests.helpers.cli import CELL, REPO, env, run_cli
from tests.helpers.openpi_style import start_openpi_style_server
from slim_envs.policies.remote import MAX_MESSAGE_BYTES, RemotePolicy

TRAIN = ["--stage", "1", "--config", "tiny", "--steps", "1", "--batch-size", "2",
         *[a for o in train_sup.OVERRIDES for a in ("--set", o)]]


def slim_policy(*args, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slim_policy.cli", *map(str, args)], cwd=REPO, env=env(),
                          capture_output=True, text=True, timeout=timeout)


def _damaged_demos(tmp_path, damage) -> tuple:
    src = train_sup.demo_dir()
    dst = tmp_path / "demos"
    shutil.copytree(src, dst)
    (path,) = sorted(dst.glob("*.hdf5"))
    with h5py.File(path, "r+") as f:
        damage(f["data/demo_1"])
    return dst, path


@pytest.mark.parametrize("kind", ["nan", "text"])
def test_train_names_the_file_and_demo_of_a_bad_action_and_writes_no_nan(tmp_path, kind):
    def damage(group):
        actions = group["actions"][()]
        del group["actions"]
        if kind == "nan":
            actions[5, 2] = np.nan
            group["actions"] = actions
        else:
            group["actions"] = actions.astype("S8")
    demos, path = _damaged_demos(tmp_path, damage)
    out = tmp_path / "run"
    done = slim_policy("train", *TRAIN, "--data", demos, "--out", out)
    assert done.returncode == 2, done.stderr[-2000:]
    message = done.stderr.strip().splitlines()
    assert len(message) == 1 and str(path) in message[0] and "demo_1/actions" in message[0]
    assert ("non-finite value (nan) at step 5" if kind == "nan" else "not numbers") in message[0]
    stats = out / "norm_stats.json"
    assert not stats.exists() or "NaN" not in stats.read_text()


def test_train_explains_a_pickled_vision_weights_file_in_one_sentence(tmp_path):
    import torch
    bad = tmp_path / "dino.pth"
    torch.save({"model": _Pickled()}, bad)
    done = slim_policy("train", "--stage", "2", "--config", "tiny", "--steps", "1", "--data", train_sup.demo_dir(),
                       "--out", tmp_path / "run", "--vision-weights", bad,
                       *[a for o in train_sup.OVERRIDES for a in ("--set", o)])
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds pickled Python objects besides tensors" in lines[0] and str(bad) in lines[0]


class _Pickled:
    """An object torch.load(weights_only=True) must refuse to rebuild."""


def test_an_oversize_reply_is_reported_as_too_large(tmp_path):
    huge = np.zeros((MAX_MESSAGE_BYTES // 28 + 1000, 7), np.float32)   # just over 16 MiB
    port, stop = start_openpi_style_server(lambda obs: {"actions": huge})
    try:
        done = run_cli("eval", "--policy", f"ws://127.0.0.1:{port}", *CELL, "--trials", "1",
                       "--out", tmp_path / "run", "--quiet")
    finally:
        stop()
    assert done.returncode == 0, done.stderr[-2000:]
    (rec,) = json.loads((tmp_path / "run" / "results.json").read_text())["per_episode"]
    assert "larger than the 16 MiB limit" in rec["error"] and "went away" not in rec["error"]


def test_silent_clients_do_not_hold_a_real_one(tmp_path):
    from websockets.sync.client import connect
    idle_s = 20
    server = subprocess.Popen([sys.executable, "-m", "slim_envs.cli", "serve-policy", "noop", "--port", "0",
                               "--idle-timeout", str(idle_s)], cwd=REPO, env=env(), stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    silent = []
    try:
        line = server.stdout.readline()
        uri = line.split(" at ")[1].split(" ")[0]
        for _ in range(5):   # connected, then never a word
            ws = connect(uri, max_size=MAX_MESSAGE_BYTES, ping_interval=None, legacy=True)
            ws.recv(timeout=30)   # the metadata comes at once, even while others are connected
            silent.append(ws)
        start = time.monotonic()
        client = RemotePolicy(uri, timeout_s=idle_s - 5)
        client.reset("put the carrot in the bowl")
        chunk = client.act({"instruction": "put the carrot in the bowl",
                            "proprio": np.zeros(17, np.float32)})
        waited = time.monotonic() - start
        client.close()
        assert chunk.shape[1] == 7
        assert waited < idle_s   # served before even one silent client could have timed out
    finally:
        for ws in silent:
            ws.close()
        server.terminate()
        server.wait(timeout=30)


def test_a_partial_results_file_is_judged_on_its_own_tasks_horizons(tmp_path, tmp_path_factory):
    import test_leaderboard_support as sup
    run_dir = sup.sample_run(tmp_path_factory.getbasetemp())
    results = sup.load(run_dir)
    results["protocol"]["horizons"] = {"carrot_in_bowl": 300, "plate_stack": 600}   # a task beyond the grid
    ok = sup.write_variant(run_dir, tmp_path / "extra", results)
    db = f"sqlite:///{tmp_path / 'b.sqlite'}"
    done = run_cli("leaderboard", "submit", ok, "--allow-partial", "--db", db)
    assert done.returncode == 0, done.stderr[-2000:]
    results["protocol"]["horizons"] = {"carrot_in_bowl": 299, "plate_stack": 600}
    bad = sup.write_variant(run_dir, tmp_path / "wrong", results)
    done = run_cli("leaderboard", "submit", bad, "--allow-partial", "--db", db)
    assert done.returncode == 2
    assert "protocol.horizons differ from this package's tasks: carrot_in_bowl recorded 299, this package 300" \
        in done.stderr


@pytest.mark.parametrize("order", ["slim_envs, gymnasium", "gymnasium, slim_envs", "slim_envs.gym_env, gymnasium"])
def test_gymnasium_ids_exist_after_import(order):
    from slim_envs.protocol import PROTOCOL_VERSION
    v = f"v{PROTOCOL_VERSION}"   # the README's ids: SlimBench/<task>-<condition>-v<protocol version>
    code = (f"import {order}\n"
            f"env = gymnasium.make('SlimBench/carrot_in_bowl-nominal-{v}')\n"
            f"print(env.spec.max_episode_steps, gymnasium.spec('SlimBench/wipe_board-distractor-{v}').id)\n"
            f"envs = gymnasium.make_vec('SlimBench/carrot_in_bowl-nominal-{v}', num_envs=1, vectorization_mode='sync')\n"
            "obs, info = envs.reset(seed=0)\n"
            "print(obs['workspace_rgb'].shape)\n")
    done = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", code], cwd=REPO, env=env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["300", f"SlimBench/wipe_board-distractor-{v}", "(1,", "224,", "224,", "3)"]


def test_importing_slim_envs_alone_stays_cheap():
    done = subprocess.run([sys.executable, "-c", "import slim_envs, sys; print('gymnasium' in sys.modules, "
                           "'mujoco' in sys.modules)"], cwd=REPO, env=env(), capture_output=True, text=True,
                          timeout=120)
    assert done.stdout.split() == ["False", "False"], done.stderr
