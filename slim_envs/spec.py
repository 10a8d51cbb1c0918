"""Fixed facts of the observation and action interface (protocol version 2).

Action, float32 (7,) in [-1, 1] (values outside are clipped; NaN/inf or another shape is an error):
  [0:3] end-effector delta position in the world frame, scaled by MAX_DELTA_POS metres per control step
  [3:6] end-effector delta rotation, axis-angle in the world frame, scaled by MAX_DELTA_ROT rad per step
  [6]   gripper: -1 open ... +1 closed (a target finger closure, not a velocity)

Observation (dict):
  workspace_rgb  uint8 (224, 224, 3)  fixed camera looking at the table; row 0 is the top of the picture
  wrist_rgb      uint8 (224, 224, 3)  camera on the hand
  proprio        float32 (17,)        PROPRIO_LAYOUT below
  instruction    str
  privileged     dict of float arrays: task object poses and the like, for scripted experts/oracles only
``make``/``make_gym`` take ``cameras`` (a subset of CAMERAS, in any order) and ``image_size`` (MIN_IMAGE_SIZE
to MAX_IMAGE_SIZE); the defaults above are the protocol's, and results record the size they used.
"""
from __future__ import annotations

CONTROL_HZ = 20                 # control steps per second
CONTROL_DT = 1.0 / CONTROL_HZ   # seconds per control step
ACTION_DIM = 7
# numpy dtype kinds an action may arrive as: signed and unsigned integers and floats (not bool, complex, text).
REAL_DTYPE_KINDS = "iuf"
IMAGE_SIZE = 224
# Other square image sizes ``make``/``make_gym`` accept (off the protocol: the board shows such runs apart).
MIN_IMAGE_SIZE = 16             # smaller views leave the objects a pixel or two
MAX_IMAGE_SIZE = 480            # the arena's offscreen framebuffer is 640 x 480; a view must fit inside it
# The cameras a view can come from, by the names ``make(..., cameras=...)`` takes; each gives the
# observation key ``<name>_rgb`` (view_key). The protocol's observation has both, in this order.
CAMERAS = ("workspace", "wrist")


def view_key(camera: str) -> str:
    """The observation key of a camera's view: ``workspace`` -> ``workspace_rgb``."""
    return f"{camera}_rgb"

MAX_DELTA_POS = 0.02            # metres per control step at |action| = 1 (0.4 m/s)
MAX_DELTA_ROT = 0.15            # radians per control step at |action| = 1 (3 rad/s)

# Proprioception: (name, start, stop). The end-effector is the hand's pinch site (tool centre point).
PROPRIO_LAYOUT = (
    ("ee_pos", 0, 3),           # metres, world frame
    # Unit quaternion (w, x, y, z), world frame. q and -q are one rotation; the sign is fixed to the
    # hemisphere of the home orientation (q . q_home >= 0), which flips only 180 degrees away from home,
    # so the value is continuous over every task (w >= 0 flipped it whenever w crossed 0, i.e. all the
    # time with the tool pointing down).
    ("ee_quat", 3, 7),
    ("gripper", 7, 8),          # 0 open ... 1 closed (mean finger closure)
    ("arm_qpos", 8, 14),        # the 6 arm joint angles, radians
    ("finger_qpos", 14, 17),    # the 3 finger joint angles, radians
)
PROPRIO_DIM = PROPRIO_LAYOUT[-1][2]

# Action components: (name, start, stop), as the module docstring describes them.
ACTION_LAYOUT = (
    ("ee_dpos", 0, 3),          # x, y, z in the world frame
    ("ee_drot", 3, 6),          # axis-angle x, y, z in the world frame
    ("gripper", 6, 7),          # -1 open ... +1 closed
)

_AXES = {3: ("x", "y", "z"), 4: ("w", "x", "y", "z")}


def component_names(layout) -> list[str]:
    """``(name, start, stop)`` entries -> one name per component: ee_pos.x, ee_quat.w, arm_qpos.0, gripper."""
    names = []
    for name, start, stop in layout:
        n = stop - start
        if n == 1:
            names.append(name)
        else:
            suffixes = _AXES.get(n) if not name.endswith("qpos") else None
            names += [f"{name}.{s}" for s in (suffixes or range(n))]
    return names
