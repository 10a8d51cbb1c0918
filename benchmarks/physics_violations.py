"""Physics sanity over scripted-expert episodes: counts interpenetration, fall-through and PhysicsError.

    MUJOCO_GL=egl python benchmarks/physics_violations.py                       # every task with an expert
    MUJOCO_GL=egl python benchmarks/physics_violations.py --tasks block_stack --trials 30
    MUJOCO_GL=egl python benchmarks/physics_violations.py --condition distractor --json out.json

Each episode is run exactly as ``slim-envs eval --policy expert`` runs it (same seeds, physics only: no
images are rendered, the experts do not read them). After every control step it checks:

- fall-through: a task object over the table whose lowest collision point is more than FALL_THROUGH_TOL
  below the table top (z = 0);
- interpenetration: an active contact involving a task object deeper than PENETRATION_TOL;
- PhysicsError (or any other exception) raised by the environment, which ends the episode.

It prints, per task, the episodes with each kind of violation, the violating steps, the deepest contact
(and the bodies in it) and the lowest object point seen, and the expert's progress. Tasks without an
expert are skipped. A healthy scene reports zero violations; the extremes show how much margin is left.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import mujoco
import numpy as np

from slim_envs.arena import TABLE_CENTER_Y, TABLE_HALF
from slim_envs.env import make
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.experts import ExpertPolicy, expert_class
from slim_envs.tasks import available_tasks

FALL_THROUGH_TOL = 0.005    # m below the table top
PENETRATION_TOL = 0.005     # m of contact depth (resting contacts sink < 1 mm)


class ViolationCounter:
    """Checks one environment's state after each step; accumulates per-episode counts."""

    def __init__(self, env):
        self.env = env
        task, physics = env.task, env.physics
        self.names = list(task.scene.task_objects)
        # Collision points of each object in its own frame, and all its geoms, computed once.
        self.points = {n: task.scene.collision_points(physics, e) for n, e in task.scene.task_objects.items()}
        self.geoms = np.concatenate([task.body_geoms(physics, e) for e in task.scene.task_objects.values()])
        self.reset()

    def reset(self) -> None:
        self.fall_steps = 0
        self.penetration_steps = 0
        self.deepest = 0.0          # m, largest contact depth involving a task object
        self.deepest_pair = ""      # the bodies of that contact
        self.lowest = np.inf        # m, lowest collision point of a task object over the table

    def _over_table(self, xy: np.ndarray) -> bool:
        return abs(xy[0]) < TABLE_HALF[0] and abs(xy[1] - TABLE_CENTER_Y) < TABLE_HALF[1]

    def __call__(self, observation) -> None:
        task, physics = self.env.task, self.env.physics
        fell = False
        for name in self.names:
            pos, quat = task.object_pose(physics, name)
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, quat)
            world = self.points[name] @ rot.reshape(3, 3).T + pos
            low = int(np.argmin(world[:, 2]))
            if self._over_table(world[low, :2]):
                self.lowest = min(self.lowest, float(world[low, 2]))
                fell |= world[low, 2] < -FALL_THROUGH_TOL
        self.fall_steps += int(fell)
        data = physics.data.ptr
        n = data.ncon
        if n:
            involved = np.isin(data.contact.geom1[:n], self.geoms) | np.isin(data.contact.geom2[:n], self.geoms)
            if involved.any():
                i = int(np.flatnonzero(involved)[np.argmin(data.contact.dist[:n][involved])])
                depth = float(-data.contact.dist[i])
                if depth > self.deepest:
                    self.deepest = depth
                    pair = (data.contact.geom1[i], data.contact.geom2[i])
                    self.deepest_pair = " / ".join(self._body(g) for g in pair)
                self.penetration_steps += int(depth > PENETRATION_TOL)

    def _body(self, geom: int) -> str:
        model = self.env.physics.model.ptr
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[geom]) or "world"


