"""Frozen configs for the SLIM policy and its named presets.

A config is data: nothing mutates it at run time (use ``dataclasses.replace`` to derive a variant).
Presets are registered by name through ``_register``, which refuses a duplicate name, so two presets can
never silently shadow each other. ``get_config(name)`` names the valid presets when asked for another.

Checkpoints store the config as JSON (``config_to_dict`` / ``config_from_dict``); reading one back is
strict: an unknown or missing field is an error, not a silent default.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

# The visual encoder's config (VisionConfig and one block per encoder kind, slim_policy.vision_config) is
# re-exported here beside the rest of the config.
from slim_policy.vision_config import (VISION_BLOCKS, VISION_ENCODERS, ConvConfig, VisionConfig,  # noqa: F401
                                       ViTConfig, from_flat_dict, is_flat_dict, register_vision_encoder)

# Objectives the trunk knows; each has its own learned condition embedding and attention mask.
OBJECTIVES = ("policy", "idm", "fdm")
TAU_SAMPLERS = ("uniform", "beta")


@dataclass(frozen=True)
class LanguageConfig:
    """Which frozen language encoder produces the per-token instruction embeddings."""

    encoder: str = "t5-small"      # see slim_policy.language.ENCODERS
    dim: int = 512                 # embedding width the encoder emits (T5-small: 512, MiniLM-L6: 384)
    max_tokens: int = 32


@dataclass(frozen=True)
class TrunkConfig:
    """The Mixture-of-Transformers trunk: two streams, one joint attention per block."""

    width: int = 768
    depth: int = 16
    heads: int = 12
    ffn_mult: float = 4.0
    norm_eps: float = 1e-6


@dataclass(frozen=True)
class SlimConfig:
    name: str
    vision: VisionConfig = field(default_factory=VisionConfig)
    language: LanguageConfig = field(default_factory=LanguageConfig)
    trunk: TrunkConfig = field(default_factory=TrunkConfig)
    action_dim: int = 7
    proprio_dim: int = 17
    horizon: int = 8                       # H: actions per chunk (paper: 8 on LIBERO, 12 on CALVIN)
    num_action_registers: int = 4
    # Rows of the learned position tables. The observation stream needs 1 + 2 * views * patches rows
    # (1025 for the paper); the paper's 7.60M interface count implies a table of ~1050-1063 rows, so we
    # size it at 1056 (1025 rounded up to a multiple of 32). Unused rows cost parameters, not compute.
    max_obs_positions: int = 1056
    max_action_positions: int = 64
    head_hidden: int = 1024                # hidden width of the velocity and future-latent heads
    time_embed_scale: float = 1000.0       # tau in [0, 1] is embedded as sinusoid(tau * scale)
    num_flow_steps: int = 4                # Euler steps at inference (dt = 1 / num_flow_steps)
    tau_sampler: str = "uniform"           # paper: U(0, 1); "beta": the public code's Beta(1.5, 1) recipe
    tau_beta_alpha: float = 1.5
    tau_beta_max: float = 0.999            # the Beta sample is clamped here, keeping tau > 0
    idm_weight: float = 0.125
    fdm_weight: float = 1.0
    ema_momentum: float = 0.999

    def __post_init__(self) -> None:
        # The vision config validates itself (its blocks too); what is left spans configs.
        t = self.trunk
        if t.width % t.heads:
            raise ValueError(f"trunk width {t.width} is not divisible by its {t.heads} heads")
        if self.obs_len > self.max_obs_positions:
            raise ValueError(f"observation stream has {self.obs_len} tokens but max_obs_positions is "
                             f"{self.max_obs_positions}")
        if self.act_len > self.max_action_positions:
            raise ValueError(f"action stream has {self.act_len} tokens but max_action_positions is "
                             f"{self.max_action_positions}")
        if self.tau_sampler not in TAU_SAMPLERS:
            raise ValueError(f"tau_sampler {self.tau_sampler!r} is not one of {TAU_SAMPLERS}")
        if self.num_flow_steps < 1 or self.horizon < 1:
            raise ValueError("num_flow_steps and horizon must be >= 1")

    # Token counts of the two streams (derived, never stored, so they cannot disagree with the sizes).
    @property
    def num_current_tokens(self) -> int:
        """Dense patch tokens of all views at time t (paper: 2 x 256 = 512)."""
        return self.vision.num_views * self.vision.patches_per_view

    @property
    def num_future_slots(self) -> int:
        """N_z: one slot per future patch token, so the FDM head predicts Z_{t+H} token for token."""
        return self.num_current_tokens

    @property
    def obs_len(self) -> int:
        return 1 + self.num_current_tokens + self.num_future_slots   # state token, Z_t, future slots

    @property
    def act_len(self) -> int:
        return self.num_action_registers + self.horizon


_PRESETS: dict[str, SlimConfig] = {}


def _register(config: SlimConfig) -> SlimConfig:
    if config.name in _PRESETS:
        raise ValueError(f"duplicate preset name {config.name!r}")
    _PRESETS[config.name] = config
    return config


# The paper's configuration: DINOv2-B/14 at 224 px, frozen T5-small, a 16-block d=768 trunk.
PAPER = _register(SlimConfig(name="paper"))

# Trains on a 2-core CPU: 64 px views, a 2-block ViT from scratch, a 2-block d=128 trunk, and the offline
# MiniLM language encoder that ships inside a wheel.
TINY = _register(SlimConfig(
    name="tiny",
    vision=VisionConfig(image_size=64, encoder=ViTConfig(patch_size=8, width=96, depth=2, heads=3, pos_grid=8,
                                                         layerscale_init=0.1)),
    language=LanguageConfig(encoder="all-minilm-l6-v2", dim=384, max_tokens=16),
    trunk=TrunkConfig(width=128, depth=2, heads=4),
    num_action_registers=2,
    max_obs_positions=257,
    head_hidden=256,
))


# Learns inside one working session of the 2-core development CPU (see slim_policy.train.config's ``cpu``
# recipe): a from-scratch conv encoder (a locality prior; SLIM-tiny's 2-block ViT at 64 px left the policy
# leaning on proprio), the tiny preset's d=128 2-block trunk and MiniLM language encoder, 64-px views.
# Total stride 16 (a 4 x 4 cell grid per view): the trunk, not the conv net, is most of a step's cost, and
# it grows with the token count. Stage-2 step, batch 32, 2 threads, synthetic batch (/tmp profile in the
# issue-16 note): stride 8 (257 observation tokens) 700 ms, stride 16 (65 tokens) 283 ms; 48-px views at
# stride 8, 394 ms. Larger views did not pay here either (80 px: 2.6x slower per sample than 64 at stride 8).
CPU = _register(SlimConfig(
    name="cpu",
    vision=VisionConfig(image_size=64, encoder=ConvConfig(stride=16, width=128, depth=1, norm_groups=8,
                                                          keypoints=32, keypoint_stride=4)),
    language=LanguageConfig(encoder="all-minilm-l6-v2", dim=384, max_tokens=16),
    trunk=TrunkConfig(width=128, depth=2, heads=4),
    num_action_registers=2,
    max_obs_positions=1 + 2 * 2 * 17,             # state + 2 views x (4 x 4 cells + keypoints), now and future
    head_hidden=256,
    # 10 Euler steps, not 4: on the val split (80 episodes, nominal) slim-cpu-kp's weights scored 15.0 with 10
    # and 5.6 with 4 (12 trials better, none worse, sign-flip p 0.001); a chunk then costs ~42 ms, not ~24.
    num_flow_steps=10,
))


def preset_names() -> tuple[str, ...]:
    return tuple(_PRESETS)


def get_config(name: str) -> SlimConfig:
    try:
        return _PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown SLIM preset {name!r}; valid presets: {', '.join(_PRESETS)}") from None


# Fields that only change how a trained model is sampled, never its weights or its training: a Stage-2 run
# may start (--init) from a checkpoint whose value differs, and the run's own value is what it saves.
INFERENCE_ONLY_FIELDS = ("num_flow_steps",)


def same_weights_config(a: SlimConfig, b: SlimConfig) -> bool:
    """Whether weights trained under ``a`` are weights of ``b`` (every field but the inference-only ones)."""
    keep = {name: getattr(a, name) for name in INFERENCE_ONLY_FIELDS}
    return dataclasses.replace(b, **keep) == a


def config_to_dict(config: SlimConfig) -> dict[str, Any]:
    data = dataclasses.asdict(config)
    v = config.vision      # the kind is the block's class, written beside it so the block reads back
    data["vision"] = {"image_size": v.image_size, "num_views": v.num_views, "kind": v.kind,
                      "encoder": dataclasses.asdict(v.encoder)}
    return data


# Fields added after checkpoints were first written, with the value every older checkpoint implies. Only
# these may be absent; any other missing field is still an error. (The flat vision dict that checkpoints
# held before each encoder kind had its own block is read by vision_config.from_flat_dict.)
_ADDED_LATER: dict[type, dict[str, Any]] = {}
_NESTED = {"language": LanguageConfig, "trunk": TrunkConfig}


def _build(cls: type, data: Mapping[str, Any], where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    data = {**_ADDED_LATER.get(cls, {}), **data}
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        kind = f" (a {cls.kind} encoder's block)" if cls in VISION_BLOCKS.values() else ""
        raise ValueError(f"{where}: unknown field(s) {unknown}{kind}")
    missing = sorted(fields - set(data))     # checkpoints write every field; a gap means a mismatch
    if missing:
        raise ValueError(f"{where}: missing field(s) {missing}")
    kwargs = {k: (_build_vision(v, f"{where}.{k}") if k == "vision" else
                  _build(_NESTED[k], v, f"{where}.{k}") if k in _NESTED else v) for k, v in data.items()}
    return cls(**kwargs)


def _build_vision(data: Mapping[str, Any], where: str) -> VisionConfig:
    """``{image_size, num_views, kind, encoder}``, the encoder block being the named kind's; or the flat
    dict of an older checkpoint, migrated first."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    if is_flat_dict(data):
        data = from_flat_dict(data, where)
    fields = {"image_size", "num_views", "kind", "encoder"}
    unknown, missing = sorted(set(data) - fields), sorted(fields - set(data))
    if unknown or missing:
        raise ValueError(f"{where}: " + (f"unknown field(s) {unknown}" if unknown else f"missing field(s) {missing}"))
    kind = data["kind"]
    if kind not in VISION_BLOCKS:
        raise ValueError(f"{where}.kind: {kind!r} is not a vision kind ({', '.join(VISION_BLOCKS)})")
    return VisionConfig(image_size=data["image_size"], num_views=data["num_views"],
                        encoder=_build(VISION_BLOCKS[kind], data["encoder"], f"{where}.encoder"))


def config_from_dict(data: Mapping[str, Any]) -> SlimConfig:
    return _build(SlimConfig, data, "config")
