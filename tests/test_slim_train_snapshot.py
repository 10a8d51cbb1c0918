"""A long run's committed snapshot resumes on another machine to the same bits (issue 29): `slim-policy
snapshot` and `slim-policy train --resume-from`, with the demos and --init at other paths."""
import dataclasses
import json
import os
import shutil
import signal

import pytest
import torch
from safetensors.torch import load_file

import test_slim_train_support as sup
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.cli import main
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.options import TrainOptions


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _interrupt_at(at):
    def hook(step, record):
        if step == at:
            os.kill(os.getpid(), signal.SIGINT)       # the trainer stops after the next step, with a checkpoint
    return hook


def _weights(run):
    return load_file(str(resolve_checkpoint(run) / "model.safetensors"))


def _moved(opts: TrainOptions, out, data, init, **changes) -> TrainOptions:
    return dataclasses.replace(opts, out=str(out), data=str(data), init=str(init), **changes)


def test_a_snapshot_resumes_elsewhere_to_the_same_bits(tmp_path):
    s1 = tmp_path / "s1"
    train(sup.options(s1, steps=2))
    extra = ("train.freeze_vision=true", "train.latent_draws=2")
    opts = sup.options(tmp_path / "straight", stage=2, steps=5, init=str(s1), extra=extra)
    train(opts)
    lost = tmp_path / "lost"
    first = train(_moved(opts, lost, sup.demo_dir(), s1), on_step=_interrupt_at(2))
    assert first["interrupted"] and first["step"] == 3
    committed = tmp_path / "repo" / "candidates" / "run"
    assert main(["snapshot", str(lost), "--to", str(committed)]) == 0
    meta = json.loads((committed / "SNAPSHOT.json").read_text())
    assert meta["step"] == 3 and "checkpoints/step_00000003/optimizer.safetensors" in meta["files"]

    # Another machine: the demos and the Stage-1 checkpoint at other paths, the run folder gone.
    shutil.rmtree(lost)
    data = shutil.copytree(sup.demo_dir(), tmp_path / "elsewhere" / "demos")
    init = shutil.copytree(resolve_checkpoint(s1), tmp_path / "elsewhere" / "stage1")
    fresh = tmp_path / "fresh"
    resumed = train(_moved(opts, fresh, data, init, resume_from=str(committed)))
    assert resumed["resumed_from"].endswith("step_00000003") and resumed["step"] == 5
    straight, again = _weights(tmp_path / "straight"), _weights(fresh)
    assert all(torch.equal(v, again[k]) for k, v in straight.items())
    rows = [json.loads(line)["loss"] for line in (fresh / "metrics.jsonl").read_text().splitlines()]
    assert rows == [json.loads(line)["loss"]
                    for line in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]


def test_a_damaged_snapshot_or_another_run_is_refused(tmp_path):
    s1 = tmp_path / "s1"
    train(sup.options(s1, steps=2))
    snap = tmp_path / "snap"
    assert main(["snapshot", str(s1), "--to", str(snap)]) == 0
    weights = next(snap.glob("checkpoints/*/model.safetensors"))
    weights.write_bytes(weights.read_bytes()[:-8] + b"\0" * 8)
    with pytest.raises(ValueError, match="does not match its recorded sha256"):
        train(sup.options(tmp_path / "new", steps=3, resume_from=str(snap)))
    other = tmp_path / "other"
    train(sup.options(other, steps=2, seed=1))
    assert main(["snapshot", str(other), "--to", str(snap)]) == 2      # a snapshot of s1 lives there
    # A different demo set (other file names) is another run, wherever it sits.
    opts = sup.options(tmp_path / "moved", steps=2)
    train(opts)
    renamed = shutil.copytree(sup.demo_dir(), tmp_path / "renamed")
    for f in renamed.iterdir():
        f.rename(f.with_name("x" + f.name))
    with pytest.raises(ValueError, match="differs in: .*data"):
        train(dataclasses.replace(opts, data=str(renamed)))


def _regenerated_with_fewer_windows(tmp_path):
    """The same demo files by name, one demo shorter: what a regeneration that came out different gives."""
    import h5py

    data = shutil.copytree(sup.demo_dir(), tmp_path / "regenerated")
    (path,) = data.glob("*.hdf5")
    with h5py.File(path, "a") as f:
        del f["data"]["demo_1"]
    return data


def test_a_run_goes_on_over_regenerated_data_only_when_told_and_records_it(tmp_path):
    opts = sup.options(tmp_path / "run", steps=5)
    first = train(opts, on_step=_interrupt_at(2))
    assert first["interrupted"] and first["step"] == 3
    before = json.loads((tmp_path / "run" / "run.json").read_text())["identity"]["windows"]
    data = _regenerated_with_fewer_windows(tmp_path)
    moved = dataclasses.replace(opts, data=str(data))
    with pytest.raises(ValueError, match=r"differs in: windows.*--data-changed REASON"):
        train(moved)
    done = train(dataclasses.replace(moved, data_changed="demos regenerated on another CPU"))
    assert done["step"] == 5 and done["resumed_from"].endswith("step_00000003")
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    (change,) = record["data_changes"]
    assert change["after_step"] == 3 and change["reason"] == "demos regenerated on another CPU"
    assert change["from"]["windows"] == before and change["to"]["windows"] == record["identity"]["windows"] < before
    assert len(change["to"]["files_sha256"]) == 1
    # The run now is the run over the new data: resuming it needs no flag, the old data is refused.
    assert train(dataclasses.replace(moved, steps=5))["step"] == 5
    with pytest.raises(ValueError, match="differs in: windows"):
        train(dataclasses.replace(opts, data=str(sup.demo_dir())))


def test_only_the_data_may_change_under_data_changed(tmp_path):
    opts = sup.options(tmp_path / "run", steps=3)
    train(dataclasses.replace(opts, steps=3, stop_at=2))
    data = _regenerated_with_fewer_windows(tmp_path)
    with pytest.raises(ValueError, match=r"differs in: seed, windows"):
        train(dataclasses.replace(opts, data=str(data), seed=1, data_changed="regenerated"))
    assert "data_changes" not in json.loads((tmp_path / "run" / "run.json").read_text())


def test_a_snapshot_carries_the_val_points_and_follows_a_data_change(tmp_path):
    opts = sup.options(tmp_path / "run", steps=4)
    train(dataclasses.replace(opts, stop_at=2))
    run = tmp_path / "run"
    point = run / "val" / "step_00000002"
    point.mkdir(parents=True)
    (point / "episodes.jsonl").write_text(json.dumps({"task": sup.TASK, "condition": "nominal", "trial": 0,
                                                      "score": 0.5}) + "\n")
    committed = tmp_path / "candidate"
    assert main(["snapshot", str(run), "--to", str(committed)]) == 0
    assert "val/step_00000002/episodes.jsonl" in json.loads((committed / "SNAPSHOT.json").read_text())["files"]
    # The machine is lost; the run goes on elsewhere over regenerated data, and its next snapshot replaces
    # the one taken before the change (the same run), with the val point restored from the first.
    fresh = tmp_path / "fresh"
    data = _regenerated_with_fewer_windows(tmp_path)
    train(dataclasses.replace(opts, out=str(fresh), data=str(data), resume_from=str(committed),
                              data_changed="regenerated"))
    assert (fresh / "val" / "step_00000002" / "episodes.jsonl").read_text() == (point / "episodes.jsonl").read_text()
    assert main(["snapshot", str(fresh), "--to", str(committed)]) == 0
    assert json.loads((committed / "SNAPSHOT.json").read_text())["step"] == 4
