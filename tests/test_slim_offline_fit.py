"""`slim-policy fit`: the offline per-dimension fit of a Stage-2 checkpoint and its shuffle controls."""
import json
import math

import pytest
import torch

import test_slim_train_support as sup
from slim_policy.checkpoint import load_checkpoint
from slim_policy.cli import main
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.offline_fit import ACTION_NAMES, CONTROLS, format_fit, offline_fit


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("fit") / "s2"
    with torch_threads(1):
        train(sup.options(run, stage=2, steps=2))
    return run


def test_fit_reports_every_dimension_and_control_reproducibly(checkpoint):
    a = offline_fit(str(checkpoint), str(sup.demo_dir()), windows=8, batch=4, seed=3)
    b = offline_fit(str(checkpoint), str(sup.demo_dir()), windows=8, batch=4, seed=3)
    assert a == b                                               # seeded windows and sampling noise
    assert tuple(a["nmse"]) == CONTROLS and a["dimensions"] == list(ACTION_NAMES)
    assert a["dimensions"][:3] == ["ee_dpos.x", "ee_dpos.y", "ee_dpos.z"] and a["dimensions"][-1] == "gripper"
    for row in a["nmse"].values():
        assert len(row) == 7 and all(math.isfinite(v) and v >= 0 for v in row)
    # The controls change the input only: the shuffled views move the sampled chunks.
    assert a["nmse"]["images shuffled"] != a["nmse"]["real"]
    assert offline_fit(str(checkpoint), str(sup.demo_dir()), windows=8, batch=4, seed=4) != a
    text = format_fit(a)
    assert "images shuffled" in text and "gripper" in text


def test_shuffling_encoded_views_is_encoding_shuffled_views(checkpoint):
    """The images-shuffled control permutes the encoded views of the batch; that is only the same as
    encoding permuted views because the encoder treats every sample alone (GroupNorm, no batch statistics)."""
    model, _, _ = load_checkpoint(str(checkpoint))
    cfg = model.cfg.vision
    images = torch.rand(4, cfg.num_views, 3, cfg.image_size, cfg.image_size, generator=torch.Generator().manual_seed(0))
    perm = torch.tensor([2, 0, 3, 1])
    with torch.no_grad():
        torch.testing.assert_close(model.encode_views(images[perm]), model.encode_views(images)[perm])


def test_fit_cli_prints_json_and_refuses_a_batch_of_one(checkpoint, capsys):
    assert main(["fit", str(checkpoint), "--data", str(sup.demo_dir()), "--windows", "4", "--batch", "2",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["windows"] == 4
    with pytest.raises(ValueError, match="batch must both be >= 2"):
        offline_fit(str(checkpoint), str(sup.demo_dir()), windows=4, batch=1)
