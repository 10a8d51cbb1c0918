"""`slim-policy val-curve`: a run's checkpoints scored on the val split by the benchmark's runner, with the
paired change between points and the plateau rule (issue 29)."""
import json

import numpy as np
import pytest

import test_slim_train_support as sup
from slim_policy.cli import main
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.val_curve import VAL_DIR, curve


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def test_val_curve_scores_kept_checkpoints_once_with_real_episodes(tmp_path, capsys):
    run = tmp_path / "run"
    # --keep 1 --keep-every 2: the checkpoint at step 2 survives the ones after it.
    train(sup.options(run, stage=2, steps=4, keep=1, keep_every=2, extra=("train.save_every=1",)))
    assert sorted(p.name for p in (run / "checkpoints").glob("step_*")) == ["step_00000002", "step_00000004"]
    argv = ["val-curve", str(run), "--every", "2", "--trials", "1", "--tasks", sup.TASK,
            "--conditions", "nominal,lighting", "--replan", "4", "--quiet"]
    assert main(argv) == 0
    data = json.loads((run / "val_curve.json").read_text())
    assert [p["step"] for p in data["points"]] == [2, 4] and data["plateau"] is False
    second = data["points"][1]["conditions"]
    assert set(second) == {"nominal", "lighting"} and "vs_previous" in second["nominal"]
    assert "vs_previous" not in data["points"][0]["conditions"]["nominal"]
    # Each point is an ordinary eval run folder on the val split, with the same episodes at every point.
    first = [json.loads(line) for line in (run / VAL_DIR / "step_00000002" / "episodes.jsonl").read_text().splitlines()]
    later = [json.loads(line) for line in (run / VAL_DIR / "step_00000004" / "episodes.jsonl").read_text().splitlines()]
    assert json.loads((run / VAL_DIR / "step_00000002" / "run.json").read_text())["split"] == "val"
    assert sorted((r["condition"], r["layout_digest"]) for r in first) == \
        sorted((r["condition"], r["layout_digest"]) for r in later)
    # A second call scores nothing again.
    stamp = (run / VAL_DIR / "step_00000004" / "episodes.jsonl").stat().st_mtime_ns
    assert main(argv) == 0
    assert (run / VAL_DIR / "step_00000004" / "episodes.jsonl").stat().st_mtime_ns == stamp
    assert (run / "val_curve.png").stat().st_size > 1000
    assert "no plateau yet" in capsys.readouterr().out


def _point(run, step, scores):
    """A val point's episodes: scores (tasks, trials) under nominal."""
    folder = run / VAL_DIR / f"step_{step:08d}"
    folder.mkdir(parents=True)
    lines = [json.dumps({"task": f"t{i}", "condition": "nominal", "trial": j, "score": float(s)})
             for i, row in enumerate(scores) for j, s in enumerate(row)]
    (folder / "episodes.jsonl").write_text("\n".join(lines) + "\n")


def test_plateau_needs_three_points_whose_paired_changes_hold_zero(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.choice([0.0, 0.5, 1.0], size=(5, 16))
    tasks = [f"t{i}" for i in range(5)]
    flat = tmp_path / "flat"
    for step in (5000, 10000, 15000):               # the same trials flip both ways by one milestone
        _point(flat, step, np.clip(base + rng.choice([-0.5, 0.0, 0.5], size=base.shape, p=[0.1, 0.8, 0.1]), 0, 1))
    data = curve(flat, tasks, ["nominal"], 16)
    assert data["plateau"] is True and len(data["points"]) == 3
    rising = tmp_path / "rising"
    for k, step in enumerate((5000, 10000, 15000)):  # every trial up a milestone at each point
        _point(rising, step, np.clip(base * 0 + 0.5 * k, 0, 1))
    data = curve(rising, tasks, ["nominal"], 16)
    assert data["plateau"] is False
    assert data["points"][1]["conditions"]["nominal"]["vs_previous"]["diff"] == pytest.approx(50.0)
    assert data["points"][1]["conditions"]["nominal"]["vs_previous"]["ci"] == [50.0, 50.0]


def test_plateau_is_judged_on_points_every_apart(tmp_path):
    """Points 2,500 apart that hold still do not make a plateau of points 5,000 apart that rise."""
    tasks = [f"t{i}" for i in range(5)]
    run = tmp_path / "run"
    for step, level in ((5000, 0.0), (7500, 0.5), (10000, 0.5), (12500, 0.5), (15000, 1.0)):
        _point(run, step, np.full((5, 16), level))
    assert curve(run, tasks, ["nominal"], 16)["plateau"] is False            # 10k, 12.5k, 15k: 15k rose
    run2 = tmp_path / "run2"
    for step, level in ((5000, 0.0), (7500, 0.5), (10000, 0.5), (12500, 0.5)):
        _point(run2, step, np.full((5, 16), level))
    assert curve(run2, tasks, ["nominal"], 16)["plateau"] is True             # 7.5k, 10k, 12.5k: flat
    spaced = curve(run2, tasks, ["nominal"], 16, every=5000)                  # only 5k and 10k are 5,000 apart
    assert spaced["plateau"] is False and spaced["plateau_every"] == 5000 and len(spaced["points"]) == 4


def test_val_curve_refuses_bad_arguments(tmp_path, capsys):
    assert main(["val-curve", str(tmp_path), "--conditions", "nominal,fog"]) == 2
    assert "unknown condition or task: fog" in capsys.readouterr().err
    assert main(["val-curve", str(tmp_path)]) == 2
    assert "not a training run" in capsys.readouterr().err


def test_points_whose_episodes_are_gone_stay_as_recorded_and_pair_nothing(tmp_path):
    """A run resumed on a fresh machine from a snapshot without its val episodes keeps the curve it had."""
    tasks = [f"t{i}" for i in range(5)]
    run = tmp_path / "run"
    for step, level in ((5000, 0.0), (10000, 0.5)):
        _point(run, step, np.full((5, 16), level))
    (run / "val_curve.json").write_text(json.dumps(curve(run, tasks, ["nominal"], 16, every=5000)))
    import shutil
    shutil.rmtree(run / VAL_DIR)                                  # lost with the machine
    for step, level in ((15000, 0.5), (20000, 0.5), (25000, 0.5)):
        _point(run, step, np.full((5, 16), level))
    data = curve(run, tasks, ["nominal"], 16, every=5000)
    assert [p["step"] for p in data["points"]] == [5000, 10000, 15000, 20000, 25000]
    assert [p.get("episodes", True) for p in data["points"]] == [False, False, True, True, True]
    assert data["points"][1]["conditions"]["nominal"]["vs_previous"]["diff"] == pytest.approx(50.0)  # as recorded
    assert "vs_previous" not in data["points"][2]["conditions"]["nominal"]    # not paired across the gap
    assert data["plateau"] is True                                            # 15k, 20k, 25k
    # Another grid's curve is not taken for this one's.
    other = curve(run, tasks, ["nominal"], 8, every=5000)
    assert [p["step"] for p in other["points"]] == [15000, 20000, 25000]
