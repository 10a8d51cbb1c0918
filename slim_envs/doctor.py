"""`slim-envs doctor`: which headless GL backend renders here, and the versions that matter."""
from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
import sys

BACKENDS = ("egl", "osmesa", "glfw")
_PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos=\"0 0 1\"/>"
          "<geom type=\"sphere\" size=\".1\"/></worldbody></mujoco>'); r = mujoco.Renderer(m, 32, 32); "
          "d = mujoco.MjData(m); mujoco.mj_forward(m, d); r.update_scene(d); img = r.render(); "
          "print('ok', int(img.max()))")
_INSTALL = {"egl": "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri",
            "osmesa": "apt-get install libosmesa6",
            "glfw": "a display (X server) and apt-get install libglfw3"}


def probe(backend: str, timeout_s: float = 60.0) -> tuple[bool, str]:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend if backend != "glfw" else "")
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                             timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return False, "timed out"
    if res.returncode == 0 and res.stdout.startswith("ok"):
        return True, "renders"
    last = (res.stderr.strip().splitlines() or ["failed"])[-1]
    return False, last[:160]


def main() -> int:
    print(f"python {platform.python_version()} on {platform.platform()}")
    for dist in ("slim-bench", "mujoco", "dm-control", "numpy", "torch", "gymnasium"):
        try:
            print(f"  {dist:12s} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            print(f"  {dist:12s} not installed")
    print(f"MUJOCO_GL is {os.environ.get('MUJOCO_GL', '<unset>')} (slim_envs defaults it to egl)")
    working = []
    for backend in BACKENDS:
        ok, why = probe(backend)
        print(f"  {backend:7s} {'OK  ' if ok else 'FAIL'} {why}" + ("" if ok else f"  -> needs: {_INSTALL[backend]}"))
        if ok:
            working.append(backend)
    if not working:
        print("no GL backend works: install EGL/Mesa (`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`) "
              "or OSMesa (`apt-get install libosmesa6`) and set MUJOCO_GL accordingly")
        return 1
    print(f"use MUJOCO_GL={working[0]}")
    return 0
