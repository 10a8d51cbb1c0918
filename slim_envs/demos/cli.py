"""``slim-envs demos [generate options] | demos {verify,rerender,info,export} ...``.

``slim-envs demos --tasks all --per-task 150 --out DIR`` generates (the bare form the docs use); the
subcommands work on a generated directory. Heavy imports happen inside the commands so that building the
``slim-envs`` parser stays cheap.
"""
from __future__ import annotations

import argparse

from slim_envs.cli_args import name_list
from slim_envs import protocol
from slim_envs.demos.layout import CODECS, DEFAULT_CODEC
from slim_envs.registry import EXPORT_FORMATS
from slim_envs.spec import IMAGE_SIZE
from slim_envs.tasks import available_tasks


DEMO_CONDITIONS = protocol.CONDITIONS


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def cmd_generate(args) -> int:
    from slim_envs.demos.generate import DemoConfig, generate, report_table   # local: start-up cost
    from slim_envs.demos.info import collect, write_stats   # local: h5py
    if not args.out:
        raise ValueError("--out is required to generate demos (slim-envs demos --tasks all --per-task N --out DIR)")
    cfg = DemoConfig(tasks=name_list("task", args.tasks, available_tasks()),
                     # Demonstrations come from the ranked grid's conditions only: the extended grid's
                     # (paraphrased instructions among them) stay unseen by training.
                     conditions=name_list("condition", args.conditions, DEMO_CONDITIONS),
                     per_task=args.per_task, out=args.out, workers=args.workers, backend=args.backend,
                     ray_address=args.ray_address, image_size=args.image_size, render_mode=args.render_mode,
                     image_codec=args.image_codec, max_candidates=args.max_candidates)
    reports = generate(cfg, show_progress=not args.quiet)
    print(report_table(reports))
    unfinished = [r for r in reports if r.status != "built"]
    if len(unfinished) < len(reports):
        stats = write_stats(args.out, collect(args.out))
        print(f"\ndemo files in {args.out}; action/proprio normalisation statistics: {stats}")
    for r in unfinished:
        print(f"{r.task}/{r.condition}: only {r.demos} of {cfg.per_task} demos ({r.status}: the expert succeeded in "
              f"{r.attempts - r.failures} of {r.attempts} attempts); no file written. Raise --max-candidates "
              "or fix the expert, then re-run to resume.")
    return 1 if unfinished else 0


def cmd_verify(args) -> int:
    from slim_envs.demos.verify import verify_dir   # local: start-up cost
    report = verify_dir(args.dir, replay=not args.no_replay, images=args.images, show_progress=not args.quiet)
    print(report.text())
    return 0 if report.ok else 1


def cmd_rerender(args) -> int:
    from slim_envs.demos.rerender import rerender   # local: start-up cost
    summaries = rerender(args.dir, args.condition, args.out, workers=args.workers, image_size=args.image_size,
                         render_mode=args.render_mode, image_codec=args.image_codec, backend=args.backend,
                         show_progress=not args.quiet)
    for s in summaries:
        note = " (already complete)" if s["skipped"] else (
            f"; {s['interpenetration_steps']} step(s) where the arm or a task object passes through a body "
            "only this condition has" if s["interpenetration_steps"] else "")
        print(f"{args.out}/{s['file']}: {s['demos']} demos{note}")
    return 0


def cmd_info(args) -> int:
    from slim_envs.demos.info import collect, compare, text, write_stats   # local: h5py
    info = collect(args.dir)
    print(text(info))
    if args.compare:
        print("\n" + compare(info, args.compare))
    print(f"\nwrote {write_stats(args.dir, info)}")
    return 0


def cmd_export(args) -> int:
    from slim_envs.demos.export import export   # local: the exporters load pyarrow, h5py, cv2 and ffmpeg
    result = export(args.dir, args.format, args.out, image_size=args.image_size, force=args.force,
                    show_progress=not args.quiet)
    if args.format == "lerobot":
        print(f"{args.out}: LeRobotDataset {result['codebase_version']}, {result['total_episodes']} episodes, "
              f"{result['total_frames']} frames at {result['fps']} fps, {result['total_tasks']} task(s); "
              f"read it with lerobot's LeRobotDataset(repo_id, root={str(args.out)!r})")
    else:
        for r in result:
            print(f"{args.out}/{r['file']}: {r['demos']} demos, {r['steps']} steps (mask/train {r['train']}, "
                  f"mask/valid {r['valid']})")
    return 0


