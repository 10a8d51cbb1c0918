"""The DINOv2-layout encoder and the checkpoint loader (tested on state dicts saved from our module)."""
import dataclasses

import pytest
import torch
from safetensors.torch import save_file

from slim_policy.config import ViTConfig, get_config
from slim_policy.testing import torch_threads
from slim_policy.vision import VisionTransformer, preprocess
from slim_policy.vision_weights import VisionWeightsError, load_vision_weights

SMALL = ViTConfig(patch_size=14, width=32, depth=2, heads=2, pos_grid=4)   # fed 28-px views: 2 x 2 patches
OFFICIAL_BLOCK_KEYS = {"norm1.weight", "norm1.bias", "attn.qkv.weight", "attn.qkv.bias", "attn.proj.weight",
                       "attn.proj.bias", "ls1.gamma", "norm2.weight", "norm2.bias", "mlp.fc1.weight",
                       "mlp.fc1.bias", "mlp.fc2.weight", "mlp.fc2.bias", "ls2.gamma"}


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _vit(cfg=SMALL, seed=0):
    vit = VisionTransformer(cfg)
    vit.init_weights(torch.Generator().manual_seed(seed))
    return vit.eval()


def test_official_key_layout_and_paper_shapes():
    with torch.device("meta"):
        vit = VisionTransformer(get_config("paper").vision.encoder)
    keys = set(vit.state_dict())
    top = {"cls_token", "pos_embed", "mask_token", "patch_embed.proj.weight", "patch_embed.proj.bias",
           "norm.weight", "norm.bias"}
    assert keys == top | {f"blocks.{i}.{k}" for i in range(12) for k in OFFICIAL_BLOCK_KEYS}
    assert vit.pos_embed.shape == (1, 1370, 768)              # DINOv2-B/14: 37 x 37 + 1 at 518 px
    assert vit.patch_embed.proj.weight.shape == (768, 3, 14, 14)


def test_dense_tokens_per_view():
    vit = _vit()
    x = torch.randn(2, 3, 3, 28, 28)
    out = vit(x)
    assert out.shape == (2, 3, 4, 32)                          # (B, V, P, D), no CLS
    torch.testing.assert_close(vit(x[:, 1:2])[:, 0], out[:, 1], atol=1e-5, rtol=1e-5)   # views independent


@pytest.mark.parametrize("suffix", [".safetensors", ".pth"])
def test_loader_round_trip(tmp_path, suffix):
    src, dst = _vit(seed=1), _vit(seed=2)
    path = tmp_path / f"dinov2{suffix}"
    state = {k: v.contiguous() for k, v in src.state_dict().items()}
    save_file(state, str(path)) if suffix == ".safetensors" else torch.save(state, path)
    x = torch.randn(1, 2, 3, 28, 28)
    assert not torch.allclose(src(x), dst(x))
    load_vision_weights(dst, path)
    torch.testing.assert_close(dst(x), src(x), rtol=0, atol=0)


def test_loader_with_registers(tmp_path):
    cfg = dataclasses.replace(SMALL, num_registers=4)
    src = _vit(cfg, seed=1)
    path = tmp_path / "reg.safetensors"
    save_file({k: v.contiguous() for k, v in src.state_dict().items()}, str(path))
    dst = _vit(cfg, seed=2)
    load_vision_weights(dst, path)
    assert torch.equal(dst.register_tokens, src.register_tokens) and dst.register_tokens.shape == (1, 4, 32)
    with pytest.raises(VisionWeightsError, match=r"unexpected keys: register_tokens"):
        load_vision_weights(_vit(SMALL), path)


def test_loader_errors_name_the_problem(tmp_path):
    state = {k: v.contiguous() for k, v in _vit().state_dict().items()}
    missing = dict(state)
    del missing["blocks.1.ls2.gamma"]
    save_file(missing, str(tmp_path / "missing.safetensors"))
    with pytest.raises(VisionWeightsError, match=r"missing keys: blocks\.1\.ls2\.gamma"):
        load_vision_weights(_vit(), tmp_path / "missing.safetensors")
    extra = dict(state, **{"head.weight": torch.zeros(2, 2)})
    save_file(extra, str(tmp_path / "extra.safetensors"))
    with pytest.raises(VisionWeightsError, match=r"unexpected keys: head\.weight"):
        load_vision_weights(_vit(), tmp_path / "extra.safetensors")
    wide = {k: v.contiguous() for k, v in _vit(dataclasses.replace(SMALL, pos_grid=5)).state_dict().items()}
    save_file(wide, str(tmp_path / "wide.safetensors"))
    with pytest.raises(VisionWeightsError, match=r"wrong shapes .*pos_embed \(1, 26, 32\) != \(1, 17, 32\)"):
        load_vision_weights(_vit(), tmp_path / "wide.safetensors")
    with pytest.raises(FileNotFoundError, match="vision weights file not found"):
        load_vision_weights(_vit(), tmp_path / "nope.pth")


def test_preprocess_resizes_and_normalises():
    views = torch.full((1, 2, 224, 224, 3), 255, dtype=torch.uint8)
    out = preprocess(views, 64)
    assert out.shape == (1, 2, 3, 64, 64)
    torch.testing.assert_close(out[0, 0, :, 0, 0], (1 - torch.tensor([0.485, 0.456, 0.406])) /
                               torch.tensor([0.229, 0.224, 0.225]))


def test_build_model_loads_vision_weights(tmp_path):
    from slim_policy.model import build_model
    from slim_policy.testing import tiny_hash_config
    cfg = tiny_hash_config()
    src = _vit(cfg.vision.encoder, seed=9)
    path = tmp_path / "tiny_vit.safetensors"
    save_file({k: v.contiguous() for k, v in src.state_dict().items()}, str(path))
    model = build_model(cfg, seed=0, vision_weights=str(path))
    assert all(torch.equal(a, b) for a, b in zip(model.vision.state_dict().values(), src.state_dict().values()))
    with pytest.raises(VisionWeightsError, match="does not fit the configured encoder"):
        build_model(tiny_hash_config(vision=cfg.vision.with_encoder(width=48, heads=3)),
                    vision_weights=str(path))
