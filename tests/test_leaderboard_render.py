"""`leaderboard show` and `render`: text, Markdown, JSON, the static HTML page and its chart, with
submitted text escaped; the page is opened in headless Chromium and a screenshot kept as an artifact."""
from __future__ import annotations

import json
import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.leaderboard.board import build_board
from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.render import html_page, render
from slim_envs.leaderboard.tables import format_markdown, format_text

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
EVIL_NAME = '<script>alert("x")</script> & co'
EVIL_NOTES = "<img src=x onerror=alert(1)> | *bold*"
LEVEL = {"nominal": 8, "background": 6, "lighting": 5, "distractor": 4}   # of 10 trials succeed
TAB_BLUE, TAB_ORANGE = (31, 119, 180), (255, 127, 14)   # matplotlib's first two bar colours


def _graded(strength: float):
    """Scores that fall off from nominal to distractor, scaled by ``strength``."""
    return lambda t, c, i: 1.0 if i < LEVEL[c] * strength else (0.5 if i < LEVEL[c] * strength + 2 else 0.0)


@pytest.fixture(scope="module")
def board():
    return build_board([
        sup.synthetic_entry(1, "SLIM (ours)", _graded(1.0), model_size_m=182.5, latency_ms=35.0,
                            notes="stage 2, 50k steps", has_action_logs=True, verified=True),
        sup.synthetic_entry(2, "scripted expert", lambda t, c, i: 1.0 if i < 9 else 0.5, uses_privileged=True),
        sup.synthetic_entry(3, EVIL_NAME, _graded(0.5), notes=EVIL_NOTES),
        sup.synthetic_entry(4, "quick check", lambda t, c, i: 0.5, grid=Grid(("carrot_in_bowl",), ("nominal",), 3),
                            partial=True, deviations=["partial grid (missing tasks plate_stack)"]),
    ])


def test_submitted_text_is_escaped_in_html_and_markdown(board):
    page = html_page(board)
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; co" in page
    assert not re.search(r"<script", page, re.I) and "<img src=x" not in page
    md = format_markdown(board)
    assert "&lt;script>alert(\"x\")&lt;/script> & co" in md and "<script" not in md
    assert "&quot;" not in md and "&#x27;" not in md   # quotes stay quotes in Markdown (HTML escaping is the page's)
    assert r"\| \*bold\*" in md   # a pipe in notes cannot break the table


def test_the_text_table_ranks_and_marks(board):
    text = format_text(board)
    lines = text.splitlines()
    ranked = lines[lines.index("Ranked (whole protocol, current assets):") + 3:][:3]
    assert [line.split()[0] for line in ranked] == ["1", "2", "3"]
    assert "scripted expert" in ranked[0] and " P " in ranked[0]
    assert "SLIM (ours)" in ranked[1] and "182.5" in ranked[1] and "verified" in ranked[1]
    assert "partial grid (missing tasks plate_stack)" in text


def test_render_writes_page_markdown_and_chart(board, tmp_path):
    paths = render(board, tmp_path)
    assert set(paths) == {"html", "markdown", "chart"}
    img = iio.imread(paths["chart"])
    assert img.shape[:2] == (480, 1000)
    assert 'src="leaderboard.png"' in paths["html"].read_text()


def test_show_and_render_through_the_cli(tmp_path, capsys, tmp_path_factory):
    run_dir = sup.sample_run(tmp_path_factory.getbasetemp())
    db = f"sqlite:///{tmp_path / 'board.sqlite'}"
    assert cli_main(["leaderboard", "submit", str(run_dir), "--db", db, "--allow-partial", "--name", EVIL_NAME]) == 0
    capsys.readouterr()
    assert cli_main(["leaderboard", "show", "--db", db, "--format", "json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["ranked"] == [] and shown["shown_apart"][0]["name"] == EVIL_NAME
    assert shown["shown_apart"][0]["uses_privileged"] is True and shown["shown_apart"][0]["replay"] == "not run"
    assert cli_main(["leaderboard", "render", "--db", db, "--out", str(tmp_path / "site")]) == 0
    assert "&lt;script&gt;" in (tmp_path / "site" / "index.html").read_text()
    assert (tmp_path / "site" / "leaderboard.png").stat().st_size > 1000


def _near(img: np.ndarray, rgb, tol: int = 12) -> int:
    return int(np.sum(np.all(np.abs(img[..., :3].astype(int) - rgb) <= tol, axis=-1)))


def test_the_page_shows_table_and_chart_in_headless_chromium(board, tmp_path):
    binary, reason = sup.find_or_install_chromium()
    if binary is None:
        pytest.skip(reason)
    paths = render(board, tmp_path / "site")
    url = paths["html"].resolve().as_uri()
    dom = sup.chromium(binary, "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    ranked = re.search(r'<table id="ranked">(.*?)</table>', dom.stdout, re.S).group(1)
    assert ranked.count("<tr") == 1 + 3   # header and the three ranked entries
    assert "&lt;script&gt;" in dom.stdout and not re.search(r"<script", dom.stdout, re.I)
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "leaderboard_page.png"
    shot.unlink(missing_ok=True)
    run = sup.chromium(binary, f"--screenshot={shot}", "--window-size=1300,1300", "--hide-scrollbars", url)
    assert shot.exists(), run.stderr[-2000:]
    img = iio.imread(shot)
    assert img.shape[:2] == (1300, 1300)
    # The chart is drawn: bars of the first two entries' colours cover a visible area of the page.
    assert _near(img, TAB_BLUE) > 2000 and _near(img, TAB_ORANGE) > 2000


def test_markdown_keeps_quotes_as_quotes():
    from slim_envs.leaderboard.tables import md_escape
    assert md_escape("the protocol's \"upper\" reference") == "the protocol's \"upper\" reference"
    assert md_escape("a <b> & c") == "a &lt;b> & c"          # no tag opens; > and a lone & read as themselves


def test_markdown_notes_read_as_plain_text_and_open_nothing():
    from slim_envs.leaderboard.tables import md_escape
    assert md_escape("cosine 3e-4 -> 1e-6 (>= 25 on nominal)") == "cosine 3e-4 -> 1e-6 (>= 25 on nominal)"
    # What would render as something else is quoted: an entity shows as typed, a tag as text.
    assert md_escape("&amp; &#x27; &copy;") == "&amp;amp; &amp;#x27; &amp;copy;"
    assert md_escape("<img src=x onerror=alert(1)>") == "&lt;img src=x onerror=alert(1)>"
    assert md_escape("a | b *c* `d` [e](f)") == r"a \| b \*c\* \`d\` \[e\](f)"
