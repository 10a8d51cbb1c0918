"""`demos info` names a broken file and leaves it out, as `demos verify` does; stats.json never holds NaN."""
from __future__ import annotations

import json

import h5py
import numpy as np

from tests.helpers.cli import run_cli

ENV_ARGS = {"env_name": "carrot_in_bowl", "env_kwargs": {"task": "carrot_in_bowl", "condition": "nominal",
                                                         "image_size": 224}}


def _demo_file(path, actions, proprio=None, env_args=ENV_ARGS):
    """The part of a demo file info reads: data/demo_0/{actions, obs/proprio} and data.attrs['env_args']."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        if env_args is not None:
            data.attrs["env_args"] = json.dumps(env_args)
        demo = data.create_group("demo_0")
        demo.attrs["image_codec"] = "jpeg"
        demo["actions"] = actions
        demo["obs/proprio"] = np.zeros((len(actions), 17), np.float32) if proprio is None else proprio


def _strict_json(text: str):
    def refuse(token):
        raise AssertionError(f"stats.json holds {token}, which is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_broken_files_are_named_and_left_out(tmp_path):
    good = np.linspace(-1, 1, 5 * 7, dtype=np.float32).reshape(5, 7)
    _demo_file(tmp_path / "a_good.hdf5", good)
    nan = good.copy()
    nan[2, 3] = np.nan
    _demo_file(tmp_path / "b_nan.hdf5", nan)
    _demo_file(tmp_path / "c_no_env_args.hdf5", good, env_args=None)
    _demo_file(tmp_path / "d_wrong_shape.hdf5", np.zeros((5, 6), np.float32))
    (tmp_path / "e_not_hdf5.hdf5").write_text("not an HDF5 file")
    with h5py.File(tmp_path / "f_no_data.hdf5", "w"):
        pass
    run = run_cli("demos", "info", tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Traceback" not in run.stderr
    for name, why in [("b_nan.hdf5", "demo_0/actions holds NaN or infinity"),
                      ("c_no_env_args.hdf5", "missing"), ("d_wrong_shape.hdf5", "shape (5, 6), expected (T, 7)"),
                      ("e_not_hdf5.hdf5", "cannot be opened as HDF5"), ("f_no_data.hdf5", "missing group 'data'")]:
        line = next(line for line in run.stdout.splitlines() if name in line)
        assert "left out" in line and why in line, line
    assert "5 file(s) left out" in run.stdout
    stats = _strict_json((tmp_path / "stats.json").read_text())
    assert stats["files"] == ["a_good.hdf5"] and stats["steps"] == 5 and stats["demos"] == 1
    assert np.allclose(stats["action"]["low"], np.percentile(good.astype(np.float64), 1, axis=0))


def test_a_directory_of_broken_files_is_refused_and_writes_nothing(tmp_path):
    nan = np.full((3, 7), np.nan, np.float32)
    _demo_file(tmp_path / "only_nan.hdf5", nan)
    (tmp_path / "junk.hdf5").write_bytes(b"\x00" * 100)
    run = run_cli("demos", "info", tmp_path)
    assert run.returncode == 2
    err = run.stderr.strip().splitlines()
    assert len(err) == 1 and "no readable demo" in err[0] and "only_nan.hdf5: demo_0/actions holds NaN" in err[0]
    assert not (tmp_path / "stats.json").exists()
