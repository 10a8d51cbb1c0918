"""The tabletop arena: floor, table, walls, lights and the fixed workspace camera.

World frame: the table top is the plane z = 0; the robot base stands at the origin on the table's back
edge and faces +y; task objects live in front of it (x in [-0.3, 0.3] m, y in [0.25, 0.65] m). The
workspace camera looks at that region from the front, so the robot faces the viewer.

Surface textures and lights are named so perturbations (``slim_envs.conditions``) can replace them as
data before the model is compiled.
"""
from __future__ import annotations

import numpy as np
from dm_control import composer

from slim_envs.numerics import norm
from slim_envs.props import NOMINAL_TEXTURES, add_texture_material
from slim_envs.spec import IMAGE_SIZE, MAX_IMAGE_SIZE

TABLE_HALF = (0.70, 0.55, 0.025)     # x, y, thickness/2 (m)
TABLE_CENTER_Y = 0.30
TABLE_HEIGHT = 0.75                  # floor to table top (m)
WORKSPACE_CAMERA = "workspace"
WORKSPACE_CAMERA_POS = (0.0, 0.98, 0.62)
WORKSPACE_CAMERA_LOOKAT = (0.0, 0.40, 0.06)
WORKSPACE_CAMERA_FOVY = 52.0


def lookat_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MJCF camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` (image up ~ ``up``)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= norm(forward)
    x_axis = np.cross(forward, up)
    x_axis /= norm(x_axis)
    y_axis = np.cross(x_axis, forward)
    return np.concatenate([x_axis, y_axis])


class TableArena(composer.Arena):
    """Floor, a table, three walls, two lights and the workspace camera."""

    def _build(self, name: str = "arena"):
        super()._build(name=name)
        root = self._mjcf_root
        # Fast protocol rendering: no multisampling (must be set before a renderer is created).
        root.visual.quality.offsamples = 0
        root.visual.quality.shadowsize = 2048
        root.visual.map.znear = 0.005
        root.visual.headlight.ambient = (0.35, 0.35, 0.35)
        root.visual.headlight.diffuse = (0.45, 0.45, 0.45)
        root.visual.headlight.specular = (0.0, 0.0, 0.0)

        # Surface materials are named "table", "floor" and "wall"; the background condition re-points them
        # at held-out textures.
        self.materials = {
            "table": add_texture_material(root, NOMINAL_TEXTURES["table"], texrepeat=(2.0, 2.0), specular=0.1,
                                          reflectance=0.03),
            "floor": add_texture_material(root, NOMINAL_TEXTURES["floor"], texrepeat=(1.0, 1.0), reflectance=0.05),
            "wall": add_texture_material(root, NOMINAL_TEXTURES["wall"], texrepeat=(1.0, 1.0), specular=0.0),
        }
        for role, material in self.materials.items():
            material.name = role
        self.texrepeat = {role: np.asarray(m.texrepeat, float) for role, m in self.materials.items()}
        wb = root.worldbody
        hx, hy, hz = TABLE_HALF
        self.table_top = wb.add("geom", name="table_top", type="box", size=(hx, hy, hz),
                                pos=(0.0, TABLE_CENTER_Y, -hz), material="table", friction=(1.0, 0.005, 0.0001))
        leg_h = (TABLE_HEIGHT - 2 * hz) / 2
        for i, (sx, sy) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
            wb.add("geom", name=f"table_leg_{i}", type="box", size=(0.03, 0.03, leg_h), material="table",
                   pos=(sx * (hx - 0.06), TABLE_CENTER_Y + sy * (hy - 0.06), -2 * hz - leg_h),
                   contype=0, conaffinity=0)
        self.floor = wb.add("geom", name="floor", type="plane", size=(3.0, 3.0, 0.1), pos=(0, 0, -TABLE_HEIGHT),
                            material="floor", contype=0, conaffinity=0)
        wall_h = 1.5
        self.walls = [
            wb.add("geom", name="wall_back", type="box", size=(2.5, 0.02, wall_h), pos=(0, -1.2, wall_h - TABLE_HEIGHT),
                   material="wall", contype=0, conaffinity=0),
            wb.add("geom", name="wall_left", type="box", size=(0.02, 2.5, wall_h), pos=(-2.0, 0.6, wall_h - TABLE_HEIGHT),
                   material="wall", contype=0, conaffinity=0),
            wb.add("geom", name="wall_right", type="box", size=(0.02, 2.5, wall_h), pos=(2.0, 0.6, wall_h - TABLE_HEIGHT),
                   material="wall", contype=0, conaffinity=0),
        ]
        self.lights = [   # the scene's lights; conditions add more with add_light
            wb.add("light", name="key_light", pos=(0.6, 1.0, 1.6), dir=(-0.35, -0.45, -0.82), directional=False,
                   diffuse=(0.55, 0.55, 0.55), specular=(0.1, 0.1, 0.1), castshadow=True),
            wb.add("light", name="fill_light", pos=(-0.8, 0.2, 1.4), dir=(0.45, 0.1, -0.88), directional=True,
                   diffuse=(0.25, 0.25, 0.25), specular=(0.0, 0.0, 0.0), castshadow=False),
        ]
        self.workspace_camera = wb.add(
            "camera", name=WORKSPACE_CAMERA, pos=WORKSPACE_CAMERA_POS,
            xyaxes=lookat_xyaxes(WORKSPACE_CAMERA_POS, WORKSPACE_CAMERA_LOOKAT), fovy=WORKSPACE_CAMERA_FOVY)
        root.visual.__getattr__("global").offwidth = max(IMAGE_SIZE, 640)
        root.visual.__getattr__("global").offheight = max(IMAGE_SIZE, MAX_IMAGE_SIZE)

    def add_light(self, name: str, **attributes):
        """Add a light to the scene (before compile); it joins ``lights``. Returns its MJCF element."""
        light = self.mjcf_model.worldbody.add("light", name=name, **attributes)
        self.lights.append(light)
        return light
