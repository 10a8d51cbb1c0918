"""`slim-envs demos rerender`: the same demos seen under another condition.

Kinematic re-rendering, not re-simulation: the target condition's environment is reset with the demo's
candidate seeds (so the condition places its lights, textures and distractors exactly as generation under
that condition would), then at every step the demo's stored state is carried onto the target model by
element names (``state_map``) and both views are rendered. Actions, proprio, rewards and the trajectory
are the source's; ``states`` are in the target model's layout. Bodies only the target has (distractors)
stay where the condition put them, so the arm or a carried object may pass through one: the steps where
that happens are counted in the demo's ``interpenetration_steps`` attribute (re-simulating instead would
change the trajectory and could fail the demo). ``physics_condition`` keeps naming the condition whose
physics produced the trajectory; ``demos verify`` replays the actions there.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np

from slim_envs import protocol
from slim_envs.demos import layout
from slim_envs.demos.check import demo_files, open_demo_file
from slim_envs.parallel import execute
from slim_envs.demos.h5write import build_task_file, demo_file_image, staged_source
from slim_envs.demos.record import DemoArrays
from slim_envs.demos.staging import StemStore
from slim_envs.demos.frames import check_codec, codec_from_attrs, codec_of
from slim_envs.demos.state_map import StateMap
from slim_envs.conditions import available_conditions
from slim_envs.demos.views import OverlapCounter, body_names, render_views, seeded_base_state, set_state
from slim_envs.evaluation.runner import check_run_identity
from slim_envs.progress import progress_bar

COPIED = ("actions", "obs/proprio", "rewards", "dones")


@dataclasses.dataclass(frozen=True)
class RerenderSettings:
    image_size: int | None     # None: each source file's own
    render_mode: str
    image_codec: str | None = None   # None: each source demo's own

    def run_identity(self) -> dict:
        """What must match for staged demos of an interrupted rerender to be reused."""
        return {"kind": "slim-bench demos rerender", "format_version": layout.FORMAT_VERSION,
                "image_size": self.image_size, "render_mode": self.render_mode, "image_codec": self.image_codec}


@dataclasses.dataclass(frozen=True)
class RerenderJob:
    source: str          # path of the source task file
    demo: str            # demo_<i>
    out_index: int


_WORKER: dict = {}


def init(condition: str, image_size: int | None, render_mode: str, image_codec: str | None = None) -> None:
    _WORKER.clear()
    _WORKER.update(condition=condition, image_size=image_size, render_mode=render_mode, image_codec=image_codec,
                   envs={}, maps={})


def _env(task: str, condition: str, image_size: int | None, render: bool):
    from slim_envs.env import make   # local: MuJoCo in the worker only
    key = (task, condition, image_size, render)
    if key not in _WORKER["envs"]:
        opts = {"image_size": image_size, "render_mode": _WORKER["render_mode"]} if render else {}
        _WORKER["envs"][key] = make(task, condition, 0, render=render, demo=True, **opts)
    return _WORKER["envs"][key]


def run(job: RerenderJob) -> tuple[dict, bytes]:
    with open_demo_file(Path(job.source)) as f:
        group = f["data"][job.demo]
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in group.attrs.items()}
        copied = {p: group[p][()] for p in COPIED}
        states = group["states"][()]
    task, candidate = str(attrs["task"]), int(attrs["candidate"])
    condition = _WORKER["condition"]
    size = int(_WORKER["image_size"] or attrs["image_size"])
    target = _env(task, condition, size, render=True)
    source_model = _env(task, str(attrs["condition"]), None, render=False).physics.model.ptr
    key = (task, str(attrs["condition"]), size)
    if key not in _WORKER["maps"]:
        _WORKER["maps"][key] = StateMap(source_model, target.physics.model.ptr)
    state_map = _WORKER["maps"][key]
    if state_map.missing:
        raise ValueError(f"{job.demo}: the {condition} scene lacks the task joints {state_map.missing}")
    base = seeded_base_state(target, candidate)
    overlap = OverlapCounter(target, body_names(target.physics.model.ptr) - body_names(source_model))
    frames = {v: [] for v in layout.VIEWS}
    mapped, overlapping = [], 0
    for state in states:
        new = state_map(state, base)
        set_state(target, new)
        for view, image in render_views(target).items():
            frames[view].append(image)
        overlapping += overlap.overlapping(target)
        mapped.append(new)
    datasets = {**{f"obs/{v}": np.stack(frames[v]) for v in layout.VIEWS}, **copied, "states": np.stack(mapped)}
    attrs.update(condition=condition, image_size=size, render_mode=_WORKER["render_mode"],
                 image_codec=_WORKER["image_codec"] or codec_from_attrs(attrs),
                 perturbation_seed=np.uint64(target.episode.seeds.perturbation),   # seeded_base_state's trial
                 rerendered_from=f"{Path(job.source).name}/{job.demo}", interpenetration_steps=int(overlapping))
    record = {"task": task, "condition": condition, "candidate": job.out_index, "score": float(attrs["score"]),
              "error": None, "interpenetration_steps": int(overlapping), "steps": len(states)}
    return record, demo_file_image(DemoArrays(datasets, attrs), name=f"rerender_{job.out_index}")


def rerender(source_dir: str, condition: str, out_dir: str, *, workers: int = 1, backend: str = "local",
             image_size: int | None = None, render_mode: str = "fast", image_codec: str | None = None,
             show_progress: bool = True) -> list[dict]:
    """Rerender every task file of ``source_dir`` into ``out_dir``; returns one summary per output file."""
    protocol.check_name("condition", condition, available_conditions())
    out = Path(out_dir)
    plans = []
    for path in demo_files(Path(source_dir)):
        with open_demo_file(path) as f:
            env_args = json.loads(f["data"].attrs["env_args"])
            demos = layout.sorted_demo_names(f["data"].keys())
        store = StemStore(out, env_args["env_kwargs"]["task"], condition)
        if store.final_path.resolve() == path.resolve():
            raise ValueError(f"{path} already shows {condition}; choose another --out or condition")
        plans.append((path, demos, env_args, store))
    out.mkdir(parents=True, exist_ok=True)
    if image_codec is not None:
        check_codec(image_codec)
    settings = RerenderSettings(image_size, render_mode, image_codec)
    check_run_identity(out, settings)
    return [_rerender_file(path, demos, env_args, store, condition, settings, workers, backend, show_progress)
            for path, demos, env_args, store in plans]


def _rerender_file(path: Path, demos: list[str], env_args: dict, store: StemStore, condition: str,
                   settings: RerenderSettings, workers: int, backend: str, show_progress: bool) -> dict:
    """Stage every demo not staged yet (resumable, in parallel), then build the file in demo order."""
    store.prepare()
    if store.final_path.exists() and _rendered_count(store.final_path) == len(demos):
        return {"file": store.final_path.name, "demos": len(demos), "interpenetration_steps": None, "skipped": True}
    # The attempts log's "candidate" is the output demo index here (every demo is kept).
    done = {j: r for j, r in store.outcomes().items() if store.staged_path(j).exists()}
    jobs = [RerenderJob(str(path), name, i) for i, name in enumerate(demos) if i not in done]
    bar = progress_bar(total=len(demos), initial=len(done), unit="demo", desc=f"rerender {store.stem}",
                       disable=not show_progress)
    try:
        init_args = (condition, settings.image_size, settings.render_mode, settings.image_codec)
        for record, image in execute(init, init_args, run, jobs, workers=workers, backend=backend):
            store.commit(record, image)
            done[int(record["candidate"])] = record
            bar.update(1)
    finally:
        bar.close()
    sources = [staged_source(store.staged_path(i)) for i in range(len(demos))]
    f, group = sources[0]()
    with f:
        state_size, size, codec = int(group["states"].shape[1]), int(group.attrs["image_size"]), codec_of(group)
    physics = env_args.get("physics_condition", env_args["env_kwargs"]["condition"])
    args = layout.env_args(store.task, condition, size, settings.render_mode, state_size, image_codec=codec,
                           physics_condition=physics, rerendered_from=path.name)
    build_task_file(store.final_path, sources, args)
    store.clear_staged()
    return {"file": store.final_path.name, "demos": len(demos), "skipped": False,
            "interpenetration_steps": sum(int(done[i].get("interpenetration_steps", 0)) for i in range(len(demos)))}


def _rendered_count(path: Path) -> int:
    with h5py.File(path, "r") as f:
        return len(layout.sorted_demo_names(f["data"].keys()))
