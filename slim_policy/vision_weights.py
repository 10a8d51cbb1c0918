"""Load a real DINOv2 checkpoint (official facebookresearch key layout) into VisionTransformer.

Accepted files: ``.safetensors``, or a ``.pth``/``.pt`` state dict read with ``torch.load(weights_only=True)``
(the restricted loader that rebuilds tensors only and refuses arbitrary objects). The keys must match the
module exactly: a missing key, an unexpected key or a wrong shape is an error that names the keys, so a
ViT-S or a "with registers" checkpoint cannot be half-loaded into the wrong configuration.
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Mapping

import torch
from safetensors.torch import load_file

from slim_policy.vision import VisionTransformer

_SHOWN = 8   # how many offending keys an error message lists


class VisionWeightsError(ValueError):
    """A DINOv2 checkpoint does not fit the configured encoder."""


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"vision weights file not found: {path}")
    if path.suffix == ".safetensors":
        return load_file(str(path))
    if path.suffix in (".pth", ".pt", ".bin"):
        try:
            state = torch.load(str(path), map_location="cpu", weights_only=True)
        except pickle.UnpicklingError:
            raise VisionWeightsError(f"{path} holds pickled Python objects besides tensors, which are never "
                                     "loaded (only a plain state dict is read, weights_only=True): save "
                                     "model.state_dict() with torch.save, or use .safetensors") from None
        except (RuntimeError, EOFError, OSError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise VisionWeightsError(f"{path} cannot be read as a PyTorch state dict: {first}") from None
        if not isinstance(state, Mapping):
            raise VisionWeightsError(f"{path} holds a {type(state).__name__}, not a state dict")
        return dict(state)
    raise VisionWeightsError(f"{path}: unsupported extension {path.suffix!r} (use .safetensors or .pth)")


def _listing(keys: list[str]) -> str:
    more = f" (+{len(keys) - _SHOWN} more)" if len(keys) > _SHOWN else ""
    return ", ".join(keys[:_SHOWN]) + more


def load_state_dict_strict(encoder: VisionTransformer, state: Mapping[str, torch.Tensor], source: str) -> None:
    expected = encoder.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    problems = []
    if missing:
        problems.append(f"missing keys: {_listing(missing)}")
    if unexpected:
        problems.append(f"unexpected keys: {_listing(unexpected)}")
    wrong = [f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}" for k, v in expected.items()
             if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if wrong:
        problems.append(f"wrong shapes (checkpoint != encoder): {_listing(wrong)}")
    if problems:
        cfg = encoder.cfg
        raise VisionWeightsError(
            f"{source} does not fit the configured encoder (ViT block: width {cfg.width}, depth {cfg.depth}, patch "
            f"{cfg.patch_size}, pos_grid {cfg.pos_grid}, registers {cfg.num_registers}): " + "; ".join(problems))
    encoder.load_state_dict(state, strict=True)


def load_vision_weights(encoder: VisionTransformer, path: str | Path) -> None:
    load_state_dict_strict(encoder, read_state_dict(path), str(path))
