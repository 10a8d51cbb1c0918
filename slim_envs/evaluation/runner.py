"""The evaluation runner: a grid of episodes over worker processes, appended as they finish, resumable.

Each episode depends only on its key (task, condition, trial): the environment replays the trial from
its seeds and the policy is reset with the episode's policy seed. So results are identical whatever the
worker count, the order episodes run in or whether the policy runs in a process of its own, and a re-run
of the same command skips finished episodes (``retry_errors`` also re-runs the errored ones).

The policy runs in a process of its own per worker (``isolation.py``) unless ``isolate=False``: then a
policy that ends its process (os._exit, a segfault) ends the run with it. One run at a time holds OUT
(``run_lock.py``); the run identity is written only once the policy has loaded, so a mistyped spec
leaves the directory free for the corrected command. A folder that is not an eval run (no run.json) is
refused unless it is empty, so a run never adopts or overwrites files it did not write. The parent keeps
the run's records (``run_records.py``): a policy that deletes or edits files in OUT changes nothing.
A policy sees ``observation["privileged"]`` only if it declares ``uses_privileged``, and results say
what it was given.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path


from slim_envs import protocol
from slim_envs.evaluation.episode import EpisodeKey, PolicyTimeout, _TimedCaller, run_episode
from slim_envs.evaluation.figures import conditions_sheet, progress_bar_chart
from slim_envs.evaluation.isolation import IsolatedPolicy, PolicyRaised
from slim_envs.evaluation.provenance import protocol_block
from slim_envs.evaluation.results import aggregate, markdown_table, sort_records
from slim_envs.evaluation.run_lock import LOCK_NAME, hold_run_directory
from slim_envs.evaluation.run_records import RunRecords
from slim_envs.evaluation.video import VideoWriter, video_relpath
from slim_envs.parallel import BACKENDS, execute
from slim_envs.policies.base import PolicyMetadataError, adapt
from slim_envs.policies.spec import PolicySpecError, load_policy
from slim_envs.progress import progress_bar


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    policy: str
    tasks: tuple[str, ...]
    conditions: tuple[str, ...]
    trials: int
    out: str
    workers: int = 1
    replan: int | None = None
    policy_timeout_s: float | None = 60.0
    record_actions: bool = False
    render_mode: str = "fast"
    image_size: int = 224
    backend: str = "local"          # "local" (processes on this machine) or "ray"
    ray_address: str | None = None  # None: start a local Ray instance; "auto" or host:port: join a cluster
    video: bool = False             # write OUT/videos/<task>/<condition>/<trial>.mp4 (both views)
    figures: bool = True            # write OUT/progress.png and OUT/conditions_trial0.png
    split: str = "test"             # "test": the protocol's trials; "val": held-out tuning trials
    isolate: bool = True            # the policy in its own process (its death costs one episode, not the run)
    retry_errors: bool = False      # on resume, run errored episodes again (a server that was down)
    give_privileged: bool = False   # set by the runner from what the policy declares (uses_privileged)

    def __post_init__(self) -> None:
        protocol.check_name("split", self.split, protocol.SPLITS)

    def keys(self) -> list[EpisodeKey]:
        return [EpisodeKey(t, c, i) for t in self.tasks for c in self.conditions for i in range(self.trials)]

    def run_identity(self) -> dict:
        """What must match for episodes of an earlier run in the same directory to be reused."""
        ident = {"policy": self.policy, "replan": self.replan, "render_mode": self.render_mode,
                 "image_size": self.image_size, "protocol": protocol.PROTOCOL_VERSION}
        if self.split != "test":      # only then: run directories written before splits existed still resume
            ident["split"] = self.split
        return ident


# ---------------------------------------------------------------------------- worker side
_WORKER: dict = {}


def _worker_init(cfg: EvalConfig) -> None:
    _WORKER.clear()
    _WORKER.update(cfg=cfg, envs={}, policy=None)


def _worker_close() -> None:
    """Release the in-process worker's policy (a connection, threads) and environments."""
    policy = _WORKER.get("policy")
    if policy is not None:
        policy.close()
    for env in _WORKER.get("envs", {}).values():
        env.close()
    _WORKER.clear()


def open_policy(cfg: EvalConfig):
    """The policy of ``cfg`` behind the full contract: in its own process unless ``cfg.isolate`` is off.
    Building it is bounded by ``--policy-timeout`` like every call (an isolated one is killed past it)."""
    if cfg.isolate:
        return IsolatedPolicy(cfg.policy, timeout_s=cfg.policy_timeout_s, load_timeout_s=cfg.policy_timeout_s)
    try:
        return _TimedCaller(cfg.policy_timeout_s)(lambda: adapt(load_policy(cfg.policy), f"policy spec {cfg.policy!r}"))
    except PolicyTimeout:
        raise PolicyTimeout(f"building the policy took longer than --policy-timeout ({cfg.policy_timeout_s:g} s); "
                            "raise --policy-timeout for a policy that loads slowly") from None


def _worker_policy():
    if _WORKER["policy"] is None:
        _WORKER["policy"] = open_policy(_WORKER["cfg"])
    return _WORKER["policy"]


