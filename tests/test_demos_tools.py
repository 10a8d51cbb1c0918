"""`demos rerender` (another condition, same trajectory) and `demos info` (counts, sizes, stats.json)."""
from __future__ import annotations

import json

import h5py
import mujoco
import numpy as np
import pytest

import test_demos_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.demos import layout
from slim_envs.demos.frames import FrameReader
from slim_envs.demos.rerender import rerender
from slim_envs.demos.verify import verify_dir


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def one_demo(ref, tmp_path_factory):
    return sup.one_demo_dataset(ref, tmp_path_factory.mktemp("one_demo"))


def _demo(path, name="demo_0") -> dict:
    with h5py.File(path, "r") as f:
        g = f["data"][name]
        return {"attrs": dict(g.attrs), **{k: g[k][()] for k in ("actions", "obs/proprio", "states")},
                "obs/wrist_rgb": FrameReader.of(g, "wrist_rgb").read_all()}


def _joint_qpos(condition: str, state: np.ndarray) -> dict[str, np.ndarray]:
    from slim_envs.env import make
    env = make(sup.TASK, condition, 0, render=False, demo=True)
    try:
        model, data = env.physics.model.ptr, env.physics.data.ptr
        mujoco.mj_setState(model, data, state, layout.state_spec())
        sizes = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}
        return {model.joint(j).name: data.qpos[model.jnt_qposadr[j]:model.jnt_qposadr[j] + sizes.get(
            int(model.jnt_type[j]), 1)].copy() for j in range(model.njnt)}
    finally:
        env.close()


@pytest.mark.parametrize("condition", ["lighting", "distractor"])
def test_rerender_keeps_the_trajectory_and_verifies(one_demo, tmp_path, condition):
    out = tmp_path / condition
    [summary] = rerender(str(one_demo), condition, str(out), show_progress=False)
    path = out / layout.file_name(sup.TASK, condition)
    assert summary["file"] == path.name and summary["demos"] == 1
    src, new = _demo(sup.task_file(one_demo)), _demo(path)
    assert np.array_equal(src["actions"], new["actions"]) and np.array_equal(src["obs/proprio"], new["obs/proprio"])
    assert not np.array_equal(src["obs/wrist_rgb"], new["obs/wrist_rgb"])   # the condition shows
    assert new["attrs"]["condition"] == condition and new["attrs"]["physics_condition"] == "nominal"
    assert new["attrs"]["rerendered_from"] == f"{sup.task_file(one_demo).name}/demo_0"
    if condition == "lighting":   # lights are not state: same layout
        assert np.array_equal(src["states"], new["states"])
    else:   # distractors add free joints; the task's joints carry over by name, exactly
        assert new["states"].shape[1] > src["states"].shape[1]
        before = _joint_qpos("nominal", src["states"][-1])
        after = _joint_qpos(condition, new["states"][-1])
        assert set(before) < set(after) and "carrot/" in before
        for name, qpos in before.items():
            assert np.array_equal(after[name], qpos), name
        assert new["attrs"]["final_state_digest"] == src["attrs"]["final_state_digest"]   # the physics' digest
    report = verify_dir(str(out), images=condition == "lighting")   # frames of the other: same code path
    assert report.ok, report.text()


def test_rerender_refuses_to_overwrite_its_source(one_demo):
    with pytest.raises(ValueError, match="already shows nominal"):
        rerender(str(one_demo), "nominal", str(one_demo), show_progress=False)


def test_info_reports_counts_sizes_and_writes_normalisation_stats(ref, capsys):
    from slim_policy.normalize import NormStats
    assert cli_main(["demos", "info", str(ref)]) == 0
    out = capsys.readouterr().out
    assert f"{layout.file_name(sup.TASK, 'nominal')} | {sup.PER_TASK} |" in out and "100% of" in out
    stats = json.loads((ref / "stats.json").read_text())
    with h5py.File(sup.task_file(ref), "r") as f:
        actions = np.concatenate([f[f"data/demo_{i}/actions"][()] for i in range(sup.PER_TASK)])
    assert stats["steps"] == len(actions) and stats["demos"] == sup.PER_TASK
    assert np.allclose(stats["action"]["low"], np.percentile(actions.astype(np.float64), 1, axis=0))
    assert np.allclose(stats["action"]["high"], np.percentile(actions.astype(np.float64), 99, axis=0))
    norm = NormStats.from_dict(stats)   # the policy reads the file as it is
    assert norm.action.dim == 7 and norm.proprio.dim == 17


def test_info_compare_names_the_demos_that_differ_from_another_set(ref, tmp_path, capsys):
    """Per-demo digests in stats.json: a regenerated set is compared demo by demo, not by its totals."""
    import shutil
    assert cli_main(["demos", "info", str(ref)]) == 0
    recorded = tmp_path / "recorded_stats.json"
    shutil.copy(ref / "stats.json", recorded)
    digests = json.loads(recorded.read_text())["demo_digests"][layout.file_name(sup.TASK, "nominal")]
    assert sorted(digests) == [f"demo_{i}" for i in range(sup.PER_TASK)]
    capsys.readouterr()
    assert cli_main(["demos", "info", str(ref), "--compare", str(recorded)]) == 0
    assert f"{sup.PER_TASK} of {sup.PER_TASK} demos identical" in capsys.readouterr().out
    other = shutil.copytree(ref, tmp_path / "other")
    with h5py.File(sup.task_file(other), "a") as f:          # one action nudged by one float32 step
        a = f["data/demo_1/actions"]
        a[3, 0] = np.nextafter(a[3, 0], np.float32(2.0))
    assert cli_main(["demos", "info", str(other), "--compare", str(recorded)]) == 0
    out = capsys.readouterr().out
    assert f"{sup.PER_TASK - 1} of {sup.PER_TASK} demos identical" in out
    assert "demo_1: here" in out and "(same length, other values)" in out
    broken = tmp_path / "broken_stats.json"
    broken.write_text("{not json")
    assert cli_main(["demos", "info", str(ref), "--compare", str(broken)]) == 2
    assert f"{broken} is not a stats.json" in capsys.readouterr().err
    assert (ref / "stats.json").read_text() == recorded.read_text()     # nothing overwritten on the error


def test_cli_lists_the_demos_commands(capsys):
    with pytest.raises(SystemExit):
        cli_main(["demos", "--help"])
    text = capsys.readouterr().out
    for word in ("verify", "rerender", "info", "export", "--per-task", "--workers", "--backend", "--image-size", "--conditions"):
        assert word in text


def test_rerender_to_gzip_remakes_exact_lossless_frames_of_a_jpeg_demo(one_demo, tmp_path):
    """States are the ground truth: a JPEG-stored demo rerendered with --image-codec gzip gets the exact
    frames a fresh render gives (verify --images compares them bit for bit)."""
    out = tmp_path / "lossless"
    rerender(str(one_demo), "lighting", str(out), image_codec="gzip", show_progress=False)
    with h5py.File(out / layout.file_name(sup.TASK, "lighting"), "r") as f:
        g = f["data/demo_0"]
        assert g.attrs["image_codec"] == "gzip" and g["obs/wrist_rgb"].ndim == 4
        assert json.loads(f["data"].attrs["env_args"])["image_storage"]["codec"] == "gzip"
    report = verify_dir(str(out), images=True)
    assert report.ok, report.text()
