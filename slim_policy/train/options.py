"""What a training run is: its options, the configs they resolve to, and the identity a resume must match.

``overrides`` are ``key=value`` strings on the model config (``vision.image_size=32``) or, with the prefix
``train.``, on the training config (``train.stage1.warmup_steps=10``). Values are parsed as the field's
type; the resolved configs (not the strings) are what the run records and what a checkpoint stores.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slim_policy.config import SlimConfig, config_from_dict, config_to_dict, get_config
from slim_policy.train.config import TrainConfig, get_train_config, train_config_identity

RUN_FILE = "run.json"
RUN_FORMAT = "slim-train-run/1"
TRAIN_PREFIX = "train."


@dataclass(frozen=True)
class TrainOptions:
    stage: int
    config: str
    data: str
    out: str
    init: str | None = None           # checkpoint (or run dir) to start from; Stage 2 without it = ablation
    steps: int | None = None          # total optimiser steps; or
    epochs: float | None = None       # passes over the training windows (default: the preset's per stage)
    batch_size: int | None = None     # global batch (default: the preset's)
    seed: int = 0
    workers: int = 0                  # DataLoader worker processes (do not change the trajectory)
    ema: bool = True                  # Stage 1: EMA target encoder; False = the collapse ablation
    overrides: tuple[str, ...] = ()
    device: str | None = None         # cpu | cuda (default: cuda when available)
    keep: int = 3                     # checkpoints kept (newest)
    keep_every: int | None = None     # ... and every checkpoint at a multiple of this many steps
    lang_cache: str | None = None     # on-disk language-embedding cache dir
    language_path: str | None = None  # local T5-small dir for the paper preset
    plots: bool = True                # write loss.png / diagnostics.png (at the end and every few minutes)
    frame_cache: bool | None = None   # views decoded and resized once, kept in RAM (rounds to grey levels);
                                      # None: the training preset's default (TrainConfig.frame_cache)
    vision_weights: str | None = None # DINOv2 state dict for the ViT encoder at the start (slim_policy.vision_weights)
    val_every: int | None = None      # evaluate on the val split every this many steps (and at the end)
    val_trials: int = 1               # val trials per task (nominal condition)
    val_tasks: tuple[str, ...] | None = None   # default: every task of the protocol
    resume_from: str | None = None    # a snapshot (slim_policy.train.snapshot) that seeds an --out without checkpoints
    data_changed: str | None = None   # why the run goes on over data that differs from the data it recorded
                                      # (regenerated demos with other windows): recorded in run.json
    stop_at: int | None = None        # end this working stretch after this step, with a checkpoint; the schedule
                                      # stays --steps/--epochs long (not part of the identity: a later stretch
                                      # resumes with another value or none)

    def __post_init__(self) -> None:
        if self.stage not in (1, 2):
            raise ValueError(f"--stage must be 1 or 2, got {self.stage}")
        if self.steps is not None and self.epochs is not None:
            raise ValueError("give --steps or --epochs, not both")
        if (self.steps is not None and self.steps < 1) or (self.epochs is not None and self.epochs <= 0):
            raise ValueError("--steps must be >= 1 and --epochs > 0")
        if self.stage == 2 and not self.ema:
            raise ValueError("--no-ema applies to Stage 1 only (Stage 2 has no EMA target)")
        if self.vision_weights and self.init:
            raise ValueError("give --vision-weights or --init, not both (--init already holds an encoder)")
        if self.keep_every is not None and self.keep_every < 1:
            raise ValueError("--keep-every must be >= 1")
        if self.stop_at is not None and self.stop_at < 1:
            raise ValueError("--stop-at must be >= 1")
        if (self.val_every is not None and self.val_every < 1) or self.val_trials < 1:
            raise ValueError("--val-every and --val-trials must be >= 1")


def _parse_value(current: Any, text: str, key: str) -> Any:
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"override {key}: expected true/false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, (int, float, str)):
        try:
            return type(current)(text)
        except ValueError:
            raise ValueError(f"override {key}: expected {type(current).__name__}, got {text!r}") from None
    if isinstance(current, tuple):
        return tuple(_parse_value(c, t.strip(), key) for c, t in zip(current, text.split(","), strict=True))
    raise ValueError(f"override {key}: field of type {type(current).__name__} cannot be set")


def _nested_hint(obj: Any, path: list[str], key: str) -> str:
    """' (did you mean vision.encoder.width?)' when a group of ``obj`` has the field ``path[0]``: the fields
    of one vision kind live in its block (``vision.width`` of the flat config is ``vision.encoder.width``)."""
    parts = key.split(".")
    above = parts[:len(parts) - len(path)]          # the groups already walked to reach ``obj``
    for f in dataclasses.fields(obj):
        group = getattr(obj, f.name)
        if dataclasses.is_dataclass(group) and path[0] in {g.name for g in dataclasses.fields(group)}:
            return f" (did you mean {'.'.join([*above, f.name, *path])}?)"
    if isinstance(getattr(type(obj), path[0], None), property):
        return f" ({path[0]} follows from the other fields)"
    return ""


def _replace_path(obj: Any, path: list[str], text: str, key: str) -> Any:
    names = {f.name for f in dataclasses.fields(obj)}
    if path[0] not in names or path[0] == "name":
        raise ValueError(f"override {key}: {type(obj).__name__} has no settable field {path[0]!r} "
                         f"(fields: {', '.join(sorted(names - {'name'}))}){_nested_hint(obj, path, key)}")
    current = getattr(obj, path[0])
    if len(path) == 1:
        if dataclasses.is_dataclass(current):
            raise ValueError(f"override {key}: {path[0]} is a group; set one of its fields")
        return dataclasses.replace(obj, **{path[0]: _parse_value(current, text, key)})
    if not dataclasses.is_dataclass(current):
        raise ValueError(f"override {key}: {path[0]} has no fields")
    return dataclasses.replace(obj, **{path[0]: _replace_path(current, path[1:], text, key)})


def resolve_configs(opts: TrainOptions) -> tuple[SlimConfig, TrainConfig]:
    model_cfg, train_cfg = get_config(opts.config), get_train_config(opts.config)
    for item in opts.overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override {item!r} is not key=value")
        if key.startswith(TRAIN_PREFIX):
            train_cfg = _replace_path(train_cfg, key[len(TRAIN_PREFIX):].split("."), value, key)
        else:
            model_cfg = _replace_path(model_cfg, key.split("."), value, key)
    return model_cfg, train_cfg


def frame_cache_on(opts: TrainOptions, train_cfg: TrainConfig) -> bool:
    return train_cfg.frame_cache if opts.frame_cache is None else opts.frame_cache


def identity(opts: TrainOptions, model_cfg: SlimConfig, train_cfg: TrainConfig, batch_size: int,
             total_steps: int, windows: int) -> dict[str, Any]:
    """Everything that decides the trajectory; a re-run of the same command must reproduce it to resume.
    Worker count, device, checkpoint retention and caches are left out: they do not change the result. The
    frame cache does (its frames are rounded to whole grey levels after the resize), so it is recorded, and
    only when on, which keeps runs recorded before it existed resumable."""
    ident = {"stage": opts.stage, "data": str(Path(opts.data).resolve()), "windows": windows,
             "init": str(Path(opts.init).resolve()) if opts.init else None,
             "ablation": "stage2_only" if opts.stage == 2 and not opts.init else (
                 "no_ema" if opts.stage == 1 and not opts.ema else None),
             "ema": opts.stage == 1 and opts.ema, "seed": opts.seed, "batch_size": batch_size,
             "total_steps": total_steps, "model_config": config_to_dict(model_cfg),
             "train_config": train_config_identity(train_cfg)}
    if frame_cache_on(opts, train_cfg):
        ident["frame_cache"] = True
    if opts.vision_weights:           # recorded only when given, like the frame cache
        ident["vision_weights"] = {"path": str(Path(opts.vision_weights).resolve()),
                                   "sha256": file_sha256(opts.vision_weights)}
    return ident


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _current_form(ident: dict[str, Any]) -> dict[str, Any]:
    """A recorded identity with its model config as this code writes it: a run recorded before the vision
    config had one block per kind holds the flat vision dict, which reads back (config_from_dict) as the
    same config, so the run stays resumable. A config that does not read is left as it is (it differs)."""
    if "model_config" not in ident:
        return ident
    try:
        model_config = config_to_dict(config_from_dict(ident["model_config"]))
    except (ValueError, TypeError):
        return ident
    return {**ident, "model_config": json.loads(json.dumps(model_config))}


def _moved_but_same(key: str, recorded: dict[str, Any], extra: dict[str, Any]) -> bool:
    """Whether identity field ``key`` differs only by path: the run resumes on another machine (or from a
    snapshot, slim_policy.train.snapshot) with the same demo files by name, or an --init whose weights have
    the recorded sha256. The window count, which must match too, is an identity field of its own."""
    if key == "data":
        names = [Path(f).name for f in recorded.get("files", [])]
        return bool(names) and names == [Path(f).name for f in extra.get("files", [])]
    if key == "init":
        digest = recorded.get("init_weights_sha256")
        return digest is not None and digest == extra.get("init_weights_sha256")
    return False


# Identity fields that regenerated data may change while the run stays the same run (same schedule, model,
# seed and optimiser): the data's path and its window count. Anything else differing is another run.
DATA_FIELDS = ("data", "windows")


def check_or_write_run(run: Path, ident: dict[str, Any], extra: dict[str, Any], write: bool,
                       data_changed: str | None = None, at_step: int | None = None) -> None:
    """First start: record the run (rank 0). Re-run: the recorded identity must match, field by field.

    ``data_changed`` (a reason) lets a resume go on over data that differs from what the run recorded in its
    path and window count only, e.g. demos regenerated on a fresh machine that came out a few windows
    different: run.json then takes the new data fields and keeps the old ones, the step and the reason in
    ``data_changes``, so the run's record says which steps saw which data."""
    path = run / RUN_FILE
    if path.is_file():
        recorded = json.loads(path.read_text())
        old = _current_form(recorded.get("identity", {}))
        # JSON turns tuples into lists; compare in JSON form.
        new = json.loads(json.dumps(ident))
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k)
                      and not _moved_but_same(k, recorded, extra))
        if diff and data_changed and set(diff) <= set(DATA_FIELDS):
            if write:
                _record_data_change(path, recorded, new, extra, diff, data_changed, at_step)
            return
        if diff:
            hint = (" (if only the data was regenerated and came out different, --data-changed REASON goes on "
                    "over it and records the change)" if set(diff) <= set(DATA_FIELDS) else "")
            raise ValueError(f"{run} holds a different run (differs in: {', '.join(diff)}); resume it with "
                             f"the same command or choose another --out{hint}")
        return
    if write:
        run.mkdir(parents=True, exist_ok=True)
        write_run_record(path, {"format": RUN_FORMAT, "identity": ident, **extra})


def write_run_record(path: Path, payload: dict[str, Any]) -> None:
    """Write run.json whole or not at all (a temporary file renamed over it)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)


def _record_data_change(path: Path, recorded: dict[str, Any], new: dict[str, Any], extra: dict[str, Any],
                        fields: list[str], reason: str, at_step: int | None) -> None:
    change = {"after_step": at_step, "reason": reason,
              "from": {**{k: recorded["identity"].get(k) for k in fields}, "files": recorded.get("files")},
              "to": {**{k: new.get(k) for k in fields}, "files": extra.get("files"),
                     "files_sha256": [file_sha256(f) for f in extra.get("files", []) if Path(f).is_file()]}}
    write_run_record(path, {**recorded, **extra, "identity": {**recorded["identity"], **{k: new[k] for k in fields}},
                            "data_changes": recorded.get("data_changes", []) + [change]})
