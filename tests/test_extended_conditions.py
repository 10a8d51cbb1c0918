"""The extended grid's conditions: paired layouts, same seed same bits, ranges respected, compositions
equal to their parts, and what experts read left exact."""
from __future__ import annotations

import colorsys
import json
import string

import mujoco
import numpy as np
import pytest

from slim_envs import protocol
from slim_envs.conditions import available_conditions, get_condition
from slim_envs.conditions.appearance import HELDOUT_COLOURS
from slim_envs.conditions.language import PARAPHRASES
from slim_envs.conditions.noise import blur, gaussian_kernel
from slim_envs.env import make
from slim_envs.gym_env import INSTRUCTION_CHARSET
from slim_envs.props import TASK_PROPS
from slim_envs.robot.jaco import HOME_QPOS
from slim_envs.tasks import get_task_class
from slim_envs.assets_gen import default_assets_dir

EXTENDED = protocol.EXTENDED_GRID


def _reset(task, condition, trial, **opts):
    env = make(task, condition, trial, **opts)
    obs = env.reset().observation
    return env, obs


def test_every_condition_is_registered_in_order():
    assert available_conditions() == protocol.ALL_CONDITIONS
    for name in protocol.EXTENDED_CONDITIONS:
        c = get_condition(name)
        assert c.name == name and c.description and c.ranges(), name


@pytest.mark.parametrize("task", protocol.TASKS)
def test_layout_digest_is_equal_across_every_condition_of_a_trial(task):
    trial = 4
    env, _ = _reset(task, "nominal", trial, render=False)
    digest = env.episode.layout_digest
    env.close()
    for condition in protocol.ALL_CONDITIONS[1:] + protocol.EXTENDED_COMPOSITIONS + ("camera+noise+dynamics",):
        env, _ = _reset(task, condition, trial, render=False)
        assert env.episode.layout_digest == digest, condition
        env.close()


@pytest.mark.parametrize("condition", ["camera", "appearance", "noise", "background+lighting"])
def test_same_seed_same_bits_and_another_trial_differs(condition):
    def views(trial):
        env, obs = _reset("plate_stack", condition, trial, image_size=96)
        frames = [obs["workspace_rgb"], obs["wrist_rgb"], obs["proprio"]]
        ts = env.step(np.zeros(7, np.float32))
        frames += [ts.observation["workspace_rgb"], ts.observation["proprio"]]
        env.close()
        return frames
    a, b, c = views(1), views(1), views(2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def test_a_fresh_trial_does_not_inherit_the_last_trials_model():
    """Conditions that edit model fields restore them first: trial 0 after trial 3 is trial 0."""
    env = make("carrot_in_bowl", "camera+appearance+dynamics", 0, render=False)
    fields = ("cam_pos", "cam_quat", "cam_fovy", "mat_rgba", "mat_texid", "body_mass", "geom_friction")

    def snapshot():   # the model of the reset just done (the first reset compiles it)
        return {f: np.array(getattr(env.physics.model.ptr, f)) for f in fields}
    env.reset()
    first = snapshot()
    env.set_trial(3)
    env.reset()
    other = snapshot()
    env.set_trial(0)
    env.reset()
    again = snapshot()
    env.close()
    assert all(np.array_equal(first[f], again[f]) for f in fields)
    assert all(not np.array_equal(first[f], other[f]) for f in ("cam_pos", "mat_rgba", "body_mass"))


# ----------------------------------------------------------------------------- compositions
def test_a_composition_applies_exactly_what_its_parts_apply_alone():
    trial = 5
    both, _ = _reset("toast_to_plate", "background+lighting", trial, render=False)
    bg, _ = _reset("toast_to_plate", "background", trial, render=False)
    li, _ = _reset("toast_to_plate", "lighting", trial, render=False)
    mb, mg, ml = both.physics.model.ptr, bg.physics.model.ptr, li.physics.model.ptr
    for role in ("table", "floor", "wall"):
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, role) for m in (mb, mg)]
        tex = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TEXTURE, int(m.mat_texid[i, 1])) for m, i in zip((mb, mg), ids)]
        assert tex[0] == tex[1], role
        assert np.array_equal(mb.mat_texrepeat[ids[0]], mg.mat_texrepeat[ids[1]])
    for field in ("light_pos", "light_dir", "light_diffuse", "light_active", "light_cutoff"):
        assert np.array_equal(getattr(mb, field), getattr(ml, field)), field
    assert np.array_equal(mb.vis.headlight.diffuse, ml.vis.headlight.diffuse)
    for env in (both, bg, li):
        env.close()


def test_an_observation_condition_in_a_composition_draws_its_own_noise():
    a, obs_a = _reset("carrot_in_bowl", "noise", 2, render=False)
    b, obs_b = _reset("carrot_in_bowl", "lighting+noise", 2, render=False)
    assert np.array_equal(obs_a["proprio"], obs_b["proprio"])
    a.close(), b.close()


