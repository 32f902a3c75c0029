"""Scene layouts: background, support and clutter placement (registry :data:`LAYOUTS`).

* ``room``: a back wall facing the cameras and, per ``cfg.support``, a floor or a table top
  (the original sampler); objects rest on the support (gravity +y, "down") or float.
* ``table``: the back wall and a table top; objects rest on the table with ``p_rest_on_support``.
* ``bin``: bin picking seen from above: the cameras look into an open box (``open_box``, opening
  towards the rig, inner bottom at ``bin_bottom_z_m``), gravity along +z; objects lie on the
  bin bottom or float inside the walls, with ``max_overlap`` controlling the clutter.

Every object vertex lies at a depth in ``cfg.z_range_m`` (the rig's working range, 0.5..1.5 m by
default) and inside both cameras' frusta shrunk by ``frustum_margin``. Objects' bounding spheres
interpenetrate by at most ``max_overlap`` of the sum of their radii (0: disjoint).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from synth.rig import spectra
from synth.errors import ConfigError
from synth.scene.families import family_params, sample_family_shape
from synth.scene.lights import (
    AMBIENT_SETUPS,
    camera_response_weights,
    levels_for_ratio,
    light_irradiance_factor,
    projector_irradiance_w_m2,
)
from synth.scene.config import SceneRig
from synth.scene.materials import SamplerConfig, sample_material
from synth.scene.meshes import build_local_mesh
from synth.registry import Registry
from synth.scene.spec import AmbientSpec, SceneSpec, ShapeSpec

__all__ = ["LAYOUTS", "Support", "sample_layout_scene", "sample_ambient"]

FloatArray = np.ndarray


@dataclass
class Support:
    """A plane objects may rest on: ``axis`` (1: y, gravity +y; 2: z, gravity +z) at ``level``;
    resting objects' extents must lie in [lo, hi] on the other axes. ``contain_lo/hi``: a box
    every object's vertices must lie in (the bin's inside), ``None`` = no such box."""

    axis: int
    level: float
    lo: FloatArray
    hi: FloatArray
    contain_lo: FloatArray | None = None
    contain_hi: FloatArray | None = None


@dataclass
class LayoutResult:
    shapes: list[ShapeSpec] = field(default_factory=list)
    support: Support | None = None


LayoutFn = Callable[[SamplerConfig, SceneRig, np.random.Generator], LayoutResult]
#: layout -> ``fn(cfg, rig, rng) -> LayoutResult`` (background shapes and support)
LAYOUTS: Registry[LayoutFn] = Registry("layout")


def _matrix(r: FloatArray, t) -> list[list[float]]:
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return [[float(x) for x in row] for row in m]


def _random_rotation(rng: np.random.Generator) -> FloatArray:
    """Uniformly random rotation matrix (normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _upright_rotation(rng: np.random.Generator, axis: int) -> FloatArray:
    """A turn about the gravity axis; for gravity +z the local up (-y) first goes to -z."""
    t = rng.uniform(0.0, 2.0 * math.pi)
    c, s = math.cos(t), math.sin(t)
    if axis == 1:
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    r0 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # local y -> world z
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ r0


def _background_size(cfg: SamplerConfig, rig: SceneRig, z_m: float) -> tuple[float, float]:
    w = cfg.background_overscan * (2 * z_m * rig.tan_half_fov_x + rig.baseline_m)
    h = cfg.background_overscan * 2 * z_m * rig.tan_half_fov_y
    return w, h


# Floor/table: rectangle rotated -90 deg about x: local -z (front) -> world -y (up), local y -> -z
_R_FLOOR = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _background_material(cfg, rng):
    return sample_material(cfg, rng, allow_glossy=False, mapping="planar")


def _wall(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator) -> tuple[ShapeSpec, float, float]:
    wall_z = float(rng.uniform(*cfg.wall_z_m))
    ww, wh = _background_size(cfg, rig, wall_z)
    s = ShapeSpec(name="wall", kind="rectangle", params={"width_m": round(ww, 6), "height_m": round(wh, 6)},
                  to_world=_matrix(np.eye(3), [0.5 * rig.baseline_m, 0.0, wall_z]),
                  material=_background_material(cfg, rng), role="background")
    return s, wall_z, ww


def _room_like(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator, support_kind: str) -> LayoutResult:
    wall, wall_z, ww = _wall(cfg, rig, rng)
    out = LayoutResult([wall])
    if support_kind == "none":
        return out
    if support_kind == "floor":
        y = float(rng.uniform(*cfg.floor_y_m))
        z_near, width, name = 0.5 * cfg.z_range_m[0], ww, "floor"
    else:
        y = float(rng.uniform(*cfg.table_y_m))
        z_near = float(rng.uniform(*cfg.table_near_z_m))
        width, name = float(rng.uniform(*cfg.table_width_m)), "table"
    depth = wall_z - z_near
    cx = 0.5 * rig.baseline_m
    out.shapes.append(ShapeSpec(name=name, kind="rectangle", params={"width_m": round(width, 6), "height_m": round(depth, 6)},
                                to_world=_matrix(_R_FLOOR, [cx, y, z_near + 0.5 * depth]),
                                material=_background_material(cfg, rng), role="background"))
    out.support = Support(1, y, np.array([cx - 0.5 * width, -np.inf, z_near]), np.array([cx + 0.5 * width, np.inf, wall_z]))
    return out


@LAYOUTS.register("room")
def _room(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator) -> LayoutResult:
    """Back wall plus the support of ``cfg.support`` (floor, table or none)."""
    return _room_like(cfg, rig, rng, cfg.support)


@LAYOUTS.register("table")
def _table(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator) -> LayoutResult:
    """Back wall plus a table top (whatever ``cfg.support`` says)."""
    return _room_like(cfg, rig, rng, "table")


@LAYOUTS.register("bin")
def _bin(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator) -> LayoutResult:
    """Back wall (the floor under the bin, seen from above) plus an open box facing the rig."""
    wall, wall_z, _ = _wall(cfg, rig, rng)
    t = 0.01
    r6 = lambda x: round(float(x), 6)  # noqa: E731 - compact YAML; geometry uses the rounded values
    bottom = r6(rng.uniform(*cfg.bin_bottom_z_m))  # inner bottom
    w = r6(rng.uniform(*cfg.bin_size_m))
    h = r6(0.75 * w)
    d = r6(min(float(rng.uniform(*cfg.bin_depth_m)), bottom + t - cfg.z_range_m[0]))  # rim in the working range
    cx = 0.5 * rig.baseline_m
    zc = bottom + t - 0.5 * d
    if bottom + t >= wall_z:
        raise ConfigError(f"bin_bottom_z_m {cfg.bin_bottom_z_m} must lie in front of the wall wall_z_m {cfg.wall_z_m}")
    mat = sample_material(cfg, rng, allow_glossy=True, mapping="box")
    box = ShapeSpec(name="bin", kind="open_box", params={"extents_m": [w, h, d], "wall_m": t},
                    to_world=_matrix(np.eye(3), [cx, 0.0, zc]), material=mat, role="background")
    lo = np.array([cx - 0.5 * w + t, -0.5 * h + t, bottom - d + t])
    hi = np.array([cx + 0.5 * w - t, 0.5 * h - t, bottom])
    return LayoutResult([wall, box], Support(2, bottom, lo, hi, lo, hi))


def _pick_weighted(weights: dict[str, float], rng: np.random.Generator) -> str:
    names = list(weights)
    w = np.array([weights[n] for n in names], float)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def _place_objects(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator, support: Support | None, seed: int
                   ) -> list[ShapeSpec]:
    tx = rig.tan_half_fov_x * (1.0 - cfg.frustum_margin)
    ty = rig.tan_half_fov_y * (1.0 - cfg.frustum_margin)
    b = rig.baseline_m
    z0, z1 = cfg.z_range_m
    fam_params = {n: family_params(n, cfg.family_params.get(n)) for n in cfg.object_families}
    n_objects = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
    placed: list[tuple[FloatArray, float]] = []
    shapes: list[ShapeSpec] = []
    keep = 1.0 - cfg.max_overlap
    for i in range(n_objects):
        for _ in range(cfg.max_tries_per_object):
            family = _pick_weighted(cfg.object_families, rng)
            size = float(rng.uniform(*cfg.object_size_m))
            kind, params = sample_family_shape(family, fam_params[family], size, rng, cfg.object_kinds)
            rest = support is not None and rng.uniform() < cfg.p_rest_on_support
            rot = _upright_rotation(rng, support.axis) if rest else _random_rotation(rng)
            v = np.asarray(build_local_mesh(kind, params).vertices) @ rot.T
            lo, hi = v.min(axis=0), v.max(axis=0)
            c_lo, c_hi = np.array([-np.inf] * 3), np.array([np.inf] * 3)
            c_lo[2], c_hi[2] = z0 - lo[2], z1 - hi[2]
            if support is not None and support.axis == 2:
                c_hi[2] = min(c_hi[2], support.level - hi[2])
            if support is not None and support.contain_lo is not None:
                c_lo = np.maximum(c_lo, support.contain_lo - lo)
                c_hi = np.minimum(c_hi, support.contain_hi - hi)
            if c_lo[2] > c_hi[2]:
                continue
            zc = support.level - hi[2] if rest and support.axis == 2 else float(rng.uniform(c_lo[2], c_hi[2]))
            if not c_lo[2] - 1e-12 <= zc <= c_hi[2] + 1e-12:
                continue
            zn = zc + lo[2]  # nearest depth: the frustum is narrowest there (conservative)
            # x: left camera x <= tx z, right camera x >= b - tx z ; y: |y| <= ty z
            c_lo[0], c_hi[0] = max(c_lo[0], b - tx * zn - lo[0]), min(c_hi[0], tx * zn - hi[0])
            c_lo[1], c_hi[1] = max(c_lo[1], -ty * zn - lo[1]), min(c_hi[1], ty * zn - hi[1])
            if support is not None and support.axis == 1:
                c_hi[1] = min(c_hi[1], support.level - hi[1])  # not below the support
            if c_lo[0] > c_hi[0] or c_lo[1] > c_hi[1]:
                continue
            xc = float(rng.uniform(c_lo[0], c_hi[0]))
            if rest and support.axis == 1:
                yc = support.level - hi[1]
                if not (c_lo[1] <= yc <= c_hi[1] and support.lo[0] <= xc + lo[0] and xc + hi[0] <= support.hi[0]
                        and support.lo[2] <= zc + lo[2] and zc + hi[2] <= support.hi[2]):
                    continue
            else:
                yc = float(rng.uniform(c_lo[1], c_hi[1]))
            centre = np.array([xc, yc, zc])
            radius = float(np.max(np.linalg.norm(v, axis=1)))
            if any(np.linalg.norm(centre - c) < keep * (radius + r) for c, r in placed):
                continue
            placed.append((centre, radius))
            shapes.append(ShapeSpec(name=f"object_{i:02d}", kind=kind, params=params, to_world=_matrix(rot, centre),
                                    material=sample_material(cfg, rng, mapping="spherical" if kind in ("icosphere", "blob") else "box"),
                                    role="object"))
            break
    if len(placed) < cfg.min_objects:
        raise ConfigError(
            f"sample_scene(seed={seed}): placed only {len(placed)} objects, fewer than "
            f"min_objects={cfg.min_objects}; widen z_range_m or shrink object_size_m"
        )
    return shapes


def reference_point(cfg: SamplerConfig, rig: SceneRig) -> np.ndarray:
    """The ambient ratio's reference point: on the ray through the projected image's centre (the
    projector axis without a lens offset) at depth ``ambient_reference_z_m``."""
    tx, ty = rig.projector_image_centre_tan
    z = cfg.ambient_reference_z_m
    return np.asarray(rig.projector_centre_m, float) + np.array([tx * z, ty * z, z])


def sample_ambient(cfg: SamplerConfig, rig: SceneRig, rng: np.random.Generator) -> AmbientSpec:
    """One illuminant, a constant environment and the sources of a drawn setup, with levels set
    so that the ambient/projector irradiance ratio at the reference point is drawn
    log-uniformly from ``ambient_ratio_range`` (definition: :mod:`synth.scene.lights`)."""
    illum = cfg.ambient_illuminants[int(rng.integers(0, len(cfg.ambient_illuminants)))]
    if cfg.ambient_ratio_range is None:
        lo_r, hi_r = cfg.ambient_radiance_range_w_m2_sr_nm
        radiance = float(math.exp(rng.uniform(math.log(lo_r), math.log(hi_r))))
        return AmbientSpec(illuminant=illum, radiance_w_m2_sr_nm=round(radiance, 9))
    setup = _pick_weighted(cfg.ambient_setups, rng)
    ref = reference_point(cfg, rig)
    normal = np.array([0.0, 0.0, -1.0])
    lights = AMBIENT_SETUPS.get_method(setup)(rng, ref)
    lo, hi = cfg.ambient_ratio_range
    ratio = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    shares = [float(rng.uniform(0.3, 0.9)) / max(len(lights), 1) for _ in lights]
    factors = [light_irradiance_factor(li, ref, normal) for li in lights]
    env_sr = math.pi - sum(g for li, g in zip(lights, factors) if li.kind != "spot")
    resp = camera_response_weights(rig.camera_qe)
    wl = resp.wavelength_nm
    s = spectra.resample(*spectra.illuminant_sd(illum), wl)
    spd_table = spectra.projector_spds(rig.projector_spds)
    spd = spectra.resample(spd_table.wavelength_nm, spd_table.values, wl)  # [N, 3], each primary integrating to 1
    e_proj = projector_irradiance_w_m2(rig.projector_power_w, rig.projector_mean_emission, rig.projector_image_area_1m_m2,
                                       cfg.ambient_reference_z_m)
    # in camera-response terms: E_proj's response per W and the illuminant's response per unit level
    # each primary weighted by the light it emits on average (not its drive: under γ 2.2 the mean
    # drive 0.5 emits 0.36 of full white)
    p_k = np.asarray(rig.projector_power_w, dtype=np.float64) * np.asarray(rig.projector_mean_emission, dtype=np.float64)
    proj_resp_per_w = float(np.dot(p_k / p_k.sum(), np.trapezoid(spd * resp.per_nm[:, None], wl, axis=0))) if p_k.sum() > 0 else 1.0
    env, levels = levels_for_ratio(ratio, e_proj * proj_resp_per_w, float(np.trapezoid(s * resp.per_nm, wl)), env_sr,
                                   factors, shares)
    return AmbientSpec(illuminant=illum, radiance_w_m2_sr_nm=float(f"{env:.9g}"),
                       lights=[li.with_level(float(f"{x:.9g}")) for li, x in zip(lights, levels)],
                       ratio_to_projector=float(f"{ratio:.9g}"), reference_z_m=cfg.ambient_reference_z_m)


def sample_layout_scene(cfg: SamplerConfig, rig: SceneRig, seed: int) -> SceneSpec:
    """The body of :func:`synth.scene.sampler.sample_scene`."""
    rng = np.random.default_rng(seed)
    layout = LAYOUTS.get_method(cfg.layout, key="layout")(cfg, rig, rng)
    shapes = list(layout.shapes) + _place_objects(cfg, rig, rng, layout.support, seed)
    return SceneSpec(seed=int(seed), shapes=shapes, ambient=sample_ambient(cfg, rig, rng),
                     notes=f"sampled by synth.scene_spec.sample_scene(seed={seed}), layout {cfg.layout}")
