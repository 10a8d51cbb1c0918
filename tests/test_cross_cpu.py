"""Same seed, same bits on every CPU: episodes do not depend on which BLAS kernels or SIMD code paths
numpy picks on this machine.

OpenBLAS chooses its kernels by CPU at run time; ``OPENBLAS_CORETYPE`` forces another CPU's choice, and
``NPY_DISABLE_CPU_FEATURES`` turns off numpy's dispatched SIMD code. Each setting runs the expert's
episodes of every task in a fresh process and must give digests identical to the plain run's.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
import subprocess
import sys
from pathlib import Path

from slim_envs.evaluation.provenance import machine_fingerprint

HELPER = Path(__file__).parent / "helpers" / "episode_digests.py"
# Core types and the CPU flags their kernels need (a type this CPU cannot execute is skipped).
# Three of them run (oldest first), beside the plain run and the one without numpy's dispatched SIMD.
CORE_TYPES = {"Prescott": {"sse3"}, "Sandybridge": {"avx"}, "SkylakeX": {"avx512f", "avx512bw"},
              "Zen": {"avx2", "fma"}, "Haswell": {"avx2", "fma"}}


def _cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _digests(extra_env: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    env.update(extra_env)
    env.setdefault("MUJOCO_GL", "egl")
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, str(HELPER)], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{extra_env}: {proc.stderr[-2000:]}"
    return json.loads(proc.stdout)


def test_digests_are_identical_across_blas_kernels_and_numpy_cpu_features():
    flags = _cpu_flags()
    settings = [{}]
    settings += [{"OPENBLAS_CORETYPE": name} for name, need in CORE_TYPES.items() if need <= flags][:3]
    features = machine_fingerprint()["numpy_simd_found"]   # numpy's dispatched SIMD levels on this CPU
    if features:
        settings.append({"NPY_DISABLE_CPU_FEATURES": " ".join(features)})
    assert len(settings) >= 5, f"too few settings to compare on this CPU: {settings}"
    with ThreadPoolExecutor(2) as pool:   # one process per core
        results = list(pool.map(_digests, settings))
    reference = results[0]
    assert all(score == 1.0 for *_, score in reference.values()), reference
    for setting, result in zip(settings[1:], results[1:]):
        differ = [case for case in reference if result.get(case) != reference[case]]
        assert not differ, f"{setting} changed the episodes of {differ}"
