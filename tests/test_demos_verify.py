"""`demos verify`: an intact dataset replays exactly; every kind of damage is named with its demo."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

import test_demos_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.demos.verify import verify_dir


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


@pytest.fixture
def damaged(ref, tmp_path):
    return sup.copy_dataset(ref, tmp_path / "damaged")


def _problems(directory, **kw) -> str:
    report = verify_dir(str(directory), **kw)
    assert not report.ok
    return report.text()


def test_intact_dataset_replays_exactly(ref):
    report = verify_dir(str(ref))
    assert report.ok, report.text()
    assert report.replayed == sup.PER_TASK


def test_truncated_file_is_named(damaged, capsys):
    path = sup.task_file(damaged)
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.truncate(size // 2)
    assert cli_main(["demos", "verify", str(damaged), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert f"{path.name}: truncated: {size // 2} of its {size} bytes" in out


def test_missing_dataset_is_named_with_its_demo(damaged):
    with h5py.File(sup.task_file(damaged), "r+") as f:
        del f["data/demo_1/obs/wrist_rgb"]
    text = _problems(damaged, replay=False)
    assert "demo_1: missing dataset 'obs/wrist_rgb'" in text
    assert "demo_0" not in text


def test_missing_attribute_is_named(damaged):
    with h5py.File(sup.task_file(damaged), "r+") as f:
        del f["data/demo_0"].attrs["candidate"]
    assert "demo_0: missing attribute 'candidate'" in _problems(damaged, replay=False)


def test_wrong_shape_and_dtype_are_named(damaged):
    with h5py.File(sup.task_file(damaged), "r+") as f:
        g = f["data/demo_0"]
        actions = g["actions"][()]
        del g["actions"]
        g["actions"] = actions[:, :6]
        proprio = g["obs/proprio"][()]
        del g["obs/proprio"]
        g["obs/proprio"] = proprio.astype(np.float64)
    text = _problems(damaged, replay=False)
    assert f"demo_0: actions has shape ({len(actions)}, 6), expected (T, 7)" in text
    assert "demo_0: obs/proprio has dtype float64, expected float32" in text


def test_damaged_jpeg_frame_is_named_with_its_step(damaged):
    path = sup.task_file(damaged)
    with h5py.File(path, "r") as f:
        frame = f["data/demo_1/obs/workspace_rgb"][3].tobytes()
    raw = path.read_bytes()
    assert raw.count(frame) == 1
    offset = raw.index(frame)
    with open(path, "r+b") as f:   # scribble over the frame's JPEG header (in HDF5's heap)
        f.seek(offset)
        f.write(b"\x00" * 64)
    text = _problems(damaged, replay=False)
    assert "demo_1: obs/workspace_rgb[3]: not a decodable JPEG image (corrupted frame)" in text


def test_damaged_gzip_chunk_is_named(tmp_path):
    from slim_envs.demos.generate import generate
    out = tmp_path / "gzip"
    generate(sup.config(out, per_task=1, image_codec="gzip"), show_progress=False)
    with h5py.File(sup.task_file(out), "r") as f:
        offset = f["data/demo_0/obs/workspace_rgb"].id.get_chunk_info(3).byte_offset
    with open(sup.task_file(out), "r+b") as f:   # scribble over one compressed image chunk
        f.seek(offset + 16)
        f.write(b"\xff" * 64)
    text = _problems(out, replay=False)
    assert "demo_0: reading obs/workspace_rgb failed" in text


def test_edited_action_is_caught_by_the_replay(damaged):
    with h5py.File(sup.task_file(damaged), "r+") as f:
        f["data/demo_1/actions"][5, 0] = -f["data/demo_1/actions"][5, 0] + 0.5
    text = _problems(damaged)
    assert "demo_1: replay diverges from states at step 6" in text
