"""slim-policy average: the mean of checkpoints of one model, and the inputs it refuses."""
import dataclasses
import json

import numpy as np
import pytest
import torch

from slim_envs.spec import PROPRIO_DIM
from slim_policy.average import average_checkpoints
from slim_policy.checkpoint import CONFIG, load_checkpoint, save_checkpoint
from slim_policy.cli import main
from slim_policy.model import build_model
from slim_policy.normalize import Normalizer, NormStats
from slim_policy.testing import tiny_hash_config


def _stats(seed=0):
    rng = np.random.default_rng(seed)
    return NormStats(action=Normalizer.fit(rng.uniform(-0.5, 0.5, size=(500, 7))),
                     proprio=Normalizer.fit(rng.normal(size=(500, PROPRIO_DIM))))


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    root = tmp_path_factory.mktemp("avg")
    cfg = tiny_hash_config()
    dirs = [save_checkpoint(root / f"s{seed}", build_model(cfg, seed=seed), _stats()) for seed in range(3)]
    return root, dirs


def test_the_mean_of_three_checkpoints(three, tmp_path):
    _, dirs = three
    out = average_checkpoints(dirs, tmp_path / "avg")
    avg, stats, _ = load_checkpoint(out)
    states = [load_checkpoint(d)[0].state_dict() for d in dirs]
    for key, value in avg.state_dict().items():
        expected = sum(s[key].double() for s in states) / 3
        torch.testing.assert_close(value.double(), expected, rtol=0, atol=1e-6)
    assert any(not torch.equal(v, states[0][k]) for k, v in avg.state_dict().items())   # not a copy of one
    assert stats.to_dict() == _stats().to_dict()
    meta = json.loads((out / CONFIG).read_text())["meta"]
    assert [m["checkpoint"] for m in meta["averaged_from"]] == [str(d) for d in dirs]
    assert all(len(m["weights_sha256"]) == 64 for m in meta["averaged_from"])


def test_refuses_what_cannot_be_averaged(three, tmp_path):
    root, dirs = three
    with pytest.raises(ValueError, match="at least two"):
        average_checkpoints(dirs[:1], tmp_path / "a")
    with pytest.raises(ValueError, match="named twice"):
        average_checkpoints([dirs[0], dirs[0]], tmp_path / "b")
    other_stats = save_checkpoint(root / "stats", build_model(tiny_hash_config(), seed=5), _stats(seed=1))
    with pytest.raises(ValueError, match="other normalisation stats"):
        average_checkpoints([dirs[0], other_stats], tmp_path / "c")
    wider = dataclasses.replace(tiny_hash_config(), head_hidden=tiny_hash_config().head_hidden * 2)
    other_model = save_checkpoint(root / "wider", build_model(wider, seed=0), _stats())
    with pytest.raises(ValueError, match="another model config"):
        average_checkpoints([dirs[0], other_model], tmp_path / "d")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="never overwrites"):
        average_checkpoints(dirs[:2], tmp_path / "full")
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"


def test_cli_averages_and_reports_errors(three, tmp_path, capsys):
    _, dirs = three
    assert main(["average", *map(str, dirs[:2]), "--out", str(tmp_path / "avg")]) == 0
    assert "averaged 2 checkpoints" in capsys.readouterr().out
    assert main(["average", str(dirs[0]), str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    assert "SLIM checkpoint not found" in capsys.readouterr().err
