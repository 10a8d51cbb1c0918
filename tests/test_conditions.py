"""Conditions: paired layouts across conditions, visibly different images, perturbations from their own seeds."""
from __future__ import annotations

import numpy as np
import pytest

from slim_envs.conditions import available_conditions
from slim_envs.conditions.distractor import convex_hull_2d, distance_to_polygon
from slim_envs.env import make
from slim_envs.protocol import ALL_CONDITIONS, CONDITIONS
from slim_envs.tasks import available_tasks


def _first(task, condition, trial):
    env = make(task, condition, trial)
    try:
        obs = env.reset().observation
        return obs, env.episode.layout_digest, env
    except Exception:
        env.close()
        raise


def test_every_protocol_condition_exists():
    assert available_conditions() == ALL_CONDITIONS and ALL_CONDITIONS[:len(CONDITIONS)] == CONDITIONS


@pytest.mark.parametrize("task", available_tasks())
def test_layout_is_paired_and_images_differ(task):
    trial = 2
    obs0, digest0, env0 = _first(task, "nominal", trial)
    base = obs0["workspace_rgb"].astype(float)
    env0.close()
    for condition in CONDITIONS[1:]:
        obs, digest, env = _first(task, condition, trial)
        env.close()
        assert digest == digest0, f"{condition} moved the task objects"
        for key in obs0["privileged"]:
            if key.endswith(("_pos", "_quat")):
                assert np.array_equal(obs["privileged"][key], obs0["privileged"][key]), (condition, key)
        # Fraction of pixels that changed clearly (any channel by > 25 of 255). Measured: background and
        # lighting change most of the picture (0.3-0.96), 2-5 small distractors 2-4% of it.
        changed = (np.abs(obs["workspace_rgb"].astype(float) - base).max(axis=2) > 25).mean()
        floor = 0.01 if condition == "distractor" else 0.2
        assert changed > floor, f"{condition} looks like nominal ({changed:.3f} of pixels changed)"


def test_perturbation_varies_by_trial_and_replays_exactly():
    env = make("carrot_in_bowl", "background", 0)
    imgs = {}
    for trial in (0, 1, 0):
        env.set_trial(trial)
        imgs.setdefault(trial, []).append(env.reset().observation["workspace_rgb"])
    env.close()
    assert np.array_equal(imgs[0][0], imgs[0][1]), "the same trial rendered differently"
    assert not np.array_equal(imgs[0][0], imgs[1][0])


def test_polygon_distance():
    square = convex_hull_2d(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(square) == 4
    assert distance_to_polygon(np.array([0.5, 0.5]), square) == 0.0
    assert np.isclose(distance_to_polygon(np.array([2.0, 0.5]), square), 1.0)
    assert np.isclose(distance_to_polygon(np.array([2.0, 2.0]), square), np.sqrt(2))


@pytest.mark.parametrize("task_id", available_tasks())
def test_distractors_are_clear_of_task_objects(task_id):
    for trial in range(10):   # every protocol trial must place its distractors
        env = make(task_id, "distractor", trial, render=False)
        env.reset()
        task, physics = env.task, env.physics
        active = [(n, e) for n, (e, f) in task.scene.extra_objects.items()
                  if physics.model.ptr.geom_contype[task.body_geoms(physics, e)].any()]
        assert 2 <= len(active) <= 5
        for _, ent in active:
            pos = physics.bind(task.scene.frames[id(ent)]).xpos
            for obj in task.scene.all_objects.values():
                hull = convex_hull_2d(task.scene.world_outline(physics, obj))
                assert distance_to_polygon(pos[:2], hull) > task.scene.footprint(physics, ent)
        # They rest on the table: nothing falls or flies after half a second.
        for _ in range(10):
            env.step(np.zeros(7, np.float32))
        for _, ent in active:
            z = physics.bind(task.scene.frames[id(ent)]).xpos[2]
            assert -0.01 < z < 0.2, z
        env.close()
