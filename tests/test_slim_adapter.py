"""Checkpoints and the SlimPolicy adapter behind the benchmark's policy interface."""
import hashlib
import json
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
import torch

from slim_envs.policies.base import Policy, validate_chunk
from slim_envs.spec import IMAGE_SIZE, PROPRIO_DIM
from slim_policy.adapter import SlimPolicy, parse_spec, policy_from_spec
from slim_policy.checkpoint import STATS, load_checkpoint, resolve_checkpoint, save_checkpoint
from slim_policy.model import build_model
from slim_policy.normalize import Normalizer, NormStats
from slim_policy.testing import tiny_hash_config, torch_threads


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    cfg = tiny_hash_config()
    model = build_model(cfg, seed=0)
    rng = np.random.default_rng(0)
    stats = NormStats(action=Normalizer.fit(rng.uniform(-0.5, 0.5, size=(500, 7))),
                      proprio=Normalizer.fit(rng.normal(size=(500, PROPRIO_DIM))))
    run = tmp_path_factory.mktemp("run")
    save_checkpoint(run / "checkpoints" / "step_000200", model, stats, meta={"step": 200})
    path = save_checkpoint(run / "checkpoints" / "step_001000", model, stats, meta={"step": 1000})
    return run, path, model


def _obs(seed=0, instruction="put the carrot in the bowl"):
    rng = np.random.default_rng(seed)
    return {"workspace_rgb": rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8),
            "wrist_rgb": rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8),
            "proprio": rng.normal(size=PROPRIO_DIM).astype(np.float32), "instruction": instruction}


def test_checkpoint_round_trip(ckpt):
    run, path, model = ckpt
    assert resolve_checkpoint(run) == path                       # newest step wins
    assert resolve_checkpoint(path / "model.safetensors") == path
    loaded, stats, _ = load_checkpoint(path)
    assert loaded.cfg == model.cfg
    for (k, a), (k2, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(a, b)
    assert json.loads((path / STATS).read_text())["action"]["percentiles"] == [1.0, 99.0]


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="SLIM checkpoint not found"):
        policy_from_spec(str(tmp_path / "nope"))
    with pytest.raises(FileNotFoundError, match="neither a checkpoint directory"):
        resolve_checkpoint(tmp_path)


