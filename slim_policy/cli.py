"""`slim-policy`: command-line entry point. Subcommands: params, bench, train, fit, average, serve.

Each subcommand is a (configure, run) pair registered in COMMANDS, so adding one is one entry.
"""
from __future__ import annotations

import argparse
import json
import sys

from slim_policy.config import get_config, preset_names


def _preset(name: str) -> str:
    try:
        get_config(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name


def _configure_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=_preset, required=True, help=f"preset: {', '.join(preset_names())}")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")


def _run_params(args: argparse.Namespace) -> int:
    from slim_policy.params import breakdown, format_table

    cfg = get_config(args.config)
    counts = breakdown(cfg)
    print(json.dumps({"config": cfg.name, **counts}, indent=2) if args.json else format_table(cfg, counts))
    return 0


def _configure_bench(p: argparse.ArgumentParser) -> None:
    from slim_policy.bench import add_arguments

    add_arguments(p)


def _run_bench(args: argparse.Namespace) -> int:
    from slim_policy.bench import format_summary, run

    get_config(args.config)          # unknown preset -> ValueError naming the valid ones
    summary = run(args)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def _configure_train(p: argparse.ArgumentParser) -> None:
    from slim_policy.train.cli import add_arguments

    add_arguments(p)


def _run_train(args: argparse.Namespace) -> int:
    from slim_policy.train.cli import run

    return run(args)


def _configure_fit(p: argparse.ArgumentParser) -> None:
    from slim_policy.train.offline_fit import add_arguments

    add_arguments(p)


def _run_fit(args: argparse.Namespace) -> int:
    from slim_policy.train.offline_fit import run

    return run(args)


def _configure_average(p: argparse.ArgumentParser) -> None:
    from slim_policy.average import add_arguments

    add_arguments(p)


def _run_average(args: argparse.Namespace) -> int:
    from slim_policy.average import run

    return run(args)


def _configure_val_curve(p: argparse.ArgumentParser) -> None:
    from slim_policy.train.val_curve import add_arguments
    add_arguments(p)


def _run_val_curve(args: argparse.Namespace) -> int:
    from slim_policy.train.val_curve import run
    return run(args)


def _configure_snapshot(p: argparse.ArgumentParser) -> None:
    from slim_policy.train.snapshot import add_arguments
    add_arguments(p)


def _run_snapshot(args: argparse.Namespace) -> int:
    from slim_policy.train.snapshot import run
    return run(args)


def _configure_serve(p: argparse.ArgumentParser) -> None:
    from slim_policy.serve import add_arguments

    add_arguments(p)


def _run_serve(args: argparse.Namespace) -> int:
    from slim_policy.serve import run

    return run(args)


COMMANDS = {
    "params": ("parameter breakdown of a preset (paper categories)", _configure_params, _run_params),
    "bench": ("inference latency/memory benchmark (the paper's protocol)", _configure_bench, _run_bench),
    "train": ("train Stage 1 (IDM + FDM) or Stage 2 (policy); re-running resumes", _configure_train, _run_train),
    "fit": ("offline fit of a Stage-2 checkpoint per action dimension, with image/proprio-shuffle controls",
            _configure_fit, _run_fit),
    "average": ("average the weights of checkpoints of one model (stochastic weight averaging)",
                _configure_average, _run_average),
    "val-curve": ("score a training run's checkpoints on the val split: a learning curve with paired intervals",
                  _configure_val_curve, _run_val_curve),
    "snapshot": ("copy a run's newest checkpoint (with optimiser state) and curves to a folder to commit; "
                 "`train --resume-from` resumes from it elsewhere", _configure_snapshot, _run_snapshot),
    "serve": ("serve a checkpoint over websocket (openpi protocol) for `slim-envs eval --policy ws://...`",
              _configure_serve, _run_serve),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slim-policy", description="The SLIM visuomotor policy.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, configure, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        configure(p)
        p.set_defaults(run=run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The ``slim-policy`` console script (output piped into ``head`` ends it quietly)."""
    from slim_envs.console import quiet_broken_pipe
    return quiet_broken_pipe(_main, argv)


def _main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"slim-policy {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
