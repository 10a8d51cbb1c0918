"""Props as MJCF entities: they compile, rest on a table, and do what their task needs in MuJoCo."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from slim_envs.assets_gen import default_assets_dir
from slim_envs.props import (DISTRACTORS, HELDOUT_TEXTURES, NOMINAL_TEXTURES, PROPS, TASK_PROPS, add_texture_material,
                             make_prop, prop_spec)

# Solver settings the benchmark may run: MuJoCo's defaults; the same with libccd instead of native CCD
# (the Jaco's bundled common.xml sets nativeccd="disable", so every scene with the robot has it); and the
# faster setting from NOTES-robot.md (5 ms steps, elliptic cones, impratio 10) with the Jaco's flag.
SETTINGS = {
    "default": dict(timestep=0.002),
    "fine": dict(timestep=0.002, nativeccd="disable"),
    "fast": dict(timestep=0.005, cone="elliptic", impratio=10, nativeccd="disable"),
}


def _world(setting: str):
    root = mjcf.RootElement()
    root.compiler.angle = "radian"      # every euler in these tests is in radians
    for key, value in SETTINGS[setting].items():
        if key == "nativeccd":
            root.option.flag.nativeccd = value
        else:
            setattr(root.option, key, value)
    root.worldbody.add("geom", name="table", type="plane", size=(1, 1, 0.1))
    return root


def _add(root, name, pos, euler=(0, 0, 0), free=True, **opts):
    prop = make_prop(name, **opts)
    frame = root.attach(prop.mjcf_model)
    frame.pos, frame.euler = pos, euler
    if free:
        frame.add("freejoint")
    return prop, frame


def _simulate(root, seconds: float):
    physics = mjcf.Physics.from_mjcf_model(root)
    for _ in range(int(round(seconds / physics.model.opt.timestep))):
        mujoco.mj_step(physics.model.ptr, physics.data.ptr)
    return physics


def _at_rest(physics, frame, lin=0.01):
    return np.abs(physics.bind(frame).cvel[3:]).max() < lin


def test_registry_matches_generated_props():
    generated = sorted(p.name for p in (default_assets_dir() / "meshes").iterdir())
    assert sorted(PROPS) == generated
    assert len(set(DISTRACTORS)) >= 8 and set(DISTRACTORS).isdisjoint(TASK_PROPS)


@pytest.mark.parametrize("name", PROPS)
def test_prop_compiles_with_its_mass_groups_and_sites(name):
    spec = prop_spec(name)
    root = _world("fine")
    prop, frame = _add(root, name, (0, 0, 0.1))
    physics = mjcf.Physics.from_mjcf_model(root)
    assert physics.bind(frame).mass == pytest.approx(spec.mass, rel=1e-6)
    assert physics.bind(prop.center_site).xpos is not None
    model = prop.mjcf_model
    for geom in model.find_all("geom"):
        if geom.name.startswith("visual"):
            assert (geom.contype, geom.conaffinity, geom.group) == (0, 0, 2)
        else:
            assert geom.group == 3 and geom.contype is None and tuple(geom.friction) == spec.friction
    assert model.find("site", "center") is not None
    assert not model.find_all("joint"), "free props get their joint from the caller"


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("name", PROPS)
def test_prop_rests_on_the_table(name, setting):
    spec = prop_spec(name)
    root = _world(setting)
    prop, frame = _add(root, name, (0, 0, 0.02 - spec.bounds[0][2]))     # lowest point 2 cm up
    physics = _simulate(root, 1.0)
    assert _at_rest(physics, frame)
    assert physics.bind(prop.center_site).xpos[2] > 0.003
    depth = [-c.dist for c in physics.data.contact[:physics.data.ncon]]
    assert depth and max(depth) < 0.001            # touching the table, not sinking into it


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("pose", range(4))
def test_carrot_dropped_into_bowl_rests_inside(setting, pose):
    rng = np.random.default_rng(pose)
    bowl = prop_spec("bowl")
    root = _world(setting)
    _, bowl_frame = _add(root, "bowl", (0, 0, 0))
    carrot, carrot_frame = _add(root, "carrot", (*rng.uniform(-0.03, 0.03, 2), bowl.dims["height"] + 0.10),
                                rng.uniform(-np.pi, np.pi, 3))
    physics = _simulate(root, 2.0)
    rel = physics.bind(carrot.center_site).xpos - physics.bind(bowl_frame).xpos
    assert np.hypot(rel[0], rel[1]) < bowl.dims["inner_radius"] - carrot.spec.dims["radius"]
    assert bowl.dims["floor_z"] < rel[2] < bowl.dims["height"]
    # Resting: at most a slow creep on the curved wall (soft contacts), nothing like a bounce or a roll.
    assert _at_rest(physics, carrot_frame, lin=0.02) and _at_rest(physics, bowl_frame)


@pytest.mark.parametrize("setting", SETTINGS)
def test_three_plates_stack_level(setting):
    """Place plates one by one, as the task does: each released 2 cm above its resting height and 8 mm
    off the centre of the plate below; each must slide into the rim and land flat on the floor below."""
    plate = prop_spec("plate")
    root = _world(setting)
    frames = [_add(root, "plate", (0.3 * k, 0, 0), model_name=f"plate_{k}", color=c)[1]
              for k, c in enumerate(plate.colors)]
    physics = mjcf.Physics.from_mjcf_model(root)
    steps = int(round(0.8 / physics.model.opt.timestep))
    for k in range(len(frames)):
        if k:
            below = physics.bind(frames[k - 1]).xpos
            joint = physics.bind(frames[k].freejoint)
            joint.qpos = [below[0] + 0.008 * np.cos(2.0 * k), below[1] + 0.008 * np.sin(2.0 * k),
                          below[2] + plate.dims["nest_offset"] + 0.02, 1, 0, 0, 0]
            joint.qvel = 0
        for _ in range(steps):
            mujoco.mj_step(physics.model.ptr, physics.data.ptr)
    heights = np.array([physics.bind(f).xpos[2] for f in frames])
    assert abs(heights[0]) < 0.001
    assert np.allclose(np.diff(heights), plate.dims["nest_offset"], atol=0.0015)
    for f in frames:
        assert _at_rest(physics, f)
        assert physics.bind(f).xmat.reshape(3, 3)[2, 2] > np.cos(np.radians(2))      # level, not perched
        assert np.hypot(*(physics.bind(f).xpos[:2] - physics.bind(frames[0]).xpos[:2])) < 0.01


@pytest.mark.parametrize("setting", SETTINGS)
def test_toast_stands_in_the_toaster_slot(setting):
    toaster = prop_spec("toaster")
    toast = prop_spec("toast")
    root = _world(setting)
    _add(root, "toaster", (0, 0, 0), free=False)
    floor_z = toaster.sites["slot_floor"][2]
    _, frame = _add(root, "toast", (0.006, 0.003, floor_z + toast.dims["height"] / 2 + 0.01), (0.06, 0, 0.04))
    physics = _simulate(root, 1.5)
    pose = physics.bind(frame)
    assert pose.xpos[2] == pytest.approx(floor_z + toast.dims["height"] / 2, abs=0.004)
    sticking_out = pose.xpos[2] + toast.dims["height"] / 2 - toaster.dims["height"]
    assert 0.045 < sticking_out < 0.055             # enough above the toaster for the fingertips
    assert pose.xmat.reshape(3, 3)[2, 2] > np.cos(np.radians(15))     # still upright
    assert _at_rest(physics, frame)


@pytest.mark.parametrize("setting", SETTINGS)
def test_toast_laid_on_a_plate_rests_on_it(setting):
    plate, toast = prop_spec("plate"), prop_spec("toast")
    root = _world(setting)
    _, plate_frame = _add(root, "plate", (0, 0, 0))
    # Face down (faces normal to z), released 3 cm above the rim and a little off centre.
    _, toast_frame = _add(root, "toast", (0.01, -0.005, plate.dims["height"] + toast.dims["thickness"] / 2 + 0.03),
                          (np.pi / 2, 0, 0.3))
    physics = _simulate(root, 1.5)
    rel = physics.bind(toast_frame).xpos - physics.bind(plate_frame).xpos
    assert np.hypot(rel[0], rel[1]) < 0.03
    assert plate.dims["floor_z"] < rel[2] < plate.dims["height"] + toast.dims["thickness"]
    assert _at_rest(physics, toast_frame) and _at_rest(physics, plate_frame)


@pytest.mark.parametrize("setting", SETTINGS)
def test_three_blocks_stack(setting):
    size = prop_spec("block").dims["size"]
    root = _world(setting)
    frames = [_add(root, "block", (0.003 * k, 0, size / 2 + k * (size + 0.001)), model_name=f"block_{c}",
                   color=c)[1] for k, c in enumerate(("red", "green", "blue"))]
    physics = _simulate(root, 1.0)
    for k, f in enumerate(frames):
        assert physics.bind(f).xpos[2] == pytest.approx(size / 2 + k * size, abs=0.002)


def test_colour_variants_change_the_main_material():
    rgba = {}
    for colour in prop_spec("block").colors:
        model = make_prop("block", color=colour).mjcf_model
        rgba[colour] = tuple(model.find("geom", "visual_0").material.rgba)
    assert len(set(rgba.values())) == 3
    with pytest.raises(ValueError):
        make_prop("block", color="purple")


def test_textures_load_into_mjcf():
    root = _world("fine")
    names = list(NOMINAL_TEXTURES.values()) + [HELDOUT_TEXTURES["table"][0]]
    for name in names:
        add_texture_material(root, name, texrepeat=(2, 2))
    root.worldbody.add("geom", type="box", size=(0.1, 0.1, 0.1), material=names[0])
    physics = mjcf.Physics.from_mjcf_model(root)
    assert physics.model.ntex == len(names)
    assert tuple(physics.model.tex_width) == (256,) * len(names)
