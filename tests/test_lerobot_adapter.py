"""The ``lerobot:`` adapter without LeRobot: the observation mapping against our LeRobotDataset export (a
demo frame fed through the adapter equals the exported frame: state exactly, views to the video's loss,
upright and RGB), chunk handling, spec errors, the server's protocol over a real websocket, and the
budgeted training runner's bookkeeping. What needs LeRobot itself (its dataset reader, lerobot-train, a
real checkpoint behind the spec) is tests/test_lerobot_policy.py, slow."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import test_demos_support as sup
from slim_envs.demos.export import export
from slim_envs.demos.export import lerobot as lr
from slim_envs.demos.export.source import iter_demos, scan
from slim_envs.resizing import resize
from slim_envs.demos.export.video import read_mp4
from slim_envs.policies import msgpack_numpy
from slim_envs.policies.remote import RemotePolicy, RemotePolicyError
from slim_envs.policies.spec import load_policy, registered_prefixes
from slim_envs.policies.lerobot import mapping
from slim_envs.policies.lerobot import policy as lp
from slim_envs.policies.lerobot import server as ls
from slim_envs.policies.lerobot import train as lt

EXPORT_SIZE = 32     # below the reference demos' 64 px, so the adapter's resize is exercised


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def exported(ref, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot") / "export"
    export(ref, "lerobot", out, image_size=EXPORT_SIZE)
    return out


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / mse)) if mse else float("inf")


def _observation(demo, t: int) -> dict:
    return {"workspace_rgb": demo.views["workspace_rgb"][t], "wrist_rgb": demo.views["wrist_rgb"][t],
            "proprio": demo.proprio[t], "instruction": demo.instruction}


def test_mapping_names_the_exports_features():
    assert mapping.VIEW_KEYS == lr.VIDEO_KEYS
    assert mapping.STATE_KEY == lr.STATE_KEY


def test_a_demo_frame_through_the_adapter_is_the_exported_frame(ref, exported):
    demo = next(iter_demos(scan(ref)))
    table = pq.read_table(exported / lr.DATA_PATH.format(chunk_index=0, file_index=0)).to_pydict()
    tasks = pq.read_table(exported / lr.TASKS_PATH).to_pydict()
    videos = {key: read_mp4(exported / lr.VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0))
              for key in mapping.VIEW_KEYS.values()}
    for t in (0, demo.length // 2, demo.length - 1):           # demo 0: its rows come first in the export
        wire = mapping.wire_observation(_observation(demo, t), EXPORT_SIZE, "", resize)
        frame = mapping.dataset_frame(wire, list(mapping.VIEW_KEYS.values()), demo.proprio.shape[1])
        np.testing.assert_array_equal(frame[mapping.STATE_KEY], np.asarray(table[lr.STATE_KEY][t], np.float32))
        assert frame[mapping.TASK_KEY] == tasks["task"][table["task_index"][t]] == demo.instruction
        for key, video in videos.items():
            got = frame[key]
            assert got.shape == (3, EXPORT_SIZE, EXPORT_SIZE) and got.dtype == np.float32
            assert 0.0 <= got.min() and got.max() <= 1.0
            hwc = got.transpose(1, 2, 0) * 255.0
            stored = video[t].astype(np.float64)
            assert _psnr(hwc, stored) > 30.0, key                       # the mp4's loss only
            assert _psnr(hwc, stored[::-1]) < _psnr(hwc, stored) - 5     # upright, as exported
            assert _psnr(hwc, stored[..., ::-1]) < _psnr(hwc, stored) - 1  # RGB, not BGR


def test_wire_observation_leaves_views_of_the_right_size_alone():
    calls = []
    obs = {"workspace_rgb": np.full((8, 8, 3), 7, np.uint8), "wrist_rgb": np.zeros((8, 8, 3), np.uint8),
           "proprio": np.arange(17, dtype=np.float64)}
    wire = mapping.wire_observation(obs, 8, "pick", lambda f, s: calls.append(s) or f)
    assert calls == [] and wire["task"] == "pick" and wire[mapping.STATE_KEY].dtype == np.float32
    np.testing.assert_array_equal(wire["observation.images.workspace"], obs["workspace_rgb"])


@pytest.mark.parametrize("change, message", [
    ({"wrist_rgb": None}, "no 'wrist_rgb'"),
    ({"workspace_rgb": np.zeros((8, 8, 3), np.float32)}, "must be uint8"),
    ({"proprio": None}, "no 'proprio'"),
    ({"proprio": np.zeros((2, 17))}, "must be a vector"),
])
def test_wire_observation_refuses_bad_observations(change, message):
    obs = {"workspace_rgb": np.zeros((8, 8, 3), np.uint8), "wrist_rgb": np.zeros((8, 8, 3), np.uint8),
           "proprio": np.zeros(17, np.float32)}
    obs.update(change)
    obs = {k: v for k, v in obs.items() if v is not None}
    with pytest.raises(mapping.ObservationError, match=message):
        mapping.wire_observation(obs, 8, "", resize)


def test_dataset_frame_refuses_a_state_of_another_size():
    wire = {"observation.images.wrist": np.zeros((4, 4, 3), np.uint8), "observation.state": np.zeros(5), "task": "x"}
    with pytest.raises(mapping.ObservationError, match=r"shape \(17,\)"):
        mapping.dataset_frame(wire, ["observation.images.wrist"], 17)


def test_action_chunk_is_the_first_n_action_steps():
    actions = np.arange(1 * 10 * 7, dtype=np.float64).reshape(1, 10, 7)
    chunk = mapping.action_chunk(actions, 4)
    assert chunk.shape == (4, 7) and chunk.dtype == np.float32
    np.testing.assert_array_equal(chunk, actions[0, :4])
    assert mapping.action_chunk(actions[0], 100).shape == (10, 7)   # n_action_steps beyond the chunk: all of it
    with pytest.raises(ValueError):
        mapping.action_chunk(actions[0, 0], 1)


# ----------------------------------------------------------------------------- checkpoint and spec


def _fake_checkpoint(folder: Path, size: int = 32, views=tuple(mapping.VIEW_KEYS.values())) -> Path:
    folder.mkdir(parents=True)
    features = {key: {"type": "VISUAL", "shape": [3, size, size]} for key in views}
    features["observation.state"] = {"type": "STATE", "shape": [17]}
    (folder / "config.json").write_text(json.dumps({"type": "act", "input_features": features}))
    (folder / "model.safetensors").write_bytes(b"weights")
    return folder


def test_resolve_checkpoint_accepts_the_folders_lerobot_train_writes(tmp_path):
    model = _fake_checkpoint(tmp_path / "run" / "checkpoints" / "000100" / "pretrained_model")
    (tmp_path / "run" / "checkpoints" / "last").symlink_to("000100")
    for given in (model, model.parent, tmp_path / "run", tmp_path / "run" / "checkpoints" / "last"):
        assert lp.resolve_checkpoint(given) == model.resolve()
    assert lp.checkpoint_image_size(model) == 32
    with pytest.raises(lp.LeRobotSpecError, match="holds no LeRobot checkpoint"):
        lp.resolve_checkpoint(tmp_path)


def test_a_checkpoint_without_both_views_is_refused(tmp_path):
    model = _fake_checkpoint(tmp_path / "m", views=("observation.images.wrist",))
    with pytest.raises(lp.LeRobotSpecError, match="must take both views"):
        lp.checkpoint_image_size(model)


def test_spec_errors_are_one_sentence(tmp_path, monkeypatch):
    model = _fake_checkpoint(tmp_path / "m")
    with pytest.raises(lp.LeRobotSpecError, match="unknown lerobot: option 'bogus'"):
        lp.policy_from_spec(f"{model}?bogus=1")
    with pytest.raises(lp.LeRobotSpecError, match="needs a checkpoint folder"):
        lp.policy_from_spec("")
    with pytest.raises(lp.LeRobotSpecError, match="no LeRobot interpreter"):
        lp.policy_from_spec(f"{model}?python={tmp_path / 'nope' / 'python'}")
    monkeypatch.setenv("SLIM_LEROBOT_PYTHON", sys.executable)
    with pytest.raises(lp.LeRobotSpecError, match="threads must be a number"):
        lp.policy_from_spec(f"{model}?threads=many")


def test_a_server_that_dies_at_start_up_is_reported_with_its_stderr(tmp_path):
    """The main venv's Python has no lerobot: the real server script fails at its import, and the spec says why."""
    model = _fake_checkpoint(tmp_path / "m")
    with pytest.raises(lp.LeRobotSpecError, match=r"exited before serving:[\s\S]*lerobot"):
        lp.policy_from_spec(f"{model}?python={sys.executable}&startup_timeout=120")


