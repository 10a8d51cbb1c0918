"""`slim-envs`: the benchmark's command line. Run `slim-envs COMMAND --help` for each command.

Each command imports its work (MuJoCo, the runner, ray, matplotlib, ...) inside itself: building the
parser stays cheap."""
from __future__ import annotations

import argparse
import sys

import slim_envs  # noqa: F401  (sets the MUJOCO_GL default before anything imports mujoco)
from slim_envs import protocol
from slim_envs.cli_args import image_size, int_at_least, name_list, timeout_seconds
from slim_envs.conditions import available_conditions, check_condition_name, get_condition
from slim_envs.conditions.base import format_ranges
from slim_envs.console import quiet_broken_pipe
from slim_envs.extras import MissingExtra, require
from slim_envs.demos.cli import add_demos_parser
from slim_envs.leaderboard.cli import add_leaderboard_parser
from slim_envs.tasks import available_tasks, get_task_class


def cmd_list(args) -> int:
    print(f"protocol v{protocol.PROTOCOL_VERSION}: {protocol.TRIALS_PER_CELL} trials per task x condition")
    print("tasks:")
    for t in protocol.TASKS:
        if t in available_tasks():
            info = get_task_class(t).INFO
            ms = ", ".join(f"{m.score:g} {m.name}" for m in info.milestones)
            print(f"  {t:16s} horizon {info.horizon:4d}  \"{info.instruction}\"  milestones: {ms}")
        else:
            print(f"  {t:16s} (not implemented yet)")
    print("conditions (ranked grid, v1):")
    _print_conditions(protocol.CONDITIONS)
    print("conditions (extended grid, not ranked; any a+b composes them, e.g. "
          + ", ".join(protocol.EXTENDED_COMPOSITIONS) + "):")
    _print_conditions(protocol.EXTENDED_CONDITIONS)
    others = [c for c in available_conditions() if c not in protocol.ALL_CONDITIONS]
    if others:
        print("conditions (registered outside the protocol):")
        _print_conditions(others)
    print("policies: expert, random, noop, ws://HOST:PORT, package.module:factory, PREFIX:ARG "
          "(registered prefixes: " + (", ".join(_prefixes()) or "none") + ")")
    return 0


def _print_conditions(names) -> None:
    for name in names:
        if name not in available_conditions():
            print(f"  {name:12s} (not implemented yet)")
            continue
        condition = get_condition(name)
        ranges = format_ranges(condition.ranges(), condition.range_units)
        print(f"  {name:12s} {condition.description}" + (f"\n  {'':12s} ranges: {ranges}" if ranges else ""))


def condition_words(every: bool = False) -> dict[str, tuple[str, ...]]:
    """Names for lists of conditions: ``v1`` (the ranked grid), ``extended`` (the extended grid) and
    ``all``: the ranked grid for eval (what the board ranks), every condition for pictures (``every``)."""
    words = {"v1": protocol.CONDITIONS, "extended": protocol.EXTENDED_GRID}
    words["all"] = tuple(protocol.condition_order(available_conditions() + protocol.EXTENDED_COMPOSITIONS)) \
        if every else protocol.CONDITIONS
    return words


def _prefixes() -> list[str]:
    from slim_envs.policies.spec import registered_prefixes   # local: start-up cost
    return sorted(registered_prefixes())


def cmd_render(args) -> int:
    from slim_envs import pictures   # local: start-up cost
    tasks = name_list("task", args.task, available_tasks())
    conditions = name_list("condition", args.condition, available_conditions(), check=check_condition_name,
                           words=condition_words(every=True))
    if len(tasks) == 1 and len(conditions) == 1:
        img = pictures.render_scene(tasks[0], conditions[0], args.trial, args.mode, args.size)
    else:
        img = pictures.contact_sheet(tasks, conditions, args.trial, args.mode, args.size)
    print(f"wrote {pictures.save_png(args.out, img)} ({img.shape[1]}x{img.shape[0]})")
    return 0


