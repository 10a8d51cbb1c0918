"""The board as a small static site (what ``leaderboard render`` writes into its --out folder):

    index.html, leaderboard.md, leaderboard.png     the board (``render``), entry names linking to their pages
    entries/<id>.html                               one page per entry: the task x condition heat map, the
                                                    paired comparison with every other entry, and every
                                                    episode (seeds, milestones with their steps, errors and,
                                                    when the run recorded videos, a link to each)
    compare/<a>-vs-<b>.html                         a pair (a < b): A - B per task x condition, per task, per
                                                    condition and overall, each with its paired 95% interval
    videos/<id>/<task>/<condition>/<trial>.mp4      the episodes' videos, hard-linked (else copied) from the run

Videos live in the run's folder, not in the database, so they are found by matching runs to entries: every
``results.json`` under the --runs folders (default runs/, depth 1 or 2) whose content hash is an entry's.
Differences and intervals are ``stats.compare`` (paired bootstrap over trials, sign-flip p) on the cell's
sub-grid, the same numbers as ``leaderboard compare``. Plain HTML and CSS: no script, no external resource;
every submitted text goes through ``html.escape``.
"""
from __future__ import annotations

import dataclasses
import html
import json
import os
import shutil
from pathlib import Path

from slim_envs.leaderboard import failures, storage
from slim_envs.locations import runs_home
from slim_envs.leaderboard.board import Board, Row
from slim_envs.leaderboard.compare import verdict
from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.names import MAX_NOTES_CHARS, cell_text
from slim_envs.leaderboard.render import _CSS, render
from slim_envs.leaderboard.stats import Comparison, compare, shared_grid
from slim_envs.leaderboard.validate import content_sha256

ENTRY_DIR, COMPARE_DIR, VIDEO_DIR = "entries", "compare", "videos"
DEFAULT_RUNS = runs_home()
# Heat map colours: progress 0 -> red, 50 -> yellow, 100 -> green (ColorBrewer RdYlGn ends and middle).
_STOPS = ((0.0, (215, 48, 39)), (50.0, (254, 224, 139)), (100.0, (26, 152, 80)))

_SITE_CSS = _CSS + """
td.heat { text-align: center; min-width: 6em; font-weight: 600; }
td.better { background: #d9f0d3; } td.worse { background: #f8d5d0; } td.even { background: #f4f4f4; }
td.left, th.left { text-align: left; }
span.bar { display: inline-block; height: 0.8em; background: #6a9fd4; vertical-align: middle; }
.scale { display: inline-block; width: 16em; height: 1em; vertical-align: middle; border: 1px solid #ccc;
         background: linear-gradient(to right, rgb(215,48,39), rgb(254,224,139), rgb(26,152,80)); }
nav a { margin-right: 1em; }
"""


def entry_file(entry_id: int) -> str:
    return f"{ENTRY_DIR}/{entry_id}.html"


def compare_file(a_id: int, b_id: int) -> str:
    lo, hi = sorted((a_id, b_id))
    return f"{COMPARE_DIR}/{lo}-vs-{hi}.html"


def heat_colour(progress: float) -> tuple[str, str]:
    """(background, text colour) of a progress value in [0, 100]."""
    p = min(max(float(progress), 0.0), 100.0)
    for (p0, c0), (p1, c1) in zip(_STOPS, _STOPS[1:]):
        if p <= p1:
            w = (p - p0) / (p1 - p0)
            rgb = tuple(round(a + (b - a) * w) for a, b in zip(c0, c1))
            break
    luminance = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
    return f"rgb{rgb}", ("#111" if luminance > 110 else "#fff")


_ALL_CONDITIONS = "<th>all conditions</th>"
_ALL_TASKS = '<tr><td class="left"><b>all tasks</b></td>'


def _heat_cell(progress: float | None) -> str:
    if progress is None:
        return '<td class="heat">-</td>'
    bg, fg = heat_colour(progress)
    return f'<td class="heat" style="background:{bg};color:{fg}">{progress:.1f}</td>'


