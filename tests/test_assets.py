"""The generated assets: reproducible bytes, a truthful manifest, convex collision parts, texture sets."""
from __future__ import annotations

import hashlib
import json
import shutil

import cv2
import numpy as np
import pytest
import trimesh

from slim_envs.assets_gen import assets_digest, check, default_assets_dir, generate
from slim_envs.assets_gen.manifest import digest_of
from slim_envs.assets_gen.texture_sets import HELDOUT, NOMINAL

ASSETS = default_assets_dir()
MANIFEST = json.loads((ASSETS / "manifest.json").read_text())
COLLISION = sorted(ASSETS.glob("meshes/*/collision_*.obj"))
VISUAL = sorted(ASSETS.glob("meshes/*/visual*.obj"))


def test_regenerated_bytes_match_committed_manifest(tmp_path):
    fresh = generate(tmp_path)        # the full generator (a few seconds)
    differing = sorted(rel for rel in set(fresh["files"]) | set(MANIFEST["files"])
                       if fresh["files"].get(rel, {}).get("sha256") != MANIFEST["files"].get(rel, {}).get("sha256"))
    assert differing == []
    assert fresh["assets_sha256"] == MANIFEST["assets_sha256"]


def test_manifest_describes_the_files_on_disk():
    on_disk = sorted(p.relative_to(ASSETS).as_posix() for p in ASSETS.rglob("*") if p.is_file())
    assert sorted(MANIFEST["files"]) == [p for p in on_disk if p != "manifest.json"]
    for rel, entry in MANIFEST["files"].items():
        data = (ASSETS / rel).read_bytes()
        assert entry["size"] == len(data)
        assert entry["sha256"] == hashlib.sha256(data).hexdigest(), rel
    assert MANIFEST["assets_sha256"] == digest_of(MANIFEST["files"]) == assets_digest()


def test_check_flags_a_tampered_file(tmp_path):
    copy = tmp_path / "assets"
    shutil.copytree(ASSETS, copy)
    target = copy / "meshes" / "carrot" / "collision_0.obj"
    target.write_text(target.read_text().replace("v ", "v  ", 1))
    problems = check(copy, families=["carrot"], with_textures=False)
    assert "on disk differs: meshes/carrot/collision_0.obj" in problems
    assert all("regenerated" not in p for p in problems)        # the generator itself still agrees


@pytest.mark.parametrize("path", COLLISION, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_collision_parts_are_closed_and_convex(path):
    mesh = trimesh.load(path, process=False, force="mesh")
    assert mesh.is_watertight and mesh.is_convex
    assert mesh.volume > 1e-9


@pytest.mark.parametrize("path", VISUAL, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_visual_meshes_are_small_and_have_normals(path):
    text = path.read_text()
    assert path.stat().st_size < 300_000
    n_v, n_vn = text.count("\nv "), text.count("\nvn ")
    assert n_v >= 8 and n_vn == n_v
    normals = np.array([l.split()[1:] for l in text.splitlines() if l.startswith("vn ")], dtype=float)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=2e-3)


def test_every_prop_has_visual_collision_and_metadata():
    for folder in sorted((ASSETS / "meshes").iterdir()):
        meta = json.loads((folder / "prop.json").read_text())
        assert meta["name"] == folder.name and meta["doc"]
        assert meta["mass"] > 0 and "center" in meta["sites"]
        assert (folder / "visual.obj").exists() and meta["visual"][0]["file"] == "visual.obj"
        assert [c["file"] for c in meta["collision"]] == [f"collision_{k}.obj" for k in range(len(meta["collision"]))]
        assert all(part["material"] in meta["materials"] for part in meta["visual"])


def test_concave_props_use_enough_convex_parts():
    def parts(name):
        return len(json.loads((ASSETS / "meshes" / name / "prop.json").read_text())["collision"])
    assert parts("bowl") >= 13          # bottom + >= 12 wall pieces
    assert parts("plate") >= 13
    assert parts("toaster") == 5        # boxes framing the slot
    assert parts("carrot") <= 2


def test_texture_sets_are_disjoint_and_large_enough():
    index = json.loads((ASSETS / "textures" / "index.json").read_text())
    assert index["nominal"] == NOMINAL
    assert {k: tuple(v) for k, v in index["heldout"].items()} == HELDOUT
    assert len(HELDOUT["table"]) >= 8 and len(HELDOUT["floor"]) >= 6 and len(HELDOUT["wall"]) >= 6
    heldout = {n for names in HELDOUT.values() for n in names}
    assert heldout.isdisjoint(NOMINAL.values())
    assert len(heldout) == sum(len(v) for v in HELDOUT.values())
    for name in heldout | set(NOMINAL.values()):
        img = cv2.imread(str(ASSETS / "textures" / f"{name}.png"))
        assert img is not None and img.shape == (256, 256, 3)
        assert img.std() > 2.0, f"{name} is flat"     # a pattern, not a plain colour


def test_textures_tile_without_seams():
    for name in NOMINAL.values():
        img = cv2.imread(str(ASSETS / "textures" / f"{name}.png")).astype(float)
        inner = np.abs(np.diff(img, axis=1)).mean()
        seam = np.abs(img[:, 0] - img[:, -1]).mean()
        assert seam < 3 * inner + 2.0, name
