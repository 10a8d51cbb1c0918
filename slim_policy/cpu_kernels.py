"""The same bits on every x86-64 CPU: torch's CPU kernels pinned to AVX2 before torch first runs an op.

torch chooses its CPU code at run time, by CPU: ATen's vectorised kernels (``ATEN_CPU_CAPABILITY``), MKL's
matrix products (``MKL_ENABLE_INSTRUCTIONS``) and oneDNN's convolutions (``ONEDNN_MAX_CPU_ISA``). On an
AVX-512 machine each takes another path than on an AVX2 one, and a policy's actions, so its episodes,
come out other bits: slim-cpu-kp-swa's test episodes, recorded on an AVX2-only AMD EPYC, re-ran on an
AVX-512 one (Zen 5) with other final states, and bit for bit once all three were pinned (two of them
alone did not do it). The machines this benchmark runs on change from session to session, so the SLIM
package pins all three to AVX2, which every x86-64 CPU of the last ten years has, as soon as it is
imported. A variable already set is left as it is. Measured on the AVX-512 machine (one thread, beside an
eval job): a Stage-2 step of the cpu preset 1.12 s pinned against 1.02 s native (about 10% slower).

``SLIM_NATIVE_CPU_KERNELS=1`` leaves torch its own choice: faster on AVX-512, other bits there.
"""
from __future__ import annotations

import os
import platform

PINNED = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
OPT_OUT = "SLIM_NATIVE_CPU_KERNELS"


def pin() -> dict[str, str]:
    """Set the pinned variables that are not set yet (x86-64 only); returns what was set. torch reads them
    when it first dispatches an op, so this works until then, even after ``import torch``."""
    if os.environ.get(OPT_OUT) == "1" or platform.machine().lower() not in ("x86_64", "amd64"):
        return {}
    done = {}
    for name, value in PINNED.items():
        if name not in os.environ:
            os.environ[name] = value
            done[name] = value
    return done


def describe() -> dict[str, str | None]:
    """What this process runs: ATen's capability as torch reports it, and the three variables."""
    import torch

    return {"aten": torch.backends.cpu.get_cpu_capability(), **{k: os.environ.get(k) for k in PINNED},
            OPT_OUT: os.environ.get(OPT_OUT)}