def add_demos_parser(subparsers) -> None:
    p = subparsers.add_parser("demos", help="generate, verify, rerender, describe and export expert demonstrations "
                              "(HDF5; exports: LeRobotDataset v3.0, robomimic)",
                              description="Generate demonstrations with the scripted experts (the bare form), or "
                              "work on a generated directory with a subcommand.")
    p.add_argument("--tasks", default="all", help="comma list or 'all' (the tasks implemented now)")
    p.add_argument("--conditions", default="nominal", help="comma list or 'all' (default nominal)")
    p.add_argument("--per-task", type=_positive, default=150, help="demos per task x condition (default 150)")
    p.add_argument("--out", default=None, help="output directory (re-running resumes it)")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ray-address", default=None, help="Ray cluster to join ('auto' or HOST:PORT)")
    p.add_argument("--image-size", type=_positive, default=IMAGE_SIZE, help=f"pixels (default {IMAGE_SIZE})")
    p.add_argument("--render-mode", choices=("fast", "pretty"), default="fast")
    p.add_argument("--image-codec", choices=CODECS, default=DEFAULT_CODEC,
                   help="jpeg (default: quality 90, 4:4:4, ~14 KB per 224-px frame) or gzip (lossless, ~55 KB); "
                   "states are stored either way, so 'demos rerender' can remake exact frames")
    p.add_argument("--max-candidates", type=_positive, default=None,
                   help="candidate seeds to try per task x condition (default 2 x per-task + 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate)
    sub = p.add_subparsers(dest="demos_command", metavar="SUBCOMMAND")

    s = sub.add_parser("verify", help="check every file's layout and replay every demo exactly")
    s.add_argument("dir")
    s.add_argument("--no-replay", action="store_true", help="structure checks only (fast)")
    s.add_argument("--images", action="store_true", help="also re-render every frame and compare it exactly (slow)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_verify)

    s = sub.add_parser("rerender", help="the same demos rendered under another condition")
    s.add_argument("dir")
    s.add_argument("--condition", required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--workers", type=_positive, default=1)
    s.add_argument("--backend", choices=("local", "ray"), default="local")
    s.add_argument("--image-size", type=_positive, default=None, help="pixels (default: the source's)")
    s.add_argument("--render-mode", choices=("fast", "pretty"), default="fast")
    s.add_argument("--image-codec", choices=CODECS, default=None,
                   help="jpeg or gzip (lossless; default: the source's). Frames are rendered from the stored "
                   "states, so gzip gives exact lossless frames of JPEG-stored demos")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_rerender)

    s = sub.add_parser("info", help="counts, lengths, sizes and action statistics (writes DIR/stats.json)")
    s.add_argument("dir")
    s.add_argument("--compare", default=None, metavar="STATS_JSON",
                   help="another set's stats.json (e.g. a committed copy): name the demos whose steps or "
                        "actions/proprio digest differ from it")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("export", help="convert to a LeRobotDataset v3.0 (parquet + mp4) or robomimic HDF5",
                       description="Export every demo of DIR. lerobot: one LeRobotDataset v3.0 (lerobot >= 0.4) "
                       "with all tasks, one mp4 per view at 20 fps. robomimic: one HDF5 per task file with "
                       "decoded uint8 views, next_obs and mask/train, mask/valid (robomimic 0.3 SequenceDataset). "
                       "Frames stay upright (row 0 the top).")
    s.add_argument("dir", help="a directory of demo files (slim-envs demos --out DIR)")
    s.add_argument("--format", choices=EXPORT_FORMATS, required=True)
    s.add_argument("--out", required=True, help="output directory (written whole: OUT.partial, then renamed)")
    s.add_argument("--image-size", type=_positive, default=None,
                   help="resize views to N x N pixels (default: as stored)")
    s.add_argument("--force", action="store_true", help="replace OUT if it exists")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_export)
