"""Frozen training configs (the optimiser recipe, schedule and batch), with presets named like the model's.

``slim-policy train --config NAME`` takes the model preset NAME from slim_policy.config and the training
preset NAME from here. ``paper`` is the paper's recipe verbatim (SLIM.md, "Training"). ``tiny`` keeps its
form (AdamW betas/eps, decay on matrices, clip 1.0, warmup then cosine to 1e-6, bf16, per-group rates) but
rescales the numbers for a from-scratch 2-block model trained for minutes to hours on a CPU:
- its visual encoder starts from random weights, not DINOv2, so 1e-5 would barely move it: vision 1e-4;
- the action model and the rest get 3e-4 (a d=128 trunk tolerates, and in short runs needs, larger steps);
- warmup 100 / 200 steps instead of 2,000 / 5,000, because its whole run is a few thousand steps;
- global batch 32 instead of 128 (2 CPU cores).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

PRECISIONS = ("bf16", "fp32")
STAGES = (1, 2)


@dataclass(frozen=True)
class StageSchedule:
    warmup_steps: int
    epochs: float                 # default length when neither --steps nor --epochs is given


@dataclass(frozen=True)
class TrainConfig:
    name: str
    lr_action: float = 1e-4       # "the action model": the MoT trunk + all interfaces and heads (optim.py)
    lr_vision: float = 1e-5       # the visual encoder g_psi
    lr_rest: float = 2.5e-5       # trainable parameters outside both (none in SlimModel; see optim.py)
    lr_min: float = 1e-6          # the cosine ends here, for every group
    betas: tuple[float, float] = (0.9, 0.95)
    eps: float = 1e-8
    weight_decay: float = 0.01    # matrices only (slim_policy.params.takes_decay)
    grad_clip: float = 1.0
    precision: str = "bf16"       # autocast dtype of the forward pass; parameters and optimiser stay fp32
    batch_size: int = 128         # GLOBAL batch, split evenly across data-parallel processes
    stage1: StageSchedule = StageSchedule(warmup_steps=2000, epochs=3)
    stage2: StageSchedule = StageSchedule(warmup_steps=5000, epochs=40)
    save_every: int = 5000        # optimiser steps between checkpoints (and one at the end)
    diag_every: int = 100         # Stage-1 collapse diagnostics every this many steps (an SVD per call)
    frame_cache: bool = False     # default of --frame-cache (views decoded and resized once, kept in RAM)
    shift_pad: int = 0            # random-shift augmentation in training: pad/crop by up to this many pixels
                                  # at the model's image size (0 = off; slim_policy.train.augment)
    flow_samples: int = 1         # Stage 2: (tau, eps) draws per observation. K > 1 runs the observation side
                                  # once and the small action stream K times (objectives.multi_sample_policy_loss)
    color_jitter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
                                  # photometric augmentation in training: brightness, contrast, saturation, hue
                                  # (factors drawn in [1-x, 1+x], hue shift in [-x, x] turns; 0 = off;
                                  # slim_policy.train.augment)
    freeze_vision: bool = False   # Stage 2: the visual encoder keeps the weights it starts with (Stage 1's):
                                  # no gradient, no optimiser state, its forward runs without autograd. The
                                  # paper fine-tunes it at a tenth of the action model's rate; freezing is the
                                  # limit of that (and the official code's default for DINOv2)
    latent_draws: int = 0         # Stage 2 with freeze_vision: encode every training window's views once per
                                  # augmentation draw and keep the latents in RAM (slim_policy.train.latent_cache);
                                  # epoch e reads draw e % latent_draws. 0 = encode the batch's views every step

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision {self.precision!r} is not one of {PRECISIONS}")
        if min(self.lr_action, self.lr_vision, self.lr_rest) < self.lr_min:
            raise ValueError("every peak learning rate must be >= lr_min")
        if self.shift_pad < 0:
            raise ValueError("shift_pad must be >= 0")
        if self.flow_samples < 1:
            raise ValueError("flow_samples must be >= 1")
        if len(self.color_jitter) != 4 or min(self.color_jitter) < 0 or max(self.color_jitter[:3]) >= 1 \
                or self.color_jitter[3] > 0.5:
            raise ValueError("color_jitter is (brightness, contrast, saturation, hue), each >= 0, the first "
                             f"three < 1 and hue <= 0.5; got {self.color_jitter}")
        if self.latent_draws < 0:
            raise ValueError("latent_draws must be >= 0")
        if self.latent_draws and not self.freeze_vision:
            raise ValueError("latent_draws needs freeze_vision: latents of an encoder that trains go stale")
        if self.batch_size < 1 or self.save_every < 1 or self.diag_every < 1:
            raise ValueError("batch_size, save_every and diag_every must be >= 1")

    def stage(self, stage: int) -> StageSchedule:
        if stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {stage}")
        return self.stage1 if stage == 1 else self.stage2

    def draws_per_observation(self, stage: int) -> int:
        """(tau, eps) draws per observation: ``flow_samples`` in Stage 2; Stage 1's IDM/FDM take one."""
        self.stage(stage)                     # refuses an unknown stage
        return self.flow_samples if stage == 2 else 1

    def group_lrs(self) -> dict[str, float]:
        return {"action": self.lr_action, "vision": self.lr_vision, "rest": self.lr_rest}


_PRESETS: dict[str, TrainConfig] = {}


def _register(config: TrainConfig) -> TrainConfig:
    if config.name in _PRESETS:
        raise ValueError(f"duplicate training preset name {config.name!r}")
    _PRESETS[config.name] = config
    return config


PAPER = _register(TrainConfig(name="paper"))
TINY = _register(TrainConfig(
    name="tiny", lr_action=3e-4, lr_vision=1e-4, lr_rest=3e-4, batch_size=32, precision="fp32",
    stage1=StageSchedule(warmup_steps=100, epochs=3), stage2=StageSchedule(warmup_steps=200, epochs=40),
    save_every=500, diag_every=50,
))


# The cpu recipe: fp32 (bf16 autocast is ~10x slower on CPUs without avx512_bf16/AMX), batch 64, 4 flow
# samples per observation in Stage 2 (the action stream is ~5% of a step, so 4 draws cost ~30% more time
# and cut the variance of the action head's gradient), one rate for every group (nothing starts from
# pretrained weights), random shifts of 4 px, views cached in RAM.
CPU = _register(TrainConfig(
    name="cpu", lr_action=5e-4, lr_vision=5e-4, lr_rest=5e-4, batch_size=64, precision="fp32", shift_pad=4,
    frame_cache=True, flow_samples=4,
    stage1=StageSchedule(warmup_steps=100, epochs=1), stage2=StageSchedule(warmup_steps=200, epochs=10),
    save_every=500, diag_every=100,
))


def get_train_config(name: str) -> TrainConfig:
    try:
        return _PRESETS[name]
    except KeyError:
        raise ValueError(f"no training preset {name!r}; valid: {', '.join(_PRESETS)}") from None


def train_config_to_dict(config: TrainConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


# Fields added after runs were first recorded, with the value every older run implies. A run's identity
# leaves them out at that value, so runs recorded before they existed still resume.
ADDED_LATER: dict[str, Any] = {"color_jitter": (0.0, 0.0, 0.0, 0.0), "freeze_vision": False, "latent_draws": 0}


def train_config_identity(config: TrainConfig) -> dict[str, Any]:
    """The training config as a run's identity records it (``ADDED_LATER`` fields only when set)."""
    data = train_config_to_dict(config)
    return {k: v for k, v in data.items() if not (k in ADDED_LATER and v == ADDED_LATER[k])}
