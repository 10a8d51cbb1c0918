"""export-usd writes a USD stage that pxr opens, with the task's objects and the robot in it."""
from __future__ import annotations

import pytest

pxr = pytest.importorskip("pxr")

from pxr import Usd, UsdGeom  # noqa: E402

from slim_envs.cli import main as cli_main  # noqa: E402


def test_export_usd_round_trip(tmp_path, capsys):
    out = tmp_path / "scene.usd"
    assert cli_main(["export-usd", str(out), "--task", "carrot_in_bowl", "--trial", "1", "--steps", "3"]) == 0
    assert "wrote" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    paths = [str(p.GetPath()) for p in stage.Traverse()]
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert any("carrot" in p for p in paths) and any("bowl" in p for p in paths)
    assert any("jaco" in p.lower() or "finger" in p.lower() for p in paths)
    assert len(meshes) >= 10
    assert stage.GetEndTimeCode() >= 3   # the initial frame plus three steps
    assert (tmp_path / "scene_usdpkg" / "frames").is_dir()


def test_export_usd_rejects_a_bad_suffix(tmp_path, capsys):
    assert cli_main(["export-usd", str(tmp_path / "scene.png"), "--task", "carrot_in_bowl"]) == 2
    assert ".usd" in capsys.readouterr().err
