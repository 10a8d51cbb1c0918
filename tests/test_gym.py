"""The Gymnasium view passes Gymnasium's own checker and maps seeds to trials."""
from __future__ import annotations

import warnings

import numpy as np
from gymnasium.utils.env_checker import check_env

import slim_envs


def test_gymnasium_checker_passes():
    env = slim_envs.make_gym("carrot_in_bowl")
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the checker reports problems as warnings: make them fail
        check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_seed_selects_the_trial():
    env = slim_envs.make_gym("carrot_in_bowl")
    _, info_a = env.reset(seed=4)
    _, info_b = env.reset(seed=4)
    _, info_c = env.reset(seed=5)
    assert info_a["trial"] == 4 and info_c["trial"] == 5
    assert np.array_equal(info_a["privileged"]["carrot_pos"], info_b["privileged"]["carrot_pos"])
    assert not np.allclose(info_a["privileged"]["carrot_pos"], info_c["privileged"]["carrot_pos"])
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs["workspace_rgb"].shape == (224, 224, 3) and not terminated and not truncated
    env.close()
