"""Trainer features around the loop: normalisation inherited from --init, DINOv2 weights through
--vision-weights, random-shift augmentation, val-split learning curves, the Stage-2-only ablation, and
the pack -> train path (no demo files, precomputed language embeddings)."""
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

import test_slim_train_support as sup
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.testing import torch_threads
from slim_policy.train.augment import random_shift, shift_offsets
from slim_policy.train.loop import train
from slim_policy.train.options import resolve_configs
from slim_policy.vision import VisionTransformer


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def test_stage2_takes_the_norm_stats_of_its_init(tmp_path):
    train(sup.options(tmp_path / "s1", steps=1))
    ckpt = resolve_checkpoint(tmp_path / "s1")
    stats = json.loads((ckpt / "norm_stats.json").read_text())
    # Make the init's stats differ from what a refit on the same demos would give.
    stats["action"]["low"] = [v - 0.5 for v in stats["action"]["low"]]
    stats["proprio"]["high"] = [v + 0.25 for v in stats["proprio"]["high"]]
    (ckpt / "norm_stats.json").write_text(json.dumps(stats))
    train(sup.options(tmp_path / "s2", stage=2, steps=1, init=str(tmp_path / "s1")))
    assert json.loads((tmp_path / "s2" / "norm_stats.json").read_text()) == stats
    assert json.loads((resolve_checkpoint(tmp_path / "s2") / "norm_stats.json").read_text()) == stats
    # Without --init (the Stage-2-only ablation) the stats are fitted on the data, and the run says so.
    train(sup.options(tmp_path / "abl", stage=2, steps=1))
    assert json.loads((tmp_path / "abl" / "norm_stats.json").read_text()) != stats
    assert json.loads((tmp_path / "abl" / "run.json").read_text())["identity"]["ablation"] == "stage2_only"


def _random_dinov2_file(cfg, path):
    """A state dict in DINOv2's key layout with random values (std 1: far from our 0.02 init)."""
    with torch.device("meta"):
        shapes = {k: v.shape for k, v in VisionTransformer(cfg.vision.encoder).state_dict().items()}
    g = torch.Generator().manual_seed(5)
    state = {k: torch.randn(s, generator=g) for k, s in shapes.items()}
    save_file(state, str(path))
    return state


def test_vision_weights_start_the_encoder(tmp_path):
    opts = sup.options(tmp_path / "run", stage=2, steps=1, vision_weights=str(tmp_path / "dino.safetensors"))
    state = _random_dinov2_file(resolve_configs(opts)[0], tmp_path / "dino.safetensors")
    train(opts)
    trained = load_file(str(resolve_checkpoint(tmp_path / "run") / "model.safetensors"))
    # One step at a warmup learning rate moves a weight by ~lr; the file's values are O(1).
    for key in ("blocks.0.attn.qkv.weight", "patch_embed.proj.weight", "pos_embed"):
        assert (trained[f"vision.{key}"] - state[key]).abs().max() < 1e-2
    ident = json.loads((tmp_path / "run" / "run.json").read_text())["identity"]
    assert len(ident["vision_weights"]["sha256"]) == 64
    with pytest.raises(ValueError, match="--vision-weights or --init"):
        sup.options(tmp_path / "x", stage=2, init=str(tmp_path / "run"), vision_weights="w.safetensors")


def test_random_shift_moves_content_and_keeps_shape():
    g = torch.Generator().manual_seed(0)
    images = torch.arange(2 * 2 * 3 * 8 * 8, dtype=torch.float32).view(2, 2, 3, 8, 8)
    offsets = shift_offsets(2, 2, 2, g)
    assert offsets.min() >= 0 and offsets.max() <= 4
    out = random_shift(images, offsets, 2)
    assert out.shape == images.shape
    r, c = offsets[1, 0].tolist()
    # Interior pixels are the input moved by (r - pad, c - pad).
    assert torch.equal(out[1, 0, :, 3, 3], images[1, 0, :, 3 + r - 2, 3 + c - 2])
    assert torch.equal(random_shift(images, offsets, 0), images)
    fixed = torch.full((2, 2, 2), 2)                                     # offset = pad: no shift
    assert torch.equal(random_shift(images, fixed, 2), images)


def test_val_progress_is_written_with_real_scores(tmp_path):
    # 2 steps of the tiny model, val at step 1 and at the end, on one task's first val trial (the full
    # protocol episode: nothing about the episode is shortened).
    train(sup.options(tmp_path / "run", stage=2, steps=2, val_every=1, val_trials=1, val_tasks=(sup.TASK,),
                      plots=True))
    data = json.loads((tmp_path / "run" / "val_progress.json").read_text())
    assert [p["step"] for p in data["points"]] == [1, 2]
    for p in data["points"]:
        assert p["split"] == "val" and p["condition"] == "nominal" and p["errors"] == []
        assert set(p["per_task"]) == {sup.TASK} and 0.0 <= p["overall"] <= 100.0
    assert (tmp_path / "run" / "val_progress.png").stat().st_size > 1000


