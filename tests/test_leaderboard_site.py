"""`leaderboard render` as a static site: a page per entry (heat map, paired comparisons, every episode with
its video) and per pair of entries, every link resolving to a file, and the entry page drawn in headless
Chromium (a screenshot kept as an artifact)."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from urllib.parse import unquote, urlparse

import imageio.v3 as iio
import numpy as np
import pytest

import test_leaderboard_support as sup
from slim_envs.cli import main as cli_main
from slim_envs.leaderboard.board import build_board
from slim_envs.leaderboard.site import compare_pair, entry_page, heat_colour, heat_map

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
GREEN = (26, 152, 80)    # the heat map's colour at progress 100


@pytest.fixture(scope="module")
def video_run(tmp_path_factory):
    """A real expert run on carrot_in_bowl x (nominal, lighting) x 1 trial, with videos and action logs."""
    from slim_envs.evaluation.runner import EvalConfig, run_eval
    out = tmp_path_factory.mktemp("runs") / "expert"
    fields = {f.name for f in dataclasses.fields(EvalConfig)}
    extra = {"figures": False} if "figures" in fields else {}
    run_eval(EvalConfig(policy="expert", tasks=(sup.TASK,), conditions=sup.CONDITIONS, trials=sup.TRIALS,
                        out=str(out), record_actions=True, video=True, **extra), show_progress=False)
    return out


@pytest.fixture(scope="module")
def site(video_run, tmp_path_factory):
    """Two entries (the run, and the same episodes under another name and without videos) rendered."""
    base = tmp_path_factory.mktemp("site")
    other = sup.write_variant(video_run, base / "other_run", sup.renamed(sup.load(video_run), "expert again"))
    db = f"sqlite:///{base / 'board.sqlite'}"
    for run, name in ((video_run, "expert <b>one</b>"), (other, "expert again")):
        assert cli_main(["leaderboard", "submit", str(run), "--db", db, "--allow-partial", "--name", name]) == 0
    out = base / "out"
    assert cli_main(["leaderboard", "render", "--db", db, "--out", str(out), "--runs", str(video_run.parent)]) == 0
    return out


def _links(page: Path) -> list[str]:
    return re.findall(r'(?:href|src)="([^"]+)"', page.read_text())


def test_every_page_and_link_of_the_site_exists(site):
    pages = sorted(site.rglob("*.html"))
    names = {p.relative_to(site).as_posix() for p in pages}
    assert {"index.html", "entries/1.html", "entries/2.html", "compare/1-vs-2.html"} <= names
    for page in pages:
        for link in _links(page):
            url = urlparse(link)
            assert not url.scheme and not url.netloc, f"{page}: external resource {link}"
            assert (page.parent / unquote(url.path)).is_file(), f"{page.relative_to(site)} links {link}: missing"
    index = (site / "index.html").read_text()
    assert 'href="entries/1.html"' in index and "expert &lt;b&gt;one&lt;/b&gt;" in index


def test_entry_page_has_heat_map_episodes_videos_and_comparison(site):
    page = (site / "entries/1.html").read_text()
    assert "<b>one</b>" not in page and "expert &lt;b&gt;one&lt;/b&gt;" in page
    assert page.count('<td class="heat"') == 2 + 2 + 1 + 1   # 1 task x 2 conditions, task mean, condition means, overall
    episodes = re.search(r'<table id="episodes">(.*?)</table>', page, re.S).group(1)
    assert episodes.count("<tr>") == 1 + 2
    assert "carrot_grasped @ " in episodes and episodes.count('.mp4">mp4</a>') == 2
    assert 'href="../compare/1-vs-2.html"' in page and "same on every trial" in page
    other = (site / "entries/2.html").read_text()
    assert "No videos" in other and ".mp4" not in other
    pair = (site / "compare/1-vs-2.html").read_text()
    assert "score the same on every one of the 1 shared trials" in pair and "+0.0" in pair


def test_heat_colour_runs_red_yellow_green():
    assert heat_colour(0)[0] == "rgb(215, 48, 39)" and heat_colour(100)[0] == f"rgb{GREEN}"
    assert heat_colour(50)[0] == "rgb(254, 224, 139)" and heat_colour(50)[1] == "#111"
    assert heat_colour(-5) == heat_colour(0) and heat_colour(120) == heat_colour(100)


def test_paired_comparison_per_cell_matches_the_known_difference():
    a = sup.synthetic_entry(1, "a", lambda t, c, i: 1.0 if c == "nominal" else 0.0)
    b = sup.synthetic_entry(2, "b", lambda t, c, i: 0.0)
    pc = compare_pair(a, b)
    assert pc.cells[("carrot_in_bowl", "nominal")].diff == pytest.approx(100.0)
    assert pc.cells[("carrot_in_bowl", "nominal")].ci == (100.0, 100.0)
    assert pc.cells[("carrot_in_bowl", "lighting")].diff == 0.0
    assert pc.by_condition["nominal"].resolved and pc.overall.diff == pytest.approx(25.0)
    flipped = pc.flipped()
    assert flipped.overall.diff == pytest.approx(-25.0) and flipped.overall.ci == (-pc.overall.ci[1], -pc.overall.ci[0])
    row = build_board([a, b]).ranked[0]
    html = entry_page(row, [], {}, [(b, pc)])
    assert html.count('class="better"') >= 1 and heat_map(row).count('<td class="heat"') == 5 * 4 + 5 + 4 + 1


def _near(img: np.ndarray, rgb, tol: int = 12) -> int:
    return int(np.sum(np.all(np.abs(img[..., :3].astype(int) - rgb) <= tol, axis=-1)))


def test_entry_page_renders_in_headless_chromium(site):
    binary, reason = sup.find_or_install_chromium()
    if binary is None:
        pytest.skip(f"no headless Chromium for the screenshot: {reason}")
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "leaderboard_entry_page.png"
    shot.unlink(missing_ok=True)
    url = (site / "entries/1.html").resolve().as_uri()
    run = sup.chromium(binary, f"--screenshot={shot}", "--window-size=1200,900", "--hide-scrollbars", url)
    assert shot.exists(), run.stderr[-2000:]
    img = iio.imread(shot)[..., :3]
    assert img.shape[:2] == (900, 1200)
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 50, "the page looks blank"
    assert np.mean(np.any(img < 240, axis=-1)) > 0.02     # text and tables, not a white page
    assert _near(img, GREEN) > 500                         # the heat map's cells (the expert scores 100)
