"""The Gymnasium view passes Gymnasium's own checker, maps seeds to trials, follows LeRobot's env conventions
(is_success, task_description, max_episode_steps) and plays the same episodes in vector envs."""
from __future__ import annotations

import functools
import hashlib
import re
import warnings

import gymnasium
import gymnasium.vector
import numpy as np
import pytest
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


# --- LeRobot's env conventions -------------------------------------------------------------------------

def test_lerobot_conventions_on_a_made_env():
    from slim_envs.tasks import get_task_class
    info_cls = get_task_class("carrot_in_bowl").INFO
    env = slim_envs.make_gym("carrot_in_bowl")
    assert env.spec.max_episode_steps == info_cls.horizon
    assert env.task_description == info_cls.instruction == env.unwrapped.task_description
    _, info = env.reset(seed=0)
    assert info["is_success"] is False
    _, _, _, _, info = env.step(np.zeros(7, np.float32))
    assert info["is_success"] is False
    env.close()


def test_is_success_once_the_expert_completes():
    from slim_envs.experts import ExpertPolicy
    env = slim_envs.make_gym("carrot_in_bowl", cameras=["workspace"], image_size=32)   # small: the run is the point
    policy = ExpertPolicy()
    obs, info = env.reset(seed=0)
    policy.reset(env.task_description)
    successes, done = [], False
    while not done:
        for action in policy.act({**obs, "privileged": info["privileged"]}):
            obs, _, terminated, truncated, info = env.step(action)
            successes.append(info["is_success"])
            if terminated or truncated:
                done = True
                break
    assert terminated and info["score"] == 1.0
    assert successes[-1] is True and not any(successes[:-1])   # success ends the episode
    env.close()


def test_cameras_and_image_size_options():
    env = slim_envs.make_gym("carrot_in_bowl", cameras=["wrist"], image_size=48)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"wrist_rgb", "proprio", "instruction"} and obs["wrist_rgb"].shape == (48, 48, 3)
    assert set(env.observation_space.spaces) == set(obs) and env.observation_space.contains(obs)
    assert env.render().shape == (48, 48, 3)
    env.close()
    dm = slim_envs.make("carrot_in_bowl", cameras=("wrist", "workspace"), image_size=32)
    assert list(dm.observation_spec())[:2] == ["wrist_rgb", "workspace_rgb"]
    assert dm.reset().observation["workspace_rgb"].shape == (32, 32, 3)
    dm.close()


@pytest.mark.parametrize("opts, words", [
    ({"cameras": ["top"]}, "unknown camera 'top'; valid cameras: workspace, wrist"),
    ({"cameras": []}, "cameras is empty"),
    ({"cameras": ["wrist", "wrist"]}, "repeats a name"),
    ({"cameras": 3}, "must be a sequence of camera names"),
    ({"image_size": 8}, "16 to 480 pixels, got 8"),
    ({"image_size": 4096}, "16 to 480 pixels"),
    ({"image_size": 64.0}, "must be an integer"),
    ({"image_size": True}, "must be an integer"),
    ({"render_mode": "depth"}, "unknown render_mode 'depth'"),
])
def test_bad_view_options_are_refused_in_one_sentence(opts, words):
    with pytest.raises(ValueError, match=re.escape(words)), warnings.catch_warnings():
        warnings.simplefilter("ignore")   # gymnasium warns of an unknown render_mode before we refuse it
        slim_envs.make_gym("carrot_in_bowl", **opts)
    if "render_mode" not in opts:
        with pytest.raises(ValueError, match=re.escape(words)):
            slim_envs.make("carrot_in_bowl", **opts)


def test_defaults_are_the_protocols_views():
    env = slim_envs.make_gym("carrot_in_bowl")
    assert env.unwrapped.cameras == ("workspace", "wrist")
    spaces = env.observation_space.spaces
    assert spaces["workspace_rgb"].shape == spaces["wrist_rgb"].shape == (224, 224, 3)
    env.close()


# --- vector envs play the same episodes as sequential runs ---------------------------------------------

