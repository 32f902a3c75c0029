"""Object families: registered samplers that draw a shape kind and its parameters.

Each family (:data:`OBJECT_FAMILIES`) has its own parameter model (validated from the sampler
config's ``family_params[name]``) and a function ``(params, size_m, rng) -> (kind, params)``
returning a closed-solid shape kind of :mod:`synth.scene.meshes` with parameters whose largest extent
is about ``size_m``:

* ``primitive``: box, icosphere, cylinder, capsule, torus, superquadric (``kinds``);
* ``blob``: noise-displaced spheres ("monster-like" organic shapes);
* ``thin``: rods, wires, single leaves and plant-like clusters (stem + leaves);
* ``container``: cups and buckets (concave, self-occluding, open towards the cameras or turned);
* ``box_stack``: stacked boxes (planar faces, sharp edges);
* ``mesh_folder``: OBJ/PLY/STL/GLB files from a user folder, scaled to ``size_m``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError

from synth.config_base import StrictModel, validation_error_to_config_error
from synth.errors import ConfigError
from synth.scene.meshes import MESH_FILE_SUFFIXES, SHAPE_BUILDERS
from synth.registry import Registry

__all__ = ["ObjectFamily", "OBJECT_FAMILIES", "family_params", "sample_family_shape"]


@dataclass(frozen=True)
class ObjectFamily:
    params_model: type[StrictModel]
    sample: Callable[[Any, float, np.random.Generator, list[str]], tuple[str, dict[str, Any]]]
    doc: str = ""


#: family name -> :class:`ObjectFamily`
OBJECT_FAMILIES: Registry[ObjectFamily] = Registry("object family")


def _r6(x: float) -> float:
    return round(float(x), 6)


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1))


class PrimitiveParams(StrictModel):
    superquadric_exponent_range: tuple[float, float] = Field((0.2, 1.8), description="e1, e2 range")


def _primitive(p: PrimitiveParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    u = rng.uniform
    kind = kinds[int(rng.integers(0, len(kinds)))]
    if kind == "box":
        return kind, {"extents_m": [_r6(size_m * u(0.35, 1.0)) for _ in range(3)]}
    if kind == "icosphere":
        return kind, {"radius_m": _r6(0.5 * size_m), "subdivisions": 3}
    if kind == "cylinder":
        return kind, {"radius_m": _r6(size_m * u(0.2, 0.5)), "height_m": _r6(size_m * u(0.4, 1.0))}
    if kind == "capsule":
        radius = size_m * u(0.15, 0.3)
        return kind, {"radius_m": _r6(radius), "height_m": _r6(max(size_m - 2 * radius, 0.2 * size_m))}
    if kind == "torus":
        major = size_m * u(0.3, 0.38)
        return kind, {"major_radius_m": _r6(major), "minor_radius_m": _r6(major * u(0.2, 0.45))}
    if kind == "blob":
        return _blob(BlobParams(amplitude_range=(0.1, 0.35), frequency_range=(1.0, 3.0), modes=8), size_m, rng, kinds)
    if kind == "superquadric":
        lo, hi = p.superquadric_exponent_range
        return kind, {"extents_m": [_r6(0.5 * size_m * u(0.5, 1.0)) for _ in range(3)],
                      "e1": _r6(u(lo, hi)), "e2": _r6(u(lo, hi)), "rings": 24, "sections": 32}
    raise ConfigError(f"object_kinds: the primitive family has no parameter sampler for {kind!r}")


class BlobParams(StrictModel):
    amplitude_range: tuple[float, float] = Field((0.2, 0.6), description="relative radial displacement")
    frequency_range: tuple[float, float] = Field((1.5, 4.0), description="undulations across the diameter")
    modes: int = Field(12, ge=1, le=64, description="noise modes")


def _blob(p: BlobParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    amp = rng.uniform(*p.amplitude_range)
    return "blob", {
        "radius_m": _r6(0.5 * size_m / (1 + amp)),
        "amplitude": _r6(amp),
        "frequency": _r6(rng.uniform(*p.frequency_range)),
        "seed": _seed(rng),
        "subdivisions": 4,
        "modes": p.modes,
    }


class ThinParams(StrictModel):
    weights: dict[str, float] = Field(
        default_factory=lambda: {"rod": 1.0, "wire": 1.0, "leaf": 1.0, "plant": 1.5},
        description="relative weights of rod, wire, leaf, plant",
    )
    radius_m: tuple[float, float] = Field((0.002, 0.008), description="rod/wire radius range")


def _pick(weights: dict[str, float], rng: np.random.Generator) -> str:
    names = sorted(weights)
    w = np.array([weights[n] for n in names], float)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def _thin(p: ThinParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    what = _pick(p.weights, rng)
    r = _r6(rng.uniform(*p.radius_m))
    if what == "rod":
        return "cylinder", {"radius_m": r, "height_m": _r6(size_m), "sections": 16}
    if what == "wire":
        return "wire", {"length_m": _r6(size_m), "radius_m": r, "bend": _r6(rng.uniform(0.05, 0.25)), "seed": _seed(rng)}
    if what == "leaf":
        return "leaf", {"length_m": _r6(size_m), "width_m": _r6(size_m * rng.uniform(0.25, 0.5)),
                        "thickness_m": 0.002, "curl": _r6(rng.uniform(0.0, 0.3))}
    return "plant", {"height_m": _r6(size_m), "stem_radius_m": r, "leaves": int(rng.integers(3, 9)),
                     "leaf_length_m": _r6(size_m * rng.uniform(0.25, 0.4)),
                     "leaf_width_m": _r6(size_m * rng.uniform(0.08, 0.15)), "seed": _seed(rng)}


class ContainerParams(StrictModel):
    taper_range: tuple[float, float] = Field((0.6, 1.0), description="bottom / rim radius")
    wall_m: tuple[float, float] = Field((0.002, 0.006), description="wall thickness range")


def _container(p: ContainerParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    h = size_m * rng.uniform(0.5, 1.0)
    radius = 0.5 * size_m * rng.uniform(0.5, 1.0)
    wall = min(rng.uniform(*p.wall_m), 0.2 * radius * p.taper_range[0], 0.2 * h)
    return "container", {"radius_m": _r6(radius), "height_m": _r6(h), "taper": _r6(rng.uniform(*p.taper_range)),
                         "wall_m": _r6(wall), "sections": 48}


class BoxStackParams(StrictModel):
    count_range: tuple[int, int] = Field((2, 4), description="boxes per stack")


def _box_stack(p: BoxStackParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    n = int(rng.integers(p.count_range[0], p.count_range[1] + 1))
    return "box_stack", {"size_m": _r6(0.8 * size_m), "count": n, "seed": _seed(rng)}


class MeshFolderParams(StrictModel):
    folder: str = Field("", description="folder with OBJ/PLY/STL/GLB files (searched recursively)")
    suffixes: list[str] = Field(default_factory=lambda: list(MESH_FILE_SUFFIXES), description="file suffixes")


def mesh_folder_files(p: MeshFolderParams) -> list[str]:
    """Sorted mesh files of the folder (deterministic order)."""
    d = Path(p.folder).expanduser()
    if not p.folder or not d.is_dir():
        raise ConfigError(f"family_params.mesh_folder.folder: {p.folder!r} is not a folder")
    files = sorted(str(f) for f in d.rglob("*") if f.is_file() and f.suffix.lower() in p.suffixes)
    if not files:
        raise ConfigError(f"family_params.mesh_folder.folder: no {p.suffixes} files in {p.folder!r}")
    return files


def _mesh_folder(p: MeshFolderParams, size_m: float, rng: np.random.Generator, kinds: list[str]):
    files = mesh_folder_files(p)
    return "mesh_file", {"path": files[int(rng.integers(0, len(files)))], "size_m": _r6(size_m)}


OBJECT_FAMILIES.add("primitive", ObjectFamily(PrimitiveParams, _primitive, "box, sphere, cylinder, capsule, torus, superquadric"))
OBJECT_FAMILIES.add("blob", ObjectFamily(BlobParams, _blob, "noise-displaced organic blobs"))
OBJECT_FAMILIES.add("thin", ObjectFamily(ThinParams, _thin, "rods, wires, leaves, plant clusters"))
OBJECT_FAMILIES.add("container", ObjectFamily(ContainerParams, _container, "cups and buckets"))
OBJECT_FAMILIES.add("box_stack", ObjectFamily(BoxStackParams, _box_stack, "stacked boxes"))
OBJECT_FAMILIES.add("mesh_folder", ObjectFamily(MeshFolderParams, _mesh_folder, "user mesh files"))


def family_params(name: str, data: dict[str, Any] | None, key: str = "family_params") -> StrictModel:
    """Validate one family's parameters (``ConfigError`` naming ``key.name.field``)."""
    fam = OBJECT_FAMILIES.get_method(name, key=key)
    try:
        return fam.params_model.model_validate(data or {})
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, fam.params_model, "", prefix=(key, name)) from None


def sample_family_shape(name: str, params: StrictModel, size_m: float, rng: np.random.Generator,
                        kinds: list[str]) -> tuple[str, dict[str, Any]]:
    kind, shape_params = OBJECT_FAMILIES.get_method(name).sample(params, size_m, rng, kinds)
    SHAPE_BUILDERS.get_method(kind)
    return kind, shape_params
