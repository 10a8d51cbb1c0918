"""The ``lerobot:`` adapter with LeRobot itself (slow: builds the LeRobot virtualenv on first use, see
slim_envs/policies/lerobot/venv.py): a tiny ACT trained by ``lerobot-train`` on our export, then

- a demo frame fed through the adapter's mapping equals LeRobotDataset's frame (state exactly, views to
  the video's loss, upright and RGB) and its task string;
- the chunk the ``lerobot:`` spec returns for a dataset frame is what LeRobot's own rollout executes from it
  (``n_action_steps`` calls of ``select_action``, postprocessed);
- ``slim-envs eval --policy lerobot:...`` scores an episode through the runner (when the prefix is installed).
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import test_demos_support as sup
from slim_envs.demos.export import export
from slim_envs.demos.export.source import iter_demos, scan
from slim_envs.resizing import resize
from slim_envs.policies.spec import registered_prefixes
from slim_envs.policies.lerobot import mapping
from slim_envs.policies.lerobot import policy as lp
from slim_envs.policies.lerobot import venv as lv

pytestmark = pytest.mark.slow
HELPERS = Path(__file__).resolve().parent / "helpers"
SIZE = 32
TINY_ACT = ("--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
            "--policy.pretrained_backbone_weights=null", "--policy.dim_model=32", "--policy.n_heads=2",
            "--policy.dim_feedforward=64", "--policy.n_encoder_layers=1", "--policy.n_vae_encoder_layers=1",
            "--policy.latent_dim=8", "--policy.chunk_size=8", "--policy.n_action_steps=4",
            "--dataset.repo_id=slim-bench/test", "--dataset.use_imagenet_stats=false", "--batch_size=2",
            "--num_workers=0", "--steps=4", "--save_freq=4", "--log_freq=1", "--wandb.enable=false")


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / mse)) if mse else float("inf")


def _env(home: Path) -> dict:
    return {**os.environ, **lv.OFFLINE_ENV, "OMP_NUM_THREADS": "1", "HF_HOME": str(home), "PYTHONPATH": ""}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    python, note = lv.ensure(lv.venv_path())
    if python is None:
        pytest.skip(note)
    base = tmp_path_factory.mktemp("lerobot")
    ref = sup.reference(tmp_path_factory.getbasetemp())
    data = base / "export"
    export(ref, "lerobot", data, image_size=SIZE)
    out = base / "run"
    res = subprocess.run([str(Path(python).parent / "lerobot-train"), *TINY_ACT, f"--dataset.root={data}",
                          f"--output_dir={out}"], capture_output=True, text=True, timeout=1800, env=_env(base / "hf"))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return {"python": python, "ref": ref, "data": data, "checkpoint": lp.resolve_checkpoint(out), "base": base}


@pytest.fixture(scope="module")
def lerobot_says(trained):
    demo = next(iter_demos(scan(trained["ref"])))
    indices = [0, demo.length // 2]
    npz = trained["base"] / "frames.npz"
    res = subprocess.run([trained["python"], str(HELPERS / "lerobot_frames.py"), str(trained["data"]), str(npz),
                          *map(str, indices), "--checkpoint", str(trained["checkpoint"])],
                         capture_output=True, text=True, timeout=900, env=_env(trained["base"] / "hf"))
    assert res.returncode == 0, res.stderr[-3000:]
    return demo, indices, dict(np.load(npz)), json.loads(res.stdout.strip().splitlines()[-1])


def test_a_demo_frame_through_the_adapter_is_lerobots_dataset_frame(lerobot_says):
    demo, indices, got, report = lerobot_says
    for n, t in enumerate(indices):
        obs = {"workspace_rgb": demo.views["workspace_rgb"][t], "wrist_rgb": demo.views["wrist_rgb"][t],
               "proprio": demo.proprio[t], "instruction": demo.instruction}
        frame = mapping.dataset_frame(mapping.wire_observation(obs, SIZE, "", resize),
                                      list(mapping.VIEW_KEYS.values()), demo.proprio.shape[1])
        np.testing.assert_array_equal(frame[mapping.STATE_KEY], got[f"{t}/observation.state"])
        assert frame[mapping.TASK_KEY] == report["tasks"][n] == demo.instruction
        for key in mapping.VIEW_KEYS.values():
            ours, theirs = frame[key] * 255.0, got[f"{t}/{key}"] * 255.0
            assert ours.shape == theirs.shape == (3, SIZE, SIZE)
            assert _psnr(ours, theirs) > 30.0, key
            assert _psnr(ours[:, ::-1], theirs) < _psnr(ours, theirs) - 5       # same orientation
            assert _psnr(ours[::-1], theirs) < _psnr(ours, theirs) - 1          # same channel order


def test_the_spec_returns_the_chunk_lerobots_rollout_executes(trained, lerobot_says):
    demo, indices, got, report = lerobot_says
    policy = lp.policy_from_spec(f"{trained['checkpoint']}?python={trained['python']}")
    try:
        meta = policy.metadata()
        assert meta["policy_type"] == "act" and meta["n_action_steps"] == report["n_action_steps"] == 4
        assert meta["image_size"] == SIZE and len(meta["weights_sha256"]) == 64
        for t in indices:
            policy.reset(demo.instruction, seed=0)
            # LeRobot's decoded frame back as the uint8 view the environment would give at the trained size
            obs = {view: np.rint(got[f"{t}/{key}"].transpose(1, 2, 0) * 255.0).astype(np.uint8)
                   for view, key in mapping.VIEW_KEYS.items()}
            obs.update(proprio=demo.proprio[t], instruction=demo.instruction)
            chunk = policy.act(obs)
            assert chunk.shape == (4, 7)
            np.testing.assert_allclose(chunk, got[f"{t}/actions"], rtol=1e-5, atol=1e-6)
            full = policy.act({"workspace_rgb": demo.views["workspace_rgb"][t], "wrist_rgb": demo.views["wrist_rgb"][t],
                               "proprio": demo.proprio[t], "instruction": demo.instruction})   # 64 px: resized
            assert full.shape == (4, 7) and np.all(np.isfinite(full))
    finally:
        policy.close()
    assert policy.server.proc.poll() is not None     # close() stopped the server process


def test_slim_envs_eval_scores_a_lerobot_checkpoint(trained, tmp_path):
    if "lerobot" not in registered_prefixes():
        pytest.skip("the lerobot: prefix is not installed in this environment (pip install -e . registers it)")
    from slim_envs.cli import main
    out = tmp_path / "eval"
    spec = f"lerobot:{trained['checkpoint']}?python={trained['python']}"
    assert main(["eval", "--policy", spec, "--tasks", "carrot_in_bowl", "--conditions", "nominal", "--trials", "1",
                 "--workers", "1", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    (episode,) = results["per_episode"]
    assert episode["error"] is None and episode["steps"] > 0
    assert results["policy"]["policy_type"] == "act" and results["policy"]["image_size"] == SIZE
