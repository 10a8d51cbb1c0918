"""The benchmark environment: a dm_control composer environment with the protocol's observation dict.

``make(task, condition, trial)`` returns a :class:`SlimEnvironment` (a ``dm_env.Environment``). Every
``reset`` replays the selected trial exactly (call ``set_trial`` to pick another), so the same
(task, condition, trial) always gives the same bits, whatever ran before in the process. ``env.episode``
(``slim_envs.episode_state.Episode``) says which task, condition, seed stream and trial it plays, with
their seeds.
"""
from __future__ import annotations

import numbers

import numpy as np
import dm_env
from dm_control import composer
from dm_env import specs

from slim_envs.arena import WORKSPACE_CAMERA
from slim_envs.rendering import SceneRenderer
from slim_envs import protocol
from slim_envs.conditions import get_condition
from slim_envs.episode_state import Episode
from slim_envs.tasks import get_task_class
from slim_envs.spec import (ACTION_DIM, CAMERAS, IMAGE_SIZE, MAX_IMAGE_SIZE, MIN_IMAGE_SIZE, PROPRIO_DIM,
                            REAL_DTYPE_KINDS, view_key)


def validate_action(action) -> np.ndarray:
    """float32 (7,) clipped to [-1, 1]; raises ValueError naming the problem for bad input."""
    try:
        arr = np.asarray(action)
        if arr.dtype.kind not in REAL_DTYPE_KINDS:   # complex or text would convert (losing the imaginary part)
            raise TypeError(f"dtype {arr.dtype} is not real numbers")
        arr = arr.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be an array of {ACTION_DIM} numbers, got {type(action).__name__}: {exc}") from exc
    if arr.shape != (ACTION_DIM,):
        raise ValueError(f"action has shape {arr.shape}; expected ({ACTION_DIM},): "
                         "delta position (3), delta rotation (3), gripper (1)")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"action contains a non-finite value ({arr[i]}) at index {i}")
    return np.clip(arr, -1.0, 1.0).astype(np.float32)


def check_image_size(size) -> int:
    """``size`` (pixels, the side of the square views) as an int, or a ValueError in one sentence."""
    if isinstance(size, bool) or not isinstance(size, numbers.Integral):
        raise ValueError(f"image_size must be an integer number of pixels, got {size!r} ({type(size).__name__})")
    if not MIN_IMAGE_SIZE <= size <= MAX_IMAGE_SIZE:
        raise ValueError(f"image_size must be {MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE} pixels, got {size} "
                         f"(the protocol's is {IMAGE_SIZE})")
    return int(size)