def test_pack_then_train_without_demo_files(tmp_path):
    from slim_policy.train.pack_subset import pack

    extra = ("vision.image_size=32",)
    summary = pack(str(sup.demo_dir()), tmp_path / "pack.npz", config="tiny",
                   overrides=("language.encoder=hash",) + extra, max_mib=1.0)
    assert summary["demos"] >= 1 and summary["mib"] <= 1.0
    with np.load(tmp_path / "pack.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        assert z["frames_workspace_rgb"].shape[1:] == (32, 32, 3) and meta["source_demos"] == 2
        assert len(z["demo_starts"]) == summary["demos"] + 1
    for stage in (1, 2):
        run = tmp_path / f"s{stage}"
        opts = sup.options(run, stage=stage, steps=2)
        opts = type(opts)(**{**opts.__dict__, "data": str(tmp_path / "pack.npz")})
        out = train(opts)
        assert out["step"] == 2
        rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        assert all(np.isfinite(r["loss"]) for r in rows)
        # The pack's stats are those of its whole source set.
        assert json.loads((run / "norm_stats.json").read_text()) == meta["norm_stats"]
    # A pack made for another image size is refused by name.
    opts = sup.options(tmp_path / "bad", stage=2, steps=1, extra=("vision.image_size=64",))
    with pytest.raises(ValueError, match="holds 32 px views"):
        train(type(opts)(**{**opts.__dict__, "data": str(tmp_path / "pack.npz")}))


def test_init_ignores_inference_only_fields_and_refuses_the_rest(tmp_path):
    train(sup.options(tmp_path / "s1", stage=1, steps=1))
    # Another Euler step count samples the same weights differently: Stage 2 may start from them.
    out = train(sup.options(tmp_path / "s2", stage=2, steps=1, init=str(tmp_path / "s1"),
                            extra=("num_flow_steps=7",)))
    assert out["step"] == 1
    saved = json.loads((next((tmp_path / "s2" / "checkpoints").iterdir()) / "config.json").read_text())
    assert saved["config"]["num_flow_steps"] == 7                         # the run's own value is what it saves
    with pytest.raises(ValueError, match=r"another model config \(differs in: horizon\)"):
        train(sup.options(tmp_path / "bad", stage=2, steps=1, init=str(tmp_path / "s1"), extra=("horizon=6",)))
    with pytest.raises(ValueError, match=r"another model config \(differs in: horizon\)"):   # not num_flow_steps
        train(sup.options(tmp_path / "bad2", stage=2, steps=1, init=str(tmp_path / "s1"),
                          extra=("horizon=6", "num_flow_steps=7")))


def test_pack_is_the_same_whatever_the_worker_count(tmp_path):
    from slim_policy.train.pack_subset import main as pack_main
    from slim_policy.train.pack_subset import pack

    over = ("language.encoder=hash", "vision.image_size=32")
    one = pack(str(sup.demo_dir()), tmp_path / "one.npz", config="tiny", overrides=over, max_mib=5.0)
    two = pack(str(sup.demo_dir()), tmp_path / "two.npz", config="tiny", overrides=over, max_mib=5.0, workers=2)
    assert one["demos"] == two["demos"] == 2
    with np.load(tmp_path / "one.npz") as a, np.load(tmp_path / "two.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            assert np.array_equal(a[key], b[key]), key
    with pytest.raises(ValueError, match="workers must be >= 1"):
        pack(str(sup.demo_dir()), tmp_path / "bad.npz", config="tiny", overrides=over, workers=0)
    with pytest.raises(SystemExit) as exit_info:                 # the CLI refuses it before reading anything
        pack_main(["--data", str(sup.demo_dir()), "--out", str(tmp_path / "bad.npz"), "--workers", "0"])
    assert exit_info.value.code == 2 and not (tmp_path / "bad.npz").exists()


def test_shift_augmentation_is_in_the_training_step_only(tmp_path):
    def first_loss(name, *extra):
        train(sup.options(tmp_path / name, stage=2, steps=1, extra=extra))
        return json.loads((tmp_path / name / "metrics.jsonl").read_text().splitlines()[0])["loss"]

    plain, again, shifted = first_loss("a"), first_loss("b"), first_loss("c", "train.shift_pad=3")
    assert plain == again != shifted                     # same seed: only the shift changes the step