def heat_map(row: Row) -> str:
    s, grid = row.summary, row.entry.grid
    head = '<th class="left">task</th>' + "".join(f"<th>{html.escape(c)}</th>" for c in grid.conditions) + _ALL_CONDITIONS
    body = ["<tr><td class=\"left\">" + html.escape(t) + "</td>"
            + "".join(_heat_cell(s.grid[t][c]) for c in grid.conditions) + _heat_cell(s.by_task[t]) + "</tr>"
            for t in grid.tasks]
    body.append(_ALL_TASKS + "".join(_heat_cell(s.by_condition[c]) for c in grid.conditions)
                + _heat_cell(s.overall) + "</tr>")
    return (f'<table id="heat-map"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'
            '<p class="legend">Progress (100 x mean trial score) per task x condition; the last column is per '
            'task, the last row per condition, the corner the overall. Colour: 0 <span class="scale"></span> 100.</p>')


# ---------------------------------------------------------------------------- paired comparisons
@dataclasses.dataclass(frozen=True)
class PairComparison:
    """A - B on the grid two entries share: overall, per task, per condition, per task x condition."""
    overall: Comparison
    by_task: dict          # task -> Comparison
    by_condition: dict     # condition -> Comparison
    cells: dict            # (task, condition) -> Comparison

    @property
    def grid(self) -> Grid:
        return self.overall.grid

    def flipped(self) -> "PairComparison":
        return PairComparison(_flip(self.overall), {k: _flip(v) for k, v in self.by_task.items()},
                              {k: _flip(v) for k, v in self.by_condition.items()},
                              {k: _flip(v) for k, v in self.cells.items()})


def _flip(c: Comparison) -> Comparison:
    """B - A from A - B (the bootstrap distribution mirrors, the two-sided p is the same)."""
    return dataclasses.replace(c, a=c.b, b=c.a, diff=-c.diff, ci=(-c.ci[1], -c.ci[0]),
                               a_better=c.b_better, b_better=c.a_better)


def compare_pair(a: storage.Entry, b: storage.Entry) -> PairComparison:
    grid = shared_grid(a.grid, b.grid)
    if len(grid) == 0:
        raise ValueError(f"entries {a.id} and {b.id} share no episode")

    def on(tasks, conditions) -> Comparison:
        sub = Grid(tuple(tasks), tuple(conditions), grid.trials)
        return compare(a.scores, sub, b.scores, sub)
    return PairComparison(overall=compare(a.scores, a.grid, b.scores, b.grid),
                          by_task={t: on([t], grid.conditions) for t in grid.tasks},
                          by_condition={c: on(grid.tasks, [c]) for c in grid.conditions},
                          cells={(t, c): on([t], [c]) for t in grid.tasks for c in grid.conditions})


def _diff_cell(c: Comparison) -> str:
    cls = ("better" if c.diff > 0 else "worse") if c.resolved else "even"
    return (f'<td class="{cls}" title="A {c.a:.1f}, B {c.b:.1f}; p = {c.p:.3g}">{c.diff:+.1f}<br>'
            f'<small>[{c.ci[0]:+.1f}, {c.ci[1]:+.1f}]</small></td>')


def _pair_table(pc: PairComparison) -> str:
    grid = pc.grid
    head = '<th class="left">task</th>' + "".join(f"<th>{html.escape(c)}</th>" for c in grid.conditions) + _ALL_CONDITIONS
    body = ['<tr><td class="left">' + html.escape(t) + "</td>"
            + "".join(_diff_cell(pc.cells[(t, c)]) for c in grid.conditions) + _diff_cell(pc.by_task[t]) + "</tr>"
            for t in grid.tasks]
    body.append(_ALL_TASKS
                + "".join(_diff_cell(pc.by_condition[c]) for c in grid.conditions) + _diff_cell(pc.overall) + "</tr>")
    return f'<table id="paired"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'


def _name(entry: storage.Entry) -> str:
    return f"#{entry.id} {cell_text(entry.name)}"


def _page(title: str, body: str, up: str) -> str:
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_SITE_CSS}</style></head>
<body>
<nav><a href="{up}index.html">leaderboard</a></nav>
{body}
</body></html>
"""


def compare_page(a: storage.Entry, b: storage.Entry, pc: PairComparison) -> str:
    c = pc.overall
    a_link = f'<a href="../{entry_file(a.id)}">{html.escape(_name(a))}</a>'
    b_link = f'<a href="../{entry_file(b.id)}">{html.escape(_name(b))}</a>'
    body = f"""<h1>{html.escape(_name(a))} vs {html.escape(_name(b))}</h1>
