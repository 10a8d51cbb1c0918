"""``leaderboard ood``: each condition against nominal, paired by trial."""
import json

import pytest

from slim_envs.leaderboard.grid import Grid
from slim_envs.leaderboard.ood import condition_effects, report

TASKS = ("carrot_in_bowl", "wipe_board")
CONDITIONS = ("nominal", "background", "lighting")


def _scores(background_drop: bool) -> dict:
    scores = {}
    for t in TASKS:
        for i in range(10):
            nominal = 1.0 if i < 8 else 0.5
            scores[(t, "nominal", i)] = nominal
            scores[(t, "background", i)] = 0.0 if background_drop else nominal
            scores[(t, "lighting", i)] = nominal if i % 2 else max(0.0, nominal - 0.5)
    return scores


def test_a_drop_on_every_trial_is_resolved_and_a_tie_is_not():
    grid = Grid(TASKS, CONDITIONS, 10)
    effects = {e.condition: e for e in condition_effects(_scores(True), grid)}
    bg, light = effects["background"], effects["lighting"]
    assert bg.nominal == pytest.approx(90.0) and bg.progress == 0.0 and bg.diff == pytest.approx(-90.0)
    assert bg.ci[1] < 0 and bg.p < 0.001 and bg.worse == 20 and bg.better == 0
    assert bg.by_task == {t: pytest.approx(-90.0) for t in TASKS}
    assert light.diff == pytest.approx(-25.0) and light.ci[0] < light.diff < light.ci[1] and light.better == 0
    same = {e.condition: e for e in condition_effects(_scores(False), grid)}["background"]
    assert same.diff == 0.0 and same.ci == (0.0, 0.0) and same.p == 1.0


def test_needs_nominal_and_another_condition():
    with pytest.raises(ValueError, match="no 'nominal'"):
        condition_effects({(t, "lighting", 0): 1.0 for t in TASKS}, Grid(TASKS, ("lighting",), 1))
    with pytest.raises(ValueError, match="only 'nominal'"):
        condition_effects({(t, "nominal", 0): 1.0 for t in TASKS}, Grid(TASKS, ("nominal",), 1))


def test_reads_a_results_file_and_refuses_a_holey_grid(tmp_path):
    episodes = [{"task": t, "condition": c, "trial": i, "score": s, "error": None}
                for (t, c, i), s in _scores(True).items()]
    (tmp_path / "results.json").write_text(json.dumps({"policy": {"name": "p"}, "per_episode": episodes}))
    text = report(None, str(tmp_path))
    assert "background" in text and "-90.0" in text and "lighting" in text
    episodes[3]["error"] = "policy crashed"
    (tmp_path / "results.json").write_text(json.dumps({"policy": {"name": "p"}, "per_episode": episodes}))
    with pytest.raises(ValueError, match="not rectangular"):
        report(None, str(tmp_path))
    (tmp_path / "results.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a readable results.json"):
        report(None, str(tmp_path))