VECTOR_TASK, FIRST_TRIAL, N_ENVS, VECTOR_STEPS = "carrot_in_bowl", 3, 2, 4


def _actions() -> np.ndarray:
    """(steps, envs, 7) fixed actions, different per env."""
    return np.random.default_rng(17).uniform(-1, 1, (VECTOR_STEPS, N_ENVS, 7)).astype(np.float32)


def _digest_update(h, obs: dict, reward, terminated, truncated) -> None:
    for key in ("workspace_rgb", "wrist_rgb", "proprio"):
        h.update(np.ascontiguousarray(obs[key]).tobytes())
    h.update(obs["instruction"].encode())
    h.update(np.array([reward, terminated, truncated], np.float64).tobytes())


@pytest.fixture(scope="module")
def sequential_digests() -> list[str]:
    env = slim_envs.make_gym(VECTOR_TASK)
    out = []
    for i in range(N_ENVS):
        h = hashlib.sha256()
        obs, _ = env.reset(seed=FIRST_TRIAL + i)
        _digest_update(h, obs, 0.0, False, False)
        for action in _actions()[:, i]:
            obs, reward, terminated, truncated, _ = env.step(action)
            _digest_update(h, obs, reward, terminated, truncated)
        out.append(h.hexdigest())
    env.close()
    return out


def _vector_digests(envs) -> list[str]:
    hashes = [hashlib.sha256() for _ in range(N_ENVS)]
    at = lambda obs, i: {k: v[i] for k, v in obs.items()}
    try:
        assert envs.call("task_description") == (envs.call("task_description")[0],) * N_ENVS
        obs, info = envs.reset(seed=FIRST_TRIAL)
        assert list(info["trial"]) == [FIRST_TRIAL + i for i in range(N_ENVS)]
        for i in range(N_ENVS):
            _digest_update(hashes[i], at(obs, i), 0.0, False, False)
        for actions in _actions():
            obs, rewards, terminated, truncated, info = envs.step(actions)
            assert info["is_success"].dtype == bool
            for i in range(N_ENVS):
                _digest_update(hashes[i], at(obs, i), rewards[i], terminated[i], truncated[i])
    finally:
        envs.close()
    return [h.hexdigest() for h in hashes]


def test_sync_vector_env_matches_sequential_runs(sequential_digests):
    envs = gymnasium.vector.SyncVectorEnv([functools.partial(slim_envs.make_gym, VECTOR_TASK)] * N_ENVS)
    assert _vector_digests(envs) == sequential_digests


def test_async_vector_env_matches_sequential_runs(sequential_digests):
    # spawn: each worker starts a fresh interpreter (no GL state inherited from this process). The default
    # shared memory carries the instruction too (InstructionSpace; the digest covers it).
    envs = gymnasium.vector.AsyncVectorEnv([functools.partial(slim_envs.make_gym, VECTOR_TASK)] * N_ENVS,
                                           context="spawn")
    assert _vector_digests(envs) == sequential_digests


def _make_in_forked_child(queue) -> None:
    try:
        slim_envs.make_gym(VECTOR_TASK)
        queue.put("built")
    except RuntimeError as exc:
        queue.put(str(exc))


def test_a_forked_process_is_refused_with_the_way_out_not_left_hanging():
    """EGL hangs in a process forked from one that has rendered (AsyncVectorEnv's default context on Linux
    builds one env in the parent first): such a process gets an error naming the spawn context instead."""
    import multiprocessing
    import os
    if os.environ.get("MUJOCO_GL", "egl").lower() != "egl":
        pytest.skip("the refusal is for MUJOCO_GL=egl")
    parent = slim_envs.make_gym(VECTOR_TASK)   # this process renders first, as AsyncVectorEnv's parent does
    parent.reset(seed=0)
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_make_in_forked_child, args=(queue,))
    child.start()
    try:
        message = queue.get(timeout=60)
    finally:
        child.join(timeout=10)
        if child.is_alive():
            child.kill()
        parent.close()
    assert "forked" in message and "context='spawn'" in message
