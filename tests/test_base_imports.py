"""The benchmark does not import the learning stack: ``import slim_envs``, a full expert episode (rendered),
the runner and the board load no torch, ray or transformers module, though they are installed here, so a
base install (``pip install slim-bench``, without extras) runs them."""
from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = r"""
import json, sys
import slim_envs
after_import = sorted(sys.modules)
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.evaluation import runner   # noqa: F401
from slim_envs.leaderboard import board, connect   # noqa: F401
from slim_envs.policies.spec import load_policy
env = slim_envs.make("carrot_in_bowl", "nominal", 0)
record = run_episode(env, load_policy("expert"), EpisodeKey("carrot_in_bowl", "nominal", 0), policy_timeout_s=None)
env.close()
heavy = ("torch", "ray", "transformers", "sentence_transformers", "pyarrow", "slim_policy")
print(json.dumps({"score": record["score"], "mujoco_on_import": "mujoco" in after_import,
                  "heavy": sorted(m for m in sys.modules if m.split(".")[0] in heavy)}))
"""


def test_import_and_an_episode_load_no_learning_stack():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.splitlines()[-1])
    assert report["score"] == 1.0
    assert report["heavy"] == []
    assert not report["mujoco_on_import"]   # `import slim_envs` stays cheap
