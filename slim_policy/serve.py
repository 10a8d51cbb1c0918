"""`slim-policy serve`: a trained SLIM checkpoint behind the benchmark's websocket policy server.

The server (slim_envs.policies.server, openpi's wire format: metadata first, msgpack observations in,
``{"actions": (H, 7)}`` out, ``/healthz``) is the benchmark's own, so ``slim-envs eval --policy
ws://HOST:PORT`` scores the checkpoint exactly as it scores ``slim:CHECKPOINT`` in-process. The model is
loaded once, before the port opens, and shared by connections (the server serves one at a time).
"""
from __future__ import annotations

import argparse
import logging
from typing import Any

from slim_policy.adapter import DTYPES, SlimPolicy


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True,
                   help="checkpoint directory, its model.safetensors, or a run directory (its newest checkpoint)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0 picks a free one; default 8000)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; others expose an unauthenticated policy)")
    p.add_argument("--device", default=None, help="cpu | cuda (default: cuda when available)")
    p.add_argument("--dtype", default="fp32", choices=tuple(DTYPES))
    p.add_argument("--seed", type=int, default=0, help="sampling-noise seed (reset per episode)")
    p.add_argument("--language-path", default=None, help="local T5-small directory (paper preset)")
    p.add_argument("--lang-cache", default=None, help="on-disk language-embedding cache directory")


def load_policy(args: argparse.Namespace) -> SlimPolicy:
    return SlimPolicy.load(args.checkpoint, device=args.device, dtype=args.dtype, seed=args.seed,
                           language_path=args.language_path, lang_cache=args.lang_cache)


def run(args: argparse.Namespace) -> int:
    from slim_envs.policies.server import serve_policy

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    policy = load_policy(args)
    extra: dict[str, Any] = {"server": "slim-policy serve"}

    def ready(port: int) -> None:
        # The CLI's output (scripts and tests read the port from it), not a log record.
        print(f"serving {policy.source} at ws://{args.host}:{port} (health check: http://{args.host}:{port}/healthz)",
              flush=True)

    serve_policy(policy, args.host, args.port, metadata=extra, on_ready=ready)
    return 0
