"""Shapes for both presets, cached == uncached sampling, and a tiny model that overfits one batch."""
import dataclasses

import pytest
import torch

from slim_policy.config import get_config
from slim_policy.model import SlimModel, build_model
from slim_policy.objectives import stage2_loss
from slim_policy.sampling import predict_chunk, sample_actions
from slim_policy.testing import random_batch, random_views, tiny_hash_config, torch_threads


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _shapes(model, cfg, latent, batch):
    b = latent.shape[0]
    assert latent.shape == (b, cfg.num_current_tokens, cfg.vision.width)
    tau = torch.full((b,), 0.5, device=latent.device)
    obs, act = model("policy", latent, batch["proprio"], batch["actions"], tau, batch["lang"], batch["mask"])
    assert obs.shape == (b, cfg.obs_len, cfg.trunk.width) and act.shape == (b, cfg.act_len, cfg.trunk.width)
    assert model.velocity(act).shape == (b, cfg.horizon, cfg.action_dim)
    obs, _ = model("idm", latent, batch["proprio"], batch["actions"], tau, batch["lang"], batch["mask"], latent)
    assert obs.shape == (b, cfg.obs_len, cfg.trunk.width)
    obs, _ = model("fdm", latent, batch["proprio"], batch["actions"], tau, batch["lang"], batch["mask"])
    assert model.future_prediction(obs).shape == (b, cfg.num_future_slots, cfg.vision.width)
    cache = model.build_cache(latent, batch["proprio"], batch["lang"], batch["mask"])
    assert len(cache.layers) == cfg.trunk.depth
    assert cache.layers[0].obs_k.shape == (b, cfg.trunk.heads, cfg.obs_len, cfg.trunk.width // cfg.trunk.heads)
    assert model.cached_velocity(cache, batch["actions"], tau).shape == (b, cfg.horizon, cfg.action_dim)


def _inputs(cfg, b, device, lang_len=5):
    return {"proprio": torch.zeros(b, cfg.proprio_dim, device=device),
            "actions": torch.zeros(b, cfg.horizon, cfg.action_dim, device=device),
            "lang": torch.zeros(b, lang_len, cfg.language.dim, device=device),
            "mask": torch.ones(b, lang_len, dtype=torch.bool, device=device)}


def test_paper_shapes_on_meta():
    cfg = get_config("paper")
    with torch.device("meta"):
        model = SlimModel(cfg)
        images = torch.empty(1, 2, 3, 224, 224)
        latent = model.encode_views(images)
        _shapes(model, cfg, latent, _inputs(cfg, 1, "meta"))


def test_tiny_shapes_real():
    cfg = tiny_hash_config()
    model = build_model(cfg).eval()
    views = random_views(cfg, 3, torch.Generator().manual_seed(0), size=224)
    with torch.no_grad():
        from slim_policy.vision import preprocess
        latent = model.encode_views(preprocess(views, cfg.vision.image_size))
        _shapes(model, cfg, latent, _inputs(cfg, 3, "cpu"))
        chunk = predict_chunk(model, views, torch.zeros(3, cfg.proprio_dim), torch.zeros(3, 4, cfg.language.dim),
                              torch.ones(3, 4, dtype=torch.bool), torch.Generator().manual_seed(0))
    assert chunk.shape == (3, cfg.horizon, cfg.action_dim) and torch.isfinite(chunk).all()


def test_bad_inputs_are_named():
    cfg = tiny_hash_config()
    model = build_model(cfg).eval()
    from slim_policy.vision import preprocess
    with pytest.raises(ValueError, match=r"\(B, V, H, W, 3\)"):
        preprocess(torch.zeros(1, 2, 3, 64, 64, dtype=torch.uint8), 64)
    with pytest.raises(ValueError, match="language embeddings"):
        model.lang_tokens(torch.zeros(1, 4, 512))


def test_cached_sampling_equals_uncached():
    cfg = tiny_hash_config()
    model = build_model(cfg, seed=3).eval()
    with torch.no_grad():   # non-zero AdaLN so the cached action path carries real conditioning
        for block in model.trunk.blocks:
            for s in (block.obs, block.act):
                s.modulation.weight.normal_(0, 0.05, generator=torch.Generator().manual_seed(4))
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(1))
    with torch.no_grad():
        latent = model.encode_views(batch.images)
    args = (model, latent, batch.proprio, batch.lang, batch.lang_mask)
    cached = sample_actions(*args, generator=torch.Generator().manual_seed(7), cached=True)
    uncached = sample_actions(*args, generator=torch.Generator().manual_seed(7), cached=False)
    torch.testing.assert_close(cached, uncached, rtol=0, atol=1e-5)
    other = sample_actions(*args, generator=torch.Generator().manual_seed(8), cached=True)
    assert (other - cached).abs().max() > 1e-3          # the comparison is not vacuous


def test_tiny_overfits_one_batch():
    # One batch = fixed observations, actions, tau and eps (the generator is reseeded every step).
    # The tiny preset at 32 px (16 patches per view) keeps this under a few seconds on 2 shared cores.
    cfg = tiny_hash_config(vision=dataclasses.replace(get_config("tiny").vision.with_encoder(pos_grid=4), image_size=32),
                           max_obs_positions=65)
    model = build_model(cfg, seed=0).train()
    batch = random_batch(cfg, 4, torch.Generator().manual_seed(0))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.0)
    losses = []
    for _ in range(50):
        loss = stage2_loss(model, batch, torch.Generator().manual_seed(123))["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] <= losses[0] / 10, losses[::10]