def test_the_lerobot_prefix_is_registered():
    if "lerobot" not in registered_prefixes():
        pytest.skip("this environment's slim-bench install predates the lerobot entry point: pip install -e . again")
    with pytest.raises(lp.LeRobotSpecError, match="holds no LeRobot checkpoint"):
        load_policy("lerobot:/nonexistent/run")


# ----------------------------------------------------------------------------- the server's protocol


class _ChunkPolicy:
    """Stands in for LeRobotChunkPolicy (which needs lerobot): the server's protocol is what is under test."""

    image_keys, state_dim, n_action_steps = list(mapping.VIEW_KEYS.values()), 17, 3

    def __init__(self):
        self.resets: list[tuple[str, int | None]] = []

    def reset(self, instruction, seed=None):
        self.resets.append((instruction, seed))

    def act(self, wire):
        frame = mapping.dataset_frame(wire, self.image_keys, self.state_dim)
        value = frame["observation.images.wrist"].mean() + frame[mapping.STATE_KEY].sum()
        return mapping.action_chunk(np.full((1, 5, 7), value), self.n_action_steps)

    def metadata(self):
        return {"name": "lerobot-test", "n_action_steps": self.n_action_steps}


@pytest.fixture
def served():
    from websockets.sync.server import serve
    import threading

    inner = _ChunkPolicy()
    server = ls.Server(inner, msgpack_numpy, idle_timeout_s=30)
    ws_server = serve(server.handle, "127.0.0.1", 0, max_size=ls.MAX_MESSAGE_BYTES, compression=None)
    thread = threading.Thread(target=ws_server.serve_forever, daemon=True)
    thread.start()
    yield inner, f"ws://127.0.0.1:{ws_server.socket.getsockname()[1]}"
    ws_server.shutdown()
    thread.join(10)