<p>A = {a_link}, B = {b_link}. Shared grid: {html.escape(c.grid.describe())}, {c.units} paired trials (same
seeds). Progress A {c.a:.1f}, B {c.b:.1f}; A - B = {c.diff:+.1f} [95% paired bootstrap CI {c.ci[0]:+.1f},
{c.ci[1]:+.1f}], paired sign-flip p = {c.p:.3g}.</p>
<p>{html.escape(verdict(c, _name(a), _name(b)))}</p>
<h2>A - B per task x condition</h2>
{_pair_table(pc)}
<p class="legend">Each cell: A - B in progress points, and below it the paired 95% bootstrap interval over the
cell's trials (trial i of both entries has the same seeds). Green: A ahead and resolved (the interval excludes 0
and p &lt; 0.05); red: B ahead and resolved; grey: not resolved. Hover a cell for both progress values and p.</p>
"""
    return _page(f"{_name(a)} vs {_name(b)}", body, "../")


# ---------------------------------------------------------------------------- runs and videos
def find_runs(dirs) -> dict[str, Path]:
    """content sha256 -> run folder, for every readable results.json in (or one or two levels under) ``dirs``."""
    found = {}
    for d in dirs or ():
        d = Path(d)
        for path in [d / "results.json", *d.glob("*/results.json"), *d.glob("*/*/results.json")]:
            try:
                found.setdefault(content_sha256(json.loads(path.read_text())), path.parent)
            except (OSError, ValueError):
                continue
    return found


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def link_videos(run_dir: Path, out: Path, entry_id: int) -> dict[tuple, str]:
    """(task, condition, trial) -> path relative to ``out`` of the episode's video, for the episodes of the
    run's results.json whose video file exists."""
    results = json.loads((run_dir / "results.json").read_text())
    links = {}
    for rec in results.get("per_episode", []):
        rel = rec.get("video_path") if isinstance(rec, dict) else None
        if not rel or not (run_dir / rel).is_file():
            continue
        key = (rec["task"], rec["condition"], int(rec["trial"]))
        target = f"{VIDEO_DIR}/{entry_id}/{key[0]}/{key[1]}/{key[2]:03d}.mp4"
        _link_or_copy(run_dir / rel, out / target)
        links[key] = target
    return links


# ---------------------------------------------------------------------------- entry pages
def _milestones(m: dict) -> str:
    return ", ".join(f"{html.escape(name)} @ {step}" for name, step in sorted(m.items(), key=lambda x: x[1])) or "-"


