"""The paper's inference benchmark: latency per action chunk and peak incremental memory.

Protocol (paper: one H100, batch 1, BF16, eager): two 224x224 uint8 views, a fixed instruction whose
language embeddings are precomputed, model inference only (preprocessing, visual encoder, the cached
observation side and ``num_flow_steps`` Euler steps of the action stream). ``warmup`` unmeasured calls,
then ``calls`` synchronised, timed calls, in ``procs`` fresh processes, pooled; mean and p95 per chunk.
Peak memory is measured in a separate fresh process as the increment over the process's state before the
model is built: device memory on CUDA (``max_memory_allocated``), peak resident set size on CPU (VmHWM,
after resetting it through /proc/self/clear_refs). That process also counts FLOPs of one chunk.
Weights are random (speed and memory do not depend on their values).

``--compile`` times the same calls through ``torch.compile`` of the three inference stages (encoder, cache,
cached velocity). It is a measurement, not a scoring mode: inductor reorders floating-point sums, so its
chunks differ from eager ones in the last bits (the worker checks and reports it), and scored runs stay
eager so that recorded results replay bit for bit.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode, sdpa_flop_count

from slim_envs.spec import IMAGE_SIZE
from slim_policy.adapter import DTYPES, check_device
from slim_policy.config import get_config
from slim_policy.language import HashEncoder
from slim_policy.model import build_model
from slim_policy.sampling import predict_chunk

INSTRUCTION = "put the carrot in the bowl"
KIB = 1024
GIB = 1024 ** 3
P95 = 95.0


def _cpu_sdpa_flops(query_shape, key_shape, value_shape, *args, **kwargs) -> int:
    return sdpa_flop_count(query_shape, key_shape, value_shape)


# torch's FLOP counter knows the CUDA attention kernels but not the CPU one; count it the same way.
_CPU_SDPA = {torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: _cpu_sdpa_flops}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _inputs(cfg, device: str, seed: int):
    g = torch.Generator().manual_seed(seed)
    views = torch.randint(0, 256, (1, cfg.vision.num_views, IMAGE_SIZE, IMAGE_SIZE, 3), generator=g,
                          dtype=torch.uint8)
    proprio = torch.randn(1, cfg.proprio_dim, generator=g)
    # Precomputed embeddings of a fixed instruction; their values do not matter for timing, their length does.
    lang = torch.from_numpy(HashEncoder(cfg.language.dim, cfg.language.max_tokens).encode(INSTRUCTION))[None]
    mask = torch.ones(lang.shape[:2], dtype=torch.bool)
    return [t.to(device) for t in (views, proprio, lang, mask)]


COMPILED_STAGES = ("encode_views", "build_cache", "cached_velocity")


def _build(args):
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = get_config(args.config)
    model = build_model(cfg, device=args.device, dtype=DTYPES[args.dtype], seed=args.seed,
                        vision_weights=args.vision_weights).eval()
    gen = torch.Generator(device=args.device).manual_seed(args.seed)
    return model, _inputs(cfg, args.device, args.seed), gen


def compile_stages(model) -> dict:
    """Swap the model's inference stages for ``torch.compile``'d ones (fixed shapes: batch 1 never
    changes) and compare a chunk against eager on the same inputs and noise; returns the compile time of
    the first call and whether the chunks agree bit for bit."""
    inputs = _inputs(model.cfg, str(next(model.parameters()).device), seed=1)

    def chunk():
        return predict_chunk(model, *inputs, generator=torch.Generator(inputs[0].device).manual_seed(1))

    eager = chunk()
    for name in COMPILED_STAGES:
        setattr(model, name, torch.compile(getattr(model, name), dynamic=False))
    t0 = time.perf_counter()
    compiled = chunk()
    return {"compile_s": time.perf_counter() - t0, "bits_equal_eager": bool(torch.equal(eager, compiled)),
            "max_abs_diff_eager": float((eager - compiled).abs().max())}


def worker_latency(args) -> dict:
    model, inputs, gen = _build(args)
    compiled = compile_stages(model) if args.compile else None
    for _ in range(args.warmup):
        predict_chunk(model, *inputs, generator=gen)
    _sync(args.device)
    times = []
    for _ in range(args.calls):
        _sync(args.device)
        t0 = time.perf_counter()
        predict_chunk(model, *inputs, generator=gen)
        _sync(args.device)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"latencies_ms": times, "compiled": compiled}


def _rss_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def _prime_runtime(device: str, dtype: torch.dtype) -> None:
    """Run each kind of kernel once on tiny tensors, so the baseline already holds the library code and
    allocator arenas that any model would pull in; the increment is then the model's own."""
    with torch.device("meta"):          # build_model starts on `meta`, whose first use imports torch._refs
        torch.nn.Linear(2, 2)(torch.empty(1, 2))
    x = torch.randn(1, 3, 28, 28, device=device, dtype=dtype)
    conv = torch.nn.Conv2d(3, 8, 14, 14).to(device=device, dtype=dtype)
    y = conv(torch.nn.functional.interpolate(x, size=(28, 28), mode="bilinear", antialias=True))
    q = torch.nn.functional.layer_norm(y.flatten(2).transpose(1, 2), (8,))[:, None]     # (1, 1, 4, 8)
    torch.nn.functional.scaled_dot_product_attention(q, q, q).sum().item()


