"""Running a worker function over items in this process, in spawned worker processes, or on Ray actors.

Shared by the evaluation runner and the demonstration generator. ``init``/``run`` (and ``close``) must be
module-level functions (they are sent to workers by reference); each worker process or Ray actor calls
``init(*init_args)`` once and then ``run(item)`` per item, keeping whatever state ``init`` built (envs,
a policy). Results are yielded as they finish, in any order; callers that need an order (the demo seed
rule, the sorted results file) impose it themselves.
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from typing import Callable, Iterable, Iterator

from slim_envs.extras import require
from slim_envs.process_guard import die_with_parent

BACKENDS = ("local", "ray")


def execute(init: Callable, init_args: tuple, run: Callable, items: Iterable, *, workers: int = 1,
            backend: str = "local", ray_address: str | None = None, close: Callable | None = None) -> Iterator:
    """Yield ``run(item)`` for every item. ``close()`` releases the in-process worker's state when the
    work runs in this process (worker processes and actors release theirs when they exit)."""
    items = list(items)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    if not items:
        return
    if backend == "ray":
        yield from _on_ray(init, init_args, run, items, workers, ray_address)
    elif workers <= 1:
        init(*init_args)
        try:
            for item in items:
                yield run(item)
        finally:
            if close is not None:
                close()
    else:
        ctx = multiprocessing.get_context("spawn")   # fresh interpreters: no inherited GL or h5py state
        with concurrent.futures.ProcessPoolExecutor(min(workers, len(items)), mp_context=ctx,
                                                    initializer=_guarded_init,
                                                    initargs=(os.getpid(), init, init_args)) as pool:
            futures = [pool.submit(run, item) for item in items]
            try:
                for fut in concurrent.futures.as_completed(futures):
                    yield fut.result()
            finally:
                for fut in futures:   # an error or an interrupted caller: do not start the rest
                    fut.cancel()


def _guarded_init(parent_pid: int, init: Callable, init_args: tuple) -> None:
    """A pool worker's initializer: die with the parent (a killed run leaves no workers behind), then init."""
    die_with_parent(parent_pid)
    init(*init_args)


def _on_ray(init, init_args, run, items, workers, ray_address) -> Iterator:
    require("ray", "--backend ray")
    import ray   # local: ray is optional (the [ray] extra)
    started_here = not ray.is_initialized()
    if started_here:
        env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        kwargs = dict(include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env_vars})
        if ray_address:
            ray.init(address=ray_address, **kwargs)
        else:
            ray.init(num_cpus=max(1, workers), **kwargs)
    try:
        @ray.remote(num_cpus=1)
        class Worker:
            def __init__(self):
                init(*init_args)

            def run(self, item):
                return run(item)

        actors = [Worker.remote() for _ in range(max(1, min(workers, len(items))))]
        queue = list(items)
        pending = {}
        for actor in actors:
            if queue:
                pending[actor.run.remote(queue.pop(0))] = actor
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(done[0])
            yield ray.get(done[0])
            if queue:
                pending[actor.run.remote(queue.pop(0))] = actor
    finally:
        if started_here:
            ray.shutdown()
