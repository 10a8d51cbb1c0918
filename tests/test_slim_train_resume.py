"""An interrupted and resumed training run computes exactly what an uninterrupted one does."""
import os
import signal

import pytest
import torch
from safetensors.torch import load_file

import test_slim_train_support as sup
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.plots import read_metrics


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


class Crash(RuntimeError):
    pass


def _crash_at(step):
    def hook(s, record):
        if s == step:
            raise Crash(f"simulated crash after step {s}")
    return hook


def _interrupt_at(step):
    def hook(s, record):
        if s == step:
            os.kill(os.getpid(), signal.SIGINT)     # what Ctrl-C does
    return hook


def test_interrupted_and_resumed_run_matches_straight_run(tmp_path):
    extra = ("train.save_every=2",)
    straight = train(sup.options(tmp_path / "straight", extra=extra))
    assert straight["step"] == 6 and not straight["interrupted"]

    run = tmp_path / "resumed"
    # 1) SIGINT during step 3 (the hook runs after step 2's all-reduce; every rank sees the flag at the
    #    next one): stop after step 3 with a checkpoint off the save_every grid.
    first = train(sup.options(run, extra=extra), on_step=_interrupt_at(2))
    assert first["interrupted"] and first["step"] == 3 and not first["stretch_end"]
    assert resolve_checkpoint(run).name == "step_00000003"
    # 2) Same command: resumes at 3, then crashes after step 5 with no checkpoint since step 4.
    with pytest.raises(Crash):
        train(sup.options(run, extra=extra), on_step=_crash_at(5))
    assert resolve_checkpoint(run).name == "step_00000004"
    # 3) Same command again: resumes at 4 (step 5 is recomputed) and finishes.
    last = train(sup.options(run, extra=extra))
    assert last["resumed_from"].endswith("step_00000004") and last["step"] == 6

    a, b = read_metrics(tmp_path / "straight" / "metrics.jsonl"), read_metrics(run / "metrics.jsonl")
    assert [m["step"] for m in b] == list(range(1, 7))           # no duplicated or missing steps
    for ma, mb in zip(a, b, strict=True):
        # Exact equality: same ops in the same order on the same thread count (bf16 autocast included).
        for key in ("loss", "idm", "fdm", "grad_norm", "lr"):
            assert ma[key] == mb[key], (ma["step"], key)
    assert a[0]["diagnostics"] == b[0]["diagnostics"]
    wa = load_file(str(resolve_checkpoint(tmp_path / "straight") / "model.safetensors"))
    wb = load_file(str(resolve_checkpoint(run) / "model.safetensors"))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    ea = load_file(str(resolve_checkpoint(tmp_path / "straight") / "ema.safetensors"))
    eb = load_file(str(resolve_checkpoint(run) / "ema.safetensors"))
    assert all(torch.equal(ea[k], eb[k]) for k in ea)
    assert a[-1]["loss"] != a[0]["loss"]                         # it trained


def test_frame_cache_run_trains_like_the_plain_one_and_records_itself(tmp_path):
    """--frame-cache feeds the model frames within half a grey level of the plain path's, so the losses of
    the first steps agree closely (not bit for bit: the cached frames are rounded); the run records it."""
    import json

    plain = train(sup.options(tmp_path / "plain", steps=3))
    cached = train(sup.options(tmp_path / "cached", steps=3, frame_cache=True))
    assert plain["step"] == cached["step"] == 3
    a, b = read_metrics(tmp_path / "plain" / "metrics.jsonl"), read_metrics(tmp_path / "cached" / "metrics.jsonl")
    for ma, mb in zip(a, b, strict=True):
        assert mb["loss"] == pytest.approx(ma["loss"], rel=5e-3), ma["step"]     # measured: <= 1e-3
    assert json.loads((tmp_path / "cached" / "run.json").read_text())["identity"]["frame_cache"] is True
    assert "frame_cache" not in json.loads((tmp_path / "plain" / "run.json").read_text())["identity"]


def test_stop_at_ends_a_stretch_of_the_same_schedule(tmp_path):
    """--stop-at ends a working stretch with a checkpoint; the schedule stays the full run's, so stretches
    run back to back are the straight run, and a stretch that is already past its stop does nothing."""
    straight = train(sup.options(tmp_path / "straight"))
    run = tmp_path / "stretches"
    first = train(sup.options(run, stop_at=2))
    assert first["step"] == 2 and first["interrupted"] and resolve_checkpoint(run).name == "step_00000002"
    assert first["stretch_end"]          # a planned end: the CLI exits 0, a signal's stop exits 130
    again = train(sup.options(run, stop_at=2))
    assert again["step"] == 2 and again["steps_this_run"] == 0
    train(sup.options(run, stop_at=4))
    last = train(sup.options(run))
    assert last["step"] == straight["step"] == 6 and not last["interrupted"]
    a, b = read_metrics(tmp_path / "straight" / "metrics.jsonl"), read_metrics(run / "metrics.jsonl")
    assert [m["step"] for m in b] == list(range(1, 7))
    assert [(m["lr"], m["loss"]) for m in a] == [(m["lr"], m["loss"]) for m in b]   # one schedule, same bits


def test_stop_at_must_be_a_step():
    with pytest.raises(ValueError, match="--stop-at"):
        sup.options("unused", stop_at=0)
