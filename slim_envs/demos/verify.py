"""`slim-envs demos verify`: structure checks, then an exact replay of every demo.

A demo is replayed in the environment of its ``physics_condition`` with its candidate's demo seeds: the
seeded reset must give ``states[0]``, every action must lead to the stored next state (compared exactly,
after mapping to the stored layout for a rerendered demo), and the end must match the stored score,
milestones, step count and final state digest. ``images=True`` also re-renders every frame from the
stored states under the demo's condition and compares it exactly (for JPEG demos: the stored bytes with
the fresh render's encoding).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.check import DemoCheck, check_file, demo_files, open_demo_file
from slim_envs.demos.frames import FrameReader
from slim_envs.demos.provenance import environment_facts
from slim_envs.demos.record import get_state
from slim_envs.demos.state_map import StateMap
from slim_envs.demos.views import render_views, seeded_base_state, set_state
from slim_envs.progress import progress_bar


@dataclasses.dataclass(frozen=True)
class VerifyReport:
    checks: list[DemoCheck]
    replayed: int
    caveats: list[str]

    @property
    def failed(self) -> list[DemoCheck]:
        return [c for c in self.checks if not c.ok]

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        demos = sum(c.demo is not None for c in self.checks)
        head = (f"checked {demos} demo(s) in {len({c.file for c in self.checks})} file(s), replayed {self.replayed}: "
                + ("all good" if self.ok else f"{len(self.failed)} problem group(s)"))
        return "\n".join([head] + [c.text() for c in self.failed] + [f"note: {c}" for c in self.caveats])


class _Envs:
    """Environments reused across demos, keyed by (task, condition, rendered image size or None)."""

    def __init__(self):
        self._envs: dict = {}

    def get(self, task: str, condition: str, image_size: int | None = None):
        from slim_envs.env import make   # local: MuJoCo only for a replay
        key = (task, condition, image_size)
        if key not in self._envs:
            opts = {"render": False} if image_size is None else {"image_size": image_size}
            self._envs[key] = make(task, condition, 0, demo=True, **opts)
        return self._envs[key]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()


def verify_dir(directory: str, *, replay: bool = True, images: bool = False, show_progress: bool = False) -> VerifyReport:
    checks, caveats, replayed = [], set(), 0
    envs = _Envs()
    try:
        for path in demo_files(Path(directory)):
            file_checks, env_args = check_file(path)
            caveats |= _caveats(env_args)
            if replay:
                todo = [c for c in file_checks if c.demo is not None and c.ok]
                for c in progress_bar(todo, unit="demo", desc=f"verify {path.name}", disable=not show_progress):
                    problems = replay_demo(envs, path, c.demo, images=images)
                    replayed += 1
                    file_checks[file_checks.index(c)] = DemoCheck(c.file, c.demo, tuple(problems))
            checks += file_checks
    finally:
        envs.close()
    return VerifyReport(checks, replayed, sorted(caveats))


def _caveats(env_args: dict) -> set[str]:
    facts, out = environment_facts(), set()
    for key in ("mujoco_version", "assets_sha256"):
        if env_args.get(key) not in (None, facts[key]):
            out.add(f"the demos were made with {key} {str(env_args[key])[:16]}, this replay uses "
                    f"{str(facts[key])[:16]}; a mismatch may come from that")
    return out


def replay_demo(envs: _Envs, path: Path, demo: str, *, images: bool = False) -> list[str]:
    with open_demo_file(path) as f:
        group = f["data"][demo]
        attrs = dict(group.attrs)
        actions, states = group["actions"][()], group["states"][()]
        frames = {v: FrameReader.of(group, v) for v in layout.VIEWS} if images else None
        task, candidate = str(attrs["task"]), int(attrs["candidate"])
        condition, physics_condition = str(attrs["condition"]), str(attrs["physics_condition"])
        env = envs.get(task, physics_condition)
        to_stored = None
        if condition != physics_condition:
            shown = envs.get(task, condition)
            base = seeded_base_state(shown, candidate)
            state_map = StateMap(env.physics.model.ptr, shown.physics.model.ptr)
            to_stored = lambda s: state_map(s, base)   # noqa: E731
        problems = _replay(env, candidate, actions, states, to_stored, attrs)
        if images and not problems:
            problems += _check_frames(envs.get(task, condition, int(attrs["image_size"])), candidate, states, frames)
    return problems


def _replay(env, candidate: int, actions: np.ndarray, states: np.ndarray, to_stored, attrs: dict) -> list[str]:
    env.set_trial(candidate)
    ts = env.reset()
    problems = []
    for t, action in enumerate(actions):
        state = get_state(env.physics)
        state = to_stored(state) if to_stored is not None else state
        if state.shape != states[t].shape:
            return [f"states has {states.shape[1]} values per step, the replay's model has {state.shape[0]}"]
        if not np.array_equal(state, states[t]):
            diff = np.abs(state - states[t])
            what = "the seeded reset differs from states[0]" if t == 0 else f"replay diverges from states at step {t}"
            return [f"{what} (max |difference| {np.nanmax(diff):.3g} at state index {int(np.nanargmax(diff))})"]
        if ts.last():
            return [f"the episode ended after {t} steps but the demo holds {len(actions)} actions"]
        ts = env.step(action)
    summary = env.episode_summary()
    if float(attrs["score"]) != summary["score"]:
        problems.append(f"score stored {float(attrs['score']):g}, replay gives {summary['score']:g}")
    if json.loads(attrs["milestones"]) != summary["milestones"]:
        problems.append(f"milestones stored {attrs['milestones']}, replay gives {json.dumps(summary['milestones'])}")
    if int(attrs["steps"]) != summary["steps"]:
        problems.append(f"steps stored {int(attrs['steps'])}, replay gives {summary['steps']}")
    if str(attrs["final_state_digest"]) != summary["final_state_digest"]:
        problems.append(f"final_state_digest stored {str(attrs['final_state_digest'])[:12]}, replay gives "
                        f"{summary['final_state_digest'][:12]}")
    return problems


def _check_frames(env, candidate: int, states: np.ndarray, frames) -> list[str]:
    seeded_base_state(env, candidate)   # applies the condition's per-episode scene edits (lights, textures)
    for t, state in enumerate(states):
        set_state(env, state)
        for view, image in render_views(env).items():
            if not frames[view].matches(t, image):
                return [f"obs/{view}[{t}] differs from a fresh render of states[{t}] ({frames[view].codec})"]
    return []
