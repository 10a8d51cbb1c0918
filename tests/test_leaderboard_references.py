"""The reference entries committed under leaderboard/submissions/ pass the same validation as any
submission, and the trained SLIM-tiny entry ships the weights it was scored with."""
from __future__ import annotations

import hashlib
import json

from slim_envs.leaderboard.references import reference_dirs
from slim_envs.leaderboard.validate import load_results, validate_results


def test_every_committed_reference_validates_as_a_complete_entry():
    names = {d.name for d in reference_dirs()}
    assert {"expert", "random", "noop", "slim-tiny"} <= names
    for folder in reference_dirs():
        results, results_dir = load_results(str(folder))
        sub = validate_results(results, results_dir)   # raises SubmissionError listing every problem
        assert len(results["per_episode"]) == 200, folder.name
        assert all(ep.get("actions_path") for ep in results["per_episode"]), folder.name   # verifiable
        assert sub is not None


def test_slim_tiny_reference_ships_the_weights_it_was_scored_with():
    [folder] = [d for d in reference_dirs() if d.name == "slim-tiny"]
    policy = json.loads((folder / "results.json").read_text())["policy"]
    weights = folder / "checkpoint" / "model.safetensors"
    assert policy["name"] == "slim" and policy["preset"] == "tiny" and policy["uses_privileged"] is False
    assert hashlib.sha256(weights.read_bytes()).hexdigest() == policy["weights_sha256"]
    assert (folder / "checkpoint" / "config.json").is_file() and (folder / "checkpoint" / "norm_stats.json").is_file()
