"""One evaluation episode: a policy acting in one (task, condition, trial) until completion or horizon.

Robust to bad policies: an exception (SystemExit included), a non-finite or wrongly shaped chunk, or a
call that exceeds the per-call timeout ends the episode with score 0 and the error recorded; the caller
goes on. A policy that ends its process is handled one level up: the runner runs policies in a process of
their own (``slim_envs.evaluation.isolation``), whose death reaches this loop as a PolicyFailure.

A policy sees ``observation["privileged"]`` (object poses) only if it declares ``uses_privileged``: what
the board marks is then what the policy could read.
"""
from __future__ import annotations

import dataclasses
import threading
import time
import traceback

import numpy as np

from slim_envs.evaluation.trace import EpisodeTrace
from slim_envs.policies.base import PolicyFailure, adapt, validate_chunk


@dataclasses.dataclass(frozen=True, order=True)
class EpisodeKey:
    task: str
    condition: str
    trial: int

    def as_id(self) -> str:
        return f"{self.task}/{self.condition}/{self.trial}"


class PolicyTimeout(PolicyFailure):
    pass


PRIVILEGED_KEY = "privileged"


def visible_observation(observation, uses_privileged: bool):
    """The observation a policy is given: without the privileged facts unless it declared it uses them."""
    if uses_privileged or PRIVILEGED_KEY not in observation:
        return observation
    return {k: v for k, v in observation.items() if k != PRIVILEGED_KEY}


class _TimedCaller:
    """Runs each policy call on a daemon thread and waits at most ``timeout_s`` for it.

    A hung call cannot be killed in Python; its daemon thread is abandoned (it never blocks exit) and the
    episode ends with a PolicyTimeout. The runner then builds a fresh policy for the next episode.
    """

    def __init__(self, timeout_s: float | None):
        self.timeout_s = timeout_s

    def __call__(self, fn, *args, **kwargs):
        if not self.timeout_s:
            return fn(*args, **kwargs)
        box: dict = {}

        def target():
            try:
                box["value"] = fn(*args, **kwargs)
            except BaseException as exc:   # noqa: BLE001 - re-raised in the caller's thread
                box["error"] = exc

        thread = threading.Thread(target=target, name="policy-call", daemon=True)
        thread.start()
        thread.join(self.timeout_s)
        if thread.is_alive():
            raise PolicyTimeout(f"policy call exceeded the per-call timeout of {self.timeout_s:g} s")
        if isinstance(box.get("error"), (SystemExit, KeyboardInterrupt)):
            # Raised by the policy on its own thread (a real Ctrl-C reaches the main thread instead).
            raise PolicyFailure(f"the policy raised {type(box['error']).__name__}({box['error']})")
        if "error" in box:
            raise box["error"]
        return box["value"]


def run_episode(env, policy, key: EpisodeKey, *, replan: int | None = None, policy_timeout_s: float | None = 60.0,
                record_actions: bool = False, frame_callback=None, give_privileged: bool | None = None) -> dict:
    """Run one episode and return its record (see DESIGN.md section 4). ``env`` plays ``key``'s trial of its
    own seed stream (slim_envs.make(..., split=)); the record's seeds are its episode's.
    ``give_privileged``: whether act() sees observation["privileged"] (None: as the policy declares now;
    the runner passes what the policy declared when the run started, which results record)."""
    episode = env.episode
    if not episode.matches(key.task, key.condition):
        raise ValueError(f"episode {key.as_id()} cannot run in an environment of "
                         f"{episode.task_id}/{episode.condition_name}")
    env.set_trial(key.trial)
    policy = adapt(policy)
    call = _TimedCaller(policy_timeout_s)
    seeds = episode.seeds
    actions: list[np.ndarray] = []
    policy_time = sim_time = 0.0
    error = None
    start = time.perf_counter()
    t0 = time.perf_counter()
    ts = env.reset()
    trace = EpisodeTrace(env)      # how it went, from privileged facts (secondary metrics; never scored)
    sim_time += time.perf_counter() - t0
    if frame_callback is not None:
        frame_callback(ts.observation)
    try:
        t0 = time.perf_counter()
        given_privileged = bool(call(lambda: policy.uses_privileged)) if give_privileged is None else give_privileged
        call(policy.reset, ts.observation["instruction"], seed=seeds.policy)
        policy_time += time.perf_counter() - t0
        while not ts.last():
            t0 = time.perf_counter()
            chunk = validate_chunk(call(policy.act, visible_observation(ts.observation, given_privileged)))
            policy_time += time.perf_counter() - t0
            n = len(chunk) if replan is None else min(replan, len(chunk))
            t0 = time.perf_counter()
            for action in chunk[:n]:
                ts = env.step(action)
                trace.observe(action)
                if record_actions:
                    actions.append(np.asarray(action, np.float32))
                if frame_callback is not None:
                    frame_callback(ts.observation)
                if ts.last():
                    break
            sim_time += time.perf_counter() - t0
    except PolicyFailure as exc:   # described in full by its message: our frames would only add noise
        error = exc.describe()
    except (Exception, SystemExit) as exc:   # noqa: BLE001 - any policy failure scores 0 and is recorded
        error = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exception(exc)[-3:])
    summary = env.episode_summary()
    record = {
        "task": key.task, "condition": key.condition, "trial": key.trial,
        **seeds.record(),
        "score": 0.0 if error else summary["score"],
        "milestones": summary["milestones"],
        "steps": summary["steps"],
        "wall_time_s": round(time.perf_counter() - start, 4),
        "policy_time_s": round(policy_time, 4),
        "sim_time_s": round(sim_time, 4),
        "error": error,
        "layout_digest": summary["layout_digest"],
        "final_state_digest": summary["final_state_digest"],
        "final_qpos": summary["final_qpos"],
        "actions_path": None,
        **trace.summary(error),
    }
    if record_actions:
        record["_actions"] = np.stack(actions) if actions else np.zeros((0, 7), np.float32)
    return record
