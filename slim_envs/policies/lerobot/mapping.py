"""How a benchmark observation becomes the frame a LeRobot policy was trained on, written down once.

Both halves are numpy only: the first runs in the benchmark's process, the second in the LeRobot
virtualenv (which has no slim_envs), so this module imports nothing from either side.

Benchmark side, ``wire_observation`` (what travels over the websocket, small and exact):

    workspace_rgb uint8 (224, 224, 3)  -> "observation.images.workspace" uint8 (N, N, 3)
    wrist_rgb     uint8 (224, 224, 3)  -> "observation.images.wrist"     uint8 (N, N, 3)
    proprio       float32 (17,)        -> "observation.state"            float32 (17,)
    instruction   str                  -> "task"                         str

N is the size the dataset was exported at (read from the checkpoint's config); the views are resized
by the caller's ``resize``, which must be the export's own (cv2.INTER_AREA in
slim_envs.demos.export.source), so that a policy sees at inference the pixels it was trained on. Frames
stay upright (row 0 is the top of the picture) and RGB, as the environment gives them and the export
writes them: no flip, no channel swap.

LeRobot side, ``dataset_frame``: what ``LeRobotDataset[i]`` returns for that step, before the policy's own
preprocessor (which adds the batch dimension and normalises with the checkpoint's statistics):

    "observation.images.<view>"  float32 (3, N, N) in [0, 1]   (channels first, value / 255)
    "observation.state"          float32 (17,)
    "task"                       str

Actions come back as LeRobot's postprocessor gives them (unnormalised, the benchmark's units): the chunk
the policy predicts, cut to its ``n_action_steps`` (see ``action_chunk``), which the runner executes
open-loop unless ``--replan`` says fewer.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

# The export's feature names (slim_envs.demos.export.lerobot.VIDEO_KEYS and STATE_KEY; a test holds them equal).
VIEW_KEYS = {"workspace_rgb": "observation.images.workspace", "wrist_rgb": "observation.images.wrist"}
STATE_KEY = "observation.state"
TASK_KEY = "task"
PROPRIO_KEY, INSTRUCTION_KEY = "proprio", "instruction"
PIXEL_MAX = 255.0


class ObservationError(ValueError):
    """An observation that cannot be mapped onto the policy's inputs."""


def _image(observation: Mapping[str, Any], key: str) -> np.ndarray:
    if key not in observation:
        raise ObservationError(f"observation has no {key!r} (keys: {sorted(map(str, observation))})")
    img = np.asarray(observation[key])
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ObservationError(f"observation[{key!r}] must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    return img


def wire_observation(observation: Mapping[str, Any], image_size: int, instruction: str,
                     resize: Callable[[np.ndarray, int], np.ndarray]) -> dict[str, Any]:
    """The benchmark observation as the LeRobot-side keys, views at ``image_size`` (see the module docstring).
    ``resize(frames (T, H, W, 3), size)`` is the export's resize; it is not called when the size already fits."""
    wire: dict[str, Any] = {}
    for view, key in VIEW_KEYS.items():
        img = _image(observation, view)
        if img.shape[:2] != (image_size, image_size):
            img = resize(img[None], image_size)[0]
        wire[key] = np.ascontiguousarray(img)
    if PROPRIO_KEY not in observation:
        raise ObservationError(f"observation has no {PROPRIO_KEY!r} (keys: {sorted(map(str, observation))})")
    state = np.asarray(observation[PROPRIO_KEY], dtype=np.float32)
    if state.ndim != 1:
        raise ObservationError(f"observation[{PROPRIO_KEY!r}] must be a vector, got shape {state.shape}")
    wire[STATE_KEY] = state
    wire[TASK_KEY] = str(observation.get(INSTRUCTION_KEY, instruction))
    return wire


def dataset_frame(wire: Mapping[str, Any], image_keys: list[str], state_dim: int) -> dict[str, Any]:
    """A wire observation as LeRobotDataset gives a frame (numpy; the server wraps the arrays as tensors).
    ``image_keys`` and ``state_dim`` are the policy's inputs; a missing or misshapen one is refused."""
    frame: dict[str, Any] = {}
    for key in image_keys:
        img = _image(wire, key)
        frame[key] = np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32) / np.float32(PIXEL_MAX)
    state = np.asarray(wire.get(STATE_KEY, ()), dtype=np.float32)
    if state.shape != (state_dim,):
        raise ObservationError(f"{STATE_KEY!r} must have shape ({state_dim},), got {state.shape}")
    frame[STATE_KEY] = state
    task = wire.get(TASK_KEY)
    if not isinstance(task, str):
        raise ObservationError(f"{TASK_KEY!r} must be a string, got {type(task).__name__}")
    frame[TASK_KEY] = task
    return frame


def action_chunk(actions: np.ndarray, n_action_steps: int) -> np.ndarray:
    """The policy's predicted chunk (1, chunk_size, A) or (chunk_size, A) as the (H, A) float32 chunk the
    benchmark executes: its first ``n_action_steps`` actions, as LeRobot's own rollout would run them."""
    chunk = np.asarray(actions, dtype=np.float32)
    if chunk.ndim == 3 and chunk.shape[0] == 1:
        chunk = chunk[0]
    if chunk.ndim != 2 or n_action_steps < 1:
        raise ValueError(f"expected a (chunk_size, action_dim) chunk and n_action_steps >= 1, got shape "
                         f"{chunk.shape} and {n_action_steps}")
    return np.ascontiguousarray(chunk[:n_action_steps])
