"""Expert demonstrations: generation, verification, re-rendering and statistics (``slim-envs demos``).

    slim-envs demos --tasks all --per-task 150 --out DIR [--workers N] [--backend ray] [--image-size S]
                    [--conditions nominal,...]
    slim-envs demos verify DIR [--no-replay] [--images]
    slim-envs demos rerender DIR --condition C --out DIR2
    slim-envs demos info DIR                  (also writes DIR/stats.json)
    slim-envs demos export DIR --format {lerobot,robomimic} --out OUT [--image-size N]
                                              (slim_envs.demos.export)

File layout: ``slim_envs.demos.layout`` (robomimic/LIBERO style, one HDF5 file per task x condition).

Seed rule (deterministic whatever the worker count, order or interruptions):
    For (task, condition), candidate j = 0, 1, 2, ... is the episode with the demo seed streams of index j
    (``protocol.layout_seed(task, j, demo=True)``, ``perturbation_seed(task, j, condition, demo=True)``,
    and the expert reset with ``policy_seed(task, j, condition, demo=True)``); demo seeds never coincide
    with evaluation seeds. A candidate is kept iff it scores 1.0 (no error). demo_i is the i-th kept
    candidate in increasing j, and the file holds the first ``per_task`` kept ones. At most
    ``max_candidates`` (default 2 x per_task + 10) candidates are tried; a (task, condition) whose first
    10 candidates all fail is given up on. Each demo records its j as the ``candidate`` attribute.

Output directory:
    <task>.hdf5, <task>.<condition>.hdf5   the task files (complete files only, renamed into place)
    attempts/<stem>.jsonl                  every candidate's outcome (the expert success rate comes from it)
    .staging/<stem>/                       finished demos waiting for their task file (removed once built)
    run.json                               image size, render mode, protocol: what a resume must match
    stats.json                             action / proprio normalisation statistics
"""
