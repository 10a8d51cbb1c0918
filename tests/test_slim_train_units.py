"""Pieces of the trainer that need no data: schedule, groups, sampler, overrides, run identity, training
state round trip, collapse diagnostics, the masked and split-invariant flow loss."""
import dataclasses
import json

import pytest
import torch

from slim_policy.config import get_config
from slim_policy.ema import EmaEncoder
from slim_policy.model import SlimModel, build_model
from slim_policy.normalize import Normalizer, NormStats
from slim_policy.objectives import stage1_loss, stage2_loss
from slim_policy.testing import random_batch, tiny_hash_config, torch_threads
from slim_policy.train.config import get_train_config
from slim_policy.train.diagnostics import collapse_diagnostics
from slim_policy.train.loop import flow_draws, freeze_unused, unused_parameters
from slim_policy.train.optim import build_optimizer, component_of, param_groups
from slim_policy.train.options import TrainOptions, check_or_write_run, identity, resolve_configs
from slim_policy.train.sampler import GlobalBatchSampler
from slim_policy.train.schedule import learning_rate
from slim_policy.train.state import Position, load_training_state, save_training_checkpoint


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def test_schedule_warmup_then_cosine_to_floor():
    lrs = [learning_rate(s, 10, 100, 1e-4, 1e-6) for s in range(100)]
    assert lrs[0] == pytest.approx(1e-5) and lrs[9] == pytest.approx(1e-4)          # linear warmup
    assert all(a < b for a, b in zip(lrs[:10], lrs[1:10]))
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:]))                          # then never rises
    assert lrs[-1] == pytest.approx(1e-6)                                           # ends at the floor
    assert lrs[10 + 45] == pytest.approx((1e-4 + 1e-6) / 2, rel=0.05)                # cosine midpoint


def test_paper_groups_and_optimizer_recipe():
    with torch.device("meta"):
        model = SlimModel(get_config("paper"))
    cfg = get_train_config("paper")
    groups = param_groups(model, cfg)
    seen = [id(p) for g in groups for p in g["params"]]
    assert len(seen) == len(set(seen)) == sum(1 for p in model.parameters())          # each exactly once
    lr = {g["name"]: g["base_lr"] for g in groups}
    assert lr["action/decay"] == 1e-4 and lr["vision/decay"] == 1e-5 and cfg.lr_rest == 2.5e-5
    # The paper's appendix: the action model (trunk 377.96M + interfaces 7.60M) is 385.56M; nothing of
    # SlimModel is left over for the 2.5e-5 group.
    action = sum(p.numel() for g in groups if g["name"].startswith("action/") for p in g["params"])
    assert action == pytest.approx(385.56e6, rel=1e-3)
    assert not [g for g in groups if g["name"].startswith("rest/")]
    for g in groups:
        assert all((p.dim() >= 2) == g["name"].endswith("/decay") for p in g["params"])
        assert g["weight_decay"] == (0.01 if g["name"].endswith("/decay") else 0.0)
    assert component_of("trunk.blocks.3.act.qkv.weight") == "action"
    assert component_of("trunk.blocks.3.obs.qkv.weight") == component_of("obs_pos") == "action"
    assert component_of("velocity_head.fc2.weight") == component_of("time_mlp.0.bias") == "action"
    assert component_of("future_head.fc1.weight") == component_of("lang_proj.weight") == "action"
    assert component_of("some_new_module.weight") == "rest"
    assert component_of("vision.blocks.0.attn.qkv.weight") == "vision"
    vision = sum(p.numel() for g in groups if g["name"].startswith("vision/") for p in g["params"])
    assert vision == pytest.approx(86.58e6, rel=1e-3)
    opt = build_optimizer(model, cfg)
    assert opt.defaults["betas"] == (0.9, 0.95) and opt.defaults["eps"] == 1e-8
    assert (cfg.lr_min, cfg.grad_clip, cfg.precision, cfg.batch_size) == (1e-6, 1.0, "bf16", 128)
    assert (cfg.stage1.warmup_steps, cfg.stage2.warmup_steps, cfg.stage1.epochs, cfg.stage2.epochs) == (2000, 5000, 3, 40)


