"""``slim-envs leaderboard {submit,show,compare,ood,verify,rescore,render}``.

Imports of the database and plotting stack happen inside the commands, so building the ``slim-envs``
parser stays cheap and works even where the leaderboard's dependencies are missing.
"""
from __future__ import annotations

import argparse
import functools
from pathlib import Path

from slim_envs.protocol import PROTOCOL_VERSION

DB_HELP = ("SQLAlchemy database URL, e.g. sqlite:///board.sqlite or postgresql+psycopg://user@host/db "
           "(default: $SLIM_LEADERBOARD_DB, else leaderboard/leaderboard.sqlite in a checkout, "
           "~/.local/share/slim-bench/leaderboard.sqlite for an installed package)")


def _database_errors(fn):
    """Report a database that cannot be reached or read as a one-line error, not a traceback."""
    @functools.wraps(fn)
    def wrapper(args):
        from sqlalchemy.exc import SQLAlchemyError   # local: sqlalchemy only for board commands
        try:
            return fn(args)
        except SQLAlchemyError as exc:
            raise RuntimeError(f"database error ({args.db or 'default database'}): "
                               f"{type(exc).__name__}: {getattr(exc, 'orig', None) or exc}") from exc
    return wrapper


def _database(args):
    from slim_envs.leaderboard.connect import database   # local: sqlalchemy only for board commands
    return database(args.db)


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of worker processes >= 1, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


@_database_errors
def cmd_submit(args) -> int:
    from slim_envs.leaderboard.names import check_name, check_notes   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.stats import summarize   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.storage import insert_submission   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.validate import load_results, validate_results   # local: sqlalchemy
    # Checked first: a refused name costs the submitter nothing, not a full validation.
    notes = check_notes(args.notes or "")
    if args.name is not None:
        check_name(args.name)
    results, results_dir = load_results(args.results)
    sub = validate_results(results, results_dir, allow_partial=args.allow_partial)
    policy = results["policy"]
    name = args.name or str(policy.get("name") or policy.get("spec") or "unnamed")
    try:
        name = check_name(name)
    except ValueError as exc:
        raise ValueError(f"{exc} (taken from the policy's metadata; give another with --name)") from None
    from slim_envs.leaderboard.storage import DuplicateSubmission   # local: sqlalchemy only for board commands
    with _database(args) as engine:
        try:
            entry_id = insert_submission(engine, sub, name=name, notes=notes,
                                         model_size_m=args.model_size_m, latency_ms=args.latency_ms)
        except DuplicateSubmission as exc:
            if not args.if_new:
                raise
            print(f"not stored: {exc}")
            return 0
        report = None
        if args.verify and sub.action_logs is not None:
            from slim_envs.leaderboard.verify import verify_entry   # local: MuJoCo only for a replay
            report = verify_entry(engine, entry_id, workers=args.workers, show_progress=not args.quiet)
    s = summarize({(r["task"], r["condition"], r["trial"]): r["score"] for r in sub.episodes}, sub.grid)
    print(f"stored entry {entry_id} {name!r}: overall progress {s.overall:.1f} "
          f"[95% CI {s.overall_ci[0]:.1f}, {s.overall_ci[1]:.1f}], success rate {s.success:.1f}% "
          f"[95% Wilson CI {s.success_ci[0]:.1f}, {s.success_ci[1]:.1f}] over {len(sub.episodes)} episodes"
          + (" (privileged observations)" if sub.uses_privileged else "")
          + (", without action logs: listed as unverifiable, not ranked (re-run eval with --record-actions)"
             if not sub.action_logs else "" if report is not None else
             f", with action logs: not ranked until `slim-envs leaderboard verify {entry_id}` replays them "
             "(or submit with --verify)"))
    if report is not None:
        print(report.text())
    if sub.deviations:
        print("shown apart from the ranked board: " + "; ".join(sub.deviations))
    return 1 if report is not None and not report.ok and report.verdict == "diverged" else 0