@pytest.mark.parametrize("name, words", [
    ("background+fog", "unknown condition 'fog'; valid conditions: nominal, background"),
    ("lighting+lighting", "names a condition twice"),
    ("nominal+lighting", "nominal is no perturbation and is not part of a composition; use 'lighting'"),
    ("lighting+background", "'background+lighting'"),
    ("background+", "has an empty part"),
])
def test_bad_compositions_are_refused_in_one_sentence(name, words):
    with pytest.raises(ValueError, match=words.replace("+", r"\+").replace("(", r"\(")):
        make("carrot_in_bowl", name, render=False)


def test_the_cli_runs_compositions_and_refuses_bad_names(tmp_path, capsys):
    from slim_envs.cli import main
    assert main(["eval", "--policy", "noop", "--tasks", "carrot_in_bowl", "--conditions", "lighting+background",
                 "--trials", "1", "--out", str(tmp_path / "o")]) == 2
    assert "'background+lighting'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- camera
def _project(model, data, cam: int, point, size: int) -> np.ndarray:
    """Pixel (column, row) of a world point in camera ``cam`` (row 0 at the top)."""
    rel = np.asarray(point, float) - data.cam_xpos[cam]
    x, y, z = (float(sum(rel[k] * data.cam_xmat[cam].reshape(3, 3)[k, j] for k in range(3))) for j in range(3))
    f = 0.5 * size / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    return np.array([size / 2 + f * x / -z, size / 2 - f * y / -z])


@pytest.mark.parametrize("task", protocol.TASKS)
def test_the_moved_camera_keeps_every_task_object_in_view_and_the_wrist_camera_stays(task):
    cond = get_condition("camera")
    for trial in range(protocol.TRIALS_PER_CELL):
        env, _ = _reset(task, "camera", trial, render=False)
        model, data = env.physics.model.ptr, env.physics.data.ptr
        scene = env.task.scene
        cam = scene.camera_id(env.physics, "workspace")
        assert cond.fovy_range[0] <= model.cam_fovy[cam] <= cond.fovy_range[1]
        wrist = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, env.task.robot.wrist_camera)
        assert np.array_equal(model.cam_pos[wrist], scene.nominal["cam_pos"][wrist])
        assert np.array_equal(model.cam_quat[wrist], scene.nominal["cam_quat"][wrist])
        for name in scene.all_objects:
            pos, _ = env.task.object_pose(env.physics, name)
            u, v = _project(model, data, cam, pos, 224)
            assert 5 <= u <= 219 and 5 <= v <= 219, (task, trial, name, u, v)
        env.close()


def test_the_camera_at_zero_offsets_is_the_designed_camera():
    from slim_envs.conditions.camera import camera_pose, camera_quat
    from slim_envs.arena import WORKSPACE_CAMERA_LOOKAT, WORKSPACE_CAMERA_POS
    env = make("carrot_in_bowl", "nominal", render=False)
    scene = env.task.scene
    cam = scene.camera_id(env.physics, "workspace")
    pos, target = camera_pose(0.0, 0.0, 1.0, (0.0, 0.0))
    assert np.allclose(pos, WORKSPACE_CAMERA_POS) and np.allclose(target, WORKSPACE_CAMERA_LOOKAT)
    quat = camera_quat(pos, target)
    ref = env.physics.model.ptr.cam_quat[cam]
    assert np.allclose(quat, ref, atol=1e-6) or np.allclose(quat, -ref, atol=1e-6)
    env.close()


# ----------------------------------------------------------------------------- robot_init
@pytest.mark.parametrize("task", protocol.TASKS)
def test_robot_init_stays_in_range_and_starts_clear_of_everything(task):
    low, high = get_condition("robot_init").joint_noise_range
    offsets = []
    for trial in range(protocol.TRIALS_PER_CELL):
        env, obs = _reset(task, "robot_init", trial, render=False)
        robot, physics = env.task.robot, env.physics
        q = physics.data.ptr.qpos[robot._arm_qpos]
        offsets.append(q - HOME_QPOS)
        assert np.all(q - HOME_QPOS >= low - 1e-12) and np.all(q - HOME_QPOS <= high + 1e-12)
        hand = robot.hand_geom_ids(physics)
        contact = physics.data.ptr.contact
        touching = [i for i in range(physics.data.ptr.ncon) if contact.geom1[i] in hand or contact.geom2[i] in hand]
        assert not touching, (task, trial)
        before = obs["proprio"][:3].copy()
        ts = env.step(np.zeros(7, np.float32))       # the controller holds the drawn pose
        assert np.abs(ts.observation["proprio"][:3] - before).max() < 0.003
        env.close()
    assert np.abs(np.array(offsets)).max() > 0.5 * high     # the range is used, not just its middle


