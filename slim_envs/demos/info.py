"""`slim-envs demos info`: counts, lengths, sizes on disk and action statistics; writes DIR/stats.json.

stats.json's "action" and "proprio" entries have the policy's normaliser format ({"low", "high",
"percentiles"}: the 1st/99th percentiles per dimension over every step of every demo, numpy's default
linear interpolation), so ``slim_policy.normalize.NormStats.from_dict`` reads the file as it is; "mean",
"std", "min" and "max" ride along for people.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slim_envs.demos import layout
from slim_envs.demos.check import demo_files, open_demo_file
from slim_envs.demos.frames import codec_of
from slim_envs.demos.staging import is_kept
from slim_envs.evaluation.runner import write_json_atomic, load_episodes

PERCENTILES = (1.0, 99.0)
STATS_FILE = "stats.json"


def _array_stats(data: np.ndarray) -> dict:
    low, high = np.percentile(data.astype(np.float64), PERCENTILES, axis=0)
    return {"low": low.tolist(), "high": high.tolist(), "percentiles": list(PERCENTILES),
            "mean": data.mean(0).tolist(), "std": data.std(0).tolist(),
            "min": data.min(0).tolist(), "max": data.max(0).tolist()}


def collect(directory: str) -> dict:
    root = Path(directory)
    files, actions, proprio = {}, [], []
    for path in demo_files(root):
        with open_demo_file(path) as f:
            data = f["data"]
            names = layout.sorted_demo_names(data.keys())
            lengths = [int(data[n]["actions"].shape[0]) for n in names]
            for n in names:
                actions.append(data[n]["actions"][()])
                proprio.append(data[n]["obs/proprio"][()])
            env_args = json.loads(data.attrs["env_args"])
            codec = codec_of(data[names[0]]) if names else "-"
        size = path.stat().st_size
        files[path.name] = {
            "task": env_args["env_kwargs"]["task"], "condition": env_args["env_kwargs"]["condition"],
            "image_size": env_args["env_kwargs"]["image_size"], "image_codec": codec, "demos": len(names), "steps": int(sum(lengths)),
            "length": {"min": int(min(lengths)), "median": float(np.median(lengths)), "max": int(max(lengths))}
            if lengths else None,
            "bytes": size, "bytes_per_demo": size // max(1, len(names)), "bytes_per_step": size // max(1, sum(lengths)),
            "expert": None if "rerendered_from" in env_args else _attempts(root, path),
        }
    all_actions, all_proprio = np.concatenate(actions), np.concatenate(proprio)
    return {"files": files, "demos": sum(f["demos"] for f in files.values()), "steps": int(len(all_actions)),
            "bytes": sum(f["bytes"] for f in files.values()),
            "action": _array_stats(all_actions), "proprio": _array_stats(all_proprio)}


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
             "files": sorted(info["files"])}
    write_json_atomic(path, stats)
    return path


def text(info: dict) -> str:
    lines = ["| file | demos | steps | length min/median/max | images | size | per demo | per step | expert success |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, f in info["files"].items():
        ln = f["length"]
        expert = f"{100 * f['expert']['success_rate']:.0f}% of {f['expert']['attempts']}" if f["expert"] else "-"
        lines.append(f"| {name} | {f['demos']} | {f['steps']} | {ln['min']}/{ln['median']:g}/{ln['max']} | "
                     f"{f['image_size']} px {f['image_codec']} | {_size(f['bytes'])} | {_size(f['bytes_per_demo'])} | "
                     f"{_size(f['bytes_per_step'])} | {expert} |")
    lines.append(f"\ntotal: {info['demos']} demos, {info['steps']} steps, {_size(info['bytes'])}")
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