@_database_errors
def cmd_show(args) -> int:
    from slim_envs.leaderboard import tables   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.board import build_board   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.storage import list_entries   # local: sqlalchemy only for board commands
    if args.condition and not args.metrics:
        raise ValueError("--condition selects the episodes of --metrics; give --metrics too")
    with _database(args) as engine:
        entries = list_entries(engine)
        board = build_board(entries)
        fmt = {"table": tables.format_text, "md": tables.format_markdown, "json": tables.format_json}[args.format]
        print(fmt(board))
        if args.metrics:
            from slim_envs.leaderboard import failures   # local: sqlalchemy only for board commands
            conditions = [args.condition] if args.condition else None
            for entry in entries:
                summary = failures.summarize(failures.records_of(engine, entry.id), conditions)
                print("\n" + failures.format_text(f"entry {entry.id} {entry.name}"
                                                  + (f" ({args.condition})" if args.condition else ""), summary))
    return 0


@_database_errors
def cmd_compare(args) -> int:
    from slim_envs.leaderboard.compare import report   # local: sqlalchemy only for board commands
    with _database(args) as engine:
        _, text = report(engine, args.a, args.b)
    print(text)
    return 0


@_database_errors
def cmd_ood(args) -> int:
    from slim_envs.leaderboard.ood import report   # local: sqlalchemy only for board commands
    print(report(lambda: _database(args), args.entry))
    return 0


@_database_errors
def cmd_verify(args) -> int:
    from slim_envs.leaderboard.verify import DIVERGED, verify_entry   # local: sqlalchemy only for board commands
    if args.references:
        from slim_envs.leaderboard.references import (  # local: sqlalchemy only for board commands
            VERIFICATION_NAME, reference_dirs, verify_reference)
        folders = reference_dirs()
        if args.ids:                     # with --references, the names are reference folders
            unknown = sorted(set(args.ids) - {f.name for f in folders})
            if unknown:
                raise ValueError(f"no reference folder named {', '.join(unknown)}; the references are "
                                 f"{', '.join(f.name for f in folders)}")
            folders = [f for f in folders if f.name in args.ids]
        worst = 0
        for folder in folders:
            report = verify_reference(folder, workers=args.workers, show_progress=not args.quiet)
            print(report.text() + f"\n  recorded in {folder / VERIFICATION_NAME}")
            worst = max(worst, int(report.verdict == DIVERGED))
        return worst
    if not args.ids:
        raise ValueError("name the entries to verify (ids or unique names), or give --references")
    worst = 0
    with _database(args) as engine:
        for ident in args.ids:
            report = verify_entry(engine, ident, show_progress=not args.quiet, workers=args.workers)
            print(report.text())
            worst = max(worst, int(report.verdict == DIVERGED))
    return worst