def run_task(task: str, condition: str, trials: int) -> dict:
    env = make(task, condition, trial=0, render=False)
    counter = ViolationCounter(env)
    policy = ExpertPolicy()
    rows = []
    for trial in range(trials):
        counter.reset()
        record = run_episode(env, policy, EpisodeKey(task, condition, trial), policy_timeout_s=None,
                             frame_callback=counter)
        rows.append({"trial": trial, "score": record["score"], "steps": record["steps"], "error": record["error"],
                     "physics_error": bool(record["error"] and "PhysicsError" in record["error"]),
                     "fall_steps": counter.fall_steps, "penetration_steps": counter.penetration_steps,
                     "deepest_mm": 1000 * counter.deepest, "deepest_pair": counter.deepest_pair,
                     "lowest_mm": 1000 * counter.lowest if np.isfinite(counter.lowest) else None})
    env.close()
    lowest = [r["lowest_mm"] for r in rows if r["lowest_mm"] is not None]
    return {
        "task": task, "condition": condition, "episodes": trials,
        "progress": 100.0 * float(np.mean([r["score"] for r in rows])),
        "median_steps": float(np.median([r["steps"] for r in rows])),
        "physics_errors": sum(r["physics_error"] for r in rows),
        "other_errors": sum(bool(r["error"]) and not r["physics_error"] for r in rows),
        "fall_through_episodes": sum(r["fall_steps"] > 0 for r in rows),
        "penetration_episodes": sum(r["penetration_steps"] > 0 for r in rows),
        "violating_steps": sum(r["fall_steps"] + r["penetration_steps"] for r in rows),
        "deepest_contact_mm": max(r["deepest_mm"] for r in rows),
        "deepest_pair": max(rows, key=lambda r: r["deepest_mm"])["deepest_pair"],
        "lowest_point_mm": min(lowest) if lowest else None,
        "per_episode": rows,
    }


def _has_expert(task: str) -> bool:
    try:
        expert_class(task)
    except (ImportError, AttributeError, ValueError):
        return False
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default="all", help="comma list or 'all' (every task with an expert)")
    parser.add_argument("--condition", default="nominal")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--json", help="also write the full report (with per-episode rows) here")
    args = parser.parse_args(argv)
    tasks = available_tasks() if args.tasks == "all" else tuple(args.tasks.split(","))
    reports = []
    header = (f"{'task':<16}{'episodes':>9}{'progress':>9}{'med.len':>8}{'PhysErr':>8}{'other':>6}{'fall':>6}"
              f"{'penetr':>7}{'viol.steps':>11}{'deepest mm':>11}{'lowest mm':>10}{'s':>6}  deepest contact")
    print(header)
    for task in tasks:
        if not _has_expert(task):
            print(f"{task:<16}  (no scripted expert: skipped)")
            continue
        start = time.perf_counter()
        r = run_task(task, args.condition, args.trials)
        reports.append(r)
        lowest = f"{r['lowest_point_mm']:.1f}" if r["lowest_point_mm"] is not None else "-"
        print(f"{task:<16}{r['episodes']:>9}{r['progress']:>9.1f}{r['median_steps']:>8.0f}{r['physics_errors']:>8}"
              f"{r['other_errors']:>6}{r['fall_through_episodes']:>6}{r['penetration_episodes']:>7}"
              f"{r['violating_steps']:>11}{r['deepest_contact_mm']:>11.2f}{lowest:>10}"
              f"{time.perf_counter() - start:>6.0f}  {r['deepest_pair']}", flush=True)
    total = sum(r["physics_errors"] + r["fall_through_episodes"] + r["penetration_episodes"] for r in reports)
    print(f"violations (episodes with a PhysicsError, fall-through or penetration > "
          f"{1000 * PENETRATION_TOL:.0f} mm): {total}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"fall_through_tol_m": FALL_THROUGH_TOL, "penetration_tol_m": PENETRATION_TOL,
                       "reports": reports}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
