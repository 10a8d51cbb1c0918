"""`slim-envs bench`: control steps/s of the environment, with and without the two camera renders,
beside the raw MuJoCo limit for the same compiled model measured in the same run.

Raw limit = per control step, ``mj_step`` for the same physics time (same number of substeps) plus the
same two 224x224 renders with one ``mujoco.Renderer`` and the same fast-mode flags; no Python task logic,
no controller, no observation dict. The ratio env/raw says what the benchmark's own code costs.
"""
from __future__ import annotations

import statistics
import time

import mujoco
import numpy as np

from slim_envs.arena import WORKSPACE_CAMERA


def _env_rate(task: str, steps: int, render: bool) -> float:
    from slim_envs.env import make   # local: MuJoCo only when a bench runs
    env = make(task, render=render)
    env.reset()
    rng = np.random.default_rng(0)
    # Small random motions keep the arm moving (contacts, IK) without leaving the workspace.
    actions = rng.uniform(-0.3, 0.3, (steps, 7)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        if env.step(a).last():
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def _raw_rate(task: str, steps: int, render: bool) -> float:
    from slim_envs.env import make   # local: MuJoCo only when a bench runs
    env = make(task, render=False)
    env.reset()
    model = env.physics.model.ptr
    data = mujoco.MjData(model)
    data.qpos[:] = env.physics.data.ptr.qpos
    mujoco.mj_forward(model, data)
    substeps = env.task.physics_steps_per_control_step
    renderer = mujoco.Renderer(model, 224, 224) if render else None
    cams = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, WORKSPACE_CAMERA),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, env.task.robot.wrist_camera)]
    start = time.perf_counter()
    for _ in range(steps):
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        if renderer is not None:
            for cam in cams:
                renderer.update_scene(data, camera=cam)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                renderer.render()
    rate = steps / (time.perf_counter() - start)
    if renderer is not None:
        renderer.close()
    env.close()
    return rate


def run(task: str = "carrot_in_bowl", steps: int = 300, repeats: int = 3) -> dict:
    """Median rates; the four measurements alternate within each repeat, so a load that comes and goes on
    the machine affects the env and the raw limit alike and the ratios stay fair."""
    cases = [("env, 2 cameras rendered", _env_rate, True), ("raw MuJoCo, 2 renders", _raw_rate, True),
             ("env, no rendering", _env_rate, False), ("raw MuJoCo, physics only", _raw_rate, False)]
    rates: dict[str, list[float]] = {name: [] for name, _, _ in cases}
    for _ in range(repeats):
        for name, fn, render in cases:
            rates[name].append(fn(task, steps, render))
    return {name: statistics.median(values) for name, values in rates.items()}


def main(task: str, steps: int, repeats: int) -> int:
    rows = run(task, steps, repeats)
    print(f"control steps/s on {task} (median of {repeats} runs x {steps} steps, 224x224 fast render mode)")
    for name, rate in rows.items():
        print(f"  {name:28s} {rate:9.1f}")
    print(f"  ratio env/raw rendered       {rows['env, 2 cameras rendered'] / rows['raw MuJoCo, 2 renders']:9.2f}")
    print(f"  ratio env/raw physics only   {rows['env, no rendering'] / rows['raw MuJoCo, physics only']:9.2f}")
    return 0
