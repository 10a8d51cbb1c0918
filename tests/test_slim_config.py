"""Presets, their uniqueness check, strict JSON round trip, validation."""
import dataclasses
import json

import pytest
import torch

from slim_policy import config as C
from tests.helpers.flat_vision import FLAT_VISION


def test_presets_exist_and_are_frozen():
    assert set(C.preset_names()) >= {"paper", "tiny"}
    cfg = C.get_config("paper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.horizon = 12


def test_duplicate_preset_name_is_refused():
    with pytest.raises(ValueError, match="duplicate preset name 'tiny'"):
        C._register(dataclasses.replace(C.get_config("tiny")))
    assert C.get_config("tiny") is C.TINY


def test_unknown_preset_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown SLIM preset 'huge'; valid presets: paper, tiny, cpu"):
        C.get_config("huge")


def test_paper_token_counts():
    cfg = C.get_config("paper")
    assert cfg.vision.patches_per_view == 256
    assert cfg.num_current_tokens == 512 and cfg.num_future_slots == 512
    assert cfg.obs_len == 1025 and cfg.act_len == 4 + 8


@pytest.mark.parametrize("name", ["paper", "tiny", "cpu"])
def test_json_round_trip(name):
    cfg = C.get_config(name)
    assert C.config_from_dict(json.loads(json.dumps(C.config_to_dict(cfg)))) == cfg


def test_from_dict_is_strict():
    data = C.config_to_dict(C.get_config("tiny"))
    data["trunk"]["wdith"] = 3
    with pytest.raises(ValueError, match=r"config.trunk: unknown field\(s\) \['wdith'\]"):
        C.config_from_dict(data)
    with pytest.raises(ValueError, match="missing field"):
        C.config_from_dict({"horizon": 8})


def test_validation_catches_inconsistent_sizes():
    with pytest.raises(ValueError, match="max_obs_positions"):
        dataclasses.replace(C.get_config("tiny"), max_obs_positions=10)
    with pytest.raises(ValueError, match="image_size 65 is not a multiple of the vit encoder's patch_size 8"):
        C.VisionConfig(image_size=65, encoder=C.ViTConfig(patch_size=8))
    with pytest.raises(ValueError, match="tau_sampler"):
        dataclasses.replace(C.get_config("tiny"), tau_sampler="lognormal")
    with pytest.raises(ValueError, match="divisible by its heads"):
        C.get_config("tiny").vision.with_encoder(heads=5)


def test_conv_preset_token_counts_follow_the_grid():
    cfg = C.get_config("cpu")
    conv = cfg.vision.encoder
    assert cfg.vision.kind == "conv" and cfg.vision.grid == cfg.vision.image_size // conv.stride
    # Per view: the grid's cells, plus one keypoint token when the preset reads keypoints.
    assert conv.keypoints > 0 and cfg.vision.patches_per_view == cfg.vision.grid ** 2 + 1
    assert cfg.num_current_tokens == 2 * cfg.vision.patches_per_view and cfg.obs_len == 1 + 2 * cfg.num_current_tokens
    assert cfg.vision.with_encoder(keypoints=0).patches_per_view == cfg.vision.grid ** 2
    with pytest.raises(ValueError, match="keypoint_stride"):
        cfg.vision.with_encoder(keypoint_stride=32)
    with pytest.raises(ValueError, match="keypoints must be >= 0"):
        cfg.vision.with_encoder(keypoints=-1)
    with pytest.raises(ValueError, match="power of 2"):
        dataclasses.replace(cfg.vision, image_size=96, encoder=dataclasses.replace(conv, stride=12))


def test_each_kind_has_a_block_with_only_its_own_fields():
    vit = {f.name for f in dataclasses.fields(C.ViTConfig)}
    conv = {f.name for f in dataclasses.fields(C.ConvConfig)}
    assert vit == {"patch_size", "width", "depth", "heads", "mlp_ratio", "pos_grid", "num_registers",
                   "layerscale_init", "norm_eps"}
    assert conv == {"stride", "width", "depth", "norm_groups", "keypoints", "keypoint_stride", "norm_eps"}
    assert {f.name for f in dataclasses.fields(C.VisionConfig)} == {"image_size", "num_views", "encoder"}
    # The block is the kind: a ViT cannot be given keypoints, nor a conv net heads.
    with pytest.raises(TypeError, match="keypoints"):
        C.get_config("tiny").vision.with_encoder(keypoints=4)
    with pytest.raises(TypeError, match="heads"):
        C.get_config("cpu").vision.with_encoder(heads=1)
    assert C.get_config("tiny").vision.kind == "vit" and C.get_config("paper").vision.encoder == C.ViTConfig()
    with pytest.raises(ValueError, match="must be the config block of a vision kind .*got dict"):
        C.VisionConfig(encoder={"patch_size": 14})


def test_new_checkpoints_write_the_kind_and_its_block():
    assert C.config_to_dict(C.get_config("cpu"))["vision"] == {
        "image_size": 64, "num_views": 2, "kind": "conv",
        "encoder": {"stride": 16, "width": 128, "depth": 1, "norm_groups": 8, "keypoints": 32,
                    "keypoint_stride": 4, "norm_eps": 1e-06}}


def test_a_block_that_is_not_the_kinds_is_refused():
    data = C.config_to_dict(C.get_config("tiny"))
    data["vision"]["encoder"] = C.config_to_dict(C.get_config("cpu"))["vision"]["encoder"]   # conv's block
    with pytest.raises(ValueError, match=r"config.vision.encoder: unknown field\(s\) \['keypoint_stride', "
                                         r"'keypoints', 'norm_groups', 'stride'\] \(a vit encoder's block\)"):
        C.config_from_dict(data)
    data["vision"]["kind"] = "resnet"
    with pytest.raises(ValueError, match=r"config.vision.kind: 'resnet' is not a vision kind \(vit, conv\)"):
        C.config_from_dict(data)
    del data["vision"]["encoder"]
    with pytest.raises(ValueError, match=r"config.vision: missing field\(s\) \['encoder'\]"):
        C.config_from_dict(data)


def _flat(name):
    # The flat vision dict a checkpoint of this preset held before the blocks (fields of both kinds).
    return dict(FLAT_VISION[name])


def test_checkpoints_written_before_vision_kind_load_as_vit():
    # A flat dict as written before `kind`/`norm_groups`/keypoints existed: still strict about anything else.
    data = C.config_to_dict(C.get_config("tiny"))
    data["vision"] = _flat("tiny")
    for added in ("kind", "norm_groups", "keypoints", "keypoint_stride"):
        del data["vision"][added]
    assert C.config_from_dict(data) == C.get_config("tiny")
    del data["vision"]["depth"]
    with pytest.raises(ValueError, match=r"config.vision: missing field\(s\) \['depth'\]"):
        C.config_from_dict(data)


def test_flat_dicts_keep_what_their_kind_read_and_refuse_what_changed_it():
    # A flat conv dict's ViT-only fields were never read by the conv net: any value reads as the preset.
    data = C.config_to_dict(C.get_config("cpu"))
    data["vision"] = {**_flat("cpu"), "heads": 7, "pos_grid": 3, "layerscale_init": 0.5}
    assert C.config_from_dict(data) == C.get_config("cpu")
    # A flat ViT with keypoints was refused by the flat format's own validation (it would add a token).
    data = C.config_to_dict(C.get_config("tiny"))
    data["vision"] = {**_flat("tiny"), "keypoints": 4}
    with pytest.raises(ValueError, match="a vit encoder with keypoints=4 is not a config this code can read"):
        C.config_from_dict(data)
    data["vision"] = {**_flat("tiny"), "stride": 8}
    with pytest.raises(ValueError, match=r"config.vision: unknown field\(s\) \['stride'\]"):
        C.config_from_dict(data)


def test_every_vision_kind_has_its_block_and_its_registered_encoder():
    from slim_policy import encoders  # noqa: F401 - imports every encoder module, which registers it
    from slim_policy.vision_config import VisionBlock, vision_block
    assert set(C.VISION_ENCODERS) == set(C.VISION_BLOCKS) == {"vit", "conv"}
    for kind, block in C.VISION_BLOCKS.items():
        with torch.device("meta"):          # the default blocks' encoders, shapes only
            encoder = encoders.build_vision_encoder(C.VisionConfig(image_size=224, encoder=block()))
        assert block.kind == kind and type(encoder) is C.VISION_ENCODERS[kind] and encoder.cfg == block()
        with pytest.raises(TypeError, match="is built from its block .*got a VisionConfig"):
            C.VISION_ENCODERS[kind](C.VisionConfig(image_size=224, encoder=block()))

    @dataclasses.dataclass(frozen=True)
    class ResnetConfig(VisionBlock):
        width: int = 8

    with pytest.raises(ValueError, match="not a registered vision block"):
        C.register_vision_encoder(ResnetConfig)(type("Resnet", (), {}))
    with pytest.raises(ValueError, match="registered twice"):
        C.register_vision_encoder(C.ConvConfig)(type("OtherConv", (), {}))
    with pytest.raises(ValueError, match="vision kind 'conv' has two config blocks"):
        vision_block("conv")(ResnetConfig)
    with pytest.raises(ValueError, match="ResnetConfig is not a vision block"):     # no stride_field
        vision_block("resnet")(ResnetConfig)
    assert "resnet" not in C.VISION_BLOCKS
    assert C.VISION_BLOCKS["conv"] is C.ConvConfig