def _worker_run(key: EpisodeKey) -> dict:
    from slim_envs.env import make   # local: MuJoCo in the worker only
    cfg: EvalConfig = _WORKER["cfg"]
    envs = _WORKER["envs"]
    if (key.task, key.condition) not in envs:
        envs[(key.task, key.condition)] = make(key.task, key.condition, key.trial, render_mode=cfg.render_mode,
                                               image_size=cfg.image_size, split=cfg.split)
    env = envs[(key.task, key.condition)]
    try:
        policy = _worker_policy()
    except Exception as exc:   # noqa: BLE001 - a policy that cannot load fails every episode, visibly
        raise RuntimeError(f"could not load policy {cfg.policy!r}: {exc}") from exc
    video = VideoWriter(Path(cfg.out) / video_relpath(key)) if cfg.video else None
    # An isolated policy times its own calls (and kills a hung process); a thread here would only add a hop.
    timeout_s = None if cfg.isolate else cfg.policy_timeout_s
    record = run_episode(env, policy, key, replan=cfg.replan, policy_timeout_s=timeout_s,
                         record_actions=cfg.record_actions, frame_callback=video.add if video else None,
                         give_privileged=cfg.give_privileged)
    if video is not None:
        record["video_path"] = str(video_relpath(key)) if video.close() else None
    if record.get("error"):
        # A failed policy may be left in a broken state (a dead connection, a stuck thread): rebuild it.
        _WORKER["policy"] = None
        try:
            policy.close()
        except Exception:   # noqa: BLE001 - a broken policy may fail to close too; it is dropped either way
            pass
    # The action log travels back with the record: the parent writes it and keeps it (run_records.py).
    return record


# ---------------------------------------------------------------------------- main side
def load_episodes(path: Path) -> list[dict]:
    """Records of episodes.jsonl; a torn last line (an interrupted write) is dropped with a warning."""
    if not path.exists():
        return []
    records = []
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                print(f"warning: dropping a torn last line of {path} (an interrupted run); it will be re-run",
                      file=sys.stderr)
                continue
            raise ValueError(f"{path}:{i + 1} is not valid JSON ({exc}); fix or delete the line") from exc
    return records


def write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=False) + "\n")
    os.replace(tmp, path)


def check_run_folder(out: Path) -> None:
    """Refuse a folder that is not an eval run (no run.json) unless it is empty: its files (another
    program's episodes.jsonl, a user's results.md) would be adopted or overwritten."""
    if (out / "run.json").exists():
        return
    others = sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME)
    if others:
        shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        raise ValueError(f"{out} is not an eval run folder (it has no run.json) and is not empty ({shown}); "
                         "nothing was read or written: give --out a new or empty folder")


def check_run_identity(out: Path, cfg, *, write: bool = True) -> None:
    """Refuse a directory that holds another run's episodes; write this run's identity when it has none
    (unless ``write`` is off: eval writes it only once the policy has loaded)."""
    ident_path = out / "run.json"
    ident = cfg.run_identity()
    if ident_path.exists():
        old = json.loads(ident_path.read_text())
        if old != ident:
            diff = {k: (old.get(k), v) for k, v in ident.items() if old.get(k) != v}
            raise ValueError(f"{out} holds episodes of a different run ({diff}); use another --out "
                             "or delete the directory")
    elif write:
        write_json_atomic(ident_path, ident)


def _resume(episodes_path: Path, cfg: EvalConfig) -> dict[str, dict]:
    """The finished episodes of this grid, by id, after rewriting episodes.jsonl with one record per
    episode (the latest; earlier runs may have left two) and without a torn line or, with
    ``retry_errors``, the errored records that are about to be run again."""
    wanted = {k.as_id() for k in cfg.keys()}
    latest: dict[str, dict] = {}
    for rec in load_episodes(episodes_path):
        latest[EpisodeKey(rec["task"], rec["condition"], int(rec["trial"])).as_id()] = rec
    if cfg.retry_errors:
        latest = {rid: r for rid, r in latest.items() if not (rid in wanted and r.get("error"))}
    if episodes_path.exists():
        tmp = episodes_path.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in latest.values()))
        os.replace(tmp, episodes_path)
    return {rid: r for rid, r in latest.items() if rid in wanted}


def run_eval(cfg: EvalConfig, *, show_progress: bool = True) -> dict:
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown backend {cfg.backend!r}; valid backends: {', '.join(BACKENDS)}")
    # Absolute from here on: a policy that changes the working directory (in-process) cannot move OUT.
    out = Path(cfg.out).resolve()
    cfg = dataclasses.replace(cfg, out=str(out))
    out.mkdir(parents=True, exist_ok=True)
    with hold_run_directory(out) as lock:
        return _run_locked(cfg, out, show_progress, lock)