# ----------------------------------------------------------------------------- language
def test_paraphrases_are_new_words_the_policy_sees_and_fit_the_instruction_space():
    demo_instructions = {get_task_class(t).INFO.instruction.lower().strip(" .") for t in protocol.TASKS}
    assert set(PARAPHRASES) == set(protocol.TASKS)
    for task, options in PARAPHRASES.items():
        assert len(set(options)) == len(options) >= 5
        for text in options:
            assert text.lower().strip(" .") not in demo_instructions, text
            assert set(text) <= set(INSTRUCTION_CHARSET) and 0 < len(text) <= 200, text
    seen = set()
    for trial in range(protocol.TRIALS_PER_CELL):
        env, obs = _reset("block_stack", "language", trial, render=False)
        assert obs["instruction"] in PARAPHRASES["block_stack"] and env.episode.instruction == obs["instruction"]
        seen.add(obs["instruction"])
        env.close()
    assert len(seen) >= 3
    env, obs = _reset("block_stack", "nominal", 0, render=False)
    assert obs["instruction"] == get_task_class("block_stack").INFO.instruction
    env.close()
    assert set(string.ascii_lowercase) & set(INSTRUCTION_CHARSET)


def test_the_gym_env_tells_the_paraphrase():
    import gymnasium
    from slim_envs.gym_env import SlimGymEnv
    env = SlimGymEnv("carrot_in_bowl", "language", render_mode=None, cameras=("workspace",), image_size=32)
    obs, _ = env.reset(seed=3)
    assert obs["instruction"] in PARAPHRASES["carrot_in_bowl"] and env.task_description == obs["instruction"]
    assert isinstance(env, gymnasium.Env)
    env.close()


def test_make_gym_takes_both_grids_and_compositions():
    import slim_envs
    env = slim_envs.make_gym("carrot_in_bowl", "language+noise", cameras=["workspace"], image_size=32)
    assert env.spec.id == "SlimBench/carrot_in_bowl-language.noise-v3"
    obs, info = env.reset(seed=1)
    assert obs["instruction"] in PARAPHRASES["carrot_in_bowl"]
    assert not np.array_equal(obs["proprio"], info["privileged"]["proprio"])   # noise for the policy only
    env.close()
    with pytest.raises(ValueError, match="unknown condition 'fog'"):
        slim_envs.make_gym("carrot_in_bowl", "fog")


# ----------------------------------------------------------------------------- noise
def test_noise_reaches_learned_policies_only_and_stays_in_range():
    cond = get_condition("noise")
    env, obs = _reset("carrot_in_bowl", "noise", 1, image_size=64)
    clean, clean_obs = _reset("carrot_in_bowl", "nominal", 1, image_size=64)
    true = env.task.robot.proprio(env.physics)
    assert np.array_equal(obs["privileged"]["proprio"], true)      # experts read the exact state
    assert not np.array_equal(obs["proprio"], true)
    assert np.abs(obs["proprio"][:3] - true[:3]).max() < 5 * cond.position_noise_range[1] + 1e-9
    assert np.isclose(np.linalg.norm(obs["proprio"][3:7]), 1.0, atol=1e-5)
    assert obs["workspace_rgb"].dtype == np.uint8
    assert not np.array_equal(obs["workspace_rgb"], clean_obs["workspace_rgb"])
    levels = env.task.scene.episode["noise"]
    for field, rng in (("blur", cond.blur_range), ("exposure", cond.exposure_range),
                       ("pixel_noise", cond.pixel_noise_range), ("jpeg_quality", cond.jpeg_quality_range)):
        assert rng[0] <= getattr(levels, field) <= rng[1], field
    # The physics is the nominal twin's: noise is never simulated.
    for _ in range(3):
        a, b = env.step(np.full(7, 0.3, np.float32)), clean.step(np.full(7, 0.3, np.float32))
    assert np.array_equal(env.physics.data.ptr.qpos, clean.physics.data.ptr.qpos)
    assert not np.array_equal(a.observation["proprio"], b.observation["proprio"])
    env.close(), clean.close()


def test_blur_keeps_a_flat_picture_and_its_kernel_sums_to_one():
    img = np.full((9, 11, 3), 100.0, np.float32)
    assert np.allclose(blur(img, 1.2), 100.0, atol=1e-4)
    assert blur(img, 0.1) is img
    assert abs(float(gaussian_kernel(1.5).sum()) - 1.0) < 1e-6
    spot = np.zeros((9, 9, 1), np.float32)
    spot[4, 4] = 1.0
    out = blur(spot, 1.0)
    assert out[4, 4, 0] < 1.0 and out[4, 5, 0] > 0.0 and np.isclose(out.sum(), 1.0, atol=1e-5)