def worker_memory(args) -> dict:
    cuda = args.device.startswith("cuda")
    _prime_runtime(args.device, DTYPES[args.dtype])
    if cuda:
        torch.cuda.init()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    else:
        Path("/proc/self/clear_refs").write_text("5")      # resets VmHWM to the current RSS
        base = _rss_kib("VmRSS") * KIB
    model, inputs, gen = _build(args)
    weights = sum(p.numel() * p.element_size() for p in model.parameters())
    for _ in range(max(1, args.memory_calls)):
        predict_chunk(model, *inputs, generator=gen)
    _sync(args.device)
    peak = (torch.cuda.max_memory_allocated() if cuda else _rss_kib("VmHWM") * KIB) - base
    with FlopCounterMode(display=False, custom_mapping=_CPU_SDPA) as counter:
        predict_chunk(model, *inputs, generator=gen)
    return {"peak_bytes": peak, "weight_bytes": weights, "flops": counter.get_total_flops()}


def _worker_cmd(args, kind: str) -> list[str]:
    cmd = [sys.executable, "-m", "slim_policy.bench", "--worker", kind, "--config", args.config,
           "--device", args.device, "--dtype", args.dtype, "--calls", str(args.calls), "--warmup",
           str(args.warmup), "--seed", str(args.seed), "--memory-calls", str(args.memory_calls),
           "--threads", str(args.threads)] + (["--compile"] if args.compile else [])
    if args.vision_weights:
        cmd += ["--vision-weights", args.vision_weights]
    return cmd


def _spawn(args, kind: str) -> dict:
    proc = subprocess.run(_worker_cmd(args, kind), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"bench {kind} worker failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(args) -> dict:
    """Run the whole protocol in fresh processes and return the summary."""
    check_device(args.device)
    pooled: list[float] = []
    per_proc = []
    compiled = []
    for _ in range(args.procs):
        out = _spawn(args, "latency")
        lat = out["latencies_ms"]
        per_proc.append(float(np.mean(lat)))
        pooled.extend(lat)
        if out["compiled"]:
            compiled.append(out["compiled"])
    memory = _spawn(args, "memory")
    arr = np.asarray(pooled)
    return {
        "config": args.config, "device": args.device, "dtype": args.dtype,
        "device_name": torch.cuda.get_device_name() if args.device.startswith("cuda") else _cpu_name(),
        "torch": torch.__version__, "threads": args.threads or torch.get_num_threads(),
        "flow_steps": get_config(args.config).num_flow_steps, "horizon": get_config(args.config).horizon,
        "procs": args.procs, "warmup": args.warmup, "calls_per_proc": args.calls, "pooled_calls": arr.size,
        "mean_ms": float(arr.mean()), "p50_ms": float(np.percentile(arr, 50)),
        "p95_ms": float(np.percentile(arr, P95)), "std_ms": float(arr.std()),
        "per_proc_mean_ms": per_proc,
        "peak_incremental_gib": memory["peak_bytes"] / GIB, "weights_gib": memory["weight_bytes"] / GIB,
        "gflops_per_chunk": memory["flops"] / 1e9,
        "compile": _compile_summary(compiled) if args.compile else None,
    }


def _compile_summary(per_proc: list[dict]) -> dict:
    return {"stages": list(COMPILED_STAGES),
            "median_compile_s": float(np.median([c["compile_s"] for c in per_proc])),
            "bits_equal_eager": all(c["bits_equal_eager"] for c in per_proc),
            "max_abs_diff_eager": max(c["max_abs_diff_eager"] for c in per_proc)}


def _cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "cpu"


def format_summary(s: dict) -> str:
    rows = [
        ("preset / device / dtype", f"{s['config']} / {s['device']} ({s['device_name']}, {s['threads']} "
                                    f"threads) / {s['dtype']}"),
        ("protocol", f"{s['procs']} procs x ({s['warmup']} warmup + {s['calls_per_proc']} calls) = "
                     f"{s['pooled_calls']} pooled; batch 1, H={s['horizon']}, {s['flow_steps']} flow steps"),
        ("mean latency per chunk", f"{s['mean_ms']:.1f} ms"),
        ("p50 / p95 latency", f"{s['p50_ms']:.1f} / {s['p95_ms']:.1f} ms"),
        ("per-process means", ", ".join(f"{m:.1f}" for m in s["per_proc_mean_ms"]) + " ms"),
        ("peak incremental memory", f"{s['peak_incremental_gib']:.2f} GiB (weights {s['weights_gib']:.2f} GiB)"),
        ("compute per chunk", f"{s['gflops_per_chunk']:.2f} GFLOPs"),
    ]
    c = s.get("compile")
    if c:
        bits = ("bit-equal to eager" if c["bits_equal_eager"]
                else f"NOT bit-equal to eager (max |diff| {c['max_abs_diff_eager']:.1e}): not for scoring")
        rows.append(("torch.compile", f"{', '.join(c['stages'])}; first call {c['median_compile_s']:.1f} s; {bits}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="preset name (paper, tiny)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--dtype", default="bf16", choices=tuple(DTYPES))
    p.add_argument("--calls", type=int, default=200, help="timed calls per process (paper: 200)")
    p.add_argument("--warmup", type=int, default=20, help="untimed calls per process (paper: 20)")
    p.add_argument("--procs", type=int, default=3, help="fresh processes, pooled (paper: 3)")
    p.add_argument("--memory-calls", type=int, default=2, help="calls in the memory process")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="CPU intra-op threads (0: torch's default)")
    p.add_argument("--vision-weights", default=None, help="a DINOv2 checkpoint for the visual encoder")
    p.add_argument("--compile", action="store_true",
                   help="time torch.compile'd inference stages (reports compile time and bit-equality with eager)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _worker_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m slim_policy.bench")
    p.add_argument("--worker", required=True, choices=("latency", "memory"))
    add_arguments(p)
    args = p.parse_args(argv)
    out = worker_latency(args) if args.worker == "latency" else worker_memory(args)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(_worker_main(sys.argv[1:]))
