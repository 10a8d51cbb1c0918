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