def cmd_eval(args) -> int:
    from slim_envs.evaluation.results import markdown_table   # local: start-up cost
    from slim_envs.evaluation.runner import EvalConfig, run_eval   # local: start-up cost
    if args.video:   # before any episode: the videos are written as episodes finish
        require("export", "eval --video", ("imageio_ffmpeg",))
    cfg = EvalConfig(policy=args.policy, tasks=name_list("task", args.tasks, available_tasks()),
                     conditions=name_list("condition", args.conditions, available_conditions(),
                                          check=check_condition_name, words=condition_words()),
                     trials=args.trials, out=args.out, workers=args.workers, replan=args.replan,
                     policy_timeout_s=args.policy_timeout or None, record_actions=args.record_actions,
                     render_mode=args.render_mode, backend=args.backend, ray_address=args.ray_address,
                     video=args.video, split=args.split, isolate=not args.in_process,
                     retry_errors=args.retry_errors)
    results = run_eval(cfg, show_progress=not args.quiet)
    agg = results["aggregate"]
    print(f"\npolicy {args.policy}" + (" (uses privileged observations)" if results["policy"].get("uses_privileged") else "")
          + (f" on the {args.split!r} split (tuning trials; the leaderboard takes test runs)" if args.split != "test" else ""))
    print(markdown_table(agg))
    print(f"\nresults: {args.out}/results.json  table: {args.out}/results.md  episodes: {args.out}/episodes.jsonl")
    print(f"pictures: {args.out}/progress.png (bar chart)  {args.out}/conditions_trial0.png (trial 0, every condition)"
          + (f"  {args.out}/videos/" if args.video else ""))
    if agg["errored_episodes"]:
        print(f"{agg['errored_episodes']} episode(s) errored (scored 0); see the 'error' field in episodes.jsonl; "
              "re-run with --retry-errors to run them again")
    return 0


def cmd_bench(args) -> int:
    from slim_envs import bench   # local: start-up cost
    return bench.main(args.task, args.steps, args.repeats)


def cmd_doctor(args) -> int:
    from slim_envs import doctor   # local: start-up cost
    return doctor.main()


def cmd_export_usd(args) -> int:
    from slim_envs.usd_export import export_usd   # local: start-up cost
    protocol.check_name("task", args.task, available_tasks())
    path = export_usd(args.task, args.out, condition=args.condition, trial=args.trial, steps=args.steps,
                      policy_spec=args.policy)
    print(f"wrote {path} (package {path.parent / (path.stem + '_usdpkg')})")
    return 0