def check_cameras(cameras) -> tuple[str, ...]:
    """``cameras`` (a name or a sequence of distinct names from CAMERAS) as a tuple, or a ValueError."""
    if isinstance(cameras, str):
        cameras = (cameras,)
    try:
        names = tuple(cameras)
    except TypeError:
        raise ValueError(f"cameras must be a sequence of camera names ({', '.join(CAMERAS)}), "
                         f"got {cameras!r}") from None
    if not names:
        raise ValueError(f"cameras is empty; give at least one of {', '.join(CAMERAS)}")
    for name in names:
        if name not in CAMERAS:
            raise ValueError(f"unknown camera {name!r}; valid cameras: {', '.join(CAMERAS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"cameras repeats a name: {', '.join(names)}")
    return names


class SlimEnvironment(composer.Environment):
    """composer.Environment whose observation is the protocol's dict (images, proprio, instruction,
    privileged) rendered once per control step, for one ``Episode`` (task, condition, seed stream, trial).
    ``cameras`` picks the views (``<camera>_rgb`` each)."""

    def __init__(self, episode: Episode, *, render: bool = True, image_size: int = IMAGE_SIZE,
                 render_mode: str = "fast", cameras=CAMERAS):
        self.episode = episode
        self._render_enabled = render
        self._image_size = check_image_size(image_size)
        self._cameras = check_cameras(cameras)
        self._render_mode = render_mode
        self._renderer = None
        super().__init__(episode.task, time_limit=float("inf"), random_state=0, strip_singleton_obs_buffer_dim=True,
                         raise_exception_on_physics_error=True, max_reset_attempts=1,
                         recompile_mjcf_every_episode=False)   # the scene is fixed per (task, condition)
        # After the task's own hook (counters, robot): the episode lays out and perturbs the trial.
        self.add_extra_hook("initialize_episode", episode.initialize)

    # composer calls this on every (re)compile; the renderer belongs to the compiled model.
    def _recompile_physics_and_update_observables(self):
        super()._recompile_physics_and_update_observables()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._render_enabled:
            self._renderer = SceneRenderer(self.physics.model.ptr, self._image_size, self._image_size,
                                           self._render_mode)

    @property
    def cameras(self) -> tuple[str, ...]:
        """The cameras whose views the observation holds (``<camera>_rgb``), in order."""
        return self._cameras if self._render_enabled else ()

    @property
    def image_size(self) -> int:
        return self._image_size

    def camera_name(self, camera: str) -> str:
        """The compiled model's name of a camera in CAMERAS (the wrist camera is the robot's)."""
        return {"workspace": WORKSPACE_CAMERA, "wrist": self.episode.scene.robot.wrist_camera}[camera]

    @property
    def horizon(self) -> int:
        return self.task.INFO.horizon

    def set_trial(self, trial: int) -> None:
        """Pick the trial every following reset replays (the compiled model is unchanged)."""
        self.episode.set_trial(trial)

    def render_camera(self, camera: str) -> np.ndarray:
        return self._renderer.render(self.physics.data.ptr, camera)

    def _observation(self) -> dict:
        task = self.task
        obs = {}
        for camera in self.cameras:
            obs[view_key(camera)] = self.render_camera(self.camera_name(camera))
        obs["proprio"] = task.robot.proprio(self.physics)
        obs = self.episode.perturb_observation(obs)
        obs["instruction"] = self.episode.instruction
        # After the perturbation and apart from it: experts read the true state (privileged["proprio"]).
        obs["privileged"] = task.privileged(self.physics)
        return obs

    def reset(self) -> dm_env.TimeStep:
        ts = super().reset()
        return ts._replace(observation=self._observation())

    def step(self, action) -> dm_env.TimeStep:
        """One control step. composer's own step runs Python hooks at every physics substep; ours sets
        the actuator commands once (``before_step``), lets MuJoCo integrate the whole step
        (``task.advance``) and then runs the per-step hooks, so the benchmark's code costs little beside
        MuJoCo's (``slim-envs bench``)."""
        if self._reset_next_step:
            return self.reset()
        action = validate_action(action)
        physics, task = self._physics, self.task
        self._hooks.before_step(physics, action, self._random_state)
        task.advance(physics)
        self._hooks.after_step(physics, self._random_state)
        reward = task.get_reward(physics)
        discount = task.get_discount(physics)
        obs = self._observation()
        if task.should_terminate_episode(physics):
            self._reset_next_step = True
            return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount, obs)
        if task.steps >= self.horizon:   # time limit: truncation, discount stays 1
            self._reset_next_step = True
            return dm_env.truncation(reward, obs, discount)
        return dm_env.TimeStep(dm_env.StepType.MID, reward, discount, obs)

    def observation_spec(self):
        size = self._image_size
        spec = {}
        for camera in self.cameras:
            spec[view_key(camera)] = specs.Array((size, size, 3), np.uint8, name=view_key(camera))
        spec["proprio"] = specs.Array((PROPRIO_DIM,), np.float32, name="proprio")
        spec["instruction"] = specs.StringArray((), name="instruction")
        spec["privileged"] = self._privileged_spec()
        return spec

    def _privileged_spec(self) -> dict:
        """The task's privileged facts (fixed keys and shapes per task), read off a reset's observation."""
        if getattr(self, "_privileged_spec_cache", None) is None:
            if not self.episode.layout_digest:   # no episode yet: lay out the current trial once
                super().reset()               # (the next reset replays it exactly anyway)
                self._reset_next_step = True
            facts = self.task.privileged(self.physics)
            self._privileged_spec_cache = {
                key: (specs.StringArray((), name=key) if isinstance(value, str)
                      else specs.Array(np.shape(value), np.asarray(value).dtype, name=key))
                for key, value in facts.items()}
        return self._privileged_spec_cache

    def action_spec(self):
        return specs.BoundedArray((ACTION_DIM,), np.float32, -1.0, 1.0, name="action")

    def episode_summary(self) -> dict:
        """Score, milestones (with the step first verified), steps and digests of the episode so far."""
        task = self.task
        return {"score": float(task.score), "milestones": dict(task.reached), "steps": int(task.steps),
                "layout_digest": self.episode.layout_digest,
                "final_state_digest": task.final_state_digest(self.physics),
                # The final positions themselves, so `leaderboard verify` can tell "same outcome, states
                # within tolerance" from "diverged" when the digests differ.
                "final_qpos": [round(float(x), 7) for x in self.physics.data.ptr.qpos]}

    def close(self):
        """Release the renderer and the physics; safe to call more than once."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "_physics", None) is not None:
            super().close()


def make(task: str, condition: str = "nominal", trial: int = 0, *, render: bool = True,
         image_size: int = IMAGE_SIZE, render_mode: str = "fast", cameras=CAMERAS, demo: bool = False,
         split: str = "test") -> SlimEnvironment:
    """Build the environment for one (task, condition); ``trial`` picks the layout and perturbation of the
    ``split``'s trial stream ("test": the evaluation trials; "val": held-out tuning trials).

    ``cameras`` (names from ``slim_envs.spec.CAMERAS``, default both) and ``image_size`` (square side in
    pixels, MIN_IMAGE_SIZE..MAX_IMAGE_SIZE, default 224) choose the views; the defaults are the protocol's.
    Bad values raise a ValueError before anything is built."""
    image_size, cameras = check_image_size(image_size), check_cameras(cameras)
    cls = get_task_class(task)
    trial, stream = protocol.check_trial(trial), protocol.seed_stream(demo, split)
    episode = Episode.compose(cls, get_condition(condition), trial=trial, stream=stream)
    return SlimEnvironment(episode, render=render, image_size=image_size, render_mode=render_mode, cameras=cameras)
