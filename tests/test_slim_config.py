"""Presets, their uniqueness check, strict JSON round trip, validation."""
import dataclasses
import json

import pytest

from slim_policy import config as C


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
    with pytest.raises(ValueError, match="patch_size"):
        dataclasses.replace(C.get_config("tiny"), vision=C.VisionConfig(image_size=65, patch_size=8))
    with pytest.raises(ValueError, match="tau_sampler"):
        dataclasses.replace(C.get_config("tiny"), tau_sampler="lognormal")


def test_conv_preset_token_counts_follow_the_grid():
    cfg = C.get_config("cpu")
    assert cfg.vision.kind == "conv" and cfg.vision.grid == cfg.vision.image_size // cfg.vision.patch_size
    # Per view: the grid's cells, plus one keypoint token when the preset reads keypoints.
    assert cfg.vision.keypoints > 0 and cfg.vision.patches_per_view == cfg.vision.grid ** 2 + 1
    assert cfg.num_current_tokens == 2 * cfg.vision.patches_per_view and cfg.obs_len == 1 + 2 * cfg.num_current_tokens
    plain = dataclasses.replace(cfg.vision, keypoints=0)
    assert plain.patches_per_view == cfg.vision.grid ** 2
    with pytest.raises(ValueError, match="keypoint_stride"):
        dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, keypoint_stride=32))
    with pytest.raises(ValueError, match="keypoints must be >= 0"):
        dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, keypoints=-1))
    with pytest.raises(ValueError, match="conv encoder"):
        dataclasses.replace(C.get_config("tiny"), vision=dataclasses.replace(C.get_config("tiny").vision, keypoints=4))
    with pytest.raises(ValueError, match="power of 2"):
        dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, patch_size=12, image_size=96))
    with pytest.raises(ValueError, match="vision.kind"):
        dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, kind="resnet"))


def test_checkpoints_written_before_vision_kind_load_as_vit():
    # A config dict as written before `kind`/`norm_groups` existed: still strict about anything else.
    data = C.config_to_dict(C.get_config("tiny"))
    for added in ("kind", "norm_groups", "keypoints", "keypoint_stride"):
        del data["vision"][added]
    assert C.config_from_dict(data) == C.get_config("tiny")
    del data["vision"]["depth"]
    with pytest.raises(ValueError, match=r"config.vision: missing field\(s\) \['depth'\]"):
        C.config_from_dict(data)


def test_every_declared_vision_kind_has_its_registered_encoder():
    from slim_policy import encoders  # noqa: F401 - imports every encoder module, which registers it
    from slim_policy.config import VISION_ENCODERS, VISION_KINDS, register_vision_encoder
    assert set(VISION_ENCODERS) == set(VISION_KINDS)
    with pytest.raises(ValueError, match="does not declare"):
        register_vision_encoder("resnet")(type("Resnet", (), {}))
    with pytest.raises(ValueError, match="registered twice"):
        register_vision_encoder("conv")(type("OtherConv", (), {}))