def _run_locked(cfg: EvalConfig, out: Path, show_progress: bool, lock) -> dict:
    check_run_folder(out)
    check_run_identity(out, cfg, write=False)
    # Ask the policy for its metadata before the episodes: a policy that cannot load (or whose metadata
    # results.json could not hold) fails here, once, before anything is written, and a one-client-at-a-time
    # server is not kept waiting behind the episodes' own connection.
    policy_meta = _policy_metadata(cfg)
    cfg = dataclasses.replace(cfg, give_privileged=policy_meta["privileged_given"])
    check_run_identity(out, cfg)
    episodes_path = out / "episodes.jsonl"
    wanted = {k.as_id(): k for k in cfg.keys()}
    done = _resume(episodes_path, cfg)
    records_kept = RunRecords(out, cfg.run_identity(), lock)
    todo = [k for rid, k in wanted.items() if rid not in done]
    # Provenance is taken now, from the code and assets the workers are about to run.
    proto = protocol_block(cfg.tasks, cfg.conditions, cfg.trials, replan=cfg.replan,
                           render_mode=cfg.render_mode, image_size=cfg.image_size, split=cfg.split)
    bar = _progress_bar(len(wanted), len(done), show_progress)
    start = time.perf_counter()
    for rec in _execute(cfg, todo):
        actions = rec.pop("_actions", None)
        rel = Path("actions") / rec["task"] / rec["condition"] / f"{rec['trial']:03d}.npy"
        records_kept.append(rec, actions, rel if actions is not None else None)
        done[EpisodeKey(rec["task"], rec["condition"], rec["trial"]).as_id()] = rec
        bar.update(1)
        bar.set_postfix_str(f"{rec['task']}/{rec['condition']}/{rec['trial']} score={rec['score']}")
    bar.close()
    records_kept.check()
    elapsed = time.perf_counter() - start
    records = sort_records(list(done.values()))
    results = {"protocol": proto, "policy": policy_meta, "per_episode": records, "aggregate": aggregate(records)}
    results["run"] = {"workers": cfg.workers, "episodes_run_now": len(todo), "wall_time_s": round(elapsed, 2),
                      "policy_process": "isolated" if cfg.isolate else "in-process"}
    if records_kept.restored:
        results["run"]["restored"] = records_kept.restored
    write_json_atomic(out / "results.json", results)
    (out / "results.md").write_text(markdown_table(results["aggregate"]) + "\n")
    if cfg.figures:
        progress_bar_chart(results["aggregate"], out / "progress.png", title=f"policy: {cfg.policy}")
        conditions_sheet(cfg.tasks, cfg.conditions, 0, out / "conditions_trial0.png", split=cfg.split)
    return results


def _execute(cfg: EvalConfig, todo: list[EpisodeKey]):
    """Yield episode records as they finish, on the configured backend."""
    yield from execute(_worker_init, (cfg,), _worker_run, todo, workers=cfg.workers, backend=cfg.backend,
                       ray_address=cfg.ray_address, close=_worker_close)


def _policy_metadata(cfg: EvalConfig) -> dict:
    """The policy's self-description for results.json; a spec that cannot load, or metadata that
    results.json could not hold, is an error here, before any episode."""
    try:
        policy = open_policy(cfg)
    except (PolicySpecError, PolicyRaised) as exc:   # the spec's own message names the problem
        if isinstance(exc, PolicyRaised) and exc.exc_type != "PolicySpecError":
            raise RuntimeError(f"could not load policy {cfg.policy!r}: {exc}") from exc
        raise RuntimeError(getattr(exc, "message", str(exc))) from exc
    except Exception as exc:   # noqa: BLE001 - any failure to build the policy ends the run, clearly
        raise RuntimeError(f"could not load policy {cfg.policy!r}: {type(exc).__name__}: {exc}") from exc
    try:
        try:
            own = dict(policy.metadata())
        except PolicyMetadataError as exc:   # results.json could not hold it: stop before any episode
            raise RuntimeError(str(exc)) from exc
        except Exception as exc:   # noqa: BLE001 - metadata is best effort (a remote server may be down)
            own = {"metadata_error": f"{type(exc).__name__}: {exc}"}
        uses_privileged = bool(policy.uses_privileged)
    finally:
        policy.close()
    return policy_block(cfg.policy, own, uses_privileged)


# The runner's own facts about the policy: a policy's metadata() cannot set them.
RUNNER_POLICY_FIELDS = ("spec", "uses_privileged", "privileged_given", "metadata_overridden")


def policy_block(spec: str, own: dict, uses_privileged: bool) -> dict:
    """results.json's policy block: the policy's metadata, then the runner's fields over it (a metadata key
    that tried to set one, other than the same ``uses_privileged``, is named in ``metadata_overridden``)."""
    runner = {"spec": spec, "uses_privileged": uses_privileged,
              # What the episodes passed to act(): observation["privileged"] only to a policy that declares it.
              "privileged_given": uses_privileged}
    clashes = sorted(k for k in own if k in RUNNER_POLICY_FIELDS and own[k] != runner.get(k))
    meta = {**own, **runner}
    if clashes:
        meta["metadata_overridden"] = {k: own[k] for k in clashes}
    else:
        meta.pop("metadata_overridden", None)
    return meta


def _progress_bar(total: int, initial: int, enabled: bool):
    return progress_bar(total=total, initial=initial, unit="ep", desc="eval", disable=not enabled)
