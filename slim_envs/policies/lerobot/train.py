"""Run LeRobot's own ``lerobot-train`` for a budget of wall time, resumable across sessions.

    python -m slim_envs.policies.lerobot.train RUN --budget-s 6720 -- --policy.type=act --dataset.root=DATA ...   # start
    python -m slim_envs.policies.lerobot.train RUN --budget-s 6720                                               # resume

RUN/train is lerobot-train's output folder; this runner adds RUN/budget.json and appends lerobot-train's
output to RUN/train.log. The first call starts lerobot-train with the arguments after ``--`` (with
``--output_dir=RUN/train`` and ``--steps`` set here); every later call resumes the latest checkpoint with
lerobot-train's own ``--resume=true``. The run stops when the checkpoint it resumed from plus the time of
this session reaches the budget; the time after the last checkpoint is lost, so set ``--save_freq`` to
a few minutes of steps.

Wall time of a checkpoint = wall time of the checkpoint its session resumed from (0 for the first session)
+ seconds from that session's start to the moment the checkpoint was written (start-up, data loading and
saving included; a session killed before it recorded its last checkpoint has it recorded on resume). budget.json records it per checkpoint with the step, so samples seen = step x batch size,
and the checkpoint to score for a budget B is the last one whose wall time is <= B (``checkpoint_within``).

Stdlib only; lerobot-train comes from the LeRobot virtualenv (slim_envs.policies.lerobot.venv) and runs offline.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from slim_envs.policies.lerobot.venv import OFFLINE_ENV, venv_path

# Never reached: the wall-time budget ends the run. Fixed, because lerobot-train names checkpoint folders
# with the number of digits of --steps (six here) and a resumed run must keep the names.
STEPS = 999_999
POLL_S = 5.0
STOP_GRACE_S = 60.0
BUDGET_FILE, LOG_FILE, TRAIN_DIR = "budget.json", "train.log", "train"
TIME_FORMAT = "%Y-%m-%dT%H:%M:%S"     # local time; sessions start and end in it
STEP_FILE = Path("training_state") / "training_step.json"   # lerobot-train writes it with every checkpoint


def _load(run: Path) -> dict:
    path = run / BUDGET_FILE
    return json.loads(path.read_text()) if path.is_file() else {"checkpoints": {}, "sessions": []}


def _save(run: Path, state: dict) -> None:
    tmp = run / (BUDGET_FILE + ".tmp")
    tmp.write_text(json.dumps(state, indent=2))
    tmp.replace(run / BUDGET_FILE)


def _last_checkpoint(train_dir: Path) -> str | None:
    link = train_dir / "checkpoints" / "last"
    return os.readlink(link) if link.is_symlink() else None


def _record_checkpoints(run: Path, state: dict, offset: float, start: float) -> bool:
    """Add the checkpoints this session wrote (files newer than its start) to ``state``; True if any was new.
    A checkpoint's wall time is the session's offset plus the time from the session's start to its
    training_step.json being written; lerobot-train moves ``last`` to a checkpoint only once it is whole."""
    added = False
    for step_file in sorted((run / TRAIN_DIR / "checkpoints").glob(f"*/{STEP_FILE}")):
        folder = step_file.parents[1]
        name = folder.name
        if folder.is_symlink():      # ``last``
            continue
        written = step_file.stat().st_mtime
        if name in state["checkpoints"] or written < start:
            continue
        step = json.loads(step_file.read_text())["step"]
        state["checkpoints"][name] = {"step": step, "wall_s": round(offset + written - start, 1)}
        added = True
    return added


def checkpoint_within(run: Path, budget_s: float) -> tuple[str, dict] | None:
    """(checkpoint folder name, its record) of the last checkpoint saved within ``budget_s`` of wall time."""
    within = [(name, rec) for name, rec in _load(run)["checkpoints"].items() if rec["wall_s"] <= budget_s]
    return max(within, key=lambda item: item[1]["step"]) if within else None


def command(run: Path, lerobot_args: list[str], python_bin: Path) -> tuple[list[str], float]:
    """(lerobot-train command, wall time it starts from)."""
    train_dir = run / TRAIN_DIR
    trainer = str(python_bin / "lerobot-train")
    last = _last_checkpoint(train_dir)
    if last is None:
        if train_dir.exists():
            raise SystemExit(f"{train_dir} exists but holds no checkpoint yet: move it away to start afresh")
        if not lerobot_args:
            raise SystemExit(f"nothing to resume in {run}: give lerobot-train's arguments after --")
        return [trainer, *lerobot_args, f"--output_dir={train_dir}", f"--steps={STEPS}"], 0.0
    if lerobot_args:
        raise SystemExit(f"{run} already has checkpoints: it resumes with the arguments it started with "
                         f"(lerobot-train's train_config.json); drop the arguments after --")
    state = _load(run)
    if last not in state["checkpoints"] and state["sessions"]:
        # the latest session was ended before it could record its last checkpoint (killed): do it now
        latest = state["sessions"][-1]
        started = time.mktime(time.strptime(latest["started"], TIME_FORMAT))
        if _record_checkpoints(run, state, float(latest["from_wall_s"]), started):
            _save(run, state)
    record = state["checkpoints"].get(last)
    if record is None:
        raise SystemExit(f"{BUDGET_FILE} has no wall time for checkpoint {last}; was it made by this runner?")
    config = train_dir / "checkpoints" / last / "pretrained_model" / "train_config.json"
    return [trainer, f"--config_path={config}", "--resume=true"], float(record["wall_s"])


def run(run_dir: Path, budget_s: float, lerobot_args: list[str], python_bin: Path) -> int:
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd, offset = command(run_dir, lerobot_args, python_bin)
    if offset >= budget_s:
        print(f"{run_dir}: the latest checkpoint is already at {offset:.0f} s of {budget_s:.0f} s; nothing to do")
        return 0
    state = _load(run_dir)
    session = {"started": time.strftime(TIME_FORMAT), "from_wall_s": offset, "command": cmd}
    state["sessions"].append(session)
    _save(run_dir, state)
    env = {**os.environ, **OFFLINE_ENV, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
           "MKL_NUM_THREADS": os.environ.get("MKL_NUM_THREADS", "1"), "PYTHONPATH": ""}
    start = time.time()
    with open(run_dir / LOG_FILE, "a") as log:
        log.write(f"\n=== {session['started']} {' '.join(cmd)}\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        stopped_by_budget = False
        try:
            while proc.poll() is None:
                time.sleep(POLL_S)
                if _record_checkpoints(run_dir, state, offset, start):
                    _save(run_dir, state)
                if offset + time.time() - start >= budget_s:
                    stopped_by_budget = True
                    _stop(proc)
                    break
        except KeyboardInterrupt:
            _stop(proc)
            raise
        finally:
            # A checkpoint can land between the last poll and the stop: it is recorded too, at the time
            # it was written (so past the budget, and never the one ``checkpoint_within`` picks for it).
            _record_checkpoints(run_dir, state, offset, start)
    session.update({"ended": time.strftime(TIME_FORMAT), "seconds": round(time.time() - start, 1),
                    "returncode": proc.returncode, "stopped_by_budget": stopped_by_budget})
    _save(run_dir, state)
    return 0 if stopped_by_budget else int(proc.returncode or 0)


def _stop(proc: subprocess.Popen) -> None:
    # SIGTERM, not SIGINT: a job started in the background by a non-interactive shell ignores SIGINT, and
    # so does the Python inside it. What lerobot-train did after its last checkpoint is lost either way.
    os.killpg(proc.pid, signal.SIGTERM)    # lerobot-train's own process group (start_new_session)
    try:
        proc.wait(STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    lerobot_args = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(prog="python -m slim_envs.policies.lerobot.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="the run folder (lerobot-train's output goes to RUN/train)")
    parser.add_argument("--budget-s", type=float, required=True, help="wall-time budget of the whole run, seconds")
    parser.add_argument("--venv", type=Path, default=None, help="the LeRobot virtualenv (default: slim_envs.policies.lerobot.venv's)")
    args = parser.parse_args(own)
    if args.budget_s <= 0:
        parser.error(f"--budget-s must be positive, got {args.budget_s:g}")
    # Stopping the runner (kill, the end of a session) stops lerobot-train with it, recording what it saved.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    return run(args.run, args.budget_s, lerobot_args, (args.venv or venv_path()) / "bin")


if __name__ == "__main__":
    sys.exit(main())
