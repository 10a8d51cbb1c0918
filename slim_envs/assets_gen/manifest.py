"""manifest.json: sha256 and size of every asset file, plus one digest over them all (`assets_sha256`).

assets_sha256 = sha256 over the sorted lines "<relative path> <file sha256>\\n"; it changes when any
file is added, removed or altered, and it is what results files record.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

MANIFEST = "manifest.json"


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def digest_of(files: dict) -> str:
    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(f"{rel} {files[rel]['sha256']}\n".encode())
    return h.hexdigest()


def build_manifest(root: Path) -> dict:
    root = Path(root)
    files = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel == MANIFEST:
            continue
        files[rel] = {"sha256": file_sha256(path), "size": path.stat().st_size}
    return {"assets_sha256": digest_of(files), "files": files}


def write_manifest(root: Path) -> dict:
    manifest = build_manifest(root)
    (Path(root) / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", newline="\n")
    return manifest


def read_manifest(root: Path) -> dict:
    return json.loads((Path(root) / MANIFEST).read_text())


def compare(expected: dict, actual: dict) -> list:
    """Problems between two manifests, one line per differing, missing or unexpected file."""
    problems = []
    want, got = expected["files"], actual["files"]
    for rel in sorted(set(want) | set(got)):
        if rel not in got:
            problems.append(f"missing: {rel}")
        elif rel not in want:
            problems.append(f"unexpected: {rel}")
        elif want[rel]["sha256"] != got[rel]["sha256"]:
            problems.append(f"differs: {rel}")
    if not problems and expected.get("assets_sha256") != actual.get("assets_sha256"):
        problems.append("assets_sha256 differs")
    return problems
