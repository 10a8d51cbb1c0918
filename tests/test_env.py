"""The environment interface: observation spec, upright images, bad input, determinism."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import slim_envs
from slim_envs.env import make, validate_action
from slim_envs.spec import PROPRIO_DIM


@pytest.fixture(scope="module")
def env():
    e = make("carrot_in_bowl", trial=0)
    yield e
    e.close()


def test_observation_matches_spec(env):
    obs = env.reset().observation
    spec = env.observation_spec()
    for key in ("workspace_rgb", "wrist_rgb", "proprio"):
        assert obs[key].shape == spec[key].shape and obs[key].dtype == spec[key].dtype, key
    assert obs["workspace_rgb"].shape == (224, 224, 3) and obs["workspace_rgb"].dtype == np.uint8
    assert obs["proprio"].shape == (PROPRIO_DIM,) and obs["proprio"].dtype == np.float32
    assert obs["instruction"] == "put the carrot in the bowl"
    priv = obs["privileged"]
    assert priv["task"] == "carrot_in_bowl" and priv["carrot_pos"].shape == (3,) and priv["bowl_quat"].shape == (4,)
    # Proprio starts with the tool-centre pose: at home it points straight down at ~0.3 m.
    assert abs(obs["proprio"][2] - 0.30) < 0.01 and np.isclose(np.linalg.norm(obs["proprio"][3:7]), 1.0, atol=1e-5)


def test_workspace_image_is_upright(env):
    """The table is at the bottom of the workspace picture and the wall at the top: row 0 is the top."""
    img = env.reset().observation["workspace_rgb"].astype(float)
    top, bottom = img[:20].mean(axis=(0, 1)), img[-20:].mean(axis=(0, 1))
    arena_table = np.array([0.62, 0.46, 0.30])   # brownish table, greyish wall
    assert bottom[0] > bottom[2] + 20, "bottom rows should show the (brown) table"
    assert abs(top[0] - top[2]) < abs(bottom[0] - bottom[2]), "top rows should show the (grey) wall"
    assert arena_table[0] > arena_table[2]


@pytest.mark.parametrize("bad, words", [
    (np.zeros(6), "shape"), (np.zeros((2, 7)), "shape"), ([0, 0, 0, np.nan, 0, 0, 0], "non-finite"),
    ([0, 0, np.inf, 0, 0, 0, 0], "index 2"), ("left", "array"),
])
def test_bad_actions_raise_clear_errors(env, bad, words):
    env.reset()
    with pytest.raises(ValueError, match=words):
        env.step(bad)


def test_out_of_range_actions_are_clipped():
    assert np.array_equal(validate_action([2, -3, 0, 0, 0, 0, 1.5]), np.array([1, -1, 0, 0, 0, 0, 1], np.float32))


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: carrot_in_bowl"):
        slim_envs.make("carrot_in_box")
    with pytest.raises(ValueError, match="valid conditions: nominal"):
        slim_envs.make("carrot_in_bowl", condition="foggy")


_DIGEST_SCRIPT = r"""
import hashlib, json, sys
import numpy as np
from slim_envs.env import make
warm = int(sys.argv[1])
env = make("carrot_in_bowl", trial=0)
if warm:   # run something else first: another trial, random actions
    env.set_trial(7); env.reset()
    for a in np.random.default_rng(1).uniform(-1, 1, (25, 7)): env.step(a)
env.set_trial(3)
h = hashlib.sha256()
ts = env.reset()
for a in np.random.default_rng(0).uniform(-1, 1, (20, 7)):
    for k in ("workspace_rgb", "wrist_rgb", "proprio"):
        h.update(ts.observation[k].tobytes())
    ts = env.step(a)
s = env.episode_summary()
print(json.dumps({"obs": h.hexdigest(), "layout": s["layout_digest"], "final": s["final_state_digest"]}))
"""


def test_bit_identical_across_processes_and_history():
    runs = [json.loads(subprocess.run([sys.executable, "-c", _DIGEST_SCRIPT, warm], check=True, capture_output=True,
                                      text=True).stdout.strip().splitlines()[-1]) for warm in ("0", "0", "1")]
    assert runs[0] == runs[1], "two fresh processes disagree"
    assert runs[0] == runs[2], "what ran before in the process changed the episode"


def test_trials_differ_and_reset_replays_the_trial(env):
    env.set_trial(1)
    a = env.reset().observation["privileged"]["carrot_pos"]
    b = env.reset().observation["privileged"]["carrot_pos"]
    env.set_trial(2)
    c = env.reset().observation["privileged"]["carrot_pos"]
    assert np.array_equal(a, b) and not np.allclose(a, c)
