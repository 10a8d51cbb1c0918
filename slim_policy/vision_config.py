"""The visual encoder's config: what every kind shares, and one frozen block per encoder kind.

``VisionConfig(image_size, num_views, encoder)``: ``encoder`` is the block of exactly one kind, and the
block's class is the kind (``cfg.vision.kind`` reads it), so a config can never hold a second kind's fields
or a kind without its block. A block holds only the fields its encoder reads, and says how its tokens tile
a view (``token_stride``: image pixels per token side; ``extra_tokens``: tokens per view beyond the grid).

Kinds are registered in one place each: ``@vision_block("conv")`` on the block (here, so that a
checkpoint's config reads without torch) names the kind, and ``@register_vision_encoder(ConvConfig)`` on
the encoder class (where it is defined) ties the encoder to that block. Nothing else lists the kinds.

Checkpoints written before the blocks hold one flat vision dict with the fields of both kinds;
``from_flat_dict`` reads it (see there for what it keeps and what it refuses).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, ClassVar, Mapping

#: kind -> its config block; filled by ``@vision_block``
VISION_BLOCKS: dict[str, type["VisionBlock"]] = {}
#: kind -> its encoder class; filled by ``@register_vision_encoder`` where each encoder is defined
#: (slim_policy.encoders imports them all)
VISION_ENCODERS: dict[str, type] = {}


def vision_block(kind: str):
    """Class decorator: registers a block as the config of vision kind ``kind`` (once)."""
    def decorate(cls):
        if kind in VISION_BLOCKS:
            raise ValueError(f"vision kind {kind!r} has two config blocks ({VISION_BLOCKS[kind].__name__}, "
                             f"{cls.__name__})")
        names = {f.name for f in fields(cls)} if is_dataclass(cls) else set()
        if not issubclass(cls, VisionBlock) or not {"width", getattr(cls, "stride_field", None)} <= names:
            raise ValueError(f"{cls.__name__} is not a vision block: a VisionBlock dataclass with a width field "
                             f"and its stride_field among its fields")
        cls.kind = kind
        VISION_BLOCKS[kind] = cls
        return cls
    return decorate


def register_vision_encoder(block: type):
    """Class decorator: ``@register_vision_encoder(ConvConfig)`` on the encoder that a VisionConfig holding
    that block builds (``cls(cfg.vision.encoder)``); the block must be registered, and gets one encoder."""
    def decorate(cls):
        kind = getattr(block, "kind", None)
        if VISION_BLOCKS.get(kind) is not block:
            raise ValueError(f"{cls.__name__} registers for {getattr(block, '__name__', block)!r}, which is not "
                             f"a registered vision block ({', '.join(b.__name__ for b in VISION_BLOCKS.values())})")
        if VISION_ENCODERS.get(kind, cls) is not cls:
            raise ValueError(f"vision kind {kind!r} is registered twice ({VISION_ENCODERS[kind].__name__}, "
                             f"{cls.__name__})")
        VISION_ENCODERS[kind] = cls
        return cls
    return decorate


def _power_of_two(n: int) -> bool:
    return n >= 2 and not n & (n - 1)


@dataclass(frozen=True)
class VisionBlock:
    """What every kind's block provides: the token width (a ``width`` field) and the token tiling."""

    kind: ClassVar[str]
    stride_field: ClassVar[str]        # the field that is ``token_stride``, named in errors

    @property
    def token_stride(self) -> int:
        return getattr(self, self.stride_field)

    @property
    def extra_tokens(self) -> int:
        return 0


@vision_block("vit")
@dataclass(frozen=True)
class ViTConfig(VisionBlock):
    """A DINOv2-style ViT (pre-norm blocks with LayerScale; slim_policy.vision). Defaults: DINOv2-B/14."""

    stride_field: ClassVar[str] = "patch_size"

    patch_size: int = 14               # patch side in pixels
    width: int = 768
    depth: int = 12
    heads: int = 12
    mlp_ratio: float = 4.0
    # Side of the learned position-embedding grid. DINOv2 was trained at 518 px = 37 x 14, so its table has
    # 37 x 37 + 1 rows; it is interpolated to image_size // patch_size at run time.
    pos_grid: int = 37
    num_registers: int = 0             # DINOv2 "with registers" checkpoints use 4
    layerscale_init: float = 1e-5
    norm_eps: float = 1e-6

    def __post_init__(self) -> None:
        if self.patch_size < 1 or self.heads < 1 or self.width % self.heads:
            raise ValueError(f"a ViT needs patch_size >= 1 and a width divisible by its heads, got patch_size "
                             f"{self.patch_size}, width {self.width}, heads {self.heads}")


@vision_block("conv")
@dataclass(frozen=True)
class ConvConfig(VisionBlock):
    """A small ResNet-style conv net for from-scratch training on little data (slim_policy.conv_encoder):
    ``stride`` is its total stride (one grid cell per token), ``width`` the channels of its last stage,
    ``depth`` the residual blocks per stage; with ``keypoints`` > 0 each view gains one token carrying that
    many spatial-softmax keypoints read from the stride-``keypoint_stride`` feature map."""

    stride_field: ClassVar[str] = "stride"

    stride: int = 16                   # total stride, a power of 2: cells of stride x stride pixels
    width: int = 128
    depth: int = 1
    norm_groups: int = 8               # GroupNorm groups (reduced to a divisor of the channels)
    keypoints: int = 0                 # spatial-softmax keypoints per view (0 = no keypoint token)
    keypoint_stride: int = 4           # the feature map (its stride) the keypoints are read from
    norm_eps: float = 1e-6             # the final LayerNorm over every token

    def __post_init__(self) -> None:
        if not _power_of_two(self.stride):
            raise ValueError(f"a conv encoder's stride is its total stride: a power of 2 >= 2, got {self.stride}")
        if self.keypoints < 0:
            raise ValueError(f"keypoints must be >= 0, got {self.keypoints}")
        if self.keypoints and (not _power_of_two(self.keypoint_stride) or self.keypoint_stride > self.stride):
            raise ValueError(f"keypoints need a keypoint_stride that is a power of 2 in [2, stride={self.stride}], "
                             f"got {self.keypoint_stride}")

    @property
    def extra_tokens(self) -> int:
        return 1 if self.keypoints else 0          # the keypoint token


