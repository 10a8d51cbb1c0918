"""Two data-parallel CPU processes (torchrun, gloo) follow the single-process trajectory of the same
global batch."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

import test_slim_train_support as sup
from slim_policy.checkpoint import resolve_checkpoint
from slim_policy.model import build_model
from slim_policy.testing import torch_threads
from slim_policy.train.loop import train
from slim_policy.train.plots import read_metrics

REPO = Path(__file__).resolve().parents[1]
STEPS, BATCH = 3, 4
# fp32: bf16 rounding of per-rank (half) batches would differ from the full batch's by more than the
# reduction-order effects this test is about.
EXTRA = ("train.precision=fp32",)


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _cli_args(opts):
    args = ["train", "--stage", str(opts.stage), "--config", opts.config, "--data", opts.data, "--out", opts.out,
            "--steps", str(opts.steps), "--batch-size", str(opts.batch_size), "--seed", str(opts.seed),
            "--threads", "1", "--no-plots"]
    for item in opts.overrides:
        args += ["--set", item]
    return args


@pytest.mark.parametrize("stage", [1, 2])      # Stage 1: EMA and both heads; Stage 2: frozen unused parts
def test_two_gloo_processes_match_one(tmp_path, stage):
    single = sup.options(tmp_path / "single", stage=stage, steps=STEPS, batch_size=BATCH, extra=EXTRA)
    train(single)
    multi = sup.options(tmp_path / "ddp", stage=stage, steps=STEPS, batch_size=BATCH, extra=EXTRA)
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone",
                           "-m", "slim_policy.cli", *_cli_args(multi)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])     # rank 0 alone prints it
    assert summary["world_size"] == 2 and summary["step"] == STEPS

    run = json.loads((tmp_path / "ddp" / "run.json").read_text())
    assert run["world_size"] == 2 and run["identity"]["batch_size"] == BATCH
    a = load_file(str(resolve_checkpoint(tmp_path / "single") / "model.safetensors"))
    b = load_file(str(resolve_checkpoint(tmp_path / "ddp") / "model.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        # Tolerance: float32 sums in another order (two half-batch means averaged by all-reduce vs one
        # mean); AdamW's normalised steps keep such differences at the 1e-6 level after a few steps.
        torch.testing.assert_close(b[k], a[k], rtol=1e-4, atol=2e-5, msg=k)
    init = build_model(sup.resolved_model_config(single), seed=0).state_dict()
    step = max((a[k] - init[k]).abs().max().item() for k in a)
    assert step > 1e-4          # the parameters did move, by far more than the tolerance
    la, lb = read_metrics(tmp_path / "single" / "metrics.jsonl"), read_metrics(tmp_path / "ddp" / "metrics.jsonl")
    for ma, mb in zip(la, lb, strict=True):
        assert mb["loss"] == pytest.approx(ma["loss"], rel=1e-4)
        assert mb["grad_norm"] == pytest.approx(ma["grad_norm"], rel=1e-3)