def test_the_server_speaks_the_benchmarks_protocol(served):
    inner, uri = served
    client = RemotePolicy(uri, timeout_s=20)
    try:
        assert client.server_metadata["supports_reset"] is True and client.uses_privileged is False
        client.reset("put the carrot in the bowl", seed=5)
        assert inner.resets == [("put the carrot in the bowl", 5)]
        obs = {"workspace_rgb": np.zeros((16, 16, 3), np.uint8), "wrist_rgb": np.full((16, 16, 3), 51, np.uint8),
               "proprio": np.full(17, 0.02, np.float32), "instruction": "put the carrot in the bowl"}
        chunk = client.act(mapping.wire_observation(obs, 8, "", resize))
        # wrist mean 51 / 255 + the state's sum, inside [-1, 1] (the client clips actions to the range)
        np.testing.assert_allclose(chunk, np.full((3, 7), 0.2 + 17 * 0.02, np.float32), rtol=1e-5)
        with pytest.raises(RemotePolicyError, match=r"raised an error:[\s\S]*shape \(17,\)"):
            client.act({**mapping.wire_observation(obs, 8, "", resize), "observation.state": np.ones(3, np.float32)})
    finally:
        client.close()


# ----------------------------------------------------------------------------- the budgeted runner


def _fake_trainer(bin_dir: Path, seconds_per_checkpoint: float) -> None:
    """A stand-in for lerobot-train that writes checkpoints the way it does (the runner's bookkeeping is
    under test, not LeRobot): step folders under checkpoints/ with training_state/training_step.json, then
    ``last`` as a relative symlink; stopped, it finishes the checkpoint it is saving (as a save in progress
    can) and exits."""
    bin_dir.mkdir(parents=True)
    script = bin_dir / "lerobot-train"
    script.write_text(f"""#!{sys.executable}
import json, signal, sys, time
from pathlib import Path
signal.signal(signal.SIGINT, signal.SIG_IGN)      # as in a job a non-interactive shell started in the background
signal.signal(signal.SIGTERM, signal.default_int_handler)   # raise KeyboardInterrupt below
args = dict(a.lstrip('-').split('=', 1) for a in sys.argv[1:])
if 'config_path' in args:
    ckpts = Path(args['config_path']).parents[2]
    step = json.loads((Path(args['config_path']).parents[1] / 'training_state' / 'training_step.json').read_text())['step']
else:
    ckpts = Path(args['output_dir']) / 'checkpoints'
    step = 0
def save(step):
    folder = ckpts / f'{{step:06d}}'
    (folder / 'training_state').mkdir(parents=True)
    (folder / 'pretrained_model').mkdir()
    (folder / 'training_state' / 'training_step.json').write_text(json.dumps({{'step': step}}))
    if (ckpts / 'last').is_symlink():
        (ckpts / 'last').unlink()
    (ckpts / 'last').symlink_to(folder.name)
try:
    while True:
        time.sleep({seconds_per_checkpoint})
        step += 10
        save(step)
except KeyboardInterrupt:
    save(step + 1)
""")
    script.chmod(0o755)


