"""The inference benchmark: worker measurements in-process (fast) and the full CLI in subprocesses (slow)."""
import argparse
import json

import pytest

from slim_policy import bench
from slim_policy.cli import main


def _args(**kw):
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    return p.parse_args(["--config", "tiny", "--dtype", "fp32", "--calls", "3", "--warmup", "1",
                         *[x for k, v in kw.items() for x in (f"--{k.replace('_', '-')}", str(v))]])


def test_latency_worker():
    out = bench.worker_latency(_args())
    assert len(out["latencies_ms"]) == 3 and all(t > 0 for t in out["latencies_ms"])


def test_memory_worker_reports_weights_and_flops():
    out = bench.worker_memory(_args(memory_calls=1))
    assert out["weight_bytes"] == 4 * 1_870_311          # tiny preset, fp32
    assert out["flops"] > 1e8
    # Peak RSS growth is only meaningful in a fresh process (here the allocator may reuse freed pages
    # from earlier tests); the slow CLI test checks it there.
    assert out["peak_bytes"] >= 0


def test_unknown_preset_and_device(capsys):
    assert main(["bench", "--config", "huge"]) == 2
    assert "valid presets: paper, tiny" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown device"):
        bench.check_device("tpu")


@pytest.mark.slow
def test_bench_cli_fresh_processes(capsys):
    assert main(["bench", "--config", "tiny", "--calls", "3", "--warmup", "1", "--procs", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pooled_calls"] == 6 and len(out["per_proc_mean_ms"]) == 2
    assert out["p95_ms"] >= out["p50_ms"] > 0 and out["peak_incremental_gib"] > 0


def test_compile_flag_reaches_the_workers_and_the_table():
    args = _args()
    assert "--compile" not in bench._worker_cmd(args, "latency")
    args.compile = True
    assert bench._worker_cmd(args, "latency")[-1] == "--compile"
    summary = {"config": "tiny", "device": "cpu", "device_name": "x", "threads": 1, "dtype": "fp32", "procs": 1,
               "warmup": 1, "calls_per_proc": 3, "pooled_calls": 3, "horizon": 8, "flow_steps": 4,
               "mean_ms": 2.0, "p50_ms": 2.0, "p95_ms": 3.0, "per_proc_mean_ms": [2.0],
               "peak_incremental_gib": 0.1, "weights_gib": 0.01, "gflops_per_chunk": 0.1,
               "compile": bench._compile_summary([{"compile_s": 4.0, "bits_equal_eager": True, "max_abs_diff_eager": 0.0},
                                                  {"compile_s": 2.0, "bits_equal_eager": False,
                                                   "max_abs_diff_eager": 1.2e-7}])}
    table = bench.format_summary(summary)
    # one process that differs from eager makes the whole measurement "not for scoring"
    assert "first call 3.0 s" in table and "NOT bit-equal to eager (max |diff| 1.2e-07)" in table
    assert "torch.compile" not in bench.format_summary({**summary, "compile": None})


@pytest.mark.slow
def test_compiled_stages_are_timed_and_checked_against_eager():
    out = bench.worker_latency(_args(calls=2))
    args = _args(calls=2)
    args.compile = True
    compiled = bench.worker_latency(args)["compiled"]
    assert out["compiled"] is None
    assert compiled["compile_s"] > 0 and compiled["max_abs_diff_eager"] < 1e-4
    assert compiled["bits_equal_eager"] == (compiled["max_abs_diff_eager"] == 0.0)
