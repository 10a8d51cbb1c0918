"""Versions and hashes a demo records about the simulator that produced it.

The benchmark's source digest is deliberately left out: other files of the package change for reasons
that do not touch the demos, and the digest would make a resumed dataset differ from an uninterrupted
one whenever any file was edited between the two runs. Physics-relevant facts are what is recorded.
"""
from __future__ import annotations

import functools

from slim_envs.evaluation.provenance import package_version, asset_digest


@functools.lru_cache(maxsize=1)
def environment_facts() -> dict:
    return {
        "mujoco_version": package_version("mujoco"),
        "dm_control_version": package_version("dm-control"),
        "numpy_version": package_version("numpy"),
        "package_version": package_version("slim-bench"),
        "assets_sha256": asset_digest(),
    }
