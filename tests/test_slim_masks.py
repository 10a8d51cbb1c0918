"""Objective-specific attention masks, checked by behaviour: perturb the actions, watch the outputs."""
import pytest
import torch

from slim_policy.config import TrunkConfig
from slim_policy.model import SlimModel
from slim_policy.testing import random_batch, tiny_hash_config, torch_threads
from slim_policy.trunk import joint_mask


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def setup():
    cfg = tiny_hash_config()
    model = SlimModel(cfg, generator=torch.Generator().manual_seed(0)).eval()
    # Non-zero AdaLN so the conditioning paths are exercised too (they start at zero).
    with torch.no_grad():
        for block in model.trunk.blocks:
            for s in (block.obs, block.act):
                s.modulation.weight.normal_(0, 0.02, generator=torch.Generator().manual_seed(1))
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(2))
    with torch.no_grad():
        latent = model.encode_views(batch.images)
    return cfg, model, batch, latent


def _other_actions(batch):
    """Actions unlike the batch's, the same in every run (a seeded draw, not the global generator)."""
    return torch.randn(batch.actions.shape, generator=torch.Generator().manual_seed(3)) * 3


def _run(model, batch, latent, objective, actions, tau, future=None):
    with torch.no_grad():
        return model(objective, latent, batch.proprio, actions, tau, batch.lang, batch.lang_mask, future)


@pytest.mark.parametrize("objective", ["policy", "idm"])
def test_observation_rows_never_see_actions(setup, objective):
    cfg, model, batch, latent = setup
    future = latent.flip(0) if objective == "idm" else None
    tau = torch.tensor([0.3, 0.8])
    obs_a, act_a = _run(model, batch, latent, objective, batch.actions, tau, future)
    obs_b, act_b = _run(model, batch, latent, objective, _other_actions(batch), tau, future)
    torch.testing.assert_close(obs_a, obs_b, rtol=0, atol=1e-6)                  # every obs row unchanged
    assert (act_a - act_b).abs().max() > 1e-2                                       # the actions did change
    # Changing only tau (the action stream's condition) must not reach the observation stream either.
    obs_c, _ = _run(model, batch, latent, objective, batch.actions, torch.tensor([0.9, 0.1]), future)
    torch.testing.assert_close(obs_a, obs_c, rtol=0, atol=1e-6)


def test_fdm_future_slots_read_the_actions(setup):
    cfg, model, batch, latent = setup
    tau = torch.ones(2)
    obs_a, _ = _run(model, batch, latent, "fdm", batch.actions, tau)
    obs_b, _ = _run(model, batch, latent, "fdm", _other_actions(batch), tau)
    slots = slice(cfg.obs_len - cfg.num_future_slots, None)
    # Far above float noise (~1e-7). The untrained slots move by 4e-3..4e-2 over 200 draws of other actions,
    # so a threshold of 1e-2 with an unseeded draw failed about one run in eight.
    assert (obs_a[:, slots] - obs_b[:, slots]).abs().max() > 1e-4


def test_fdm_blocks_state_and_current_rows_directly():
    # With one block the only route from actions to an observation row is its own attention row, so the
    # state and current rows must be unchanged while the future slots change.
    cfg = tiny_hash_config(trunk=TrunkConfig(width=128, depth=1, heads=4))
    model = SlimModel(cfg, generator=torch.Generator().manual_seed(0)).eval()
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(5))
    with torch.no_grad():
        latent = model.encode_views(batch.images)
    obs_a, _ = _run(model, batch, latent, "fdm", batch.actions, torch.ones(2))
    obs_b, _ = _run(model, batch, latent, "fdm", -batch.actions, torch.ones(2))
    current = 1 + cfg.num_current_tokens
    torch.testing.assert_close(obs_a[:, :current], obs_b[:, :current], rtol=0, atol=1e-6)
    assert (obs_a[:, current:] - obs_b[:, current:]).abs().max() > 1e-4     # far above float noise (~1e-7)


def test_mask_tensor_layout():
    m = joint_mask(5, 3, 4, torch.device("cpu"))
    assert not m[:4, 5:].any() and m[4, 5:].all()          # blocked rows lose action columns only
    assert m[:, :5].all() and m[5:].all()                   # obs columns open; action rows see everything


def test_objective_and_future_are_checked(setup):
    _, model, batch, latent = setup
    with pytest.raises(ValueError, match="unknown objective"):
        _run(model, batch, latent, "bc", batch.actions, torch.ones(2))
    with pytest.raises(ValueError, match="IDM branch only"):
        _run(model, batch, latent, "policy", batch.actions, torch.ones(2), future=latent)