@_database_errors
def cmd_rescore(args) -> int:
    from slim_envs.leaderboard import rescore   # local: sqlalchemy and MuJoCo only for board commands
    from slim_envs.leaderboard.names import check_name   # local: sqlalchemy only for board commands
    if args.name is not None:
        check_name(args.name)
    as_path = Path(args.entry)
    from_folder = as_path.is_dir() or as_path.name == "results.json"
    if args.in_place and not from_folder:
        raise ValueError("--in-place re-scores a results folder where it is; ENTRY must be that folder")
    if args.in_place and args.out:
        raise ValueError("give either --in-place or --out, not both")
    if from_folder:
        source = rescore.source_from_folder(as_path)
    else:
        with _database(args) as engine:
            source = rescore.source_from_entry(engine, args.entry)
    if args.in_place and (source.results.get("protocol") or {}).get("version") == PROTOCOL_VERSION:
        raise ValueError(f"{args.entry} is already protocol v{PROTOCOL_VERSION}: nothing to re-score in place "
                         "(give --out to re-score it into another folder)")
    name = check_name(args.name or f"{source.name}-v{PROTOCOL_VERSION}")
    out = Path(args.out) if args.out else Path("runs") / "rescore" / name
    if not args.in_place and (out / "results.json").exists():
        raise ValueError(f"{out / 'results.json'} exists already; give another --out or delete it")
    result = rescore.rescore(source, show_progress=not args.quiet)
    path = rescore.write_in_place(result, source.folder) if args.in_place else rescore.write(result, out)
    print(f"{source.name}: {result.summary()}; wrote {path} and {path.parent / rescore.RESCORE_NOTE}")
    if args.no_submit:
        return 0
    from slim_envs.leaderboard.storage import DuplicateSubmission, insert_submission   # local: sqlalchemy
    from slim_envs.leaderboard.validate import load_results, validate_results   # local: sqlalchemy
    results, results_dir = load_results(path)
    sub = validate_results(results, results_dir, allow_partial=args.allow_partial)
    notes = (f"{source.name} re-scored under protocol v{PROTOCOL_VERSION} from its action logs: "
             f"{sum(result.changes().values())} of {len(results['per_episode'])} episodes changed score "
             f"(every episode's old and new score: {rescore.RESCORE_NOTE})")
    with _database(args) as engine:
        try:
            entry_id = insert_submission(engine, sub, name=name, notes=notes)
        except DuplicateSubmission as exc:
            print(f"not stored: {exc}")
            return 0
    print(f"stored entry {entry_id} {name!r} beside the old one")
    return 0


@_database_errors
def cmd_render(args) -> int:
    from slim_envs.leaderboard.board import build_board   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.render import DEFAULT_DIR   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.site import DEFAULT_RUNS, write_site   # local: sqlalchemy only for board commands
    from slim_envs.leaderboard.storage import list_entries   # local: sqlalchemy only for board commands
    out = args.out or DEFAULT_DIR
    with _database(args) as engine:
        board = build_board(list_entries(engine))
        paths = write_site(board, engine, out, runs=args.runs or [DEFAULT_RUNS])
    print("wrote " + ", ".join(str(p) for p in paths.values()) + f" (open {paths['html']})")
    return 0


