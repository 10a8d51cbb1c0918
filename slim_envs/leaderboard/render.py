"""The static board: index.html (tables and the chart), leaderboard.md and leaderboard.png in one folder.

Every piece of submitted text (names, notes, policy specs, reasons) goes through ``html.escape``; the page
has no script and no external resource, so it opens from disk anywhere.
"""
from __future__ import annotations

import datetime as dt
import html
from pathlib import Path

from slim_envs import protocol
from slim_envs.locations import data_home, runs_home
from slim_envs.leaderboard.board import Board
from slim_envs.leaderboard.chart import write_chart
from slim_envs.leaderboard.names import MAX_NOTES_CHARS, cell_text
from slim_envs.leaderboard.tables import EXTENDED_TITLE, LEGEND, UNVERIFIABLE_TITLE, columns, format_markdown

HTML_NAME, MD_NAME, PNG_NAME = "index.html", "leaderboard.md", "leaderboard.png"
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
    apart = ("<h2>Shown apart (not ranked)</h2>" + _table(board, board.apart, True, "apart", links)) if board.apart else ""
    if board.unverifiable:
        apart += (f"<h2>{html.escape(UNVERIFIABLE_TITLE)}</h2>"
                  + _table(board, board.unverifiable, True, "unverifiable", links))
    if board.extended:
        apart += (f"<h2>{html.escape(EXTENDED_TITLE)}</h2><p class=\"legend\">Conditions beyond the ranked grid "
                  f"({html.escape(', '.join(protocol.EXTENDED_GRID))}), the same tasks and trials; an a+b "
                  "column applies both at once. Columns and overall are this grid's own.</p>"
                  + _table(board, board.extended, True, "extended", links, board.extended_conditions))
    legend = html.escape(LEGEND) + " Rows tinted orange used privileged observations." + (
        " Each name links to the entry's page: its task x condition heat map, every episode and the paired "
        "comparison with every other entry." if entry_links else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>slim-bench leaderboard</title>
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


def render(board: Board, out_dir: Path | None = None, entry_links: bool = False) -> dict[str, Path]:
    """The board's own files (page, Markdown, chart); ``leaderboard.site`` adds the per-entry pages."""
    out = Path(out_dir) if out_dir is not None else DEFAULT_DIR
    out.mkdir(parents=True, exist_ok=True)
    paths = {"html": out / HTML_NAME, "markdown": out / MD_NAME, "chart": out / PNG_NAME}
    write_chart(board, paths["chart"])
    paths["markdown"].write_text(format_markdown(board))
    paths["html"].write_text(html_page(board, entry_links=entry_links))
    return paths
