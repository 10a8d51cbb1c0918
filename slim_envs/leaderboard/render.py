"""The static board: index.html (tables and the chart), leaderboard.md and leaderboard.png in one folder.

Every piece of submitted text (names, notes, policy specs, reasons) goes through ``html.escape``; the page
has no script and no external resource, so it opens from disk anywhere.
"""
from __future__ import annotations

import datetime as dt
import html
import os
from pathlib import Path

from slim_envs import protocol
from slim_envs.locations import data_home, runs_home
from slim_envs.leaderboard.board import Board
from slim_envs.leaderboard.chart import write_chart
from slim_envs.leaderboard.names import MAX_NOTES_CHARS, cell_text
from slim_envs.leaderboard.tables import LEGEND, columns, format_markdown, sections

HTML_NAME, MD_NAME, PNG_NAME = "index.html", "leaderboard.md", "leaderboard.png"
GENERATOR = "slim-envs leaderboard render"   # marks a folder's index.html as a board this command wrote
# Where `render` writes unless told: git ignores runs/, so rendering (as `make run` does) leaves the
# working tree clean. The committed board in leaderboard/ is regenerated only on purpose
# (`render --out leaderboard`, or `make board`). An installed package renders into ./runs/leaderboard.
DEFAULT_DIR = runs_home() / "leaderboard"
COMMITTED_DIR = data_home()

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 4px 8px; text-align: right; }
th { background: #f0f0f0; }
td.name, td.text, th.name { text-align: left; }
tr.privileged { background: #fff4e5; }
img.chart { max-width: 100%; border: 1px solid #ddd; }
p.legend { font-size: 13px; color: #555; max-width: 60em; }
"""


def _cell(header: str, text: str, href: str | None = None) -> str:
    cls = ' class="name"' if header == "name" else (' class="text"' if header == "shown apart because" else "")
    if header == "name" and href:
        return f'<td{cls}><a href="{html.escape(href)}">{html.escape(text)}</a></td>'
    return f"<td{cls}>{html.escape(text)}</td>"


def _table(board: Board, rows, apart: bool, table_id: str, entry_links: bool = False, conditions=None) -> str:
    cols = columns(board, apart, conditions)
    head = "".join(('<th class="name">' if h == "name" else "<th>") + f"{html.escape(h)}</th>" for h, _ in cols)
    body = []
    for r in rows:
        cls = ' class="privileged"' if r.entry.uses_privileged else ""
        href = f"entries/{r.entry.id}.html" if entry_links else None
        body.append(f"<tr{cls}>" + "".join(_cell(h, fn(r), href) for h, fn in cols) + "</tr>")
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'


def _task_table(board: Board, figure: str = "by_task", table_id: str = "by-task") -> str:
    """One row per entry, one column per task, of a Summary field keyed by task (progress or success)."""
    rows = board.ranked + board.not_ranked
    head = '<th>id</th><th class="name">name</th>' + "".join(f"<th>{html.escape(t)}</th>" for t in board.tasks)
    body = []
    for r in rows:
        values = getattr(r.summary, figure)
        cells = "".join(f"<td>{values[t]:.1f}</td>" if t in values else "<td>-</td>" for t in board.tasks)
        body.append(f'<tr><td>{r.entry.id}</td><td class="name">{html.escape(cell_text(r.entry.name))}</td>{cells}</tr>')
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'


def _notes(board: Board) -> str:
    items = [f"<li>#{r.entry.id} {html.escape(cell_text(r.entry.name))}: {html.escape(cell_text(r.entry.notes, MAX_NOTES_CHARS))}</li>"
             for r in board.rows if r.entry.notes]
    return f"<h2>Notes</h2><ul>{''.join(items)}</ul>" if items else ""


def html_page(board: Board, chart_name: str = PNG_NAME, entry_links: bool = False) -> str:
    """The board's page; ``entry_links``: names link to entries/<id>.html (the site writes those pages)."""
    when = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    links = entry_links
    ranked = _table(board, board.ranked, False, "ranked", links) if board.ranked else "<p>No ranked entries yet.</p>"
    table_ids = {id(board.unverified): "unverified", id(board.failed): "failed", id(board.apart): "apart",
                 id(board.unverifiable): "unverifiable", id(board.extended): "extended"}
    apart = ""
    for title, rows, conditions in sections(board):
        note = ""
        if rows is board.extended:
            note = (f"<p class=\"legend\">Conditions beyond the ranked grid "
                    f"({html.escape(', '.join(protocol.EXTENDED_GRID))}), the same tasks and trials; an a+b "
                    "column applies both at once. Columns and overall are this grid's own.</p>")
        apart += f"<h2>{html.escape(title)}</h2>{note}" + _table(board, rows, True, table_ids[id(rows)], links, conditions)
    legend = html.escape(LEGEND) + " Rows tinted orange used privileged observations." + (
        " Each name links to the entry's page: its task x condition heat map, every episode and the paired "
        "comparison with every other entry." if entry_links else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="generator" content="{GENERATOR}"><title>slim-bench leaderboard</title>
<style>{_CSS}</style></head>
<body>
<h1>slim-bench leaderboard</h1>
<p>Protocol v{protocol.PROTOCOL_VERSION}: {len(protocol.TASKS)} tasks x {len(protocol.CONDITIONS)} conditions x
{protocol.TRIALS_PER_CELL} trials. Rendered {when}.</p>
<img class="chart" src="{html.escape(chart_name)}" alt="grouped bar chart of progress per condition">
<h2>Ranked (whole protocol, current assets)</h2>
{ranked}
{apart}
<h2>Progress by task</h2>
{_task_table(board)}
<h2>Success rate by task (% of trials with score 1)</h2>
{_task_table(board, "success_by_task", "success-by-task")}
{_notes(board)}
<p class="legend">{legend}</p>
</body></html>
"""


# Every name render writes in its folder (``leaderboard.site`` adds the folders).
BOARD_NAMES = (HTML_NAME, MD_NAME, PNG_NAME, "entries", "compare", "videos")
# Boards rendered before the generator mark existed open with this title: they are ours too.
_LEGACY_MARK = "<title>slim-bench leaderboard</title>"


def is_rendered_board(folder: Path) -> bool:
    """Whether ``folder`` holds a board this command wrote (its index.html says so)."""
    try:
        head = (Path(folder) / HTML_NAME).read_text(errors="replace")[:1000]
    except OSError:
        return False
    return f'content="{GENERATOR}"' in head or _LEGACY_MARK in head


def check_board_folder(folder: Path) -> None:
    """Refuse a folder where rendering would overwrite or delete files that are not a board's: render
    writes into a folder that holds none of its names, or one that holds a board it rendered before."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise FileExistsError(f"{folder} is a file, not a folder; give --out a folder")
    taken = [n for n in BOARD_NAMES if (folder / n).exists() or (folder / n).is_symlink()]
    if taken and not is_rendered_board(folder):
        raise FileExistsError(f"{folder} holds {', '.join(taken)} that `leaderboard render` did not write; "
                              "nothing was overwritten: choose another --out or move those files")


def render(board: Board, out_dir: Path | None = None, entry_links: bool = False) -> dict[str, Path]:
    """The board's own files (page, Markdown, chart); ``leaderboard.site`` adds the per-entry pages."""
    out = Path(out_dir) if out_dir is not None else DEFAULT_DIR
    check_board_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"html": out / HTML_NAME, "markdown": out / MD_NAME, "chart": out / PNG_NAME}
    # Each file is written beside its place and renamed over it: a symlink planted there is replaced,
    # never followed into a file elsewhere.
    chart_tmp = write_chart(board, out / f".{PNG_NAME}.tmp.png")
    os.replace(chart_tmp, paths["chart"])
    write_text_replacing(paths["markdown"], format_markdown(board))
    write_text_replacing(paths["html"], html_page(board, entry_links=entry_links))
    return paths


def write_text_replacing(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
