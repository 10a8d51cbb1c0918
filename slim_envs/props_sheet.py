"""Contact sheet of all props, for eyeballing the assets: `MUJOCO_GL=egl python -m slim_envs.props_sheet`.

Each tile is one prop resting on a grey table, seen from a 3/4 view at 224x224 (the benchmark's
camera resolution), labelled with its name. Writes /tmp/props_sheet.png unless --out is given.
"""
from __future__ import annotations

import argparse

import cv2
import mujoco
import numpy as np
from dm_control import mjcf

from slim_envs.props import PROPS, make_prop, prop_spec

TILE = 224


def _scene(name: str, color=None):
    root = mjcf.RootElement()
    root.visual.headlight.ambient = (0.35, 0.35, 0.35)
    root.visual.headlight.diffuse = (0.5, 0.5, 0.5)
    root.asset.add("texture", name="grid", type="2d", builtin="checker", rgb1=(0.62, 0.6, 0.56),
                   rgb2=(0.55, 0.53, 0.5), width=64, height=64)
    root.asset.add("material", name="table", texture="grid", texrepeat=(8, 8))
    root.worldbody.add("geom", type="plane", size=(1, 1, 0.1), material="table")
    root.worldbody.add("light", pos=(0.3, -0.4, 1.2), dir=(-0.3, 0.4, -1.2), diffuse=(0.6, 0.6, 0.6))
    prop = make_prop(name, color=color)
    frame = root.attach(prop.mjcf_model)
    if not prop.spec.static:
        frame.add("freejoint")
    return root, prop


def _camera(model, data) -> mujoco.MjvCamera:
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for g in range(model.ngeom):
        if model.geom_group[g] != 2:
            continue
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        corners = centre + half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
        lo, hi = np.minimum(lo, world.min(axis=0)), np.maximum(hi, world.max(axis=0))
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (lo + hi) / 2
    cam.distance = 1.35 * float(np.max(hi - lo)) + 0.05
    cam.azimuth, cam.elevation = 135.0, -30.0
    return cam


def render_tile(name: str, color=None, settle_steps: int = 300) -> np.ndarray:
    root, _ = _scene(name, color)
    physics = mjcf.Physics.from_mjcf_model(root)
    model, data = physics.model.ptr, physics.data.ptr
    if model.nq:
        data.qpos[2] += 0.01           # start just above the table and let it settle
    for _ in range(settle_steps):
        mujoco.mj_step(model, data)
    with mujoco.Renderer(model, TILE, TILE) as renderer:
        renderer.update_scene(data, camera=_camera(model, data))
        img = renderer.render().copy()
    label = name if color is None else f"{name}:{color}"
    (w, h), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.rectangle(img, (2, 2), (10 + w, 10 + h), (255, 255, 255), -1)     # legible on any background
    cv2.putText(img, label, (6, 6 + h), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def contact_sheet(names=PROPS, columns: int = 5) -> np.ndarray:
    tiles = []
    for name in names:
        colors = prop_spec(name).colors or (None,)
        tiles += [render_tile(name, c) for c in colors]
    rows = -(-len(tiles) // columns)
    sheet = np.full((rows * TILE, columns * TILE, 3), 255, np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE] = tile
    return sheet


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="/tmp/props_sheet.png")
    parser.add_argument("--props", nargs="*", default=list(PROPS))
    args = parser.parse_args(argv)
    sheet = contact_sheet(args.props)
    cv2.imwrite(args.out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