def cmd_assets(args) -> int:
    from slim_envs.assets_gen.__main__ import main as assets_main   # local: start-up cost
    return assets_main(["--check"] if args.check else [])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slim-envs", description="slim-bench: a reproducible dm_control tabletop manipulation benchmark "
        "(5 tasks x 4 conditions x 10 trials).",
        epilog="Scores: progress (100 x mean trial score, 95% bootstrap interval; it ranks the board) and "
               "the success rate (% of trials that scored 1, 95% Wilson interval), in results.json, "
               "results.md, `leaderboard show` and the rendered board (runs/leaderboard/ by default). "
               "Python: slim_envs.make(task, condition, trial, cameras=..., image_size=...) for dm_env, "
               "slim_envs.make_gym(task, condition, cameras=..., image_size=...) for Gymnasium with "
               "LeRobot's conventions (info['is_success'], env.task_description, max_episode_steps; "
               "vector envs supported).")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("list", help="tasks, conditions and policy specs")
    s.set_defaults(func=cmd_list)

    s = sub.add_parser("render", help="render a scene (both views) or a contact sheet to PNG")
    s.add_argument("--task", default="all", help="task id, comma list or 'all' (default all: a contact sheet)")
    s.add_argument("--condition", default="nominal",
                   help="condition (a+b composes), comma list, 'v1', 'extended' or 'all' (every condition)")
    s.add_argument("--trial", type=int_at_least(0), default=0)
    s.add_argument("--mode", choices=("fast", "pretty"), default="pretty", help="render mode (default pretty)")
    s.add_argument("--size", type=image_size, default=224, help="image size in pixels (16 to 480)")
    s.add_argument("--out", required=True, help="output PNG path")
    s.set_defaults(func=cmd_render)

    s = sub.add_parser("eval", help="score a policy on the protocol (progress and success rate)")
    s.add_argument("--policy", default="expert", help="expert, random, noop, ws://HOST:PORT, pkg.mod:factory, slim:CKPT")
    s.add_argument("--tasks", default="all", help="comma list or 'all'")
    s.add_argument("--conditions", default="all",
                   help="comma list (a+b composes conditions), 'all' or 'v1' (the ranked grid: "
                        + ", ".join(protocol.CONDITIONS) + ") or 'extended' (not ranked: "
                        + ", ".join(protocol.EXTENDED_GRID) + ")")
    s.add_argument("--trials", type=int_at_least(1), default=protocol.TRIALS_PER_CELL,
                   help="trials per task x condition")
    s.add_argument("--out", required=True, help="output directory (re-running resumes it)")
    s.add_argument("--workers", type=int_at_least(1), default=1, help="worker processes on this machine")
    s.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local worker processes, or Ray actors (a local Ray instance unless --ray-address)")
    s.add_argument("--ray-address", default=None, help="Ray cluster to join ('auto' or HOST:PORT)")
    s.add_argument("--replan", type=int_at_least(1), default=None,
                   help="actions executed per chunk (default: whole chunk)")
    s.add_argument("--video", action="store_true", help="write an mp4 per episode (both views) under OUT/videos")
    s.add_argument("--policy-timeout", type=timeout_seconds, default=60.0,
                   help="seconds per policy call (0: no limit); a policy past it is killed and the episode errored")
    s.add_argument("--in-process", action="store_true",
                   help="run the policy inside the worker process instead of a process of its own (saves the "
                        "start-up; a policy that exits or crashes then ends the whole run)")
    s.add_argument("--retry-errors", action="store_true",
                   help="when resuming, run the episodes that errored again (e.g. a policy server that was down)")
    s.add_argument("--record-actions", action="store_true", help="save each episode's actions (for verify)")
    s.add_argument("--render-mode", choices=("fast", "pretty"), default="fast")
    s.add_argument("--split", choices=protocol.SPLITS, default="test",
                   help="trial stream: test (the protocol's trials, default) or val (held-out layouts for "
                        "choosing settings such as --replan or a checkpoint; not accepted by the leaderboard)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("bench", help="environment speed: steps/s with and without rendering vs raw MuJoCo")
    s.add_argument("--task", default="carrot_in_bowl")
    s.add_argument("--steps", type=int_at_least(1), default=300)
    s.add_argument("--repeats", type=int_at_least(1), default=3)
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("doctor", help="which headless GL backend works; versions")
    s.set_defaults(func=cmd_doctor)

    s = sub.add_parser("export-usd", help="export a scene (or --steps of an episode) to USD")
    s.add_argument("out", help="output .usd/.usda/.usdc path; textures go to OUT_usdpkg/ beside it")
    s.add_argument("--task", required=True)
    s.add_argument("--condition", default="nominal")
    s.add_argument("--trial", type=int_at_least(0), default=0)
    s.add_argument("--steps", type=int_at_least(0), default=0, help="also animate this many control steps of --policy")
    s.add_argument("--policy", default="noop", help="policy spec for --steps (default noop)")
    s.set_defaults(func=cmd_export_usd)

    s = sub.add_parser("assets", help="regenerate the generated assets (or --check them against the manifest)")
    s.add_argument("--check", action="store_true")
    s.set_defaults(func=cmd_assets)

    try:
        from slim_envs.policies.server import add_serve_policy_parser   # local: websockets is optional
        add_serve_policy_parser(sub)
    except ImportError:   # websockets missing: the rest of the CLI still works
        pass
    add_leaderboard_parser(sub)
    add_demos_parser(sub)
    return p


def main(argv=None) -> int:
    """The ``slim-envs`` console script (output piped into ``head`` ends it quietly)."""
    return quiet_broken_pipe(_main, argv)


def _main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError, MissingExtra) as exc:
        print(f"slim-envs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; re-run the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
