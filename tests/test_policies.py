"""The policy contract, the builtin baselines and policy-spec parsing."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from slim_envs.policies import NoopPolicy, PolicyError, PolicySpecError, RandomPolicy, load_policy, validate_chunk
from slim_envs.policies.remote import RemotePolicy

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # the `tests.helpers...` specs must import under plain `pytest` too
    sys.path.insert(0, str(REPO))
OBS = {"instruction": "put the carrot in the bowl"}


# ----------------------------------------------------------------------------- validate_chunk

@pytest.mark.parametrize("chunk, message", [
    (np.array([[0.0] * 6 + [np.nan]]), r"non-finite value nan at chunk step 0, dim 6"),
    (np.array([[0.0] * 7, [0.0, np.inf] + [0.0] * 5]), r"non-finite value inf at chunk step 1, dim 1"),
    (np.zeros((4, 6)), r"shape \(4, 6\); expected \(H, 7\)"),
    (np.zeros((0, 7)), r"shape \(0, 7\); expected \(H, 7\) with H >= 1"),
    (np.zeros((2, 3, 7)), r"shape \(2, 3, 7\)"),
    (["left"] * 7, r"list, not an array of numbers"),
    ({"actions": 1}, r"dict, not an array of numbers"),
])
def test_validate_chunk_names_the_problem(chunk, message):
    with pytest.raises(PolicyError, match=message):
        validate_chunk(chunk)


def test_validate_chunk_accepts_one_action_and_returns_float32():
    out = validate_chunk(np.arange(7, dtype=np.float64) / 10)
    assert out.shape == (1, 7) and out.dtype == np.float32
    np.testing.assert_array_equal(out[0], np.arange(7, dtype=np.float32) / 10)


# ----------------------------------------------------------------------------- builtins

def _episode(policy, instruction, steps=3, **reset_kwargs):
    policy.reset(instruction, **reset_kwargs)
    return np.stack([policy.act(OBS) for _ in range(steps)])


def test_random_chunks_are_float32_in_range_and_vary_within_an_episode():
    actions = _episode(RandomPolicy(seed=0, horizon=5), "x", steps=4)
    assert actions.shape == (4, 5, 7) and actions.dtype == np.float32
    assert actions.min() >= -1.0 and actions.max() <= 1.0
    assert not np.array_equal(actions[0], actions[1])
    assert np.abs(actions).mean() > 0.3  # uniform on [-1, 1) has mean |a| = 0.5; zeros would fail


def test_random_is_reproducible_per_seed_and_differs_across_seeds():
    assert np.array_equal(_episode(RandomPolicy(seed=7), "x"), _episode(RandomPolicy(seed=7), "x"))
    assert not np.array_equal(_episode(RandomPolicy(seed=7), "x"), _episode(RandomPolicy(seed=8), "x"))
    assert not np.array_equal(_episode(RandomPolicy(seed=7), "x"), _episode(RandomPolicy(seed=7), "y"))


def test_random_episode_does_not_depend_on_what_ran_before():
    fresh = _episode(RandomPolicy(seed=3), "stack the blocks")
    used = RandomPolicy(seed=3)
    _episode(used, "wipe the board", steps=5)
    _episode(used, "stack the blocks", steps=2)  # a half-finished episode of the same task
    assert np.array_equal(_episode(used, "stack the blocks"), fresh)


def test_random_episode_seed_overrides_instruction():
    a = _episode(RandomPolicy(seed=1), "task a", seed=11)
    assert np.array_equal(a, _episode(RandomPolicy(seed=1), "task b", seed=11))
    assert not np.array_equal(a, _episode(RandomPolicy(seed=1), "task a", seed=12))
    assert not np.array_equal(a, _episode(RandomPolicy(seed=1), "task a"))


def test_noop_holds_still_with_gripper_open():
    policy = NoopPolicy(horizon=3)
    policy.reset("anything")
    chunk = policy.act(OBS)
    assert chunk.dtype == np.float32 and chunk.shape == (3, 7)
    assert np.all(chunk[:, :6] == 0.0) and np.all(chunk[:, 6] == -1.0)
    assert validate_chunk(chunk) is not None


# ----------------------------------------------------------------------------- specs

def test_builtin_specs_take_the_context_they_declare():
    policy = load_policy("random", seed=5, horizon=3, timeout_s=1.0, task="plate_stack")
    assert isinstance(policy, RandomPolicy) and (policy.seed, policy.horizon) == (5, 3)
    assert isinstance(load_policy(" noop "), NoopPolicy)


def test_ws_spec_builds_a_remote_policy_without_connecting():
    policy = load_policy("ws://127.0.0.1:9", timeout_s=2.5, seed=1)  # port 9 (discard): nothing listens
    assert isinstance(policy, RemotePolicy)
    assert policy.uri == "ws://127.0.0.1:9" and policy.timeout_s == 2.5
    assert policy._ws is None


def test_module_factory_spec_calls_the_factory():
    policy = load_policy("tests.helpers.policies:make_echo")
    assert policy.metadata()["name"] == "made-by-factory"
    assert load_policy("tests.helpers.policies:make_seeded", seed=9, horizon=2).metadata()["name"] == "seeded-9"


def test_module_factory_errors_are_clear():
    with pytest.raises(PolicySpecError, match="produced int, which has no reset"):
        load_policy("tests.helpers.policies:not_a_policy")
    with pytest.raises(PolicySpecError, match="has no callable 'missing'"):
        load_policy("tests.helpers.policies:missing")
    with pytest.raises(PolicySpecError, match="'no_such_pkg.mod' is not a registered prefix and could not be imported"):
        load_policy("no_such_pkg.mod:factory")


def test_unknown_spec_lists_the_valid_forms():
    with pytest.raises(PolicySpecError) as info:
        load_policy("gpt-robot")
    message = str(info.value)
    assert "unknown policy spec 'gpt-robot'" in message
    for form in ("expert", "random", "noop", "ws://HOST:PORT", "package.module:factory", "slim_envs.policies"):
        assert form in message


def test_entry_point_prefix_gets_the_text_after_the_colon(tmp_path, monkeypatch):
    # A real (if tiny) installed distribution, discovered by importlib.metadata from sys.path.
    dist = tmp_path / "fake_policy_family-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-policy-family\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[slim_envs.policies]\nfakefam = tests.helpers.policies:from_spec\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    policy = load_policy("fakefam:runs/ckpt:v2.safetensors", seed=4, horizon=8)
    assert policy.metadata()["name"] == "entry:runs/ckpt:v2.safetensors:seed=4"
    with pytest.raises(PolicySpecError, match="fakefam"):  # the unknown-spec message lists what is registered
        load_policy("nonsense")


def test_expert_spec_explains_a_missing_expert(monkeypatch):
    monkeypatch.setitem(sys.modules, "slim_envs.experts", None)  # makes the import fail, whatever is on disk
    with pytest.raises(PolicySpecError, match="registered as 'slim_envs.experts:ExpertPolicy', which could not be loaded"):
        load_policy("expert")
