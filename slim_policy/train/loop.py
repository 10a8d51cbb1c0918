"""The training loop: one function, ``train(options)``, for both stages, one or many processes.

Per optimiser step: learning rates from the schedule (a function of the step), the global batch's flow
randomness (and the random-shift offsets, when the recipe has them) drawn from a (seed, step) stream and
sliced per rank, a forward of the stage's objective under the recipe's autocast precision (bf16 or fp32),
backward, clip to 1.0, AdamW, then (Stage 1) the EMA target update. Rank 0 appends one JSON line per step
to ``metrics.jsonl``, writes checkpoints every ``save_every`` steps and at the end, and with ``val_every``
adds a point of the val-split learning curve (slim_policy.train.validation).

Re-running the same command resumes from the newest checkpoint of ``--out``: weights, optimiser, EMA,
RNG and the (epoch, batch) position are restored, metrics past the checkpoint are dropped, and the steps
that follow are the same computation as in an uninterrupted run. SIGINT/SIGTERM stop after the current
step with a checkpoint (a second signal interrupts at once).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import platform
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

from slim_envs.progress import progress_bar
from slim_policy.adapter import VIEWS
from slim_policy.checkpoint import read_config, read_stats, resolve_checkpoint, weights_sha256
from slim_policy.config import INFERENCE_ONLY_FIELDS, SlimConfig, config_to_dict, same_weights_config
from slim_policy.cpu_kernels import describe as describe_cpu_kernels
from slim_policy.ema import EmaEncoder
from slim_policy.flow import sample_tau
from slim_policy.language import LanguageCache
from slim_policy.model import SlimModel, build_model
from slim_policy.normalize import NormStats
from slim_policy.objectives import Batch, stage1_loss, stage2_loss
from slim_policy.train import ddp
from slim_policy.train.augment import jitter_factors, photometric, random_shift, shift_offsets
from slim_policy.train.config import TrainConfig
from slim_policy.train.data import (Collate, build_dataset, language_encoder_for, norm_stats_of, seed_worker,
                                    to_batch)
from slim_policy.train.diagnostics import collapse_diagnostics
from slim_policy.train.latent_cache import LatentCache
from slim_policy.train.optim import build_optimizer
from slim_policy.train.options import (TrainOptions, check_or_write_run, frame_cache_on, identity, resolve_configs,
                                       write_run_record)
from slim_policy.train.plots import read_metrics, write_plots
from slim_policy.train.sampler import GlobalBatchSampler, derive_seed
from slim_policy.train.schedule import set_learning_rates
from slim_policy.train.snapshot import seed_run
from slim_policy.train.validation import (evaluate_val, plot_progress, read_progress, truncate_progress,
                                          write_progress)
from slim_policy.train.state import Position, latest_training_checkpoint, load_training_state, save_training_checkpoint

METRICS, STATS = "metrics.jsonl", "norm_stats.json"
LOSS_KEYS = ("loss", "idm", "fdm", "policy")
PLOT_EVERY_S = 300.0   # figures are redrawn at a checkpoint at most this often (and always at the end)
StepHook = Callable[[int, dict[str, Any]], None]


class StageObjective(nn.Module):
    """The stage's loss as a module's forward, so DistributedDataParallel can wrap it."""

    def __init__(self, model: SlimModel, stage: int, frozen_vision: bool = False):
        super().__init__()
        self.model, self.stage, self.frozen_vision = model, stage, frozen_vision

    def forward(self, batch: Batch, ema: EmaEncoder | None) -> dict[str, torch.Tensor]:
        if self.stage == 1:
            return stage1_loss(self.model, ema, batch, None)
        return stage2_loss(self.model, batch, None, self.frozen_vision)


def unused_parameters(cfg: SlimConfig, stage: int, flow_samples: int = 1) -> set[str]:
    """Names of the parameters the stage's loss never reaches, found by one forward/backward of a model
    on the `meta` device (shapes only: no memory, no compute, no random numbers drawn). Examples:
    DINOv2's mask_token (kept so real checkpoints load), and in Stage 2 the future-latent head and the
    observation stream after the last joint attention (no action row reads them)."""
    with torch.device("meta"):
        model = SlimModel(cfg)
        b, s, v = 2, cfg.vision.image_size, cfg.vision.num_views
        batch = Batch(images=torch.empty(b, v, 3, s, s), proprio=torch.empty(b, cfg.proprio_dim),
                      actions=torch.empty(b, cfg.horizon, cfg.action_dim), lang=torch.empty(b, 2, cfg.language.dim),
                      lang_mask=torch.ones(b, 2, dtype=torch.bool), future_images=torch.empty(b, v, 3, s, s),
                      action_mask=torch.ones(b, cfg.horizon, dtype=torch.bool),
                      tau=torch.empty(b) if flow_samples == 1 else torch.empty(flow_samples, b),
                      noise=torch.empty(b, cfg.horizon, cfg.action_dim) if flow_samples == 1
                      else torch.empty(flow_samples, b, cfg.horizon, cfg.action_dim))
        ema = EmaEncoder(model.vision, cfg.ema_momentum) if stage == 1 else None
        StageObjective(model, stage)(batch, ema)["loss"].backward()
    return {n for n, p in model.named_parameters() if p.grad is None}


def freeze_unused(model: SlimModel, stage: int, flow_samples: int = 1) -> list[str]:
    """Freeze what the stage never trains: every process (and the single-process reference) then skips the
    same parameters, and DDP needs no per-step unused-parameter search."""
    unused = unused_parameters(model.cfg, stage, flow_samples)
    for name, p in model.named_parameters():
        if name in unused:
            p.requires_grad_(False)
    return sorted(unused)


def flow_draws(cfg: SlimConfig, seed: int, step: int, global_batch: int, lo: int, hi: int,
               samples: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """tau (b,) and eps (b, H, A) of samples lo..hi of the global batch of ``step``: drawn for the whole
    global batch, then sliced, so they do not depend on the number of processes. ``samples`` K > 1 (Stage 2's
    ``flow_samples``) gives K draws per observation: tau (K, b), eps (K, b, H, A)."""
    g = torch.Generator().manual_seed(derive_seed(seed, "flow", step))
    if samples == 1:
        tau = sample_tau(global_batch, cfg.tau_sampler, g, "cpu", cfg.tau_beta_alpha, cfg.tau_beta_max)    # (B,)
        noise = torch.randn(global_batch, cfg.horizon, cfg.action_dim, generator=g)                        # (B, H, A)
        return tau[lo:hi], noise[lo:hi]
    tau = sample_tau(samples * global_batch, cfg.tau_sampler, g, "cpu", cfg.tau_beta_alpha,
                     cfg.tau_beta_max).view(samples, global_batch)                                     # (K, B)
    noise = torch.randn(samples, global_batch, cfg.horizon, cfg.action_dim, generator=g)                  # (K, B, H, A)
    return tau[:, lo:hi], noise[:, lo:hi]


def check_init(init: str, cfg: SlimConfig) -> Path:
    """The checkpoint directory ``--init`` names (a run dir means its newest); its model config must be ours
    except for the inference-only fields (slim_policy.config.INFERENCE_ONLY_FIELDS)."""
    directory = resolve_checkpoint(init)
    theirs = read_config(directory)
    if not same_weights_config(theirs, cfg):
        ours, other = config_to_dict(cfg), config_to_dict(theirs)
        diff = sorted(k for k in ours if ours[k] != other[k] and k not in INFERENCE_ONLY_FIELDS)
        raise ValueError(f"--init {directory} was trained with another model config (differs in: {', '.join(diff)})")
    return directory


def load_init(model: SlimModel, directory: Path) -> None:
    """Weights of another run's checkpoint (Stage 1 -> Stage 2); its EMA encoder is deliberately not read."""
    from safetensors.torch import load_file

    device = next(model.parameters()).device
    model.load_state_dict(load_file(str(directory / "model.safetensors"), device=str(device)), strict=True)