def test_sampler_is_deterministic_resumable_and_splits_the_global_batch():
    n, b = 103, 8
    full = list(GlobalBatchSampler(n, b, seed=4, epoch=2))
    assert len(full) == n // b and all(len(x) == b for x in full)
    assert full == list(GlobalBatchSampler(n, b, seed=4, epoch=2))                   # a pure function
    assert full[5:] == list(GlobalBatchSampler(n, b, seed=4, epoch=2, start=5))      # resume mid-epoch
    assert full != list(GlobalBatchSampler(n, b, seed=4, epoch=3))
    ranks = [list(GlobalBatchSampler(n, b, seed=4, epoch=2, rank=r, world=2)) for r in range(2)]
    assert [r0 + r1 for r0, r1 in zip(*ranks)] == full                               # union = global batch
    with pytest.raises(ValueError, match="split evenly"):
        GlobalBatchSampler(n, b, seed=0, epoch=0, world=3)


def test_overrides_and_run_identity(tmp_path):
    opts = TrainOptions(stage=1, config="tiny", data=str(tmp_path), out=str(tmp_path / "r"),
                        overrides=("vision.image_size=32", "language.encoder=hash", "train.stage1.warmup_steps=7",
                                   "train.betas=0.8,0.9"))
    model_cfg, train_cfg = resolve_configs(opts)
    assert model_cfg.vision.image_size == 32 and model_cfg.language.encoder == "hash"
    assert train_cfg.stage1.warmup_steps == 7 and train_cfg.betas == (0.8, 0.9)
    for bad, match in (("vision.nope=1", "no settable field 'nope'"), ("horizon=x", "expected int"),
                       ("vision=3", "is a group"), ("horizon", "not key=value")):
        with pytest.raises(ValueError, match=match):
            resolve_configs(dataclasses.replace(opts, overrides=(bad,)))
    ident = identity(opts, model_cfg, train_cfg, 4, 10, 50)
    check_or_write_run(tmp_path / "r", ident, {}, write=True)
    check_or_write_run(tmp_path / "r", ident, {}, write=False)                       # same command: fine
    with pytest.raises(ValueError, match="differs in: batch_size, seed"):
        check_or_write_run(tmp_path / "r", {**ident, "seed": 1, "batch_size": 8}, {}, write=False)
    assert "frame_cache" not in ident          # off: the identity of runs recorded before the option existed
    cached = identity(dataclasses.replace(opts, frame_cache=True), model_cfg, train_cfg, 4, 10, 50)
    with pytest.raises(ValueError, match="differs in: frame_cache"):   # its rounded frames change the run
        check_or_write_run(tmp_path / "r", cached, {}, write=False)
    s2 = TrainOptions(stage=2, config="tiny", data=str(tmp_path), out=str(tmp_path / "s2"))
    assert identity(s2, model_cfg, train_cfg, 4, 10, 50)["ablation"] == "stage2_only"
    assert identity(dataclasses.replace(opts, ema=False), model_cfg, train_cfg, 4, 10, 50)["ablation"] == "no_ema"
    with pytest.raises(ValueError, match="Stage 1 only"):
        TrainOptions(stage=2, config="tiny", data=".", out=".", ema=False)


def test_overrides_reach_the_vision_block_and_name_where_a_flat_field_went():
    opts = TrainOptions(stage=1, config="cpu", data=".", out=".",
                        overrides=("vision.image_size=32", "vision.encoder.keypoints=0", "vision.encoder.stride=8"))
    model_cfg, _ = resolve_configs(opts)
    assert model_cfg.vision.encoder == dataclasses.replace(get_config("cpu").vision.encoder, keypoints=0, stride=8)
    assert model_cfg.vision.image_size == 32 and model_cfg.vision.patches_per_view == 16
    for bad, match in (("vision.width=64", r"no settable field 'width' .*did you mean vision\.encoder\.width\?"),
                       ("vision.kind=vit", "kind follows from the other fields"),
                       ("vision.encoder.heads=2", "ConvConfig has no settable field 'heads'"),
                       ("vision.encoder.stride=12", "power of 2")):
        with pytest.raises(ValueError, match=match):
            resolve_configs(dataclasses.replace(opts, overrides=(bad,)))