@dataclass(frozen=True)
class VisionConfig:
    """The visual encoder, returning dense patch tokens per view: ``patches_per_view`` tokens of ``width``."""

    image_size: int = 224              # every view is resized to image_size x image_size before the encoder
    num_views: int = 2                 # workspace + wrist
    encoder: VisionBlock = field(default_factory=ViTConfig)   # the block of one registered kind

    def __post_init__(self) -> None:
        if VISION_BLOCKS.get(getattr(self.encoder, "kind", None)) is not type(self.encoder):
            raise ValueError(f"vision.encoder must be the config block of a vision kind "
                             f"({', '.join(b.__name__ for b in VISION_BLOCKS.values())}), got "
                             f"{type(self.encoder).__name__}")
        stride = self.encoder.token_stride
        if self.image_size % stride:
            raise ValueError(f"image_size {self.image_size} is not a multiple of the {self.kind} encoder's "
                             f"{self.encoder.stride_field} {stride}")

    @property
    def kind(self) -> str:
        return self.encoder.kind

    def with_encoder(self, **changes: Any) -> "VisionConfig":
        """A variant whose block has ``changes`` (``dataclasses.replace`` one level down)."""
        return replace(self, encoder=replace(self.encoder, **changes))

    @property
    def width(self) -> int:
        """Width of every token the encoder emits."""
        return self.encoder.width

    @property
    def grid(self) -> int:
        return self.image_size // self.encoder.token_stride

    @property
    def patches_per_view(self) -> int:
        """Tokens per view: the grid cells, plus what the kind adds (the conv net's keypoint token)."""
        return self.grid * self.grid + self.encoder.extra_tokens


# ---- the flat format of older checkpoints -----------------------------------------------------------------
# Before the blocks, a checkpoint's vision dict held the fields of both kinds in one namespace, and each
# encoder ignored the other kind's fields. Where each flat field goes, by kind (the conv net's total stride
# was called patch_size); a field missing from a kind's map was read by no part of that kind's model, so
# dropping it changes neither the architecture nor the outputs. This table is history: a new kind never
# had a flat form.
_FLAT_SHARED = ("image_size", "num_views")
_FLAT_TO_BLOCK = {
    "vit": {"patch_size": "patch_size", "width": "width", "depth": "depth", "heads": "heads",
            "mlp_ratio": "mlp_ratio", "pos_grid": "pos_grid", "num_registers": "num_registers",
            "layerscale_init": "layerscale_init", "norm_eps": "norm_eps"},
    "conv": {"patch_size": "stride", "width": "width", "depth": "depth", "norm_groups": "norm_groups",
             "keypoints": "keypoints", "keypoint_stride": "keypoint_stride", "norm_eps": "norm_eps"},
}
# Flat fields added after the first checkpoints, with the value every older one implies (a checkpoint
# written before ``kind`` existed holds a ViT; before keypoints, none).
_FLAT_ADDED_LATER = {"kind": "vit", "norm_groups": 8, "keypoints": 0, "keypoint_stride": 4}
# Flat values another kind's model did depend on: the flat validation refused keypoints on a ViT (they
# would have added a token), so a flat dict that has them is not a ViT we can read.
_FLAT_REFUSED = {"vit": {"keypoints": 0}}
FLAT_FIELDS = frozenset(_FLAT_SHARED) | {"kind"} | {k for m in _FLAT_TO_BLOCK.values() for k in m}


def is_flat_dict(data: Mapping[str, Any]) -> bool:
    """Whether a vision dict is in the flat format: no ``encoder`` block, and block fields at its top level
    (a current dict that lost its block is reported as that, not as a broken flat one)."""
    return "encoder" not in data and bool(set(data) - {*_FLAT_SHARED, "kind"})


def from_flat_dict(data: Mapping[str, Any], where: str) -> dict[str, Any]:
    """A flat vision dict -> the same config in the current format (``{image_size, num_views, kind,
    encoder}``). As strict as any config read: an unknown or missing flat field is an error."""
    data = {**_FLAT_ADDED_LATER, **data}
    unknown, missing = sorted(set(data) - FLAT_FIELDS), sorted(FLAT_FIELDS - set(data))
    if unknown or missing:
        problem = f"unknown field(s) {unknown}" if unknown else f"missing field(s) {missing}"
        raise ValueError(f"{where}: {problem}")
    kind = data["kind"]
    if kind not in _FLAT_TO_BLOCK:
        raise ValueError(f"{where}: kind {kind!r} is not one of the flat format's kinds {sorted(_FLAT_TO_BLOCK)}")
    for name, value in _FLAT_REFUSED.get(kind, {}).items():
        if data[name] != value:
            raise ValueError(f"{where}: a {kind} encoder with {name}={data[name]!r} is not a config this code "
                             f"can read (the flat format allowed only {value!r})")
    block = {new: data[old] for old, new in _FLAT_TO_BLOCK[kind].items()}
    return {**{k: data[k] for k in _FLAT_SHARED}, "kind": kind, "encoder": block}