def test_the_runner_stops_at_the_budget_and_resumes_from_the_last_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(lt, "POLL_S", 0.05)
    bin_dir = tmp_path / "venv" / "bin"
    _fake_trainer(bin_dir, seconds_per_checkpoint=0.4)
    run = tmp_path / "run"
    assert lt.run(run, 1.5, ["--policy.type=act"], bin_dir) == 0
    first = json.loads((run / lt.BUDGET_FILE).read_text())
    records = sorted(first["checkpoints"].values(), key=lambda r: r["step"])
    assert [r["step"] for r in records[:2]] == [10, 20] and first["sessions"][0]["stopped_by_budget"] is True
    # the checkpoint written while stopping is recorded too, past the budget
    assert records[-1]["step"] % 10 == 1 and records[-1]["wall_s"] >= 1.5
    assert [r["wall_s"] for r in records] == sorted(r["wall_s"] for r in records)
    assert "last" not in first["checkpoints"]
    with pytest.raises(SystemExit, match="already has checkpoints"):
        lt.run(run, 3.0, ["--policy.type=act"], bin_dir)
    assert lt.run(run, 3.5, [], bin_dir) == 0
    second = json.loads((run / lt.BUDGET_FILE).read_text())
    assert "--resume=true" in second["sessions"][1]["command"]
    assert second["sessions"][1]["from_wall_s"] == records[-1]["wall_s"]
    assert max(r["step"] for r in second["checkpoints"].values()) > records[-1]["step"]
    name, rec = lt.checkpoint_within(run, 1.5)
    assert rec == max((r for r in records if r["wall_s"] <= 1.5), key=lambda r: r["step"])
    assert name in first["checkpoints"]
    assert lt.checkpoint_within(run, 0.01) is None


def test_a_checkpoint_a_killed_session_left_unrecorded_is_recorded_on_resume(tmp_path, monkeypatch):
    monkeypatch.setattr(lt, "POLL_S", 0.05)
    bin_dir = tmp_path / "venv" / "bin"
    _fake_trainer(bin_dir, seconds_per_checkpoint=0.3)
    run = tmp_path / "run"
    assert lt.run(run, 1.0, ["--policy.type=act"], bin_dir) == 0
    state = json.loads((run / lt.BUDGET_FILE).read_text())
    last = max(state["checkpoints"])
    lost = state["checkpoints"].pop(last)            # as if the runner had been killed before recording it
    (run / lt.BUDGET_FILE).write_text(json.dumps(state))
    cmd, offset = lt.command(run, [], bin_dir)
    assert "--resume=true" in cmd and last in cmd[1]
    assert abs(offset - lost["wall_s"]) <= 1.0       # from the file's time; the session start has 1 s resolution


def test_a_run_folder_without_checkpoints_or_arguments_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="nothing to resume"):
        lt.command(tmp_path / "run", [], tmp_path)
    (tmp_path / "run" / lt.TRAIN_DIR).mkdir(parents=True)
    with pytest.raises(SystemExit, match="holds no checkpoint yet"):
        lt.command(tmp_path / "run", ["--policy.type=act"], tmp_path)
