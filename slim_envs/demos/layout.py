"""The demonstration file format: names, dtypes, shapes and storage settings (no simulator imports).

One HDF5 file per (task, condition): ``<task>.hdf5`` for nominal, ``<task>.<condition>.hdf5`` otherwise.

    data                                   group; attrs: total (sum of num_samples), env_args (JSON)
    data/demo_<i>                          i = 0, 1, ... in seed-rule order (see ``slim_envs.demos``)
        actions            (T, 7)  float32  a_t, exactly what the environment executed (clipped to [-1, 1])
        obs/workspace_rgb  (T,) JPEG files, or (T, S, S, 3) uint8 (gzip); obs_t rendered BEFORE a_t, row 0
                           the top; the demo's image_codec attribute says which (slim_envs.demos.frames)
        obs/wrist_rgb      the same
        obs/proprio        (T, 17) float32  slim_envs.spec.PROPRIO_LAYOUT
        states             (T, N)  float64  mj_getState(mjSTATE_INTEGRATION) taken with obs_t
        rewards            (T,)    float32  score increase caused by a_t (robomimic convention)
        dones              (T,)    uint8    1 on the last step
        attrs: DEMO_ATTRS (+ RERENDER_ATTRS on demos made by ``demos rerender``)

The observation after the last action is NOT stored (T obs/action pairs per demo); its state digest is
the ``final_state_digest`` attribute, which ``demos verify`` checks.
"""
from __future__ import annotations

import json

import numpy as np

from slim_envs import protocol
from slim_envs.demos.provenance import environment_facts
from slim_envs.spec import CONTROL_HZ, PROPRIO_LAYOUT

FORMAT_VERSION = 1
SUFFIX = ".hdf5"
VIEWS = ("workspace_rgb", "wrist_rgb")
CODECS = ("jpeg", "gzip")   # how views are stored: slim_envs.demos.frames
DEFAULT_CODEC = "jpeg"
JPEG_QUALITY = 90              # the jpeg codec's settings (why q90: slim_envs.demos.frames)
JPEG_SAMPLING_444 = 0x111111   # cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444: colours are not subsampled
GZIP = {"compression": "gzip", "compression_opts": 4}   # the gzip codec's settings

# MuJoCo state stored per step. INTEGRATION is MuJoCo's "everything mj_step reads": the full physics state
# (time, qpos, qvel, act, plugin state), the user inputs (ctrl, applied forces, mocap, equality activations,
# userdata) and the solver's warm start, so setting it and stepping reproduces the next state bit for bit.
# The controller's target pose lives in Python, so an exact replay starts from the seeded reset (verify
# does that) rather than from a mid-episode state.
STATE_SPEC_NAME = "mjSTATE_INTEGRATION"

# Images: see slim_envs.demos.frames (JPEG q90 by default, gzip-4 lossless on request). For the lossless
# codec, measured on a 133-step carrot_in_bowl demo at 224x224 (both views, 40 MB raw): none 40.1 MB, lzf
# 22.1 MB (1.2 ms write / 0.8 ms read per frame), gzip-1 16.5 MB, gzip-4 14.6 MB (~5 ms write / ~2.5 ms
# read), gzip-9 14.0 MB (18 ms write): gzip-4 is the knee.
ARRAY_COMPRESSION = {"compression": "gzip", "compression_opts": 4}


def state_spec() -> int:
    import mujoco   # local: the format is read without the simulator
    return int(getattr(mujoco.mjtState, STATE_SPEC_NAME))


def file_stem(task: str, condition: str) -> str:
    return task if condition == "nominal" else f"{task}.{condition}"


def file_name(task: str, condition: str) -> str:
    return file_stem(task, condition) + SUFFIX


def demo_name(i: int) -> str:
    return f"demo_{i}"


def demo_index(name: str) -> int:
    """The i of ``demo_<i>``; raises ValueError for other names."""
    prefix, _, number = name.partition("_")
    if prefix != "demo" or not number.isdigit():
        raise ValueError(f"{name!r} is not a demo group name (demo_<i>)")
    return int(number)