def add_leaderboard_parser(subparsers) -> None:
    lb = subparsers.add_parser("leaderboard", help="the local leaderboard: submit, show, compare, ood, verify, rescore, render")
    sub = lb.add_subparsers(dest="leaderboard_command", required=True, metavar="SUBCOMMAND")

    s = sub.add_parser("submit", help="validate a results.json against the protocol and store it")
    s.add_argument("results", help="OUT/results.json of `slim-envs eval` (or the OUT directory)")
    s.add_argument("--name", help="entry name, one line of at most 64 characters (default: the policy's name)")
    s.add_argument("--notes", default="", help="free text shown with the entry, one line of at most 500 characters")
    s.add_argument("--model-size-m", type=_non_negative,
                   help="model size, millions of parameters (default: the policy metadata's \"parameters\", "
                        "when it reports them)")
    s.add_argument("--latency-ms", type=_non_negative, help="policy latency per call, milliseconds")
    s.add_argument("--if-new", action="store_true",
                   help="an identical entry already on the board is not an error (for scripted re-runs)")
    s.add_argument("--allow-partial", action="store_true",
                   help="accept a sub-grid of the protocol (or off-protocol images); shown apart, not ranked")
    s.add_argument("--verify", action="store_true",
                   help="replay every episode from its action log once stored (what ranks an entry; otherwise it "
                        "waits in the not-yet-verified list for `leaderboard verify`)")
    s.add_argument("--workers", type=_workers, default=1, help="processes for --verify's replay (default 1)")
    s.add_argument("--quiet", action="store_true", help="no progress bar for --verify")
    s.set_defaults(func=cmd_submit)

    s = sub.add_parser("show", help="verified entries ranked by overall progress (95%% paired bootstrap "
                                    "intervals), with the success rate beside it (95%% Wilson intervals); "
                                    "unverified, failed and partial entries listed apart")
    s.add_argument("--format", choices=("table", "md", "json"), default="table")
    s.add_argument("--metrics", action="store_true",
                   help="also how each entry's episodes failed, per task (never ranked): the funnel (reached, "
                        "grasped, near the goal, finished), the failure labels and the trace metrics")
    s.add_argument("--condition", default=None, help="with --metrics: only the episodes of this condition")
    s.set_defaults(func=cmd_show)

    s = sub.add_parser("compare", help="paired comparison of two entries on their shared trials")
    s.add_argument("a", help="entry id or unique name")
    s.add_argument("b", help="entry id or unique name")
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser("ood", help="each condition against nominal on the same trials, with paired 95%% intervals")
    s.add_argument("entry", help="entry id or unique name, or a results.json (or its run directory)")
    s.set_defaults(func=cmd_ood)

    s = sub.add_parser("verify", help="replay entries' action logs: identical / same outcome / diverged, "
                                      "with the likely cause; the board records it (only matched entries rank)",
                       description="Replays every episode of each entry from its action logs and records the "
                                   "outcome on the board: an entry is ranked only once its latest verify matched. "
                                   "Verdicts: 'identical' (every bit), 'same outcome' (scores, milestones and "
                                   "steps equal, final positions within 1e-3; exit 0) or 'diverged' (exit 1, the "
                                   "entry leaves the ranking, shown apart with what was found); a report that is "
                                   "not identical names the likely cause (source, package versions, assets or "
                                   "only the machine). --references replays the committed reference folders and "
                                   "writes each one's verification.json, which a fresh default board records.")
    s.add_argument("ids", nargs="*", metavar="ID", help="entry ids or unique names")
    s.add_argument("--workers", type=_workers, default=1,
                   help="processes replaying episodes in parallel (default 1; verdicts do not depend on it)")
    s.add_argument("--references", action="store_true",
                   help="replay leaderboard/submissions/*/ (or only the folders named as IDs) and write each "
                        "folder's verification.json")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_verify)

    s = sub.add_parser("rescore", help="replay an entry's action logs under the current detectors and store the "
                                       "re-scored entry beside the old one",
                       description="Re-scores an entry of an older protocol version (or this one) without "
                                   "re-running the policy: every episode's action log is replayed under the "
                                   "current detectors. Writes results.json, the logs and RESCORE.md (every "
                                   "episode's old and new score) and stores the entry under NAME.")
    s.add_argument("entry", help="entry id or unique name, or a results folder (e.g. leaderboard/submissions/X)")
    s.add_argument("--name", default=None, help="name of the re-scored entry (default: the old name + '-v<protocol>')")
    s.add_argument("--out", default=None, help="folder for the re-scored results (default: runs/rescore/NAME)")
    s.add_argument("--in-place", action="store_true",
                   help="re-score a results folder where it is: its results.json is kept as "
                        "results.protocol-v<old>.json beside the new one")
    s.add_argument("--no-submit", action="store_true", help="write the re-scored results only; store nothing")
    s.add_argument("--allow-partial", action="store_true",
                   help="store a re-scored sub-grid of the protocol (shown apart, not ranked), as submit's")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_rescore)

    s = sub.add_parser("render", help="write the board as a static site: index.html (+ .md, .png), a page per "
                                      "entry (heat map, episodes, videos) and per pair of entries (paired comparison)")
    s.add_argument("--out", default=None,
                   help="output folder (default: runs/leaderboard/ at the repository top, which git ignores, or under ./runs "
                        "for an installed package; "
                        "the committed board in leaderboard/ is regenerated on purpose: --out leaderboard, "
                        "or `make board`)")
    s.add_argument("--runs", action="append", default=None, metavar="DIR",
                   help="where to look for the runs (OUT folders of `slim-envs eval`) whose videos the entry pages "
                        "link; repeatable (default: runs/ at the repository top, or ./runs for an installed package)")
    s.set_defaults(func=cmd_render)

    for p in sub.choices.values():
        p.add_argument("--db", default=None, help=DB_HELP)
