"""Demo generation: the documented layout, the seed rule, and resume after a kill giving identical bytes."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import h5py
import mujoco
import numpy as np
import pytest

import test_demos_support as sup
from slim_envs import protocol
from slim_envs.demos import layout
from slim_envs.demos.frames import FrameReader
from slim_envs.demos.generate import generate
from slim_envs.demos.staging import plan

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


def test_file_has_the_documented_layout(ref):
    with h5py.File(sup.task_file(ref), "r") as f:
        data = f["data"]
        assert sorted(data.keys()) == ["demo_0", "demo_1"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_kwargs"] == {"task": sup.TASK, "condition": "nominal", "demo": True,
                                          "image_size": sup.SIZE, "render_mode": "fast"}
        assert env_args["state_spec"] == "mjSTATE_INTEGRATION" and env_args["final_obs_stored"] is False
        assert env_args["mujoco_version"] == mujoco.__version__
        total = 0
        for name in ("demo_0", "demo_1"):
            g = data[name]
            t = g.attrs["num_samples"]
            total += t
            assert g["actions"].shape == (t, 7) and g["actions"].dtype == np.float32
            assert g.attrs["image_codec"] == "jpeg"   # the default (slim_envs.demos.frames)
            for view in layout.VIEWS:
                ds = g[f"obs/{view}"]
                assert ds.shape == (t,) and ds.dtype == h5py.vlen_dtype(np.dtype(np.uint8))
                assert tuple(ds.attrs["frame_shape"]) == (sup.SIZE, sup.SIZE, 3)
                frame = cv2.imdecode(ds[t // 2], cv2.IMREAD_COLOR)   # a standard JPEG file (BGR in OpenCV)
                assert frame.shape == (sup.SIZE, sup.SIZE, 3)
            assert g["obs/proprio"].shape == (t, 17) and g["obs/proprio"].dtype == np.float32
            assert g["states"].shape == (t, env_args["state_size"]) and g["states"].dtype == np.float64
            assert g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            assert set(layout.DEMO_ATTRS) <= set(g.attrs)
            assert g.attrs["score"] == 1.0 and g.attrs["steps"] == t
            assert json.loads(g.attrs["milestones"])["carrot_in_bowl"] == t   # ends at full completion
        assert data.attrs["total"] == total
        assert env_args["image_storage"]["codec"] == "jpeg"


def test_gzip_codec_stores_lossless_frames_that_match_the_jpeg_ones(ref, tmp_path):
    """--image-codec gzip: (T, S, S, 3) uint8 chunked per frame; the same trajectory as the JPEG run, and the
    JPEG frames are close to the exact ones (quality 90, 4:4:4)."""
    out = tmp_path / "gzip"
    generate(sup.config(out, per_task=1, image_codec="gzip"), show_progress=False)
    with h5py.File(sup.task_file(out), "r") as f, h5py.File(sup.task_file(ref), "r") as j:
        g, jg = f["data/demo_0"], j["data/demo_0"]
        assert g.attrs["image_codec"] == "gzip" and json.loads(f["data"].attrs["env_args"])["image_storage"]["codec"] == "gzip"
        t = int(g.attrs["num_samples"])
        assert np.array_equal(g["states"][()], jg["states"][()]) and np.array_equal(g["actions"][()], jg["actions"][()])
        for view in layout.VIEWS:
            ds = g[f"obs/{view}"]
            assert ds.shape == (t, sup.SIZE, sup.SIZE, 3) and ds.dtype == np.uint8
            assert ds.chunks == (1, sup.SIZE, sup.SIZE, 3) and ds.compression == "gzip"
            exact, lossy = FrameReader.of(g, view).read_all(), FrameReader.of(jg, view).read_all()
            psnr = np.mean([cv2.PSNR(a, b) for a, b in zip(exact, lossy)])
            assert psnr > 33.0, psnr
            assert all(FrameReader.of(jg, view).matches(s, exact[s]) for s in (0, t - 1))   # bytes re-encode exactly


def test_an_unknown_codec_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ValueError, match="unknown image codec 'png'"):
        generate(sup.config(tmp_path / "x", image_codec="png"), show_progress=False)


def test_demos_use_the_demo_seed_streams_in_candidate_order(ref):
    from slim_envs.evaluation.runner import load_episodes
    attempts = load_episodes(ref / "attempts" / f"{sup.TASK}.jsonl")
    kept = sorted(r["candidate"] for r in attempts if r["score"] == 1.0)
    with h5py.File(sup.task_file(ref), "r") as f:
        candidates = [int(f["data"][f"demo_{i}"].attrs["candidate"]) for i in range(sup.PER_TASK)]
        assert candidates == kept[:sup.PER_TASK]   # the first successes, in increasing candidate index
        for i, j in enumerate(candidates):
            a = f["data"][f"demo_{i}"].attrs
            assert int(a["layout_seed"]) == protocol.layout_seed(sup.TASK, j, demo=True)
            assert int(a["policy_seed"]) == protocol.policy_seed(sup.TASK, j, "nominal", demo=True)
            assert int(a["layout_seed"]) != protocol.layout_seed(sup.TASK, j)   # never an evaluation seed


def test_observations_are_recorded_before_each_action(ref):
    from slim_envs.demos.record import get_state
    from slim_envs.env import make
    env = make(sup.TASK, "nominal", 0, image_size=sup.SIZE, demo=True)
    try:
        ts = env.reset()
        with h5py.File(sup.task_file(ref), "r") as f:
            g = f["data/demo_0"]
            assert np.array_equal(g["states"][0], get_state(env.physics))
            assert FrameReader.of(g, "workspace_rgb").matches(0, ts.observation["workspace_rgb"])
            assert not FrameReader.of(g, "workspace_rgb").matches(1, ts.observation["workspace_rgb"])
            assert np.array_equal(g["obs/proprio"][0], ts.observation["proprio"])
            ts = env.step(g["actions"][0])
            assert np.array_equal(g["states"][1], get_state(env.physics))
            assert FrameReader.of(g, "wrist_rgb").matches(1, ts.observation["wrist_rgb"])
    finally:
        env.close()


def _outcome(j, score):
    return {"candidate": j, "score": score, "error": None}


def test_seed_rule_keeps_the_first_successes_in_index_order():
    outcomes = {0: _outcome(0, 1.0), 1: _outcome(1, 0.5), 2: _outcome(2, 1.0), 4: _outcome(4, 1.0)}
    # Candidate 3 is undecided: 4 cannot be demo_2 yet, and only 3 is run (it may be the last one needed).
    p = plan(outcomes, {0, 2, 4}, per_task=3, max_candidates=20)
    assert p.todo == (3,) and not p.complete and p.selected == ()
    outcomes[3] = _outcome(3, 0.0)
    p = plan(outcomes, {0, 2, 4}, per_task=3, max_candidates=20)
    assert p.complete and p.selected == (0, 2, 4)
    # A kept candidate whose data is gone is run again; running out of candidates is reported.
    assert plan(outcomes, {0, 4}, per_task=3, max_candidates=20).todo == (2,)
    p = plan({j: _outcome(j, 0.0) for j in range(5)}, set(), per_task=2, max_candidates=5)
    assert p.exhausted and not p.todo


def test_a_failed_candidate_is_skipped(ref, tmp_path):
    """Candidate 0 recorded as failed (as if the expert had dropped the carrot) and candidate 1 staged:
    the file is built from candidate 1 alone, without running an episode."""
    from slim_envs.demos.staging import StemStore
    out = tmp_path / "skip"
    store = StemStore(out, sup.TASK, "nominal")
    store.prepare()
    with h5py.File(sup.task_file(ref), "r") as src, h5py.File(store.staged_path(1), "w") as dst:
        src.copy(src["data/demo_1"], dst, name="demo")
    store.commit({"candidate": 0, "task": sup.TASK, "condition": "nominal", "score": 0.5, "error": None}, None)
    store.commit({"candidate": 1, "task": sup.TASK, "condition": "nominal", "score": 1.0, "error": None}, None)
    [report] = generate(sup.config(out, per_task=1), show_progress=False)
    assert (report.demos, report.attempts, report.failures, report.status) == (1, 2, 1, "built")
    with h5py.File(sup.task_file(out), "r") as f:
        assert list(f["data"].keys()) == ["demo_0"] and f["data/demo_0"].attrs["candidate"] == 1


def _kill_after_first_commit(out: Path) -> None:
    cmd = [sys.executable, "-m", "slim_envs.cli", "demos", "--tasks", sup.TASK, "--per-task", str(sup.PER_TASK),
           "--image-size", str(sup.SIZE), "--out", str(out), "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / "attempts" / f"{sup.TASK}.jsonl"
    deadline = time.monotonic() + 120
    try:
        while not (log.exists() and log.read_text().count("\n") >= 1):
            assert proc.poll() is None, "the generator exited before committing a demo"
            assert time.monotonic() < deadline, "no demo committed within 120 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()


def test_killed_run_resumes_to_identical_bytes(ref, tmp_path):
    out = tmp_path / "killed"
    _kill_after_first_commit(out)
    assert not sup.task_file(out).exists()   # no half-built task file for a reader to trip on
    assert len(list((out / ".staging" / sup.TASK).glob("*.hdf5"))) == 1
    [report] = generate(sup.config(out), show_progress=False)   # one worker; the reference used two
    assert report.status == "built" and report.attempts == sup.PER_TASK
    assert sup.sha256(sup.task_file(out)) == sup.sha256(sup.task_file(ref))
    assert not list((out / ".staging" / sup.TASK).glob("*"))   # staged demos are gone once built


def test_rerunning_a_finished_directory_changes_nothing(ref):
    before = (sup.sha256(sup.task_file(ref)), sup.task_file(ref).stat().st_mtime_ns)
    [report] = generate(sup.config(ref, per_task=1), show_progress=False)   # fewer: keeps what is there
    assert report.status == "built" and report.demos == sup.PER_TASK
    assert (sup.sha256(sup.task_file(ref)), sup.task_file(ref).stat().st_mtime_ns) == before


def test_resume_refuses_other_settings(ref):
    with pytest.raises(ValueError, match="different run"):
        generate(sup.config(ref, image_size=32), show_progress=False)