def sorted_demo_names(names) -> list[str]:
    """demo_<i> names in numeric order (demo_10 after demo_9), other names dropped."""
    out = []
    for n in names:
        try:
            out.append((demo_index(n), n))
        except ValueError:
            continue
    return [n for _, n in sorted(out)]


def dataset_schema(image_size: int, proprio_dim: int, state_size: int | None,
                   image_codec: str = "gzip") -> dict[str, tuple[tuple, np.dtype]]:
    """Per-step datasets: path -> (shape after the time axis, dtype). ``state_size`` None: not checked."""
    import h5py   # local: the names and settings are used without h5py
    image = (((), h5py.vlen_dtype(np.dtype(np.uint8))) if image_codec == "jpeg"
             else ((image_size, image_size, 3), np.dtype(np.uint8)))
    return {
        "actions": ((7,), np.dtype(np.float32)),
        "obs/workspace_rgb": image,
        "obs/wrist_rgb": image,
        "obs/proprio": ((proprio_dim,), np.dtype(np.float32)),
        "states": ((state_size,) if state_size is not None else None, np.dtype(np.float64)),
        "rewards": ((), np.dtype(np.float32)),
        "dones": ((), np.dtype(np.uint8)),
    }


# Attributes of every demo group. Environment facts are repeated per demo so a demo copied into another
# file still says how it was made.
DEMO_ATTRS = (
    "num_samples",         # T
    "instruction",
    "task",
    "condition",           # the visual condition the images show
    "physics_condition",   # the condition whose physics produced the trajectory (differs after rerender)
    "candidate",           # index j in the demo seed stream (see the seed rule)
    "layout_seed", "perturbation_seed", "policy_seed",
    "score", "milestones",  # milestones: JSON {name: control step first verified}
    "steps",
    "layout_digest", "final_state_digest",
    "protocol_version", "image_size", "image_codec", "render_mode", "control_hz", "mujoco_version", "assets_sha256",
)
RERENDER_ATTRS = (
    "rerendered_from",          # "<source file>/demo_<i>"
    "interpenetration_steps",   # steps where a body only this condition has overlaps the robot or a task object
)


def env_args(task: str, condition: str, image_size: int, render_mode: str, state_size: int,
             image_codec: str = "jpeg", **extra) -> str:
    """The ``data`` group's env_args JSON: how to rebuild the environment the demos came from. ``extra``
    (e.g. ``physics_condition`` and ``rerendered_from`` of a rerendered file) is merged in."""
    facts = environment_facts()
    return json.dumps({
        "env_name": task,
        "type": "slim_envs",
        "env_kwargs": {"task": task, "condition": condition, "demo": True, "image_size": image_size,
                       "render_mode": render_mode},
        "physics_condition": condition,
        "format_version": FORMAT_VERSION,
        "protocol_version": protocol.PROTOCOL_VERSION,
        "control_hz": CONTROL_HZ,
        "proprio_layout": [list(x) for x in PROPRIO_LAYOUT],
        "state_spec": STATE_SPEC_NAME,
        "state_spec_value": state_spec(),
        "state_size": int(state_size),
        "obs_before_action": True,
        "final_obs_stored": False,
        "image_storage": ({"codec": "jpeg", "layout": "(T,) vlen uint8, each a JPEG file of an (S, S, 3) RGB frame, "
                           "row 0 top", "quality": JPEG_QUALITY, "chroma": "4:4:4"}
                          if image_codec == "jpeg" else
                          {"codec": "gzip", "layout": "(T, S, S, 3) uint8, row 0 top", "chunks": "(1, S, S, 3)",
                           **GZIP}),
        "seed_rule": SEED_RULE,
        **facts,
        **extra,
    }, sort_keys=True)


SEED_RULE = ("demos of (task, condition) come from candidate indices j = 0, 1, 2, ... of the demo seed streams: "
             "layout seed('demo-layout', task, j), perturbation seed('demo-perturbation', task, j, condition), "
             "expert seed('demo-policy', task, j, condition); a candidate is kept iff its score is 1.0; "
             "demo_i is the i-th kept candidate in increasing j; the first per_task kept ones form the file")