def test_policy_contract(ckpt):
    run, _, _ = ckpt
    policy = policy_from_spec(str(run))
    assert isinstance(policy, SlimPolicy) and isinstance(policy, Policy)
    policy.reset("put the carrot in the bowl")
    chunk = policy.act(_obs())
    assert chunk.shape == (8, 7) and chunk.dtype == np.float32
    assert np.all(np.abs(chunk) <= 1.0)
    validate_chunk(chunk)
    meta = policy.metadata()
    json.dumps(meta)
    assert meta["name"] == "slim" and meta["preset"] == "tiny" and meta["uses_privileged"] is False
    weights = Path(meta["checkpoint"]) / "model.safetensors"
    assert meta["weights_sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()


def test_episodes_are_reproducible(ckpt):
    _, path, _ = ckpt
    policy = SlimPolicy.load(path, seed=3)
    policy.reset("stack the blocks")
    first = [policy.act(_obs(1, "stack the blocks")), policy.act(_obs(1, "stack the blocks"))]
    assert not np.array_equal(first[0], first[1])               # fresh noise within an episode
    policy.reset("stack the blocks")
    np.testing.assert_array_equal(policy.act(_obs(1, "stack the blocks")), first[0])


def test_the_episode_seed_is_the_one_used(ckpt):
    """reset(instruction, seed=) seeds the episode's sampling noise: the same seed gives the same chunk
    whatever the spec's seed or the episodes before, another seed another chunk, and no seed the spec's."""
    _, path, _ = ckpt
    big = 2 ** 64 - 1   # protocol seeds are 64-bit
    a, b = SlimPolicy.load(path, seed=3), SlimPolicy.load(path, seed=11)
    obs = _obs(1, "stack the blocks")
    a.reset("stack the blocks", seed=big)
    a.act(obs)                                          # an earlier call must not matter
    a.reset("stack the blocks", seed=big)
    b.reset("stack the blocks", seed=big)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    b.reset("stack the blocks", seed=5)
    other = b.act(obs)
    a.reset("stack the blocks", seed=big)
    assert not np.array_equal(other, a.act(obs))
    a.reset("stack the blocks")
    spec_seeded = a.act(obs)
    c = SlimPolicy.load(path, seed=3)
    c.reset("stack the blocks", seed=3)
    np.testing.assert_array_equal(spec_seeded, c.act(obs))
    assert a.metadata()["seed_per_episode"] is True


def test_bad_observations_are_named(ckpt):
    _, path, _ = ckpt
    policy = SlimPolicy.load(path)
    policy.reset("wipe the board")
    bad = _obs()
    bad["wrist_rgb"] = bad["wrist_rgb"][:100]
    with pytest.raises(ValueError, match=r"wrist_rgb.*uint8 \(224, 224, 3\)"):
        policy.act(bad)
    bad = _obs()
    bad["proprio"] = np.zeros(7, np.float32)
    with pytest.raises(ValueError, match=r"proprio.*\(17,\)"):
        policy.act(bad)
    bad = _obs()
    del bad["workspace_rgb"]
    with pytest.raises(ValueError, match="no 'workspace_rgb'"):
        policy.act(bad)


def test_spec_options():
    assert parse_spec("runs/a?device=cpu&dtype=bf16&seed=4") == ("runs/a", {"device": "cpu", "dtype": "bf16",
                                                                            "seed": 4})
    with pytest.raises(ValueError, match="unknown slim: option 'gpu'"):
        parse_spec("runs/a?gpu=1")
    assert parse_spec("runs/a?threads=2") == ("runs/a", {"threads": 2})
    with pytest.raises(ValueError, match="slim: option threads must be an integer, got 'two'"):
        parse_spec("runs/a?threads=two")
    assert parse_spec("runs/a?noise_scale=0.5") == ("runs/a", {"noise_scale": 0.5})
    with pytest.raises(ValueError, match="slim: option noise_scale must be a number, got 'low'"):
        parse_spec("runs/a?noise_scale=low")


def test_flow_steps_override_the_checkpoints_integration(ckpt):
    _, path, model = ckpt
    default = policy_from_spec(str(path))
    assert default.metadata()["flow_steps"] == model.cfg.num_flow_steps
    finer = policy_from_spec(f"{path}?flow_steps={model.cfg.num_flow_steps * 3}")
    assert finer.metadata()["flow_steps"] == model.cfg.num_flow_steps * 3
    default.reset("put the carrot in the bowl")
    finer.reset("put the carrot in the bowl")
    assert not np.array_equal(default.act(_obs()), finer.act(_obs()))   # same noise, another integration
    with pytest.raises(ValueError, match="flow_steps must be >= 1"):
        policy_from_spec(f"{path}?flow_steps=0")


def test_integrator_option_picks_the_rule(ckpt):
    _, path, _ = ckpt
    euler, midpoint = policy_from_spec(str(path)), policy_from_spec(f"{path}?integrator=midpoint")
    assert (euler.metadata()["integrator"], midpoint.metadata()["integrator"]) == ("euler", "midpoint")
    euler.reset("put the carrot in the bowl")
    midpoint.reset("put the carrot in the bowl")
    assert not np.array_equal(euler.act(_obs()), midpoint.act(_obs()))   # same noise, another rule
    with pytest.raises(ValueError, match="unknown integrator 'rk4'; valid: euler, midpoint"):
        policy_from_spec(f"{path}?integrator=rk4")


def test_binary_gripper_sends_the_sign_and_leaves_the_arm_alone(ckpt):
    _, path, _ = ckpt
    continuous, binary = policy_from_spec(str(path)), policy_from_spec(f"{path}?gripper=binary")
    assert binary.metadata()["gripper"] == "binary"
    continuous.reset("put the carrot in the bowl")
    binary.reset("put the carrot in the bowl")
    a, b = continuous.act(_obs()), binary.act(_obs())
    np.testing.assert_array_equal(a[:, :6], b[:, :6])
    np.testing.assert_array_equal(b[:, 6], np.where(a[:, 6] >= 0, 1.0, -1.0))
    with pytest.raises(ValueError, match="unknown gripper mode 'sticky'; valid: continuous, binary"):
        policy_from_spec(f"{path}?gripper=sticky")


def test_noise_scale_is_a_sampling_temperature(ckpt):
    """Near 0 every seed starts the flow at the same point, so the chunk no longer depends on the seed; at 1
    it does. Out-of-range scales (and NaN) are refused when the policy is built."""
    _, path, _ = ckpt

    def chunk(seed, scale):
        policy = policy_from_spec(f"{path}?seed={seed}&noise_scale={scale}")
        policy.reset("put the carrot in the bowl")
        assert policy.metadata()["noise_scale"] == scale
        return policy.act(_obs())

    assert not np.allclose(chunk(0, 1.0), chunk(1, 1.0), atol=1e-3)
    np.testing.assert_allclose(chunk(0, 1e-6), chunk(1, 1e-6), atol=1e-4)
    assert not np.array_equal(chunk(0, 0.5), chunk(0, 1.0))
    for bad in ("0", "1.5", "nan"):
        with pytest.raises(ValueError, match="noise_scale must be in \\(0, 1\\]"):
            policy_from_spec(f"{path}?noise_scale={bad}")


def test_cpu_policy_sets_its_thread_count(ckpt):
    _, path, _ = ckpt
    with torch_threads(3):
        SlimPolicy.load(path)
        assert torch.get_num_threads() == 1   # the default: one thread per evaluation worker
        SlimPolicy.load(path, threads=2)
        assert torch.get_num_threads() == 2
        with pytest.raises(ValueError, match="threads must be >= 1"):
            SlimPolicy.load(path, threads=0)


def test_bf16_policy(ckpt):
    _, path, _ = ckpt
    policy = policy_from_spec(f"{path}?dtype=bf16")
    policy.reset("wipe the board")
    chunk = policy.act(_obs())
    assert chunk.dtype == np.float32 and chunk.shape == (8, 7) and np.isfinite(chunk).all()


def test_entry_point_is_registered():
    eps = [e for e in entry_points(group="slim_envs.policies") if e.name == "slim"]
    assert eps and eps[0].load() is policy_from_spec
