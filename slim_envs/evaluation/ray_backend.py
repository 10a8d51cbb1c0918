"""Spreading episodes over a Ray cluster (or a local Ray instance): one actor per worker, each keeping its
environments and policy between episodes, exactly like a local worker process."""
from __future__ import annotations

import os


def run_on_ray(cfg, todo):
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--backend ray needs Ray: pip install 'ray==2.60.0'") from exc
    started_here = not ray.is_initialized()
    if started_here:
        env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        kwargs = dict(include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env_vars})
        if cfg.ray_address:
            ray.init(address=cfg.ray_address, **kwargs)
        else:
            ray.init(num_cpus=max(1, cfg.workers), **kwargs)
    try:
        from slim_envs.evaluation import runner

        @ray.remote(num_cpus=1)
        class EvalWorker:
            def __init__(self, config):
                runner._worker_init(config)

            def run(self, key):
                return runner._worker_run(key)

        workers = [EvalWorker.remote(cfg) for _ in range(max(1, cfg.workers))]
        queue = list(todo)
        pending = {}
        for worker in workers:
            if queue:
                pending[worker.run.remote(queue.pop(0))] = worker
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            worker = pending.pop(ref)
            yield ray.get(ref)
            if queue:
                pending[worker.run.remote(queue.pop(0))] = worker
    finally:
        if started_here:
            ray.shutdown()
