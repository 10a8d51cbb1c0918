"""Stage-1/Stage-2 objectives and the EMA target encoder."""
import pytest
import torch

from slim_policy.ema import EmaEncoder
from slim_policy.model import build_model
from slim_policy.objectives import future_latent_loss, stage1_loss, stage2_loss
from slim_policy.testing import random_batch, tiny_hash_config, torch_threads


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture()
def parts():
    cfg = tiny_hash_config()
    model = build_model(cfg, seed=0).train()
    ema = EmaEncoder(model.vision, cfg.ema_momentum)
    return cfg, model, ema, random_batch(cfg, 2, torch.Generator().manual_seed(0))


def test_ema_update_arithmetic(parts):
    _, model, _, _ = parts
    ema = EmaEncoder(model.vision, momentum=0.75)
    before = [p.clone() for p in ema.encoder.parameters()]
    with torch.no_grad():
        for p in model.vision.parameters():
            p.add_(1.0)
    ema.update(model.vision)
    for b, e, o in zip(before, ema.encoder.parameters(), model.vision.parameters()):
        torch.testing.assert_close(e, 0.75 * b + 0.25 * o, rtol=0, atol=1e-6)
        assert (e - b).abs().max() > 0.2                  # it moved by (1 - m) * 1 = 0.25
    # Momentum 0.999, twice: target = m^2 t0 + (1 - m^2) o when the online weights stay fixed.
    ema = EmaEncoder(model.vision, momentum=0.999)
    t0 = next(ema.encoder.parameters()).clone()
    with torch.no_grad():
        next(model.vision.parameters()).mul_(-1.0)
    o = next(model.vision.parameters())
    ema.update(model.vision)
    ema.update(model.vision)
    torch.testing.assert_close(next(ema.encoder.parameters()), 0.999 ** 2 * t0 + (1 - 0.999 ** 2) * o,
                               rtol=1e-5, atol=1e-6)


def test_stage1_no_gradient_into_target(parts):
    cfg, model, ema, batch = parts
    out = stage1_loss(model, ema, batch, torch.Generator().manual_seed(1))
    out["loss"].backward()
    assert all(p.grad is None and not p.requires_grad for p in ema.parameters())
    assert not ema.training
    assert model.vision.patch_embed.proj.weight.grad is not None           # the online encoder learns
    assert model.future_slots.grad is not None and model.future_head.fc2.weight.grad is not None
    # The EMA copy is not part of the policy (not in its parameters, optimiser or checkpoint).
    policy_ids = {id(p) for p in model.parameters()}
    assert not any(id(p) in policy_ids for p in ema.parameters())
    torch.testing.assert_close(out["loss"], cfg.idm_weight * out["idm"] + cfg.fdm_weight * out["fdm"])


def test_future_loss_detaches_target():
    pred = torch.randn(2, 5, 8, requires_grad=True)
    target = torch.randn(2, 5, 8, requires_grad=True)
    future_latent_loss(pred, target).backward()
    assert pred.grad is not None and target.grad is None
    assert future_latent_loss(target, target * 3.0 + 1.0).item() < 1e-5   # LayerNorm makes it scale-free


def test_stage2_is_deterministic_given_the_generator(parts):
    _, model, _, batch = parts
    a = stage2_loss(model, batch, torch.Generator().manual_seed(5))["loss"]
    b = stage2_loss(model, batch, torch.Generator().manual_seed(5))["loss"]
    c = stage2_loss(model, batch, torch.Generator().manual_seed(6))["loss"]
    assert a.item() == b.item() and a.item() != c.item()


def test_stage1_needs_future_images(parts):
    _, model, ema, batch = parts
    batch.future_images = None
    with pytest.raises(ValueError, match="future_images"):
        stage1_loss(model, ema, batch, None)