def episode_table(records: list[dict], videos: dict[tuple, str]) -> str:
    head = "".join(f"<th>{h}</th>" for h in ("task", "condition", "trial", "layout seed", "perturbation seed",
                                             "policy seed", "score", "milestones (control step)", "steps",
                                             "wall s", "error", "video"))
    rows = []
    for r in records:
        key = (r["task"], r["condition"], int(r["trial"]))
        video = f'<a href="../{videos[key]}">mp4</a>' if key in videos else "-"
        wall = f"{r['wall_time_s']:.1f}" if r.get("wall_time_s") is not None else "-"
        error = html.escape(cell_text(r["error"], 300)) if r.get("error") else "-"
        rows.append(f"<tr><td class=\"left\">{html.escape(key[0])}</td><td class=\"left\">{html.escape(key[1])}</td>"
                    f"<td>{key[2]}</td><td>{html.escape(str(r['seed']))}</td>"
                    f"<td>{html.escape(str(r['perturbation_seed']))}</td><td>{html.escape(str(r['policy_seed']))}</td>"
                    f"<td>{float(r['score']):g}</td><td class=\"left\">{_milestones(r['milestones'])}</td>"
                    f"<td>{r['steps']}</td><td>{wall}</td><td class=\"left\">{error}</td><td>{video}</td></tr>")
    return f'<table id="episodes"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _comparison_list(entry: storage.Entry, others: list[tuple[storage.Entry, PairComparison]]) -> str:
    if not others:
        return "<p>No other entry to compare with.</p>"
    rows = []
    for other, pc in others:
        c = pc.overall
        word = ("ahead" if c.diff > 0 else "behind") if c.resolved else (
            "same on every trial" if c.a_better == c.b_better == 0 else "not resolved")
        rows.append(f'<tr><td class="left"><a href="../{entry_file(other.id)}">{html.escape(_name(other))}</a></td>'
                    f"<td>{html.escape(c.grid.describe())}</td>{_diff_cell(c)}<td>{c.p:.3g}</td><td>{word}</td>"
                    f'<td><a href="../{compare_file(entry.id, other.id)}">per task x condition</a></td></tr>')
    head = ("<th class=\"left\">other entry</th><th>shared grid</th><th>this - other [95% CI]</th><th>p</th>"
            "<th>verdict</th><th>details</th>")
    return f'<table id="comparisons"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def entry_page(row: Row, records: list[dict], videos: dict[tuple, str],
               others: list[tuple[storage.Entry, PairComparison]], traced: list[dict] = ()) -> str:
    """``traced``: the results file's per-episode records (their metrics and failure labels)."""
    e, s = row.entry, row.summary
    facts = [("policy", cell_text(e.policy_spec, 200)), ("grid", e.grid.describe()),
             ("overall progress", f"{s.overall:.1f} [95% CI {s.overall_ci[0]:.1f}, {s.overall_ci[1]:.1f}]"),
             ("rank", str(row.rank) if row.rank else "not ranked"), ("episodes", str(len(e.scores))),
             ("errored episodes", str(e.errored)), ("privileged observations", "yes" if e.uses_privileged else "no"),
             ("replay", row.replay()), ("shown apart because", "; ".join(e.deviations) or "-"),
             ("submitted", e.submitted_at), ("package sha256", e.package_sha256), ("assets sha256", e.assets_sha256),
             ("mujoco", e.mujoco_version)]
    if e.notes:
        facts.insert(1, ("notes", cell_text(e.notes, MAX_NOTES_CHARS)))
    table = "".join(f'<tr><th class="left">{html.escape(k)}</th><td class="left">{html.escape(v)}</td></tr>'
                    for k, v in facts)
    summary = failures.summarize(list(traced))
    video_note = (f"{len(videos)} of {len(records)} episodes have a video." if videos else
                  "No videos: the run was not found under --runs, or it was evaluated without --video.")
    body = f"""<h1>{html.escape(_name(e))}</h1>
<table id="facts">{table}</table>
<h2>Progress per task x condition</h2>
{heat_map(row)}
<h2>How the episodes went (never ranked)</h2>
<p>Funnel per task: the share of trials that reached an object to move, grasped one, came near the goal and
finished (slim_envs.evaluation.trace); then each task's failure labels and mean trace metrics.</p>
{failures.funnel_html(summary)}
{failures.labels_html(summary)}
<h2>Paired comparison with the other entries</h2>
{_comparison_list(e, others)}
<h2>Episodes</h2>
<p>{video_note}</p>
{episode_table(records, videos)}
"""
    return _page(_name(e), body, "../")


def write_site(board: Board, engine, out: Path, runs=(DEFAULT_RUNS,)) -> dict[str, Path]:
    """The whole site into ``out``; returns the board's files plus ``entries`` and ``compare`` folders."""
    out = Path(out)
    paths = render(board, out, entry_links=True)
    rows = board.rows
    for d in (ENTRY_DIR, COMPARE_DIR, VIDEO_DIR):
        if (out / d).is_symlink():   # removed, never followed
            (out / d).unlink()
        shutil.rmtree(out / d, ignore_errors=True)
    (out / ENTRY_DIR).mkdir(parents=True)
    (out / COMPARE_DIR).mkdir()
    pairs: dict[tuple[int, int], PairComparison | None] = {}
    for i, a in enumerate(rows):
        for b in rows[i + 1:]:
            lo, hi = sorted((a.entry, b.entry), key=lambda e: e.id)
            try:
                pc = compare_pair(lo, hi)
            except ValueError:     # no shared episode (disjoint partial grids)
                pc = None
            pairs[(lo.id, hi.id)] = pc
            if pc is not None:
                (out / compare_file(lo.id, hi.id)).write_text(compare_page(lo, hi, pc))
    run_dirs = find_runs(runs)
    for row in rows:
        e = row.entry
        run = run_dirs.get(e.content_sha256)
        videos = link_videos(run, out, e.id) if run is not None else {}
        others = []
        for other in rows:
            if other.entry.id == e.id:
                continue
            pc = pairs[tuple(sorted((e.id, other.entry.id)))]
            if pc is not None:
                others.append((other.entry, pc if e.id < other.entry.id else pc.flipped()))
        records = storage.episode_records(engine, e.id, actions=False)
        traced = failures.records_of(engine, e.id)
        (out / entry_file(e.id)).write_text(entry_page(row, records, videos, others, traced))
    paths.update({"entries": out / ENTRY_DIR, "compare": out / COMPARE_DIR})
    return paths
