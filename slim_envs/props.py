"""Props as dm_control composer entities, built from the generated assets (assets/meshes/<prop>/prop.json).

    bowl = make_prop("bowl")
    frame = arena.add_free_entity(bowl)        # free props get their freejoint from the caller
    arena.attach(make_prop("toaster"))         # static props (PropSpec.static) are attached fixed

Every prop's MJCF model has:
  - visual geoms: group 2, contype = conaffinity = 0, massless, with named materials;
  - collision geoms: group 3 (hidden in renders), convex meshes or box primitives; friction
    (1, 0.005, 0.0001) unless the prop has its own (plates 0.4, ceramic on ceramic); solref (0.02, 2)
    (over-damped: no bouncing); condim 4 (torsional friction) on graspable props; the prop's mass is
    spread over them by volume, so inertia follows the real shape;
  - sites (group 5, invisible): always `center`, plus the prop's extra sites (`<model>/center` once
    attached, model = the instance name).
The frame convention of each prop is its doc string, `prop_doc(name)` (prop.json "doc"). In short:
  carrot      origin mid-length on the axis; long axis +x, crown (leaves) at -x
  bowl, plate origin at the bottom centre, axis +z (plates stack dims["nest_offset"] apart)
  toaster     static; origin at the footprint centre, slot along x, sites slot / slot_floor
  toast       origin at the slice centre; standing: faces normal to y, width x, crust top +z
  block       origin at the cube centre (colour variants red, green, blue)
  whiteboard  static; origin at the underside centre, face up at z = dims["surface_z"]
  eraser      origin at the felt face centre (z = 0), long axis x, handle 3 cm across y
  distractors origin at the footprint centre on the table, +z up, long side along x

Background textures: NOMINAL_TEXTURES ({"table", "floor", "wall"} -> name) and HELDOUT_TEXTURES (same
keys -> tuple of names, for the background condition only); add_texture / add_texture_material put
textures/<name>.png into an MJCF model.
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from dm_control import composer, mjcf

from slim_envs.assets_gen import default_assets_dir
from slim_envs.assets_gen.texture_sets import HELDOUT as HELDOUT_TEXTURES
from slim_envs.assets_gen.texture_sets import NOMINAL as NOMINAL_TEXTURES

# Task props and distractors (names of assets/meshes/<name>). Blocks share one mesh set ("block") and
# differ by colour variant: make_prop("block", color="green").
TASK_PROPS = ("carrot", "bowl", "plate", "toaster", "toast", "block", "whiteboard", "eraser")
DISTRACTORS = ("mug", "soda_can", "banana", "apple", "rubber_duck", "sponge", "spoon", "tea_box", "lemon")
PROPS = TASK_PROPS + DISTRACTORS

FRICTION = (1.0, 0.005, 0.0001)   # sliding, torsional, rolling
# Over-damped contacts (damping ratio 2): at 5 ms steps a carrot dropped into the bowl with MuJoCo's
# default (0.02, 1) can be launched back out by the penetration recovery; with 2 it lands and stays.
SOLREF = (0.02, 2.0)
COLLISION_RGBA = (0.9, 0.3, 0.3, 0.4)
VISUAL_GROUP, COLLISION_GROUP, SITE_GROUP = 2, 3, 5


@dataclass(frozen=True)
class PropSpec:
    """What prop.json says about a prop (read-only view for tasks and experts)."""
    name: str
    doc: str
    mass: float
    static: bool
    graspable: bool
    sites: dict
    dims: dict
    colors: tuple
    bounds: tuple     # collision AABB in the prop frame: ((xmin, ymin, zmin), (xmax, ymax, zmax))
    friction: tuple   # collision friction (sliding, torsional, rolling)


@functools.lru_cache(maxsize=None)
def _meta(name: str, assets_dir: str) -> dict:
    path = Path(assets_dir) / "meshes" / name / "prop.json"
    if not path.exists():
        raise KeyError(f"unknown prop {name!r} (no {path}); known: {', '.join(PROPS)}")
    return json.loads(path.read_text())


@functools.lru_cache(maxsize=None)
def _asset_bytes(path: str) -> bytes:
    return Path(path).read_bytes()


def _assets_dir(assets_dir) -> str:
    return str(Path(assets_dir) if assets_dir is not None else default_assets_dir())


def prop_spec(name: str, assets_dir=None) -> PropSpec:
    m = _meta(name, _assets_dir(assets_dir))
    return PropSpec(name=m["name"], doc=m["doc"], mass=m["mass"], static=m["static"],
                    graspable=m["graspable"], sites={k: tuple(v) for k, v in m["sites"].items()},
                    dims=dict(m["dims"]), colors=tuple(sorted(m["colors"])),
                    bounds=(tuple(m["bounds"][0]), tuple(m["bounds"][1])),
                    friction=tuple(m.get("friction") or FRICTION))


def prop_doc(name: str, assets_dir=None) -> str:
    return prop_spec(name, assets_dir).doc


class Prop(composer.Entity):
    """One generated prop. Options: model_name (instance name, default the prop name), color (a variant
    from PropSpec.colors), rgba (overrides the main visual colour), mass (kg), friction (3-tuple),
    solref (2-tuple), solimp (3- or 5-tuple) and solmix for the collision geoms (a task stiffens a light
    graspable prop's contacts with them). Friction defaults to the prop's own (plates: 0.4) or FRICTION."""

    def _build(self, name: str, model_name=None, color=None, rgba=None, mass=None, friction=None,
               solref=SOLREF, solimp=None, solmix=None, assets_dir=None):
        root_dir = _assets_dir(assets_dir)
        meta = _meta(name, root_dir)
        folder = Path(root_dir) / "meshes" / name
        self._spec = prop_spec(name, root_dir)
        self._mjcf_root = mjcf.RootElement(model=model_name or name)
        materials = {}
        for mat_name, m in meta["materials"].items():
            materials[mat_name] = self._mjcf_root.asset.add(
                "material", name=mat_name, rgba=m["rgba"], specular=m["specular"],
                shininess=m["shininess"], reflectance=m["reflectance"])
        if color is not None:
            if color not in meta["colors"]:
                raise ValueError(f"{name}: colour {color!r} not in {sorted(meta['colors'])}")
        for k, part in enumerate(meta["visual"]):
            material = part["material"]
            if k == 0 and color is not None:
                material = meta["colors"][color]
            mesh = self._add_mesh(folder / part["file"])
            geom = self._mjcf_root.worldbody.add(
                "geom", name=f"visual_{k}", type="mesh", mesh=mesh, material=materials[material],
                contype=0, conaffinity=0, group=VISUAL_GROUP, mass=0)
            if k == 0 and rgba is not None:
                geom.rgba = rgba
        total_mass = meta["mass"] if mass is None else mass
        if friction is None:        # the prop's own (prop.json), else the common default
            friction = self._spec.friction
        total_volume = sum(part["volume"] for part in meta["collision"])
        condim = 4 if meta["graspable"] else 3
        self._collision = []
        for k, part in enumerate(meta["collision"]):
            share = part["volume"] / total_volume        # mass follows volume, so inertia follows shape
            common = dict(name=f"collision_{k}", group=COLLISION_GROUP, rgba=COLLISION_RGBA, friction=friction,
                          solref=solref, condim=condim, mass=total_mass * share)
            if solimp is not None:
                common["solimp"] = solimp
            if solmix is not None:
                common["solmix"] = solmix
            if "box" in part:
                geom = self._mjcf_root.worldbody.add("geom", type="box", pos=part["box"]["pos"],
                                                     size=part["box"]["half"], **common)
            else:
                geom = self._mjcf_root.worldbody.add("geom", type="mesh", mesh=self._add_mesh(folder / part["file"]),
                                                     **common)
            self._collision.append(geom)
        self._sites = {}
        for site_name, pos in meta["sites"].items():
            self._sites[site_name] = self._mjcf_root.worldbody.add(
                "site", name=site_name, pos=pos, size=[0.005], rgba=(1, 0, 1, 0), group=SITE_GROUP)

    def _add_mesh(self, path: Path):
        contents = _asset_bytes(str(path))
        return self._mjcf_root.asset.add("mesh", name=path.stem, file=mjcf.Asset(contents, ".obj"))

    @property
    def mjcf_model(self):
        return self._mjcf_root

    @property
    def spec(self) -> PropSpec:
        return self._spec

    @property
    def center_site(self):
        return self._sites["center"]

    @property
    def sites(self) -> dict:
        return dict(self._sites)

    @property
    def collision_geoms(self) -> list:
        return list(self._collision)


def texture_path(name: str, assets_dir=None) -> Path:
    path = Path(_assets_dir(assets_dir)) / "textures" / f"{name}.png"
    if not path.exists():
        raise KeyError(f"unknown texture {name!r} (no {path})")
    return path


def add_texture(mjcf_root, name: str, assets_dir=None, **attrs):
    """Add textures/<name>.png to an MJCF model as a 2D texture called `name`; returns the element."""
    contents = _asset_bytes(str(texture_path(name, assets_dir)))
    return mjcf_root.asset.add("texture", name=name, type="2d", file=mjcf.Asset(contents, ".png"), **attrs)


def add_texture_material(mjcf_root, name: str, texrepeat=(1.0, 1.0), texuniform: bool = True, assets_dir=None,
                         **attrs):
    """A material `name` using texture `name` (added if missing); texuniform repeats per metre, not per geom."""
    texture = mjcf_root.asset.find("texture", name) or add_texture(mjcf_root, name, assets_dir)
    return mjcf_root.asset.add("material", name=name, texture=texture, texrepeat=texrepeat,
                               texuniform=texuniform, **attrs)


def make_prop(name: str, **opts) -> Prop:
    """The prop `name` (see PROPS) as a composer entity; opts go to Prop (model_name, color, rgba, mass...)."""
    return Prop(name, **opts)


__all__ = ["PROPS", "TASK_PROPS", "DISTRACTORS", "FRICTION", "SOLREF", "NOMINAL_TEXTURES", "HELDOUT_TEXTURES", "Prop",
           "PropSpec", "make_prop", "prop_spec", "prop_doc", "texture_path", "add_texture", "add_texture_material"]
