"""Prints, as JSON, the scripted expert's episode digests for every task (trial 0; nominal, and the
distractor condition for one task, whose placement code runs too). Run as a subprocess by
tests/test_cross_cpu.py under different BLAS core types and numpy CPU-feature settings."""
from __future__ import annotations

import json
import sys

import slim_envs
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.policies.spec import load_policy

CASES = [(task, "nominal") for task in slim_envs.TASKS] + [("carrot_in_bowl", "distractor")]


def main() -> int:
    out = {}
    for task, condition in CASES:
        env = slim_envs.make(task, condition, render=False)
        record = run_episode(env, load_policy("expert"), EpisodeKey(task, condition, 0), policy_timeout_s=None)
        out[f"{task}/{condition}"] = [record["layout_digest"], record["final_state_digest"], record["steps"],
                                      record["score"]]
        env.close()
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
