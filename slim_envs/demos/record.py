"""Recording one candidate demonstration: the scripted expert acting in a demo-seeded episode.

Each step stores the observation and the MuJoCo state as they were BEFORE the action, then the action
the environment executed. Everything depends only on (task, condition, candidate index): the environment
replays the candidate's demo seeds and the expert is reset with the candidate's demo policy seed.
"""
from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np

from slim_envs import protocol
from slim_envs.demos import layout
from slim_envs.demos.provenance import environment_facts
from slim_envs.env import validate_action
from slim_envs.policies.base import validate_chunk
from slim_envs.spec import CONTROL_HZ


@dataclasses.dataclass(frozen=True, order=True)
class CandidateKey:
    task: str
    condition: str
    index: int          # j in the demo seed streams

    @property
    def stem(self) -> str:
        return layout.file_stem(self.task, self.condition)

    def as_id(self) -> str:
        return f"{self.task}/{self.condition}/{self.index}"


@dataclasses.dataclass
class DemoArrays:
    """One demonstration in memory; ``datasets`` maps layout paths (e.g. 'obs/wrist_rgb') to arrays."""
    datasets: dict[str, np.ndarray]
    attrs: dict

    @property
    def length(self) -> int:
        return int(len(self.datasets["actions"]))


def get_state(physics) -> np.ndarray:
    model, data = physics.model.ptr, physics.data.ptr
    spec = layout.state_spec()
    out = np.empty(mujoco.mj_stateSize(model, spec), np.float64)
    mujoco.mj_getState(model, data, out, spec)
    return out


def candidate_seeds(env) -> dict[str, int]:
    """The demo attributes' seeds of the candidate ``env``'s episode plays (the demo stream's)."""
    seeds = env.episode.seeds
    return {"layout_seed": seeds.layout, "perturbation_seed": seeds.perturbation, "policy_seed": seeds.policy}


def record_candidate(env, policy, key: CandidateKey, *, image_size: int, render_mode: str,
                     image_codec: str = "jpeg") -> tuple[dict, DemoArrays]:
    """Run the expert on candidate ``key`` in ``env`` (made with ``demo=True``); returns (outcome record, the
    recorded arrays)."""
    episode = env.episode
    if episode.stream != "demo" or not episode.matches(key.task, key.condition):
        raise ValueError(f"candidate {key.as_id()} needs a demo environment of {key.task}/{key.condition}, got "
                         f"the {episode.stream} stream of {episode.task_id}/{episode.condition_name}")
    env.set_trial(key.index)
    seeds = candidate_seeds(env)
    ts = env.reset()
    policy.reset(ts.observation["instruction"], seed=seeds["policy_seed"])
    columns: dict[str, list] = {"actions": [], "obs/workspace_rgb": [], "obs/wrist_rgb": [], "obs/proprio": [],
                                "states": [], "rewards": []}
    while not ts.last():
        for action in validate_chunk(policy.act(ts.observation)):
            obs = ts.observation
            columns["obs/workspace_rgb"].append(obs["workspace_rgb"])
            columns["obs/wrist_rgb"].append(obs["wrist_rgb"])
            columns["obs/proprio"].append(np.asarray(obs["proprio"], np.float32))
            columns["states"].append(get_state(env.physics))
            executed = validate_action(action)
            columns["actions"].append(executed)
            ts = env.step(executed)
            columns["rewards"].append(np.float32(ts.reward or 0.0))
            if ts.last():
                break
    summary = env.episode_summary()
    steps = len(columns["actions"])
    datasets = {name: np.stack(values) if values else np.zeros((0,)) for name, values in columns.items()}
    datasets["rewards"] = datasets["rewards"].astype(np.float32)
    dones = np.zeros(steps, np.uint8)
    dones[-1:] = 1
    datasets["dones"] = dones
    facts = environment_facts()
    attrs = {
        "num_samples": steps, "instruction": ts.observation["instruction"], "task": key.task,
        "condition": key.condition, "physics_condition": key.condition, "candidate": key.index,
        **{name: np.uint64(seed) for name, seed in seeds.items()},   # 64-bit seeds: one dtype for all
        "score": summary["score"], "milestones": json.dumps(summary["milestones"], sort_keys=True),
        "steps": summary["steps"], "layout_digest": summary["layout_digest"],
        "final_state_digest": summary["final_state_digest"], "protocol_version": protocol.PROTOCOL_VERSION,
        "image_size": image_size, "image_codec": image_codec, "render_mode": render_mode, "control_hz": CONTROL_HZ,
        "mujoco_version": facts["mujoco_version"], "assets_sha256": facts["assets_sha256"],
    }
    outcome = {"task": key.task, "condition": key.condition, "candidate": key.index, "score": summary["score"],
               "milestones": summary["milestones"], "steps": summary["steps"], "error": None}
    return outcome, DemoArrays(datasets, attrs)
