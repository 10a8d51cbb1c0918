"""The paper's parameter breakdown, reproduced from the architecture built on the `meta` device."""
import json

import pytest
import torch

from slim_policy.cli import main
from slim_policy.config import get_config
from slim_policy.params import breakdown, decay_groups
from slim_policy.model import SlimModel

M = 1e6
PAPER = {"visual_encoder": 86.58, "mot_trunk": 377.96, "interfaces_and_heads": 7.60,
         "trainable_total": 472.14, "paper_split_decay": 471.58, "ema_target_encoder": 86.58}
REL_TOL = 0.005


@pytest.fixture(scope="module")
def counts():
    return breakdown(get_config("paper"))


@pytest.mark.parametrize("key", sorted(PAPER))
def test_paper_breakdown_within_half_percent(counts, key):
    assert abs(counts[key] / M - PAPER[key]) <= REL_TOL * PAPER[key], (key, counts[key])


def test_paper_no_decay_split(counts):
    # The paper prints 0.56M (two significant digits). Its split counts *.bias tensors as no-decay:
    # 0.5558M, which rounds to 0.56 but is 0.75% under the rounded figure; see params.py.
    assert round(counts["paper_split_no_decay"] / M, 2) == 0.56
    assert counts["paper_split_decay"] + counts["paper_split_no_decay"] == counts["trainable_total"]
    # Our optimiser rule (decay on matrices only) also exempts norm and LayerScale vectors.
    assert counts["decay"] + counts["no_decay"] == counts["trainable_total"]
    assert counts["no_decay"] > counts["paper_split_no_decay"]


def test_exact_trunk_and_encoder_counts(counts):
    assert counts["visual_encoder"] == 86_580_480      # torch-hub dinov2_vitb14
    assert counts["mot_trunk"] == 377_957_376


def test_decay_groups_cover_every_parameter_once():
    with torch.device("meta"):
        model = SlimModel(get_config("tiny"))
    decay, no_decay = decay_groups(model, 0.01)
    assert all(p.dim() >= 2 for p in decay["params"]) and all(p.dim() < 2 for p in no_decay["params"])
    ids = [id(p) for g in (decay, no_decay) for p in g["params"]]
    assert len(ids) == len(set(ids)) == len(list(model.parameters()))
    assert no_decay["weight_decay"] == 0.0 and decay["weight_decay"] == 0.01


def test_params_cli_json(capsys):
    assert main(["params", "--config", "paper", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["trainable_total"] == breakdown(get_config("paper"))["trainable_total"]


def test_params_cli_table_and_bad_preset(capsys):
    assert main(["params", "--config", "paper"]) == 0
    table = capsys.readouterr().out
    assert "MoT interaction trunk" in table and "377.96" in table
    with pytest.raises(SystemExit):
        main(["params", "--config", "nope"])
    assert "valid presets: paper, tiny" in capsys.readouterr().err
