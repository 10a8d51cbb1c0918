"""The conv encoder behind the vision seam: token layout, per-sample independence, locality, the model
building it from one config value, and a Stage-1 step through it (EMA target included)."""
import dataclasses

import pytest
import torch

from slim_policy.config import get_config
from slim_policy.conv_encoder import ConvEncoder, SpatialSoftmaxKeypoints, stage_channels
from slim_policy.ema import EmaEncoder
from slim_policy.model import build_model
from slim_policy.objectives import stage1_loss, stage2_loss
from slim_policy.testing import random_batch, torch_threads


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _hash_cpu(image_size, **block):
    # The cpu preset's encoder at stride 8 unless told otherwise: these tests pin the grid they reason about.
    cfg = get_config("cpu")
    # No keypoint token unless asked for, so the tokens are exactly the grid's cells.
    v = dataclasses.replace(cfg.vision.with_encoder(**{"stride": 8, "keypoints": 0, **block}), image_size=image_size)
    return dataclasses.replace(cfg, vision=v, language=dataclasses.replace(cfg.language, encoder="hash"),
                               max_obs_positions=1 + 4 * v.patches_per_view)


def _encoder(cfg, seed=0):
    enc = ConvEncoder(cfg.vision.encoder)
    enc.init_weights(torch.Generator().manual_seed(seed))
    return enc.eval()


def test_cells_are_the_dense_tokens():
    cfg = _hash_cpu(image_size=32)
    assert stage_channels(cfg.vision.encoder) == [32, 64, 128]                 # doubling to width, one per halving
    out = _encoder(cfg)(torch.randn(3, 2, 3, 32, 32))
    assert out.shape == (3, 2, cfg.vision.patches_per_view, cfg.vision.width) == (3, 2, 16, 128)


def test_samples_do_not_mix_and_cells_are_local():
    # GroupNorm normalises per sample, so a sample's tokens do not depend on the rest of the batch.
    cfg = _hash_cpu(image_size=64)
    enc = _encoder(cfg)
    x = torch.randn(4, 2, 3, 64, 64)
    torch.testing.assert_close(enc(x)[1:2], enc(x[1:2]), rtol=1e-4, atol=1e-5)
    # A change in the top-left corner of one view leaves far-away cells of that view untouched... up to
    # GroupNorm's per-sample statistics, which move every cell a little; the near cell moves far more.
    y = x.clone()
    y[0, 0, :, :8, :8] += 3.0
    delta = (enc(y)[0, 0] - enc(x)[0, 0]).abs().mean(-1).view(8, 8)     # (grid, grid)
    assert delta[0, 0] > 5 * delta[-1, -1]


def test_model_builds_the_kind_and_trains_through_it():
    cfg = _hash_cpu(image_size=32)
    model = build_model(cfg, seed=0)
    assert isinstance(model.vision, ConvEncoder)
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(0))
    ema = EmaEncoder(model.vision, cfg.ema_momentum)
    out = stage1_loss(model, ema, batch, torch.Generator().manual_seed(1))
    out["loss"].backward()
    assert out["fdm_target"].shape == (2, cfg.num_future_slots, cfg.vision.width)
    assert model.vision.stem[0].weight.grad.abs().sum() > 0
    assert torch.isfinite(stage2_loss(model, batch, torch.Generator().manual_seed(2))["loss"])
    # The ViT stays the default kind: the same config with kind="vit" builds the DINOv2-shaped encoder.
    vit = dataclasses.replace(get_config("tiny"), language=cfg.language)
    assert type(build_model(vit).vision).__name__ == "VisionTransformer"


def test_dinov2_weights_refuse_a_conv_encoder(tmp_path):
    with pytest.raises(ValueError, match="'conv' encoder"):
        build_model(_hash_cpu(image_size=32), vision_weights=str(tmp_path / "x.safetensors"))


def test_keypoints_are_the_expected_coordinates_of_their_heat_maps():
    kp = SpatialSoftmaxKeypoints(channels=2, keypoints=2)
    with torch.no_grad():
        kp.heat.weight.zero_()
        kp.heat.bias.zero_()
        kp.heat.weight[0, 0] = kp.heat.weight[1, 1] = 1.0
        kp.log_temperature.fill_(-3.0)                       # sharp: the softmax is nearly one-hot
    f = torch.zeros(1, 2, 8, 8)
    f[0, 0, 1, 6] = 5.0                                     # keypoint 0: row 1, column 6
    f[0, 1, 7, 0] = 5.0                                     # keypoint 1: row 7, column 0
    xy = kp(f)[0]                                           # (x0, x1, y0, y1)
    centre = lambda i: -1 + (2 * i + 1) / 8                 # cell centres in [-1, 1]
    torch.testing.assert_close(xy, torch.tensor([centre(6), centre(0), centre(1), centre(7)]), atol=1e-3, rtol=0)
    # A flat map gives the image centre.
    torch.testing.assert_close(kp(torch.zeros(1, 2, 8, 8))[0], torch.zeros(4), atol=1e-6, rtol=0)


def test_keypoint_token_follows_the_cells_and_trains():
    cfg = _hash_cpu(image_size=32, keypoints=8, keypoint_stride=4)
    assert cfg.vision.patches_per_view == 16 + 1
    enc = _encoder(cfg)
    x = torch.randn(3, 2, 3, 32, 32)
    out = enc(x)
    assert out.shape == (3, 2, 17, 128)
    # The keypoint token sees the whole view: a change anywhere moves it.
    y = x.clone()
    y[0, 0, :, -4:, -4:] += 3.0
    assert (enc(y)[0, 0, -1] - out[0, 0, -1]).abs().max() > 1e-4
    model = build_model(cfg, seed=0)
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(0))
    loss = stage2_loss(model, batch, torch.Generator().manual_seed(1))["loss"]
    loss.backward()
    assert model.vision.keypoints.heat.weight.grad.abs().sum() > 0
    assert model.vision.keypoints.log_temperature.grad is not None
