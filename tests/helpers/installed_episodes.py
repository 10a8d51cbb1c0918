"""Run inside a virtualenv where slim-bench was installed from its wheel (tests/test_wheel_install.py):
the package is the installed one, its assets and references come from inside it, an expert episode of every
task scores 1 under nominal and the distractor condition (the scenes read the meshes and textures; the eval
of the wheel test renders them), no
learning-stack module is imported, and the missing [policy] extra is named. Prints one JSON line."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import slim_envs
from slim_envs import locations
from slim_envs.assets_gen.manifest import build_manifest, read_manifest
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.extras import MissingExtra
from slim_envs.policies.spec import load_policy

CONDITIONS = ("nominal", "distractor")
LEARNING_STACK = ("torch", "ray", "transformers", "sentence_transformers", "pyarrow")


def main(checkout: str) -> int:
    package = Path(slim_envs.__file__).resolve().parent
    assert "site-packages" in package.parts and not package.is_relative_to(Path(checkout).resolve()), package
    assert locations.checkout_root() is None
    assets = locations.assets_dir()
    assert assets == package / "assets", assets
    assert read_manifest(assets) == build_manifest(assets), "the installed assets differ from their manifest"
    assert locations.references_dir() == package / "references"
    scores = {}
    for task in slim_envs.TASKS:
        for condition in CONDITIONS:
            env = slim_envs.make(task, condition, 0, render=False)
            record = run_episode(env, load_policy("expert"), EpisodeKey(task, condition, 0), policy_timeout_s=None)
            env.close()
            assert record["error"] is None, record["error"]
            scores[f"{task}/{condition}"] = record["score"]
    imported = sorted(m for m in sys.modules if m.split(".")[0] in LEARNING_STACK)
    try:
        import slim_policy  # noqa: F401
        policy_message = None
    except MissingExtra as exc:
        policy_message = str(exc)
    print(json.dumps({"scores": scores, "imported": imported, "policy_message": policy_message}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
