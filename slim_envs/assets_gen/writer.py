"""Writes one PropAsset as meshes/<prop>/{visual*.obj, collision_<k>.obj, prop.json}."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .materials import material_dict
from .meshio import collision_obj, visual_obj
from .model import PropAsset


def _clean(value):
    """Fixed-precision floats so prop.json bytes do not depend on float noise."""
    if isinstance(value, float):
        return float(f"{value:.8g}")
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def dumps_json(obj) -> str:
    return json.dumps(_clean(obj), indent=1, sort_keys=True) + "\n"


def write_prop(asset: PropAsset, out_dir: Path) -> None:
    folder = Path(out_dir) / "meshes" / asset.name
    folder.mkdir(parents=True, exist_ok=True)
    visual, materials = [], {}
    for part in asset.visual:
        file = "visual.obj" if not part.name else f"visual_{part.name}.obj"
        (folder / file).write_text(visual_obj(part.mesh, part.crease_deg), newline="\n")
        visual.append({"file": file, "material": part.material})
        materials[part.material] = material_dict(part.material)
    for material in asset.colors.values():
        materials[material] = material_dict(material)
    collision = []
    for k, part in enumerate(asset.collision):
        file = f"collision_{k}.obj"
        (folder / file).write_text(collision_obj(part.mesh), newline="\n")
        entry = {"file": file, "volume": float(part.mesh.volume)}
        if part.box is not None:
            entry["box"] = {"pos": list(part.box[0]), "half": list(part.box[1])}
        collision.append(entry)
    points = np.vstack([np.asarray(part.mesh.vertices) for part in asset.collision])
    bounds = [points.min(axis=0).tolist(), points.max(axis=0).tolist()]   # collision AABB, prop frame
    if "center" not in asset.sites:
        raise ValueError(f"{asset.name}: a 'center' site is required")
    meta = {
        "name": asset.name, "doc": asset.doc, "mass": asset.mass, "static": asset.static,
        "graspable": asset.graspable, "visual": visual, "collision": collision, "materials": materials,
        "colors": asset.colors, "bounds": bounds, "sites": {k: list(v) for k, v in asset.sites.items()},
        "dims": asset.dims, "friction": list(asset.friction) if asset.friction is not None else None,
    }
    (folder / "prop.json").write_text(dumps_json(meta), newline="\n")
