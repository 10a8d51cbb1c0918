"""EpisodeSeeds (``protocol.episode_seeds``): every seed of an episode in one place, equal to the documented
derivation and to the seeds and layouts of the committed reference episodes (so moving the derivation
changed no episode)."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from slim_envs import protocol
from slim_envs.env import make
from slim_envs.protocol import episode_seeds

EXPERT = Path(__file__).resolve().parents[1] / "leaderboard" / "submissions" / "expert" / "results.json"


def documented(namespace: str, *parts) -> int:
    """The hash of protocol.py's docstring, written out again (not via stable_seed)."""
    text = "slim-bench/v1/" + "/".join([namespace, *map(str, parts)])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


@pytest.fixture(scope="module")
def expert_episodes() -> list[dict]:
    return json.loads(EXPERT.read_text())["per_episode"]


def test_seeds_equal_the_committed_reference_episodes(expert_episodes):
    assert len(expert_episodes) == len(protocol.TASKS) * len(protocol.CONDITIONS) * protocol.TRIALS_PER_CELL
    for rec in expert_episodes:
        seeds = episode_seeds(rec["task"], rec["trial"], rec["condition"])
        assert seeds.record() == {k: rec[k] for k in ("seed", "perturbation_seed", "policy_seed")}, rec["task"]


@pytest.mark.parametrize("split, prefix", [("test", ""), ("val", "val-"), ("demo", "demo-")])
def test_every_stream_follows_the_documented_derivation(split, prefix):
    for task in protocol.TASKS:
        for trial in (0, 7):
            for condition in protocol.CONDITIONS:
                s = episode_seeds(task, trial, condition, split)
                assert s.layout == documented(prefix + "layout", task, trial)
                assert s.perturbation == documented(prefix + "perturbation", task, trial, condition)
                assert s.policy == documented(prefix + "policy", task, trial, condition)
                assert s.scene == documented("scene", task, condition)


def test_the_named_seed_functions_are_episode_seeds():
    s = episode_seeds("plate_stack", 3, "lighting", "demo")
    assert protocol.layout_seed("plate_stack", 3, demo=True) == s.layout
    assert protocol.perturbation_seed("plate_stack", 3, "lighting", demo=True) == s.perturbation
    assert protocol.policy_seed("plate_stack", 3, "lighting", demo=True) == s.policy
    v = episode_seeds("plate_stack", 3, "lighting", "val")
    assert protocol.policy_seed("plate_stack", 3, "lighting", split="val") == v.policy


def test_bad_seeds_are_refused():
    with pytest.raises(ValueError, match="unknown seed stream 'train'"):
        episode_seeds("carrot_in_bowl", 0, "nominal", "train")
    with pytest.raises(ValueError, match="trial must be an integer"):
        episode_seeds("carrot_in_bowl", 0.0)


def test_fresh_envs_lay_out_trial_0_as_recorded(expert_episodes):
    recorded = {r["task"]: r for r in expert_episodes if r["trial"] == 0 and r["condition"] == "nominal"}
    for task in protocol.TASKS:
        env = make(task, "nominal", 0, render=False)
        try:
            env.reset()
            assert env.episode.seeds.record() == {k: recorded[task][k] for k in ("seed", "perturbation_seed", "policy_seed")}
            assert env.episode_summary()["layout_digest"] == recorded[task]["layout_digest"], task
        finally:
            env.close()