def test_a_run_recorded_with_the_flat_vision_dict_still_resumes(tmp_path):
    from tests.helpers.flat_vision import FLAT_VISION
    opts = TrainOptions(stage=1, config="cpu", data=str(tmp_path), out=str(tmp_path / "r"))
    model_cfg, train_cfg = resolve_configs(opts)
    ident = identity(opts, model_cfg, train_cfg, 4, 10, 50)
    # As an older writer recorded it: the same run, its vision config in the flat form.
    (tmp_path / "r").mkdir()
    flat = {**ident, "model_config": {**ident["model_config"], "vision": FLAT_VISION["cpu"]}}
    (tmp_path / "r" / "run.json").write_text(json.dumps({"format": "slim-train-run/1", "identity": flat}))
    check_or_write_run(tmp_path / "r", ident, {}, write=False)
    other = identity(opts, dataclasses.replace(model_cfg, vision=model_cfg.vision.with_encoder(keypoints=8)),
                     train_cfg, 4, 10, 50)
    with pytest.raises(ValueError, match="differs in: model_config"):
        check_or_write_run(tmp_path / "r", other, {}, write=False)


def test_training_state_round_trip(tmp_path):
    cfg, tcfg = tiny_hash_config(), get_train_config("tiny")
    model = build_model(cfg, seed=0).train()
    freeze_unused(model, 1)
    ema = EmaEncoder(model.vision, cfg.ema_momentum)
    opt = build_optimizer(model, tcfg)
    batch = random_batch(cfg, 2, torch.Generator().manual_seed(0))
    stage1_loss(model, ema, batch, torch.Generator().manual_seed(1))["loss"].backward()
    opt.step()
    ema.update(model.vision)
    stats = NormStats(action=Normalizer(torch.zeros(7).double().numpy(), torch.ones(7).double().numpy()))
    ckpt = save_training_checkpoint(tmp_path, model, stats, opt, Position(1, 0, 1), ema, {}, keep=2)
    assert {p.suffix for p in ckpt.iterdir()} == {".safetensors", ".json"}          # no pickle anywhere
    model2 = build_model(cfg, seed=9).train()
    freeze_unused(model2, 1)
    ema2, opt2 = EmaEncoder(model2.vision, cfg.ema_momentum), build_optimizer(model2, tcfg)
    assert load_training_state(ckpt, model2, opt2, ema2) == Position(1, 0, 1)
    for a, b in zip(model.state_dict().values(), model2.state_dict().values()):
        assert torch.equal(a, b)
    for a, b in zip(ema.state_dict().values(), ema2.state_dict().values()):
        assert torch.equal(a, b)
    sa, sb = opt.state_dict(), opt2.state_dict()
    assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()
    for k in sa["state"]:
        for name, value in sa["state"][k].items():
            assert torch.equal(value, sb["state"][k][name])
    for step in (2, 3, 4):
        save_training_checkpoint(tmp_path, model, stats, opt, Position(step, 0, step), ema, {}, keep=2)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_00000003", "step_00000004"]
    assert json.loads((tmp_path / "checkpoints" / "step_00000004" / "train_state.json").read_text())["step"] == 4


def test_collapse_diagnostics_tell_spread_from_collapsed():
    g = torch.Generator().manual_seed(0)
    spread = torch.randn(4, 64, 96, generator=g)
    collapsed = torch.randn(96, generator=g).expand(4, 64, 96) + 0.01 * torch.randn(4, 64, 96, generator=g)
    a, b = collapse_diagnostics(spread, spread, spread), collapse_diagnostics(collapsed, collapsed, collapsed)
    assert a["effective_rank"] > 60 and b["effective_rank"] < 3
    assert a["top1_energy"] < 0.05 and b["top1_energy"] > 0.99 and a["top5_energy"] < b["top5_energy"]
    assert abs(a["token_cosine"]) < 0.02 and b["token_cosine"] > 0.99
    assert a["future_mse"] == 0.0