# ----------------------------------------------------------------------------- appearance
def test_heldout_colours_are_far_from_every_task_prop_colour():
    nominal = []
    for prop in TASK_PROPS:
        meta = json.loads((default_assets_dir() / "meshes" / prop / "prop.json").read_text())
        nominal += [np.array(m["rgba"][:3]) for m in meta["materials"].values()]
    for name, rgb in HELDOUT_COLOURS.items():
        assert min(np.abs(np.array(rgb) - c).max() for c in nominal) > 0.12, name


def test_appearance_recolours_task_objects_and_named_colours_keep_their_hue():
    env, _ = _reset("block_stack", "appearance", 2, render=False)
    scene, model = env.task.scene, env.physics.model.ptr
    from slim_envs.conditions.appearance import object_materials
    changed = 0
    for name, entity in scene.all_objects.items():
        for mat in object_materials(scene, env.physics, entity):
            before, after = scene.nominal["mat_rgba"][mat, :3], model.mat_rgba[mat, :3]
            changed += not np.array_equal(before, after)
            if name in scene.colour_named and max(before) - min(before) > 0.3:   # a saturated named colour
                h0 = colorsys.rgb_to_hsv(*before)[0]
                h1 = colorsys.rgb_to_hsv(*after)[0]
                assert min(abs(h0 - h1), 1 - abs(h0 - h1)) < 0.02, name
    assert changed >= 3 and set(scene.colour_named) == {"red", "green", "blue"}
    # The table keeps its material: background owns it.
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "table")
    assert np.array_equal(model.mat_rgba[table], scene.nominal["mat_rgba"][table])
    env.close()


# ----------------------------------------------------------------------------- dynamics
def test_dynamics_scales_free_objects_within_range_and_leaves_the_rest():
    cond = get_condition("dynamics")
    env, _ = _reset("plate_stack", "dynamics", 6, render=False)
    scene, model = env.task.scene, env.physics.model.ptr
    for name, entity in scene.task_objects.items():
        body = scene.body_id(env.physics, entity)
        geoms = scene.body_geoms(env.physics, entity)
        mass = model.body_mass[body] / scene.nominal["body_mass"][body]
        friction = model.geom_friction[geoms, 0] / scene.nominal["geom_friction"][geoms, 0]
        assert cond.mass_range[0] <= mass <= cond.mass_range[1], name
        assert np.allclose(friction, friction[0]) and cond.friction_range[0] <= friction[0] <= cond.friction_range[1]
    robot_bodies = [int(env.physics.bind(b).element_id) for b in env.task.robot.arm.mjcf_model.find_all("body")]
    assert np.array_equal(model.body_mass[robot_bodies], scene.nominal["body_mass"][robot_bodies])
    assert np.array_equal(model.geom_friction[env.task.table_geoms(env.physics)],
                          scene.nominal["geom_friction"][env.task.table_geoms(env.physics)])
    env.close()


# ----------------------------------------------------------------------------- grids in results
def test_results_say_which_grid_they_cover():
    assert protocol.grid_of(protocol.CONDITIONS) == "v1"
    assert protocol.grid_of(["camera", "background+lighting"]) == "extended"
    assert protocol.grid_of(["nominal", "noise"]) == "v1+extended"
    from slim_envs.evaluation.results import aggregate
    recs = [{"task": "carrot_in_bowl", "condition": c, "trial": 0, "score": s}
            for c, s in (("nominal", 1.0), ("noise", 0.5), ("background+lighting", 0.0))]
    agg = aggregate(recs)
    assert list(agg["by_condition"]) == ["nominal", "noise", "background+lighting"]
    assert agg["by_grid"] == {"v1": 100.0, "extended": 25.0}


def test_noise_bits_do_not_depend_on_what_ran_before_in_the_process():
    """A worker that ran other trials first sees the same noisy observation as a fresh one."""
    fresh, first = _reset("wipe_board", "noise", 1, image_size=48)
    fresh.close()
    env, _ = _reset("wipe_board", "noise", 2, image_size=48)
    env.step(np.zeros(7, np.float32))
    env.set_trial(1)
    again = env.reset().observation
    env.close()
    assert np.array_equal(first["workspace_rgb"], again["workspace_rgb"])
    assert np.array_equal(first["proprio"], again["proprio"])


def test_list_prints_every_condition_with_its_description_and_ranges(capsys):
    from slim_envs.cli import main
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for name in protocol.ALL_CONDITIONS:
        line = next(i for i, text in enumerate(lines) if text.strip().startswith(name + " "))
        assert get_condition(name).description in lines[line]
        if name != "nominal":
            assert lines[line + 1].strip().startswith("ranges:"), name
    assert "extended grid, not ranked" in out and "background+lighting" in out
