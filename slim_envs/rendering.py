"""Camera rendering with one reusable ``mujoco.Renderer`` per environment.

Two modes:
- ``fast`` (the protocol's): no shadows, no reflections, no multisampling. With Mesa's software
  renderer these three dominate the cost; switching them off is ~6x faster at 224x224.
- ``pretty`` (pictures for people): shadows, reflections and 4x multisampling.

Images come out of MuJoCo upright (row 0 is the top of the picture); we never flip.
"""
from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

RENDER_MODES = ("fast", "pretty")
_PRETTY_SAMPLES = 4
# Set in a child made by fork() after this process had initialised an EGL display (any renderer made
# one; it lives until exit): EGL's state does not survive a fork, and making a GL context there hangs
# (with Mesa's EGL; e.g. AsyncVectorEnv's default fork context, whose parent builds one env to read its
# spaces), so such a process is refused with the way out instead. A fork before any rendering, and
# spawned processes, are unaffected. ``mujoco.egl.EGL_DISPLAY`` is MuJoCo's (pinned) module state.
_FORKED_WITH_EGL_DISPLAY = False


def _after_fork_in_child() -> None:
    global _FORKED_WITH_EGL_DISPLAY
    egl = sys.modules.get("mujoco.egl")
    _FORKED_WITH_EGL_DISPLAY = egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None


os.register_at_fork(after_in_child=_after_fork_in_child)


def forked_gl_error() -> str | None:
    """Why this process cannot render (forked from one with an EGL display), or None."""
    if _FORKED_WITH_EGL_DISPLAY:
        return ("this process was forked from one that had rendered with EGL (MUJOCO_GL=egl), and EGL cannot "
                "render in such a process (it hangs); start worker processes with multiprocessing's 'spawn' "
                "context, e.g. gymnasium.vector.AsyncVectorEnv(env_fns, context='spawn') or "
                "gymnasium.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'spawn'})")
    return None


def gl_help(exc: Exception) -> str:
    backend = os.environ.get("MUJOCO_GL", "<unset>")
    return (f"headless rendering failed with MUJOCO_GL={backend}: {exc}. Install a GL backend: on Debian/Ubuntu "
            "`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri` (MUJOCO_GL=egl) or `apt-get install "
            "libosmesa6` (MUJOCO_GL=osmesa); `slim-envs doctor` says which backend works here.")


class SceneRenderer:
    """Renders named cameras of one compiled model; rebuilt only when the model is recompiled."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, mode: str = "fast"):
        if mode not in RENDER_MODES:
            raise ValueError(f"unknown render mode {mode!r}; valid modes: {', '.join(RENDER_MODES)}")
        if forked_gl_error():
            raise RuntimeError(forked_gl_error())
        self.mode = mode
        self._model = model
        # offsamples is read when the GL context is made, so set it just for the renderer's creation.
        saved = int(model.vis.quality.offsamples)
        model.vis.quality.offsamples = 0 if mode == "fast" else _PRETTY_SAMPLES
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:   # noqa: BLE001 - every GL failure gets the same actionable message
            raise RuntimeError(gl_help(exc)) from exc
        finally:
            model.vis.quality.offsamples = saved
        self._camera_ids: dict[str, int] = {}

    def camera_id(self, name: str) -> int:
        if name not in self._camera_ids:
            cam = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cam < 0:
                names = [self._model.camera(i).name for i in range(self._model.ncam)]
                raise ValueError(f"no camera {name!r} in the model; cameras: {', '.join(names)}")
            self._camera_ids[name] = cam
        return self._camera_ids[name]

    def render(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        renderer = self._renderer
        renderer.update_scene(data, camera=self.camera_id(camera))
        # Flags are reset by every update_scene, so set them each time.
        pretty = self.mode == "pretty"
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = pretty
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = pretty
        return renderer.render()   # (H, W, 3) uint8, a fresh array

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