def _load_or_fit_stats(run: Path, dataset, d: ddp.Dist, init_dir: Path | None) -> NormStats:
    """Fixed once, on the first start, by rank 0; every later start and every rank reads the file.
    With ``--init`` the stats are the init checkpoint's, never refitted: its weights were trained on
    actions and proprio in that normalisation, and a refit on other data (or another subset) would shift
    every input and target under them."""
    path = run / STATS
    if d.main and not path.is_file():
        stats = read_stats(init_dir) if init_dir is not None else norm_stats_of(dataset)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(stats.to_dict(), indent=2) + "\n")
        tmp.replace(path)
    ddp.barrier(d)
    return NormStats.from_dict(json.loads(path.read_text()))


def _truncate_metrics(path: Path, step: int) -> None:
    """After a resume from step N, drop rows of steps > N (they are recomputed, identically)."""
    if path.is_file():
        keep = [m for m in read_metrics(path) if m["step"] <= step]
        tmp = path.with_suffix(".tmp")
        tmp.write_text("".join(json.dumps(m) + "\n" for m in keep))
        tmp.replace(path)


@contextlib.contextmanager
def _stop_on_signal() -> Iterator[threading.Event]:
    """First SIGINT/SIGTERM sets the event (stop after this step, with a checkpoint); a second one raises."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def train(opts: TrainOptions, on_step: StepHook | None = None) -> dict[str, Any]:
    """Run (or resume) training; returns a summary. ``on_step(step, record)`` runs after every step."""
    d = ddp.init_distributed(opts.device)
    try:
        with _stop_on_signal() as stop:
            return _train(opts, d, stop, on_step)
    finally:
        ddp.shutdown(d)


def _total_steps(opts: TrainOptions, train_cfg: TrainConfig, per_epoch: int) -> int:
    if opts.steps is not None:
        return opts.steps
    epochs = opts.epochs if opts.epochs is not None else train_cfg.stage(opts.stage).epochs
    return max(1, math.ceil(epochs * per_epoch))


@dataclass
class _Session:
    """Everything one training process holds, built by ``_prepare``."""

    opts: TrainOptions
    d: ddp.Dist
    model_cfg: SlimConfig
    train_cfg: TrainConfig
    run: Path
    dataset: Any
    batch_size: int
    per_epoch: int
    total: int
    stats: NormStats
    model: SlimModel
    ema: EmaEncoder | None
    optimizer: torch.optim.Optimizer
    net: nn.Module
    language: LanguageCache
    pos: Position
    resumed: Path | None
    meta: dict[str, Any]
    latents: LatentCache | None = None


def _prepare(opts: TrainOptions, d: ddp.Dist) -> _Session:
    model_cfg, train_cfg = resolve_configs(opts)
    if opts.stage == 1 and (train_cfg.freeze_vision or train_cfg.latent_draws):
        raise ValueError("train.freeze_vision and train.latent_draws apply to Stage 2 (Stage 1 trains the encoder)")
    run = Path(opts.out)
    batch_size = opts.batch_size or train_cfg.batch_size
    if batch_size % d.world:
        raise ValueError(f"--batch-size {batch_size} does not split evenly over {d.world} processes")
    dataset = build_dataset(opts.data, model_cfg, opts.stage, frame_cache=frame_cache_on(opts, train_cfg))
    per_epoch = GlobalBatchSampler.batches_per_epoch(len(dataset), batch_size)
    if per_epoch < 1:
        raise ValueError(f"{opts.data} has {len(dataset)} windows, fewer than one batch of {batch_size}")
    total = _total_steps(opts, train_cfg, per_epoch)
    init_dir = check_init(opts.init, model_cfg) if opts.init else None      # before anything is written
    ident = identity(opts, model_cfg, train_cfg, batch_size, total, len(dataset))
    extra = {"batches_per_epoch": per_epoch, "world_size": d.world, "files": [str(f) for f in dataset.files],
             "init_checkpoint": str(init_dir) if init_dir else None,
             "init_weights_sha256": weights_sha256(init_dir) if init_dir else None}
    if opts.resume_from and d.main:
        if latest_training_checkpoint(run) is None:
            seeded = seed_run(run, Path(opts.resume_from))
            tqdm.write(f"{run}: seeded from snapshot {opts.resume_from} ({seeded.name})")
        else:
            tqdm.write(f"{run} holds checkpoints already: it resumes from its own, not from {opts.resume_from}")
    ddp.barrier(d)
    resumed = latest_training_checkpoint(run)
    at_step = int(resumed.name.split("_", 1)[1]) if resumed is not None else None
    if d.main:
        check_or_write_run(run, ident, extra, write=True, data_changed=opts.data_changed, at_step=at_step)
    ddp.barrier(d)
    if not d.main:
        check_or_write_run(run, ident, extra, write=False, data_changed=opts.data_changed, at_step=at_step)
    stats = _load_or_fit_stats(run, dataset, d, init_dir)

    # DINOv2 weights only on a fresh start: on a resume the checkpoint holds the (fine-tuned) encoder.
    model = build_model(model_cfg, device=d.device, seed=opts.seed,
                        vision_weights=opts.vision_weights if resumed is None else None).train()
    if init_dir is not None and resumed is None:     # on a resume the checkpoint holds the weights
        load_init(model, init_dir)
    frozen = freeze_unused(model, opts.stage, train_cfg.draws_per_observation(opts.stage))
    frozen_vision = opts.stage == 2 and train_cfg.freeze_vision
    if frozen_vision:
        for name, p in model.vision.named_parameters():
            if p.requires_grad:
                p.requires_grad_(False)
                frozen.append(f"vision.{name}")
        frozen.sort()
    ema = EmaEncoder(model.vision, model_cfg.ema_momentum) if opts.stage == 1 and opts.ema else None
    optimizer = build_optimizer(model, train_cfg)
    pos = load_training_state(resumed, model, optimizer, ema) if resumed is not None else Position()
    if d.main:
        _truncate_metrics(run / METRICS, pos.step)
        truncate_progress(run, pos.step)
        _record_stretch(run, pos.step)
    encoder = language_encoder_for(dataset, model_cfg, opts.data, opts.language_path)
    language = LanguageCache(encoder, model_cfg.language.max_tokens, cache_dir=opts.lang_cache)
    objective = StageObjective(model, opts.stage, frozen_vision)
    net = (DistributedDataParallel(objective, device_ids=[d.device.index] if d.device.type == "cuda" else None)
           if d.enabled else objective)
    meta = {"stage": opts.stage, "run": str(run), "train_config": train_cfg.name,
            "init": str(init_dir) if init_dir else None, "ema": ema is not None, "frozen": frozen}
    latents = (LatentCache(dataset, model.encode_views, VIEWS, model_cfg.vision.image_size, train_cfg.latent_draws,
                           opts.seed, train_cfg.shift_pad, train_cfg.color_jitter, quiet=not d.main)
               if opts.stage == 2 and train_cfg.latent_draws else None)
    return _Session(opts, d, model_cfg, train_cfg, run, dataset, batch_size, per_epoch, total, stats, model, ema,
                    optimizer, net, language, pos, resumed, meta, latents)


def _record_stretch(run: Path, step: int) -> None:
    """Append this working stretch's start to run.json: a run that goes on over several sessions and machines
    says which CPU, torch kernels and versions computed which steps (a later start at an earlier step, after a
    checkpoint was lost, is recorded too)."""
    from slim_envs.evaluation.provenance import machine_fingerprint   # local: the env side, only here

    path = run / "run.json"
    record = json.loads(path.read_text())
    machine = machine_fingerprint()
    record.setdefault("stretches", []).append({
        "from_step": step, "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cpu": machine.get("cpu"), "cpu_kernels": describe_cpu_kernels(), "torch": torch.__version__,
        "python": platform.python_version()})
    write_run_record(path, record)


def _loader(s: _Session) -> DataLoader:
    """The rest of the current epoch, from the saved position on."""
    sampler = GlobalBatchSampler(len(s.dataset), s.batch_size, s.opts.seed, s.pos.epoch, s.pos.batch,
                                 s.d.rank, s.d.world)
    return DataLoader(s.dataset, batch_sampler=sampler, num_workers=s.opts.workers, collate_fn=Collate(s.stats),
                      worker_init_fn=seed_worker, pin_memory=s.d.device.type == "cuda",
                      generator=torch.Generator().manual_seed(derive_seed(s.opts.seed, "loader", s.pos.epoch)))


def _step(s: _Session, collated, params: list[torch.Tensor], amp, stop: threading.Event) -> tuple[dict, bool]:
    """One optimiser step; returns its metrics record and whether every rank is to stop now."""
    cfg, tcfg, d = s.model_cfg, s.train_cfg, s.d
    lrs = set_learning_rates(s.optimizer, s.pos.step, tcfg.stage(s.opts.stage).warmup_steps, s.total, tcfg.lr_min)
    local = s.batch_size // d.world
    tau, noise = flow_draws(cfg, s.opts.seed, s.pos.step, s.batch_size, d.rank * local, (d.rank + 1) * local,
                            tcfg.draws_per_observation(s.opts.stage))
    batch = to_batch(collated, s.language, cfg.vision.image_size, d.device, s.opts.stage, tau, noise)
    if s.latents is not None:       # augmented inside the cache, once per draw
        latent = s.latents.latents(s.pos.epoch % tcfg.latent_draws, collated.indices)
        batch = dataclasses.replace(batch, latent=latent.to(d.device))
    else:
        if tcfg.shift_pad:
            batch = _augment(batch, tcfg.shift_pad, s.opts.seed, s.pos.step, s.batch_size, d.rank * local,
                             (d.rank + 1) * local)
        if any(tcfg.color_jitter):
            batch = _jitter(batch, tcfg.color_jitter, s.opts.seed, s.pos.step, s.batch_size, d.rank * local,
                            (d.rank + 1) * local)
    with amp:
        out = s.net(batch, s.ema)
    s.optimizer.zero_grad(set_to_none=True)
    out["loss"].backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(params, tcfg.grad_clip)
    s.optimizer.step()
    if s.ema is not None:
        s.ema.update(s.model.vision)
    pos = Position(s.pos.step + 1, s.pos.epoch, s.pos.batch + 1)
    s.pos = Position(pos.step, pos.epoch + 1, 0) if pos.batch == s.per_epoch else pos
    losses = {k: v for k, v in out.items() if k in LOSS_KEYS}
    # One all-reduce carries the losses and the stop flag: the ranks decide to stop on the same step, from
    # the reduced value only (a signal arriving later on one rank is seen at the next step by all).
    reduced = ddp.mean_across(d, {**losses, "_stop": torch.tensor(float(stop.is_set()))})
    stopping = reduced.pop("_stop") > 0
    record = {"step": s.pos.step, "epoch": s.pos.epoch, "stage": s.opts.stage, **reduced,
              "grad_norm": grad_norm.item(), "lr": lrs}
    if s.opts.stage == 1 and (s.pos.step % tcfg.diag_every == 0 or s.pos.step in (1, s.total)):
        # On this rank's share of the batch (rank 0 writes the log).
        record["diagnostics"] = collapse_diagnostics(out["future"], out["fdm_prediction"], out["fdm_target"])
    return record, stopping


def _validate(s: _Session) -> None:
    """One point of the val learning curve (rank 0): the current weights on the val split."""
    from slim_envs.protocol import TASKS

    tasks = s.opts.val_tasks or TASKS
    result = evaluate_val(s.model, s.stats, s.language, tasks, s.opts.val_trials, str(s.d.device))
    points = [p for p in read_progress(s.run) if p["step"] != s.pos.step] + [{"step": s.pos.step, **result}]
    write_progress(s.run, points)
    if s.opts.plots:
        plot_progress(s.run, points)
    tqdm.write(f"val step {s.pos.step}: overall {result['overall']:.1f} "
               + " ".join(f"{k}={v:.0f}" for k, v in result["per_task"].items()))


def _augment(batch: Batch, pad: int, seed: int, step: int, global_batch: int, lo: int, hi: int) -> Batch:
    """Random shift of this rank's samples lo..hi; offsets drawn for the global batch from (seed, step) and
    sliced, like the flow draws, so they do not depend on the number of processes (or on a resume)."""
    g = torch.Generator().manual_seed(derive_seed(seed, "augment", step))
    offsets = shift_offsets(global_batch, batch.images.shape[1], pad, g)[lo:hi]          # (b, V, 2)
    future = batch.future_images
    return dataclasses.replace(batch, images=random_shift(batch.images, offsets, pad),
                               future_images=random_shift(future, offsets, pad) if future is not None else None)


def _jitter(batch: Batch, jitter: tuple[float, float, float, float], seed: int, step: int, global_batch: int,
            lo: int, hi: int) -> Batch:
    """Photometric jitter of this rank's samples lo..hi, drawn like the shifts: for the global batch, from
    (seed, step), then sliced. The views at t and t+H of a sample get the same factors."""
    g = torch.Generator().manual_seed(derive_seed(seed, "color", step))
    factors = jitter_factors(global_batch, batch.images.shape[1], jitter, g)[lo:hi]      # (b, V, 4)
    future = batch.future_images
    return dataclasses.replace(batch, images=photometric(batch.images, factors),
                               future_images=photometric(future, factors) if future is not None else None)


def _train(opts: TrainOptions, d: ddp.Dist, stop: threading.Event, on_step: StepHook | None) -> dict[str, Any]:
    s = _prepare(opts, d)
    metrics_path = s.run / METRICS
    params = [p for p in s.model.parameters() if p.requires_grad]
    amp = torch.autocast(d.device.type, dtype=torch.bfloat16, enabled=s.train_cfg.precision == "bf16")
    saved, started, first_step, plotted = None, time.perf_counter(), s.pos.step, time.perf_counter()
    stopping = False
    log = open(metrics_path, "a") if d.main else None
    bar = progress_bar(total=s.total, initial=s.pos.step, disable=not d.main, desc=f"stage {opts.stage}")
    end = min(s.total, opts.stop_at) if opts.stop_at else s.total      # this working stretch's last step
    try:
        if s.pos.step >= end and s.pos.step < s.total:
            tqdm.write(f"{s.run}: at step {s.pos.step}, already past --stop-at {opts.stop_at}; nothing to do")
        while s.pos.step < end and not stopping:
            for collated in _loader(s):
                record, stopping = _step(s, collated, params, amp, stop)
                record["wall_s"] = round(time.perf_counter() - started, 3)
                if log is not None:
                    log.write(json.dumps(record) + "\n")
                    log.flush()
                bar.update(1)
                bar.set_postfix(loss=f"{record['loss']:.4f}", refresh=False)
                if on_step is not None:
                    on_step(s.pos.step, record)
                last = s.pos.step >= end or stopping
                if s.pos.step % s.train_cfg.save_every == 0 or last:
                    if d.main:
                        saved = save_training_checkpoint(s.run, s.model, s.stats, s.optimizer, s.pos, s.ema, s.meta,
                                                         opts.keep, opts.keep_every)
                        if opts.plots and (last or time.perf_counter() - plotted > PLOT_EVERY_S):
                            write_plots(s.run, read_metrics(metrics_path))
                            plotted = time.perf_counter()
                    ddp.barrier(d)
                # Not on a signal's stop: a val round takes minutes, and the stop was asked for now.
                if opts.val_every and not stopping and (s.pos.step % opts.val_every == 0 or s.pos.step == s.total):
                    if d.main:
                        _validate(s)
                    ddp.barrier(d)
                if last:
                    break
    finally:
        bar.close()
        if log is not None:
            log.close()
    elapsed = time.perf_counter() - started
    done = s.pos.step - first_step
    return {"run": str(s.run), "stage": opts.stage, "step": s.pos.step, "total_steps": s.total,
            "checkpoint": str(saved or s.resumed) if (saved or s.resumed) else None,
            "resumed_from": str(s.resumed) if s.resumed else None, "interrupted": s.pos.step < s.total,
            # a planned end of a working stretch (--stop-at), not a signal or a crash
            "stretch_end": opts.stop_at is not None and s.pos.step >= end and not stopping,
            "world_size": d.world, "rank": d.rank, "steps_this_run": done,
            "steps_per_s": round(done / elapsed, 3) if elapsed > 0 else None}
