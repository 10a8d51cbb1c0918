"""Worker side of demo generation: one environment per (task, condition), kept between candidates.

A worker returns the outcome and, for a kept candidate, the demo as an HDF5 file image, so the main
process alone writes the output directory (and a Ray worker on another machine needs no shared disk).
"""
from __future__ import annotations

from slim_envs.demos.h5write import demo_file_image
from slim_envs.demos.record import CandidateKey, record_candidate
from slim_envs.demos.staging import is_kept

_WORKER: dict = {}


def init(image_size: int, render_mode: str, image_codec: str = "jpeg") -> None:
    _WORKER.clear()
    _WORKER.update(image_size=image_size, render_mode=render_mode, image_codec=image_codec, envs={}, policy=None)


def run(key: CandidateKey) -> tuple[dict, bytes | None]:
    from dm_control.rl.control import PhysicsError   # local: MuJoCo in the worker only

    from slim_envs.env import make   # local: MuJoCo in the worker only
    from slim_envs.experts import ExpertPolicy   # local: MuJoCo in the worker only
    envs = _WORKER["envs"]
    cell = (key.task, key.condition)
    if cell not in envs:   # built for candidate 0 whichever comes first: the scene never depends on order
        envs[cell] = make(key.task, key.condition, 0, image_size=_WORKER["image_size"],
                          render_mode=_WORKER["render_mode"], demo=True)
    if _WORKER["policy"] is None:
        _WORKER["policy"] = ExpertPolicy()
    try:
        outcome, demo = record_candidate(envs[cell], _WORKER["policy"], key, image_size=_WORKER["image_size"],
                                         render_mode=_WORKER["render_mode"], image_codec=_WORKER["image_codec"])
    except PhysicsError as exc:
        # A layout whose simulation diverges is a failed candidate like any other (it is deterministic);
        # every other exception is a bug or a broken setup and stops the run.
        return {"task": key.task, "condition": key.condition, "candidate": key.index, "score": 0.0,
                "milestones": {}, "steps": None, "error": f"PhysicsError: {exc}"}, None
    return outcome, (demo_file_image(demo, name=key.as_id().replace("/", "_")) if is_kept(outcome) else None)
