"""What the wheel is built from: every package of the source tree is listed in pyproject.toml (a folder
without __init__.py, or a package missing from the list, would be left out of the wheel), the data the
episodes need is mapped in, and a missing extra is named in one sentence."""
from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import pytest

from slim_envs import extras, locations

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def source_packages() -> set[str]:
    out = set()
    for top in ("slim_envs", "slim_policy"):
        for path in (REPO / top).rglob("*.py"):
            folder = path.parent
            if "__pycache__" not in folder.parts:
                out.add(".".join(folder.relative_to(REPO).parts))
    return out


def test_every_source_package_is_listed_and_has_an_init():
    packages = set(SETUPTOOLS["packages"])
    mapped = set(SETUPTOOLS["package-dir"])
    assert source_packages() == packages - mapped
    missing_init = sorted(p for p in source_packages() if not (REPO / p.replace(".", "/") / "__init__.py").exists())
    assert not missing_init, f"packages without __init__.py: {missing_init}"


def test_the_data_packages_are_the_folders_the_locations_use():
    mapped = SETUPTOOLS["package-dir"]
    for name, rel in locations.BUNDLED.items():
        assert mapped[f"slim_envs.{name}"] == rel.as_posix()
        assert (REPO / rel).is_dir()
    assert "manifest.json" in SETUPTOOLS["package-data"]["slim_envs.assets"]
    # Run from the checkout, the package finds its checkout's folders.
    assert locations.checkout_root() == REPO
    assert locations.assets_dir() == REPO / "assets"
    assert locations.references_dir() == REPO / "leaderboard" / "submissions"


def test_an_environment_variable_names_the_data_explicitly(monkeypatch, tmp_path):
    monkeypatch.setenv(locations.ASSETS_ENV, str(tmp_path / "a"))
    monkeypatch.setenv(locations.REFERENCES_ENV, str(tmp_path / "r"))
    assert locations.assets_dir() == tmp_path / "a"
    assert locations.references_dir() == tmp_path / "r"


def test_the_extras_in_pyproject_are_the_ones_errors_name():
    optional = PYPROJECT["project"]["optional-dependencies"]
    assert set(optional) == set(extras.EXTRAS) | {"all", "test"}
    assert optional["all"] == [f"slim-bench[{','.join(extras.EXTRAS)}]"]
    base = " ".join(PYPROJECT["project"]["dependencies"])
    for heavy in ("torch", "ray", "transformers", "pyarrow", "psycopg", "usd-core", "trimesh"):
        assert heavy not in base, heavy


def test_a_missing_extra_is_named_in_one_sentence(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a))
    extras.require("export", "usd export", ("pxr",))   # present: no error
    with pytest.raises(extras.MissingExtra) as err:
        extras.require("export", "demos export --format lerobot", ("pyarrow", "pxr"))
    message = str(err.value)
    assert message == ("demos export --format lerobot needs the [export] extra, which is not installed (no "
                       "pyarrow): pip install 'slim-bench[export]'")
    with pytest.raises(ValueError, match="unknown extra 'gpu'"):
        extras.require("gpu", "x")
