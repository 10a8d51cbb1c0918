"""A committed SLIM entry's episodes re-run bit for bit on this CPU, whichever x86-64 CPU it is.

torch picks its CPU kernels by CPU at run time; slim_policy.cpu_kernels pins them to AVX2 when the package
is imported. slim-cpu-kp-swa's test episodes were recorded on an AVX2-only AMD EPYC; re-run on an AVX-512
one without the pin they ended in other states. Here the policy runs in a fresh process (so the pin is in
place before torch runs anything, as in `slim-envs eval`) and one recorded episode must end in the state
its record names.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from test_cross_cpu import _cpu_flags     # /proc/cpuinfo's flags (empty where it is missing)

REPO = Path(__file__).resolve().parents[1]
ENTRY = REPO / "leaderboard" / "submissions" / "slim-cpu-kp-swa"
CASE = ("carrot_in_bowl", "distractor", 5)      # its shortest recorded episode (150 steps, a success)

RERUN = """
import json, sys
from slim_envs.env import make
from slim_envs.evaluation.episode import EpisodeKey, run_episode
from slim_envs.policies.spec import load_policy
task, condition, trial, spec = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
env = make(task, condition, trial, render_mode="fast", split="test")
policy = load_policy(spec)
record = run_episode(env, policy, EpisodeKey(task, condition, trial), replan=4, policy_timeout_s=None)
print(json.dumps({k: record[k] for k in ("steps", "score", "final_state_digest")}
                 | {"kernels": policy.metadata()["cpu_kernels"]}))
"""


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA", "SLIM_NATIVE_CPU_KERNELS")}
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env | extra


@pytest.mark.skipif("avx2" not in _cpu_flags(), reason="needs an AVX2 x86-64 CPU")
def test_a_committed_slim_episode_replays_its_policy_bit_for_bit():
    results = json.loads((ENTRY / "results.json").read_text())
    spec = results["policy"]["spec"]
    recorded = next(e for e in results["per_episode"] if (e["task"], e["condition"], e["trial"]) == CASE)
    proc = subprocess.run([sys.executable, "-c", RERUN, *map(str, CASE), spec], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["kernels"]["aten"] == "AVX2" and got["kernels"]["MKL_ENABLE_INSTRUCTIONS"] == "AVX2"
    assert (got["steps"], got["score"]) == (recorded["steps"], recorded["score"])
    assert got["final_state_digest"] == recorded["final_state_digest"]


def test_the_pin_keeps_a_set_variable_and_can_be_turned_off():
    probe = ("import os, slim_policy, torch; print(torch.backends.cpu.get_cpu_capability(), "
             "os.environ.get('ATEN_CPU_CAPABILITY'), os.environ.get('MKL_ENABLE_INSTRUCTIONS'))")
    run = lambda **extra: subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=_env(**extra),
                                         capture_output=True, text=True, timeout=120).stdout.split()
    if "avx2" in _cpu_flags():
        assert run() == ["AVX2", "avx2", "AVX2"]
    assert run(ATEN_CPU_CAPABILITY="default")[:2] == ["DEFAULT", "default"]      # set by the user: kept
    native = run(SLIM_NATIVE_CPU_KERNELS="1")
    assert native[1:] == ["None", "None"]
