"""Where the benchmark finds its data and keeps its files, installed or run from a checkout.

An installed package (``pip install slim-bench``) carries its data inside itself: the assets (meshes,
textures, ``manifest.json``) as ``slim_envs/assets/`` and the reference entries the board seeds from as
``slim_envs/references/`` (pyproject.toml maps the checkout's ``assets/`` and ``leaderboard/submissions/``
there when a wheel or sdist is built). Run straight from a source tree, where those folders do not exist
inside the package, the checkout's own folders are used. An environment variable names either one
explicitly and wins over both:

- ``SLIM_ASSETS_DIR``: an assets directory (with its manifest.json);
- ``SLIM_REFERENCES_DIR``: a folder of reference entries (``<name>/results.json`` each).

Files the benchmark writes by default (the board's SQLite file, rendered boards, runs) go beside the
checkout's ``leaderboard/`` and ``runs/`` as before, and for an installed package into the user's data
directory (``$XDG_DATA_HOME/slim-bench``, else ``~/.local/share/slim-bench``) and ``./runs``: never into
site-packages.

This module imports nothing of the package, so every module can use it.
"""
from __future__ import annotations

import os
from pathlib import Path

ASSETS_ENV = "SLIM_ASSETS_DIR"
REFERENCES_ENV = "SLIM_REFERENCES_DIR"
DISTRIBUTION = "slim-bench"
PACKAGE_DIR = Path(__file__).resolve().parent
#: the folders pyproject.toml maps into the package, by name inside it: their place in a checkout
BUNDLED = {"assets": Path("assets"), "references": Path("leaderboard") / "submissions"}


def checkout_root() -> Path | None:
    """The source tree this package runs from (its pyproject.toml names slim-bench), or None when the
    package is installed."""
    root = PACKAGE_DIR.parent
    pyproject = root / "pyproject.toml"
    if pyproject.is_file() and f'name = "{DISTRIBUTION}"' in pyproject.read_text():
        return root
    return None


def bundled_dir(name: str) -> Path | None:
    """A data folder of BUNDLED: inside the installed package, else in the checkout; None if neither."""
    inside = PACKAGE_DIR / name
    if inside.is_dir():
        return inside
    root = checkout_root()
    if root is not None and (root / BUNDLED[name]).is_dir():
        return root / BUNDLED[name]
    return None


def assets_dir() -> Path:
    """$SLIM_ASSETS_DIR, else the package's assets (see the module docstring)."""
    if os.environ.get(ASSETS_ENV):
        return Path(os.environ[ASSETS_ENV])
    found = bundled_dir("assets")
    if found is None:
        raise FileNotFoundError(f"slim-bench's assets are missing from {PACKAGE_DIR} (a broken install: "
                                f"reinstall slim-bench, or name an assets directory with {ASSETS_ENV})")
    return found


def references_dir() -> Path | None:
    """$SLIM_REFERENCES_DIR, else the package's reference entries; None when there are none."""
    if os.environ.get(REFERENCES_ENV):
        return Path(os.environ[REFERENCES_ENV])
    return bundled_dir("references")


def data_home() -> Path:
    """Where the default board lives: the checkout's leaderboard/, else the user's data directory."""
    root = checkout_root()
    if root is not None:
        return root / "leaderboard"
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / DISTRIBUTION


def runs_home() -> Path:
    """Where runs and rendered boards go unless told: the checkout's runs/ (git-ignored), else ./runs."""
    root = checkout_root()
    return root / "runs" if root is not None else Path.cwd() / "runs"
