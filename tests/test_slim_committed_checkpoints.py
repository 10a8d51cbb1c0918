"""Every committed SLIM checkpoint keeps loading and computing what it computed when it was recorded.

The expected figures were probed on the code that wrote these checkpoints (before the vision config was
split into one block per encoder kind), so a refactor of the config, its JSON reading or the encoders that
changes a checkpoint's architecture, its weights' meaning or its outputs fails here. The inputs are fixed:
seeded uint8 views at the checkpoint's image size, proprio, language embeddings (no language model is
loaded) and seeded flow noise; the output is the normalised action chunk of ``predict_chunk``.
"""
from pathlib import Path

import pytest
import torch

from slim_policy.checkpoint import load_checkpoint
from slim_policy.config import config_from_dict, config_to_dict, get_config
from slim_policy.model import build_model
from slim_policy.params import breakdown
from slim_policy.sampling import predict_chunk
from slim_policy.testing import random_views, torch_threads
from tests.helpers.flat_vision import FLAT_VISION

REPO = Path(__file__).resolve().parents[1]
INPUT_SEED, NOISE_SEED, LANG_TOKENS = 1234, 99, 6
# Recorded outputs agree to float32 rounding on another CPU, not necessarily bit for bit.
ATOL_ROW, ATOL_SUM = 1e-5, 1e-4

# checkpoint directory -> (parameters, sum of the chunk, sum of the chunk weighted 1..H*A, its first action)
COMMITTED = {
    "leaderboard/submissions/slim-cpu/checkpoint": (
        1_903_895, -8.25153402145952, -227.73205090407282,
        (-0.0249109, -0.118144, 0.0758951, -0.7650877, 0.0458106, -0.0653277, -0.3086091)),
    "leaderboard/submissions/slim-cpu-kp/checkpoint": (
        1_914_040, -8.913529727607965, -245.64131650701165,
        (-0.0585982, -0.6116581, -0.0692392, -0.567116, 0.1381148, 0.0164506, 0.4376948)),
    "leaderboard/submissions/slim-cpu-kp-swa/checkpoint": (
        1_914_040, -8.780692715197802, -242.7435181364417,
        (-0.0319818, -0.6322661, -0.0320287, -0.4893574, 0.2062628, 0.0641767, 0.0040025)),
    "leaderboard/candidates/slim-cpu-kp-v4/checkpoint": (
        1_914_040, -8.726170948706567, -237.56259405054152,
        (-0.0317881, -0.6358841, -0.0354229, -0.490153, 0.2109585, 0.0259389, -0.0271087)),
}
# The presets built from seed 0: same figures, so the encoders' construction and init order are pinned too.
PRESETS = {
    "tiny": (1_870_311, 6.890021520666778, 325.21732642967254,
             (0.328327, -2.7149315, 0.7408444, 0.8639221, 0.3135746, 1.7882178, 0.3821903)),
    "cpu": (1_914_040, 7.685295272618532, 347.952091332525,
            (0.3040586, -2.6506431, 0.7562323, 0.8678365, 0.3980435, 1.7853256, 0.3114444)),
}
# trainable parameters and visual-encoder parameters of each preset
PRESET_COUNTS = {"paper": (472_147_207, 86_580_480), "tiny": (1_870_311, 249_216), "cpu": (1_914_040, 316_721)}

@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _chunk(model) -> torch.Tensor:
    cfg = model.cfg
    g = torch.Generator().manual_seed(INPUT_SEED)
    views = random_views(cfg, 1, g)                                                     # (1, V, S, S, 3)
    proprio = torch.randn(1, cfg.proprio_dim, generator=g)
    lang = torch.randn(1, LANG_TOKENS, cfg.language.dim, generator=g)
    mask = torch.ones(1, LANG_TOKENS, dtype=torch.bool)
    return predict_chunk(model, views, proprio, lang, mask, generator=torch.Generator().manual_seed(NOISE_SEED))


def _check(model, expected) -> None:
    params, total, weighted, first = expected
    assert sum(p.numel() for p in model.parameters()) == params
    chunk = _chunk(model).double()                                                      # (1, H, A)
    weights = torch.arange(1, chunk.numel() + 1, dtype=torch.float64).view_as(chunk)
    assert float(chunk.sum()) == pytest.approx(total, abs=ATOL_SUM)
    assert float((chunk * weights).sum()) == pytest.approx(weighted, abs=ATOL_SUM)
    torch.testing.assert_close(chunk[0, 0], torch.tensor(first, dtype=torch.float64), atol=ATOL_ROW, rtol=0)


@pytest.mark.parametrize("directory", sorted(COMMITTED))
def test_committed_checkpoint_loads_and_computes_what_it_did(directory):
    model, _, _ = load_checkpoint(REPO / directory)
    _check(model, COMMITTED[directory])


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_built_from_seed_zero_computes_what_it_did(name):
    _check(build_model(get_config(name), seed=0).eval(), PRESETS[name])


@pytest.mark.parametrize("name", sorted(PRESET_COUNTS))
def test_preset_parameter_counts_are_unchanged(name):
    counts = breakdown(get_config(name))
    assert (counts["trainable_total"], counts["visual_encoder"]) == PRESET_COUNTS[name]


@pytest.mark.parametrize("name", sorted(FLAT_VISION))
def test_flat_vision_dict_of_older_checkpoints_reads_as_the_preset(name):
    preset = get_config(name)
    assert config_from_dict({**config_to_dict(preset), "vision": dict(FLAT_VISION[name])}) == preset
