"""The exports read back by the readers themselves (slow: each builds its virtualenv on first use, see
tests/helpers/reader_venvs.py): lerobot's LeRobotDataset on the LeRobot export, robomimic 0.3's
SequenceDataset on the robomimic export. Actions and state must come back exactly, frames approximately
(the mp4 is lossy), and the task string must be the demos' instruction."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import test_demos_support as sup
from tests.helpers import reader_venvs as rv
from slim_envs.demos.export import export
from slim_envs.demos.export.source import iter_demos, scan

pytestmark = pytest.mark.slow
HELPERS = Path(__file__).resolve().parent / "helpers"


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / mse)) if mse else float("inf")


def _venv(venv, steps, check) -> str:
    python, note = rv.ensure(venv, steps, check)
    if python is None:
        pytest.skip(note)
    print(note)
    return python


def test_lerobot_reads_the_export(ref, tmp_path):
    python = _venv(rv.LEROBOT_VENV, rv.LEROBOT_STEPS, rv.LEROBOT_CHECK)
    out = tmp_path / "lerobot"
    export(ref, "lerobot", out)
    res = rv.run_reader(python, HELPERS / "read_lerobot.py", str(out), str(tmp_path / "read.npz"), home=tmp_path / "hf")
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"lerobot {report['lerobot']}")
    demos = list(iter_demos(scan(ref)))
    got = np.load(tmp_path / "read.npz")
    assert report["len"] == sum(d.length for d in demos) and report["episodes"] == len(demos) and report["fps"] == 20
    assert report["tasks"] == [demos[0].instruction]
    assert report["episode_lengths"] == [d.length for d in demos]
    assert {"action", "observation.state", "observation.images.wrist"} <= set(report["stats_keys"])
    np.testing.assert_array_equal(got["action"], np.concatenate([d.actions for d in demos]))
    np.testing.assert_array_equal(got["observation.state"], np.concatenate([d.proprio for d in demos]))
    np.testing.assert_array_equal(got["episode_index"], np.repeat(np.arange(len(demos)), [d.length for d in demos]))
    for view, key in (("workspace_rgb", "observation.images.workspace"), ("wrist_rgb", "observation.images.wrist")):
        source = np.concatenate([d.views[view] for d in demos])
        assert got[key].shape == source.shape
        assert _psnr(got[key], source) > 33.0, key       # every frame at its own timestamp, upright
        assert _psnr(got[key], source[:, ::-1]) < _psnr(got[key], source) - 5


def test_robomimic_sequence_dataset_reads_the_export(ref, tmp_path):
    python = _venv(rv.ROBOMIMIC_VENV, rv.ROBOMIMIC_STEPS, rv.ROBOMIMIC_CHECK)
    out = tmp_path / "robomimic"
    export(ref, "robomimic", out)
    path = out / f"{sup.TASK}.hdf5"
    res = rv.run_reader(python, HELPERS / "read_robomimic.py", str(path), str(tmp_path / "read.npz"), home=tmp_path / "hf")
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"robomimic {report['robomimic']}")
    demos = {d.name: d for d in iter_demos(scan(ref))}
    got = np.load(tmp_path / "read.npz")
    assert report["train"]["demos"] == ["demo_0"] and report["valid"]["demos"] == ["demo_1"]
    for split, name in (("train", "demo_0"), ("valid", "demo_1")):
        demo = demos[name]
        assert report[split]["len"] == demo.length
        np.testing.assert_array_equal(got[f"{split}_actions"], demo.actions[:10])
        np.testing.assert_array_equal(got[f"{split}_proprio"], demo.proprio[:10])
        wrist = np.round(got[f"{split}_wrist"].transpose(0, 2, 3, 1) * 255).astype(np.uint8)
        np.testing.assert_array_equal(wrist, demo.views["wrist_rgb"][:10])
        nxt = np.round(got[f"{split}_next_wrist"].transpose(0, 2, 3, 1) * 255).astype(np.uint8)
        np.testing.assert_array_equal(nxt, demo.views["wrist_rgb"][1:11])
