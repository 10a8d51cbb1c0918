"""Regenerate every asset and compare against a committed manifest (the work behind generate/check)."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from . import bowl, carrot, distractors, plate, tabletop, textures, toaster
from .manifest import build_manifest, compare, read_manifest, write_manifest
from .writer import write_prop

# Prop families, each a build() -> [PropAsset]. Order does not matter (files are sorted in the manifest).
FAMILIES = {
    "carrot": carrot.build,
    "bowl": bowl.build,
    "plate": plate.build,
    "toaster": toaster.build,
    "tabletop": tabletop.build,
    "distractors": distractors.build,
}
OWNED_DIRS = ("meshes", "textures")


def generate(out: Path, families=None, with_textures: bool = True) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if families is None and with_textures:      # a full run: no stale files may linger in the manifest
        for sub in OWNED_DIRS:
            shutil.rmtree(out / sub, ignore_errors=True)
    for name in (FAMILIES if families is None else families):
        for asset in FAMILIES[name]():
            write_prop(asset, out)
    if with_textures:
        textures.write_all(out / "textures")
    return write_manifest(out)


def check(root: Path, families=None, with_textures: bool = True) -> list:
    root = Path(root)
    try:
        committed = read_manifest(root)
    except FileNotFoundError:
        return [f"no manifest in {root}"]
    problems = [f"on disk {p}" for p in compare(committed, build_manifest(root))]
    with tempfile.TemporaryDirectory(prefix="slim_assets_") as tmp:
        fresh = generate(Path(tmp), families=families, with_textures=with_textures)
    if families is None and with_textures:
        return problems + [f"regenerated {p}" for p in compare(committed, fresh)]
    for rel, entry in fresh["files"].items():     # a subset: compare only what was regenerated
        want = committed["files"].get(rel)
        if want is None:
            problems.append(f"regenerated unexpected: {rel}")
        elif want["sha256"] != entry["sha256"]:
            problems.append(f"regenerated differs: {rel}")
    return problems
