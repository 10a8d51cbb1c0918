"""Installed size of the base install and of what each extra adds, read from an environment that has them
all (``make setup``): every distribution's recorded files, summed over the dependency closure of the
requirements pyproject.toml declares.

    python benchmarks/extras_size.py

Prints one line per group: the distributions it adds beyond the base install and their size on disk (MiB).
Measured in the environment it runs in, so the figures are those of this platform's wheels.
"""
from __future__ import annotations

import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

DISTRIBUTION = "slim-bench"
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
MIB = 1024 * 1024


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirements(dist: md.Distribution, extras: tuple[str, ...] = ()) -> list[Requirement]:
    """The requirements of ``dist`` that apply here, with those of the given extras."""
    out = []
    for text in dist.requires or []:
        req = Requirement(text)
        if req.marker is None:
            out.append(req)
        elif any(req.marker.evaluate({"extra": extra}) for extra in (extras or ("",))):
            out.append(req)
    return out


def closure(roots: list[Requirement]) -> set[str]:
    """Canonical names of the installed distributions the requirements pull in, transitively."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        req = todo.pop()
        name = canonical(req.name)
        if name == DISTRIBUTION:   # a self-reference ([all]): its extras' requirements
            todo.extend(r for extra in req.extras for r in declared()[1][extra])
            continue
        if name in seen:
            continue
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError:
            continue   # a platform's optional dependency that is not installed here
        seen.add(name)
        todo.extend(requirements(dist, tuple(req.extras)))
    return seen


def size_mib(names: set[str]) -> float:
    total = 0
    for name in names:
        for file in md.distribution(name).files or []:
            path = file.locate()
            if path.is_file():
                total += path.stat().st_size
    return total / MIB


def declared() -> tuple[list[Requirement], dict[str, list[Requirement]]]:
    """pyproject.toml's base requirements and its extras'."""
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    return ([Requirement(t) for t in project["dependencies"]],
            {k: [Requirement(t) for t in v] for k, v in project["optional-dependencies"].items()})


def main() -> int:
    base_reqs, extras = declared()
    base = closure(base_reqs)
    print(f"base: {len(base)} distributions, {size_mib(base):.0f} MiB (slim-bench's own wheel adds its code, "
          "assets and reference entries)")
    for extra, reqs in extras.items():
        added = closure(reqs) - base
        names = ", ".join(sorted(added))
        print(f"[{extra}]: +{size_mib(added):.0f} MiB, {len(added)} distributions: {names}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
