"""`slim-envs demos info`: counts, lengths, sizes on disk and action statistics; writes DIR/stats.json.

stats.json's "action" and "proprio" entries have the policy's normaliser format ({"low", "high",
"percentiles"}: the 1st/99th percentiles per dimension over every step of every demo, numpy's default
linear interpolation), so ``slim_policy.normalize.NormStats.from_dict`` reads the file as it is; "mean",
"std", "min" and "max" ride along for people.

A file that cannot be read as a demo file (not HDF5, truncated, a missing group, dataset or attribute,
arrays of the wrong shape, NaN or infinity in its actions or proprio) is named with the reason, as
``demos verify`` names it, and left out of the statistics; stats.json is written from the readable files
only, never with a NaN, and not at all when no file is readable.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.check import demo_files, open_demo_file
from slim_envs.demos.frames import codec_of
from slim_envs.demos.staging import is_kept
from slim_envs.evaluation.runner import load_episodes
from slim_envs.spec import ACTION_DIM, PROPRIO_DIM

PERCENTILES = (1.0, 99.0)
STATS_FILE = "stats.json"


def _array_stats(data: np.ndarray) -> dict:
    low, high = np.percentile(data.astype(np.float64), PERCENTILES, axis=0)
    return {"low": low.tolist(), "high": high.tolist(), "percentiles": list(PERCENTILES),
            "mean": data.mean(0).tolist(), "std": data.std(0).tolist(),
            "min": data.min(0).tolist(), "max": data.max(0).tolist()}


class BrokenDemoFile(ValueError):
    """A demo file whose contents info cannot use; the message says why."""


def collect(directory: str) -> dict:
    root = Path(directory)
    files, broken, actions, proprio = {}, {}, [], []
    for path in demo_files(root):
        try:
            entry, file_actions, file_proprio = _read_file(root, path)
        except BrokenDemoFile as exc:
            broken[path.name] = str(exc)
            continue
        files[path.name] = entry
        actions += file_actions
        proprio += file_proprio
    if not sum(len(a) for a in actions):
        reasons = "; ".join(f"{name}: {why}" for name, why in broken.items()) or "no demos in any file"
        raise ValueError(f"no readable demo in {root} ({reasons}); `slim-envs demos verify {root}` checks each file")
    all_actions, all_proprio = np.concatenate(actions), np.concatenate(proprio)
    return {"files": files, "broken": broken, "demos": sum(f["demos"] for f in files.values()),
            "steps": int(len(all_actions)), "bytes": sum(f["bytes"] for f in files.values()),
            "action": _array_stats(all_actions), "proprio": _array_stats(all_proprio)}


def _read_file(root: Path, path: Path) -> tuple[dict, list[np.ndarray], list[np.ndarray]]:
    """(the file's table entry, its demos' actions, their proprio), or BrokenDemoFile saying why not."""
    try:
        f = open_demo_file(path)
    except ValueError as exc:
        raise BrokenDemoFile(str(exc).split(": ", 1)[-1]) from None
    try:
        with f:
            if "data" not in f:
                raise BrokenDemoFile("missing group 'data'")
            data = f["data"]
            names = layout.sorted_demo_names(data.keys())
            actions, proprio = [], []
            for n in names:
                actions.append(_finite(data[n]["actions"][()], f"{n}/actions", ACTION_DIM))
                proprio.append(_finite(data[n]["obs/proprio"][()], f"{n}/obs/proprio", PROPRIO_DIM))
            env_kwargs = json.loads(data.attrs["env_args"])["env_kwargs"]
            task, condition, image_size = env_kwargs["task"], env_kwargs["condition"], env_kwargs["image_size"]
            rerendered = "rerendered_from" in json.loads(data.attrs["env_args"])
            codec = codec_of(data[names[0]]) if names else "-"
    except BrokenDemoFile:
        raise
    except KeyError as exc:   # h5py and JSON both say which name is missing
        raise BrokenDemoFile(f"missing {exc.args[0] if exc.args else 'an entry'}") from None
    except (OSError, ValueError, TypeError, IndexError) as exc:
        raise BrokenDemoFile(f"unreadable ({type(exc).__name__}: {exc})") from None
    lengths = [len(a) for a in actions]
    size = path.stat().st_size
    # Each demo's steps and a digest of its actions and proprio: a regenerated set can then be compared
    # demo by demo (`demos info --compare`), not only by its totals.
    digests = {n: [len(a), hashlib.sha256(np.ascontiguousarray(a, "<f8").tobytes()
                                          + np.ascontiguousarray(p, "<f8").tobytes()).hexdigest()[:16]]
               for n, a, p in zip(names, actions, proprio)}
    entry = {
        "task": task, "condition": condition, "image_size": image_size, "image_codec": codec,
        "demos": len(names), "steps": int(sum(lengths)),
        "length": {"min": int(min(lengths)), "median": float(np.median(lengths)), "max": int(max(lengths))}
        if lengths else None,
        "bytes": size, "bytes_per_demo": size // max(1, len(names)), "bytes_per_step": size // max(1, sum(lengths)),
        "expert": None if rerendered else _attempts(root, path),
        "demo_digests": digests,
    }
    return entry, actions, proprio


def _finite(arr: np.ndarray, where: str, dim: int) -> np.ndarray:
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise BrokenDemoFile(f"{where} has shape {arr.shape}, expected (T, {dim})")
    if not np.all(np.isfinite(arr)):
        raise BrokenDemoFile(f"{where} holds NaN or infinity")
    return arr


def _attempts(root: Path, path: Path) -> dict | None:
    """Expert success over the candidates tried for this file (from the generation's attempts log)."""
    log = root / "attempts" / (path.name[: -len(layout.SUFFIX)] + ".jsonl")
    records = load_episodes(log) if log.exists() else []
    if not records:
        return None
    kept = sum(is_kept(r) for r in records)
    return {"attempts": len(records), "kept": kept, "success_rate": kept / len(records)}


def write_stats(directory: str, info: dict) -> Path:
    path = Path(directory) / STATS_FILE
    stats = {"action": info["action"], "proprio": info["proprio"], "demos": info["demos"], "steps": info["steps"],
             "files": sorted(info["files"]),
             "demo_digests": {name: f["demo_digests"] for name, f in sorted(info["files"].items())}}
    # allow_nan=False: a NaN would be written as a bare NaN token, which is not JSON and poisons a normaliser.
    text = json.dumps(stats, indent=1, allow_nan=False)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(text + "\n")
    os.replace(tmp, path)
    return path


def text(info: dict) -> str:
    lines = ["| file | demos | steps | length min/median/max | images | size | per demo | per step | expert success |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, f in info["files"].items():
        ln = f["length"]
        if ln is None:
            lines.append(f"| {name} | 0 | 0 | - | - | {_size(f['bytes'])} | - | - | - |")
            continue
        expert = f"{100 * f['expert']['success_rate']:.0f}% of {f['expert']['attempts']}" if f["expert"] else "-"
        lines.append(f"| {name} | {f['demos']} | {f['steps']} | {ln['min']}/{ln['median']:g}/{ln['max']} | "
                     f"{f['image_size']} px {f['image_codec']} | {_size(f['bytes'])} | {_size(f['bytes_per_demo'])} | "
                     f"{_size(f['bytes_per_step'])} | {expert} |")
    for name, why in info.get("broken", {}).items():
        lines.append(f"| {name} | left out: {why} | | | | | | | |")
    lines.append(f"\ntotal: {info['demos']} demos, {info['steps']} steps, {_size(info['bytes'])}"
                 + (f"; {len(info['broken'])} file(s) left out (see `slim-envs demos verify`)" if info.get("broken") else ""))
    a = info["action"]
    lines.append("action percentiles (p1 .. p99) per dimension:")
    names = ("dx", "dy", "dz", "rx", "ry", "rz", "grip")
    for k, name in enumerate(names):
        lines.append(f"  {name:4s} {a['low'][k]:+.3f} .. {a['high'][k]:+.3f}   mean {a['mean'][k]:+.3f} std {a['std'][k]:.3f}")
    return "\n".join(lines)


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return str(n)


def compare(info: dict, other_stats: str) -> str:
    """Which demos of this directory differ from those recorded in another stats.json (steps, digest)."""
    try:
        other = json.loads(Path(other_stats).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{other_stats} is not a stats.json (not JSON: {exc})") from None
    if "demo_digests" not in other:
        raise ValueError(f"{other_stats} records no per-demo digests (written by an older `demos info`)")
    lines, same, total = [], 0, 0
    for name in sorted(set(info["files"]) | set(other["demo_digests"])):
        mine = info["files"].get(name, {}).get("demo_digests", {})
        theirs = other["demo_digests"].get(name, {})
        for demo in layout.sorted_demo_names(set(mine) | set(theirs)):
            total += 1
            a, b = mine.get(demo), theirs.get(demo)
            if a == b:
                same += 1
                continue
            steps = lambda d: "absent" if d is None else f"{d[0]} steps"
            lines.append(f"  {name} {demo}: here {steps(a)}, there {steps(b)}"
                         + ("" if a is None or b is None or a[0] != b[0] else " (same length, other values)"))
    head = f"{same} of {total} demos identical to {other_stats}"
    return "\n".join([head + (":" if lines else "")] + lines)
