"""`slim-envs export-usd`: a scene (optionally an episode) exported to USD with MuJoCo's own exporter.

MuJoCo's ``mujoco.usd.exporter.USDExporter`` writes a package directory (the stage under ``frames/``,
textures under ``assets/``). We write that package next to the requested file and make ``OUT.usd`` a
small stage whose default prim references the package's stage, so OUT.usd opens with its textures
resolved and the package can be moved along with it.
"""
from __future__ import annotations

import os
from pathlib import Path

from slim_envs.extras import require


def export_usd(task: str, out: str | Path, *, condition: str = "nominal", trial: int = 0, steps: int = 0,
               policy_spec: str = "noop") -> Path:
    require("export", "export-usd", ("pxr",))
    from mujoco.usd.exporter import USDExporter   # local: needs usd-core
    from pxr import Sdf, Usd, UsdGeom   # local: usd-core is optional

    from slim_envs.env import make   # local: MuJoCo and usd-core only for an export
    from slim_envs.policies.base import adapt   # local: MuJoCo and usd-core only for an export
    from slim_envs.policies.spec import load_policy   # local: MuJoCo and usd-core only for an export

    out = Path(out)
    if out.suffix not in (".usd", ".usda", ".usdc"):
        raise ValueError(f"{out}: the output must end in .usd, .usda or .usdc")
    out.parent.mkdir(parents=True, exist_ok=True)
    package = out.parent / f"{out.stem}_usdpkg"
    env = make(task, condition, trial, render=False)
    try:
        ts = env.reset()
        exporter = USDExporter(model=env.physics.model.ptr, output_directory=package.name,
                               output_directory_root=str(out.parent), verbose=False)
        exporter.update_scene(data=env.physics.data.ptr)
        if steps:
            policy = adapt(load_policy(policy_spec), f"policy spec {policy_spec!r}")
            policy.reset(ts.observation["instruction"], seed=env.episode.seeds.policy)
            chunk = []
            for _ in range(steps):
                if not chunk:
                    chunk = list(policy.act(ts.observation))
                ts = env.step(chunk.pop(0))
                exporter.update_scene(data=env.physics.data.ptr)
                if ts.last():
                    break
            policy.close()
        exporter.save_scene(filetype="usd")
        frame = package / "frames" / f"frame_{exporter.frame_count}.usd"
    finally:
        env.close()
    stage = Usd.Stage.CreateNew(str(out))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    world = UsdGeom.Xform.Define(stage, Sdf.Path("/World")).GetPrim()
    world.GetReferences().AddReference(os.path.relpath(frame, out.parent))
    stage.SetDefaultPrim(world)
    inner = Usd.Stage.Open(str(frame))
    stage.SetStartTimeCode(inner.GetStartTimeCode())
    stage.SetEndTimeCode(inner.GetEndTimeCode())
    stage.SetTimeCodesPerSecond(inner.GetTimeCodesPerSecond())
    stage.GetRootLayer().Save()
    return out
