"""`demos export`: the LeRobotDataset v3.0 layout (checked with pyarrow alone) and the robomimic HDF5
(checked with h5py), on an export of the two small generated demos. Reading them back with lerobot's and
robomimic's own loaders is tests/test_demos_export_readers.py (slow: it builds their virtualenvs)."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import test_demos_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.demos.export import export
from slim_envs.demos.export import lerobot as lr
from slim_envs.demos.export.source import iter_demos, scan
from slim_envs.demos.export.video import read_mp4

VIEW_KEYS = {"workspace_rgb": "observation.images.workspace", "wrist_rgb": "observation.images.wrist"}


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def demos(ref):
    return list(iter_demos(scan(ref)))


@pytest.fixture(scope="module")
def lerobot_out(ref, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "lerobot"
    export(ref, "lerobot", out)
    return out


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / mse)) if mse else float("inf")


def test_lerobot_info_describes_the_dataset(lerobot_out, demos):
    info = json.loads((lerobot_out / "meta/info.json").read_text())
    total = sum(d.length for d in demos)
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["robot_type"] == "kinova_jaco"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (sup.PER_TASK, total, 1)
    assert info["chunks_size"] == 1000 and info["splits"] == {"train": f"0:{sup.PER_TASK}"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    feats = info["features"]
    assert feats["action"]["shape"] == [7] and feats["action"]["names"][6] == "gripper"
    assert feats["observation.state"]["shape"] == [17] and feats["observation.state"]["names"][:4] == [
        "ee_pos.x", "ee_pos.y", "ee_pos.z", "ee_quat.w"]
    for key in VIEW_KEYS.values():
        ft = feats[key]
        assert ft["dtype"] == "video" and ft["shape"] == [sup.SIZE, sup.SIZE, 3]
        assert ft["names"] == ["height", "width", "channels"]
        assert ft["info"]["video.fps"] == 20 and ft["info"]["video.codec"] == "h264"
        assert "row 0" in ft["info"]["video.orientation"]
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index", "next.reward", "next.done",
                "next.success"):
        assert feats[key]["shape"] == [1]
    assert "row 0 of every frame is the top" in info["slim_bench"]["image_orientation"]


def test_lerobot_tasks_and_episodes_tables(lerobot_out, demos):
    tasks = pq.read_table(lerobot_out / "meta/tasks.parquet")
    assert tasks.column("task").to_pylist() == [demos[0].instruction]
    assert tasks.column("task_index").to_pylist() == [0]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]   # pandas' index
    eps = pq.read_table(lerobot_out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    start = 0
    for i, (ep, demo) in enumerate(zip(eps, demos, strict=True)):
        assert ep["episode_index"] == i and ep["length"] == demo.length and ep["tasks"] == [demo.instruction]
        assert (ep["dataset_from_index"], ep["dataset_to_index"]) == (start, start + demo.length)
        assert (ep["data/chunk_index"], ep["data/file_index"]) == (0, 0)
        assert (ep["meta/episodes/chunk_index"], ep["meta/episodes/file_index"]) == (0, 0)
        for key in VIEW_KEYS.values():
            assert (ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"]) == (0, 0)
            assert ep[f"videos/{key}/from_timestamp"] == pytest.approx(start / 20)
            assert ep[f"videos/{key}/to_timestamp"] == pytest.approx((start + demo.length) / 20)
            assert np.asarray(ep[f"stats/{key}/mean"]).shape == (3, 1, 1)
            assert ep[f"stats/{key}/count"] == [demo.length]
        assert ep["stats/action/min"] == pytest.approx(demo.actions.min(0).tolist())
        assert ep["stats/observation.state/mean"] == pytest.approx(demo.proprio.astype(np.float64).mean(0).tolist())
        assert ep["source"] == f"{sup.TASK}.hdf5/demo_{i}" and ep["condition"] == "nominal"
        start += demo.length
    stats = json.loads((lerobot_out / "meta/stats.json").read_text())
    everything = np.concatenate([d.actions for d in demos]).astype(np.float64)
    assert stats["action"]["max"] == pytest.approx(everything.max(0).tolist())
    assert stats["action"]["q50"] == pytest.approx(np.quantile(everything, 0.5, axis=0).tolist())
    assert stats["observation.images.wrist"]["count"] == [start]
    assert set(stats["index"]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


def test_lerobot_data_rows_are_the_demos_exactly(lerobot_out, demos):
    table = pq.read_table(lerobot_out / "data/chunk-000/file-000.parquet")
    info = json.loads((lerobot_out / "meta/info.json").read_text())
    assert table.column_names == [k for k, ft in info["features"].items() if ft["dtype"] != "video"]
    action_type = table.schema.field("action").type
    assert pa.types.is_fixed_size_list(action_type) and action_type.list_size == 7
    assert action_type.value_type == pa.float32()
    np.testing.assert_array_equal(np.stack(table.column("action").to_numpy(zero_copy_only=False)),
                                  np.concatenate([d.actions for d in demos]))
    np.testing.assert_array_equal(np.stack(table.column("observation.state").to_numpy(zero_copy_only=False)),
                                  np.concatenate([d.proprio for d in demos]))
    col = {k: table.column(k).to_numpy() for k in ("index", "frame_index", "episode_index", "timestamp",
                                                   "task_index", "next.done", "next.success", "next.reward")}
    np.testing.assert_array_equal(col["index"], np.arange(len(table)))
    first = demos[0].length
    np.testing.assert_array_equal(col["frame_index"][first:], np.arange(demos[1].length))
    np.testing.assert_allclose(col["timestamp"], col["frame_index"] / 20, atol=1e-6)
    assert set(col["episode_index"][:first]) == {0} and set(col["episode_index"][first:]) == {1}
    assert set(col["task_index"]) == {0}
    # Each demo ends at full completion: done and success on its last row only.
    ends = np.cumsum([d.length for d in demos]) - 1
    assert list(np.flatnonzero(col["next.done"])) == list(ends) == list(np.flatnonzero(col["next.success"]))
    np.testing.assert_array_equal(col["next.reward"], np.concatenate([d.rewards for d in demos]))


def test_lerobot_videos_hold_every_frame_upright_at_20_fps(lerobot_out, demos):
    for view, key in VIEW_KEYS.items():
        path = lerobot_out / lr.VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
        frames = read_mp4(path)
        source = np.concatenate([d.views[view] for d in demos])
        assert frames.shape == source.shape
        assert _psnr(frames, source) > 33.0   # 64 px; ~40 dB at 224 px (slim_envs.demos.export.video)
        assert _psnr(frames, source[:, ::-1]) < _psnr(frames, source) - 5   # not flipped
    import imageio_ffmpeg
    meta = next(imageio_ffmpeg.read_frames(str(path)))
    assert meta["fps"] == 20.0


def test_lerobot_files_roll_over_at_the_size_limits(ref, tmp_path, monkeypatch, demos):
    monkeypatch.setattr(lr, "DATA_FILES_SIZE_IN_MB", 1e-6)
    monkeypatch.setattr(lr, "VIDEO_FILES_SIZE_IN_MB", 1e-6)
    out = tmp_path / "rolled"
    export(ref, "lerobot", out)
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [ep["data/file_index"] for ep in eps] == [0, 1]
    assert eps[1]["videos/observation.images.wrist/file_index"] == 1
    assert eps[1]["videos/observation.images.wrist/from_timestamp"] == 0.0
    assert pq.read_table(out / "data/chunk-000/file-001.parquet").num_rows == demos[1].length
    assert len(read_mp4(out / "videos/observation.images.wrist/chunk-000/file-001.mp4")) == demos[1].length


def test_robomimic_file_has_decoded_views_and_the_attributes_robomimic_reads(ref, tmp_path, demos):
    out = tmp_path / "robomimic"
    assert cli_main(["demos", "export", str(ref), "--format", "robomimic", "--out", str(out), "--image-size", "32"]) == 0
    with h5py.File(out / f"{sup.TASK}.hdf5", "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == sup.TASK and env_args["env_kwargs"]["image_size"] == 32
        assert int(data.attrs["total"]) == sum(d.length for d in demos)
        assert sorted(data) == ["demo_0", "demo_1"]
        for demo in demos:
            g = data[demo.name]
            assert int(g.attrs["num_samples"]) == demo.length
            for view in VIEW_KEYS:
                obs = g[f"obs/{view}"]
                assert obs.dtype == np.uint8 and obs.shape == (demo.length, 32, 32, 3)
                np.testing.assert_array_equal(g[f"next_obs/{view}"][:-1], obs[1:])
                np.testing.assert_array_equal(g[f"next_obs/{view}"][-1], obs[-1])
            np.testing.assert_array_equal(g["actions"][()], demo.actions)
            np.testing.assert_array_equal(g["obs/proprio"][()], demo.proprio)
            np.testing.assert_array_equal(g["next_obs/proprio"][:-1], demo.proprio[1:])
            assert g["dones"][-1] == 1 and g.attrs["instruction"] == demo.instruction
        train, valid = f["mask/train"][()], f["mask/valid"][()]
        assert train.dtype.kind == "S" and list(train) == [b"demo_0"] and list(valid) == [b"demo_1"]


def test_export_refuses_an_existing_out_unless_forced(ref, tmp_path, capsys):
    out = tmp_path / "taken"
    out.mkdir()
    with pytest.raises(FileExistsError, match="--force"):
        export(ref, "robomimic", out)
    assert cli_main(["demos", "export", str(ref), "--format", "lerobot", "--out", str(out), "--force"]) == 0
    assert "LeRobotDataset v3.0, 2 episodes" in capsys.readouterr().out
    assert (out / "meta/info.json").exists() and not (tmp_path / "taken.partial").exists()


def test_a_failed_export_leaves_neither_out_nor_a_partial_folder(ref, tmp_path, monkeypatch):
    def breaks_after_one(files, **kw):
        yield next(iter_demos(files, **kw))
        raise OSError("disk full")
    monkeypatch.setattr(lr, "iter_demos", breaks_after_one)
    with pytest.raises(OSError, match="disk full"):
        export(ref, "lerobot", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_directory_without_demo_files_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no demo files"):
        export(tmp_path / "empty", "lerobot", tmp_path / "out")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "x.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="cannot be opened as HDF5"):
        export(tmp_path / "bad", "robomimic", tmp_path / "out")