def test_masked_loss_ignores_padding_and_does_not_depend_on_the_split():
    cfg = tiny_hash_config()
    model = build_model(cfg, seed=0)
    batch = random_batch(cfg, 4, torch.Generator().manual_seed(0))
    batch.lang_mask[:] = True                               # same key set in every shard
    batch.tau, batch.noise = flow_draws(cfg, seed=3, step=0, global_batch=4, lo=0, hi=4)
    batch.action_mask = torch.ones(4, cfg.horizon, dtype=torch.bool)
    batch.action_mask[1, 5:] = False
    velocity, seen = model.velocity, {}

    def keep_velocity(act_out):
        seen["v"] = velocity(act_out)
        seen["v"].retain_grad()
        return seen["v"]
    model.velocity = keep_velocity
    full = stage2_loss(model, batch, None)["loss"]
    full.backward()
    model.velocity = velocity
    grad = seen["v"].grad                                   # (B, H, A): d loss / d predicted velocity
    assert torch.all(grad[1, 5:] == 0) and torch.all(grad[1, :5] != 0) and torch.all(grad[0] != 0)

    def half(lo, hi):
        return dataclasses.replace(batch, **{f.name: getattr(batch, f.name)[lo:hi] for f in dataclasses.fields(batch)
                                             if getattr(batch, f.name) is not None})
    with torch.no_grad():
        halves = (stage2_loss(model, half(0, 2), None)["loss"] + stage2_loss(model, half(2, 4), None)["loss"]) / 2
    assert halves.item() == pytest.approx(full.item(), rel=1e-5)
    tau, noise = flow_draws(cfg, seed=3, step=0, global_batch=4, lo=2, hi=4)
    assert torch.equal(tau, batch.tau[2:]) and torch.equal(noise, batch.noise[2:])


def test_unused_parameters_per_stage():
    cfg = tiny_hash_config()
    assert unused_parameters(cfg, 1) == {"vision.mask_token"}
    s2 = unused_parameters(cfg, 2)
    last = f"trunk.blocks.{cfg.trunk.depth - 1}.obs."
    assert {"vision.mask_token", "future_head.fc1.weight", "trunk.obs_norm.weight", last + "ffn.0.weight"} <= s2
    # The last block's observation keys/values still feed the action rows; earlier blocks are all used.
    assert last + "qkv.weight" not in s2 and not any(n.startswith("trunk.blocks.0.") for n in s2)
    assert not any(n.startswith(("action_encoder.", "velocity_head.")) for n in s2)


def test_multi_sample_policy_loss_is_the_mean_of_single_sample_losses():
    # K (tau, eps) draws per observation through the cached observation side equal the mean of K joint
    # passes, one per draw; the padding mask still applies, and the draws do not depend on the split.
    cfg = tiny_hash_config()
    model = build_model(cfg, seed=0)
    batch = random_batch(cfg, 4, torch.Generator().manual_seed(1))
    batch.action_mask = torch.ones(4, cfg.horizon, dtype=torch.bool)
    batch.action_mask[2, 3:] = False
    tau, noise = flow_draws(cfg, seed=5, step=7, global_batch=4, lo=0, hi=4, samples=3)
    assert tau.shape == (3, 4) and noise.shape == (3, 4, cfg.horizon, cfg.action_dim)
    with torch.no_grad():
        multi = stage2_loss(model, dataclasses.replace(batch, tau=tau, noise=noise), None)["loss"]
        singles = [stage2_loss(model, dataclasses.replace(batch, tau=tau[k], noise=noise[k]), None)["loss"]
                   for k in range(3)]
    assert multi.item() == pytest.approx(torch.stack(singles).mean().item(), rel=1e-5)
    part_tau, part_noise = flow_draws(cfg, seed=5, step=7, global_batch=4, lo=1, hi=3, samples=3)
    assert torch.equal(part_tau, tau[:, 1:3]) and torch.equal(part_noise, noise[:, 1:3])
    # Same parameters reached as the single-draw objective: the frozen set does not change with K.
    assert unused_parameters(cfg, 2, flow_samples=3) == unused_parameters(cfg, 2)
