"""Stage-2 step-cost levers: a frozen encoder, view latents cached once per augmentation draw, and the
photometric augmentation that goes with them (issue 29)."""
import json

import pytest
import torch
from safetensors.torch import load_file

import test_slim_train_support as sup
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.testing import torch_threads
from slim_policy.train.augment import jitter_factors, photometric
from slim_policy.train.config import TrainConfig
from slim_policy.train.latent_cache import LatentCache
from slim_policy.train.loop import train
from slim_policy.train.options import identity, resolve_configs
from slim_policy.vision import IMAGENET_MEAN, IMAGENET_STD


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def stage1(tmp_path_factory):
    out = tmp_path_factory.mktemp("levers") / "s1"
    train(sup.options(out, steps=2))
    return out


def _stage2(tmp_path, stage1, name, *extra, steps=3, **changes):
    out = tmp_path / name
    train(sup.options(out, stage=2, steps=steps, init=str(stage1), extra=extra, **changes))
    return out


def _weights(run):
    return load_file(str(resolve_checkpoint(run) / "model.safetensors"))


def _losses(run):
    return [json.loads(line)["loss"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_frozen_vision_keeps_the_encoder_and_trains_the_rest(tmp_path, stage1):
    start = _weights(stage1)
    frozen = _weights(_stage2(tmp_path, stage1, "frozen", "train.freeze_vision=true"))
    tuned = _weights(_stage2(tmp_path, stage1, "tuned"))
    vision = [k for k in start if k.startswith("vision.")]
    assert vision and all(torch.equal(frozen[k], start[k]) for k in vision)
    assert any(not torch.equal(tuned[k], start[k]) for k in vision)          # the default fine-tunes it
    assert any(not torch.equal(frozen[k], start[k]) for k in start if k.startswith("trunk."))
    run = json.loads((tmp_path / "frozen" / "run.json").read_text())
    assert run["identity"]["train_config"]["freeze_vision"] is True


def test_the_latent_cache_trains_like_the_frozen_encoder(tmp_path, stage1):
    """Without augmentation a cached latent is the encoder's output, stored in float16: the losses track
    the uncached frozen run to float16 precision, and the trained weights stay close."""
    frozen = _stage2(tmp_path, stage1, "frozen", "train.freeze_vision=true")
    cached = _stage2(tmp_path, stage1, "cached", "train.freeze_vision=true", "train.latent_draws=2")
    a, b = _losses(frozen), _losses(cached)
    assert a[0] == pytest.approx(b[0], rel=2e-3) and a != b
    wa, wb = _weights(frozen), _weights(cached)
    assert max((wa[k] - wb[k]).abs().max().item() for k in wa) < 1e-3


def test_cached_run_resumes_to_the_same_bits(tmp_path, stage1):
    extra = ("train.freeze_vision=true", "train.latent_draws=2", "train.shift_pad=2",
             "train.color_jitter=0.3,0.3,0.2,0.05")
    whole = _stage2(tmp_path, stage1, "whole", *extra, steps=4)
    part = tmp_path / "part"
    train(sup.options(part, stage=2, steps=4, init=str(stage1), extra=extra),
          on_step=lambda step, record: _stop_at(step, 2))
    train(sup.options(part, stage=2, steps=4, init=str(stage1), extra=extra))     # resumes, rebuilds the draw
    assert _losses(whole) == _losses(part)
    assert all(torch.equal(v, _weights(part)[k]) for k, v in _weights(whole).items())


def _stop_at(step, at):
    import os
    import signal
    if step == at:
        os.kill(os.getpid(), signal.SIGINT)      # the trainer stops after this step, with a checkpoint


def test_draws_differ_and_each_is_rebuilt_identically():
    class Views:                                   # 5 windows of two 8-px views with distinct content
        def __init__(self):
            g = torch.Generator().manual_seed(1)
            self.frames = torch.randint(0, 256, (5, 2, 8, 8, 3), generator=g, dtype=torch.uint8)

        def __len__(self):
            return len(self.frames)

        def __getitem__(self, i):
            return {"a": self.frames[i, 0], "b": self.frames[i, 1]}

    def encode(images):                            # (b, V, 3, S, S) -> (b, V, 3): per-view channel means
        return images.mean((3, 4))

    def cache():
        return LatentCache(Views(), encode, ("a", "b"), 8, draws=2, seed=3, shift_pad=1,
                           color_jitter=(0.3, 0.3, 0.2, 0.05), quiet=True)

    idx = torch.tensor([4, 0, 2])
    first = cache()
    d0, d1 = first.latents(0, idx), first.latents(1, idx)
    assert d0.shape == (3, 2, 3) and d0.dtype == torch.float32 and not torch.equal(d0, d1)
    assert torch.equal(cache().latents(1, idx), d1)                 # another process, same bits
    assert torch.equal(first.latents(0, torch.tensor([2])), d0[2:])  # a window's latent is batch-independent
    with pytest.raises(ValueError, match="out of range"):
        first.latents(2, idx)


def test_photometric_jitter_changes_colour_within_range():
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(4, 2, 3, 16, 16, generator=g)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 1, 3, 1, 1)
    factors = jitter_factors(4, 2, (0.3, 0.3, 0.2, 0.05), g)
    assert ((factors[..., :3] - 1).abs() <= torch.tensor([0.3, 0.3, 0.2])).all()
    assert (factors[..., 3].abs() <= 0.05).all() and len(set(factors[..., 0].flatten().tolist())) == 8
    out = photometric((rgb - mean) / std, factors) * std + mean
    assert out.shape == rgb.shape and out.min() >= -1e-6 and out.max() <= 1 + 1e-6
    assert (out - rgb).abs().mean() > 0.01
    # Brightness alone scales the pixels (until they clip).
    only_brightness = torch.tensor([1.2, 1.0, 1.0, 0.0]).expand(4, 2, 4)
    bright = photometric((rgb - mean) / std, only_brightness) * std + mean
    assert torch.allclose(bright, (rgb * 1.2).clamp(0, 1), atol=1e-5)
    # A hue shift keeps each pixel's grey level (it turns the chroma plane).
    only_hue = torch.tensor([1.0, 1.0, 1.0, 0.1]).expand(4, 2, 4)
    turned = photometric((rgb - mean) / std, only_hue) * std + mean
    luma = torch.tensor([0.299, 0.587, 0.114]).view(1, 1, 3, 1, 1)
    unclipped = ((turned > 1e-4) & (turned < 1 - 1e-4)).all(2, keepdim=True)
    diff = ((turned - rgb) * luma).sum(2, keepdim=True)
    assert diff[unclipped].abs().max() < 1e-4 and not torch.allclose(turned, rgb, atol=1e-3)


def test_lever_settings_are_checked_and_old_runs_keep_their_identity(tmp_path):
    with pytest.raises(ValueError, match="needs freeze_vision"):
        TrainConfig(name="x", latent_draws=2)
    with pytest.raises(ValueError, match="color_jitter"):
        TrainConfig(name="x", color_jitter=(0.3, 0.3, 0.2, 0.9))
    with pytest.raises(ValueError, match="Stage 2"):
        train(sup.options(tmp_path / "s1", extra=("train.freeze_vision=true",)))
    # A run recorded before the levers existed has no such fields: at their defaults they stay out.
    opts = sup.options(tmp_path / "r", stage=2)
    model_cfg, train_cfg = resolve_configs(opts)
    fields = identity(opts, model_cfg, train_cfg, 4, 6, 10)["train_config"]
    assert not {"freeze_vision", "latent_draws", "color_jitter"} & set(fields)
