"""The config of the scene sampler (:class:`SceneSamplerConfig`, the ``scene:`` section) and the
sampler's view of the rig (:class:`SceneRig`).

Plain typed data, importable without the sampler's implementation (trimesh, colour-science): the
names of shapes, layouts, families, ambient setups, textures and illuminants are checked against
their registries when a config is validated. The scene is rendered, so every field acts at
render time.

The sampler needs a few facts of the rig (the baseline and the cameras' field of view, to keep
objects inside both views; the projector's position, power, field and mean emitted light (not its mean drive) and the
camera's QE, to set the ambient level as a ratio to the projector). They come from the rig, never
from the user's ``scene:`` section: :class:`SceneRig` is built from the rig and the pattern by the
wiring module (:mod:`synth.pipeline`), and a config that still sets one of them under ``scene:``
gets an error naming its home (:data:`RIG_VIEW_KEYS`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from synth.config_base import RegistryName, StrictModel

__all__ = ["RIG_VIEW_KEYS", "SceneRig", "SceneSamplerConfig", "projector_mean_emission"]

_OBJECT_KINDS_DEFAULT = ["box", "icosphere", "cylinder", "capsule", "torus", "blob", "superquadric"]
_FAMILIES_DEFAULT = {"primitive": 3.0, "blob": 1.0, "thin": 1.0, "container": 1.0, "box_stack": 1.0}

#: Keys the scene sampler once took in ``scene:`` that come from the rig now, and where they live.
RIG_VIEW_KEYS: dict[str, str] = {
    "baseline_m": "rig.baseline_m",
    "tan_half_fov_x": "rig.camera (width_px, focal_length_mm, pixel_pitch_um)",
    "tan_half_fov_y": "rig.camera (height_px, focal_length_mm, pixel_pitch_um)",
    "projector_power_w": "rig.projector.power_w",
    "projector_image_area_1m_m2": "rig.projector.throw_ratio / fov_x_deg and the pattern's size",
    "projector_centre_m": "rig.projector.x_offset_m / y_offset_m",
    "pattern_mean_drive": "the pattern (pattern.a, pattern.b, pattern.precompensate) and the projector response",
    "projector_mean_emission": "the pattern (pattern.a, pattern.b, pattern.precompensate), rig.projector.bit_depth "
                               "and the projector response",
    "camera_qe": "rig.camera_qe",
    "projector_spds": "rig.projector.spds",
}


@dataclass(frozen=True)
class SceneRig:
    """What the scene sampler knows of the rig: rig frame, metres.

    Attributes
    ----------
    baseline_m
        The right camera sits at ``(baseline_m, 0, 0)``.
    tan_half_fov_x, tan_half_fov_y
        Of the (identical, rectified) cameras.
    projector_centre_m, projector_power_w, projector_image_area_1m_m2
        The projector's centre, the average radiant power of each primary at full drive (W) and
        the area its image covers on the plane 1 m in front of it (m²).
    projector_mean_emission
        The mean light each primary emits over the pattern, relative to its full white (0..1):
        the mean of the emitted image the projector pass renders (the displayed drive through the
        response curve, black level included; :func:`projector_mean_emission`), not the mean
        drive: under γ 2.2 a drive of mean 0.5 emits 0.36 of full white on average.
    camera_qe, projector_spds
        The ``spectra/`` tables of the cameras' QE and of the projector's primaries.
    projector_image_centre_tan
        (x/z, y/z) of the ray through the projected image's centre ((0, 0) on the lens axis; a
        lens offset moves it): the ambient ratio's reference point lies on it.
    """

    baseline_m: float
    tan_half_fov_x: float
    tan_half_fov_y: float
    projector_centre_m: tuple[float, float, float]
    projector_power_w: tuple[float, float, float]
    projector_image_area_1m_m2: float
    projector_mean_emission: tuple[float, float, float]
    camera_qe: str
    projector_spds: str
    projector_image_centre_tan: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_rig(cls, rig: Any, projector_mean_emission: tuple[float, float, float], camera_qe: str,
                 projector_spds: str) -> SceneRig:
        """The view of a built :class:`synth.rig.geometry.StereoRig`."""
        left = rig.left
        return cls(
            baseline_m=rig.baseline_m,
            tan_half_fov_x=0.5 * left.width_px / left.fx_px,
            tan_half_fov_y=0.5 * left.height_px / left.fy_px,
            projector_centre_m=tuple(rig.projector.centre_m),
            projector_power_w=tuple(rig.projector.power_w),
            projector_image_area_1m_m2=rig.projector.image_plane_area_m2,
            projector_mean_emission=tuple(float(x) for x in projector_mean_emission),
            camera_qe=camera_qe,
            projector_spds=projector_spds,
            projector_image_centre_tan=tuple(float(x) for x in rig.projector.image_centre_tan()),
        )

    @classmethod
    @functools.cache
    def default(cls) -> SceneRig:
        """The view of the built-in default rig and pattern (what ``synth generate`` without a
        config samples with)."""
        from synth.rig.config import PatternConfig, RigConfig
        from synth.rig.geometry import build_rig
        from synth.rig.pattern import make_pattern
        from synth.rig.projector import displayed_emission

        rig_cfg, pat_cfg = RigConfig(), PatternConfig()
        pattern = make_pattern(pat_cfg, rig_cfg.projector.response)
        rig = build_rig(rig_cfg, pat_cfg.width_px, pat_cfg.height_px)
        emitted = displayed_emission(pattern.rgb, rig_cfg.projector)
        mean = projector_mean_emission(emitted, rig.projector.centre_relative_illumination())
        return cls.from_rig(rig, mean, rig_cfg.camera_qe, rig_cfg.projector.spds)


def projector_mean_emission(emitted: Any, relative_illumination: float = 1.0) -> tuple[float, float, float]:
    """The mean of the emitted image ``[H, W, 3]`` per primary, summed in float64 (the light the
    projector pass carries, whatever its response model, precompensation and bit depth), times
    the lens's fall-off towards the ratio's reference point (the image centre)."""
    import numpy as np

    m = np.asarray(emitted, dtype=np.float64).reshape(-1, 3).mean(axis=0) * float(relative_illumination)
    return (float(m[0]), float(m[1]), float(m[2]))


def _range_field(default: tuple[float, float], doc: str) -> Any:
    return Field(default, description=doc)


class SceneSamplerConfig(StrictModel):
    """Options of :func:`sample_scene`. Lengths in metres, rig frame (y down, z forward)."""

    min_objects: int = Field(3, ge=0, le=64, description="fewest objects per scene")
    max_objects: int = Field(8, ge=0, le=64, description="most objects per scene")
    z_range_m: tuple[float, float] = _range_field(
        (0.5, 1.5), "every vertex of every object lies at a depth z in this range"
    )
    wall_z_m: tuple[float, float] = _range_field(
        (1.55, 1.8), "depth range of the back wall (must lie behind z_range_m)"
    )
    support: Literal["floor", "table", "none"] = Field(
        "floor", description="horizontal plane below the cameras' axis that objects may rest on"
    )
    floor_y_m: tuple[float, float] = _range_field(
        (0.28, 0.4), "height range of the floor plane below the optical axis (y > 0 is down)"
    )
    table_y_m: tuple[float, float] = _range_field(
        (0.15, 0.25), "height range of the table top below the optical axis"
    )
    table_width_m: tuple[float, float] = _range_field((1.0, 1.6), "table width range (along x)")
    table_near_z_m: tuple[float, float] = _range_field(
        (0.55, 0.8), "depth range of the table's front edge (it reaches back to the wall)"
    )
    p_rest_on_support: float = Field(
        0.6, ge=0.0, le=1.0, description="probability that an object rests on the support"
    )
    object_size_m: tuple[float, float] = _range_field(
        (0.06, 0.25), "range of an object's characteristic size (about its largest extent)"
    )
    object_kinds: list[str] = Field(
        default_factory=lambda: list(_OBJECT_KINDS_DEFAULT),
        description="shape kinds to draw objects from (uniformly)",
    )
    p_roughplastic: float = Field(0.35, ge=0.0, le=1.0, description="P(rough plastic) per object")
    alpha_range: tuple[float, float] = _range_field((0.05, 0.35), "rough-plastic GGX roughness")
    p_colorchecker: float = Field(
        0.5, ge=0.0, le=1.0, description="P(ColorChecker reflectance), else a smooth random one"
    )
    colorchecker_chart: Literal["BabelColor Average", "ColorChecker N Ohta"] = "BabelColor Average"
    ambient_illuminants: list[str] = Field(
        default_factory=lambda: ["D65", "D50", "A", "FL2", "FL11", "LED-B3"],
        description="colour-science illuminants the ambient light is drawn from",
    )
    ambient_radiance_range_w_m2_sr_nm: tuple[float, float] = _range_field(
        (2e-5, 2e-4),
        "ambient radiance at 560 nm (log-uniform); 1.3e-3 ~ 300 lux D65 on a horizontal surface. "
        "The default keeps the ambient at roughly 3-30 % of the projector's irradiance on the "
        "back wall, as in a dimmed lab; raise it to study ambient robustness",
    )
    frustum_margin: float = Field(
        0.08, ge=0.0, lt=1.0, description="objects stay inside (1 - margin) of the half-FOVs"
    )
    background_overscan: float = Field(
        1.3, ge=1.0, description="wall/floor size relative to what just fills the views"
    )
    max_tries_per_object: int = Field(200, ge=1, description="placement attempts per object")
    # ---- layouts, families, clutter (issue 4)
    layout: RegistryName("synth.scene.layouts:LAYOUTS") = Field("room", description="a key of synth.scene.layouts.LAYOUTS: room (wall + support), table, bin")
    object_families: dict[str, float] = Field(
        default_factory=lambda: dict(_FAMILIES_DEFAULT),
        description="object family -> relative weight (keys of synth.scene.families.OBJECT_FAMILIES)",
    )
    family_params: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="per-family parameters (e.g. mesh_folder: {folder: ...})"
    )
    max_overlap: float = Field(
        0.0, ge=0.0, le=0.9, description="clutter: objects' bounding spheres may interpenetrate by this "
        "fraction of the sum of their radii (0 = disjoint; meshes may then intersect)",
    )
    bin_bottom_z_m: tuple[float, float] = _range_field((1.2, 1.4), "bin layout: depth of the bin's inner bottom")
    bin_size_m: tuple[float, float] = _range_field((0.4, 0.55), "bin layout: bin width range (height = 0.75 width)")
    bin_depth_m: tuple[float, float] = _range_field((0.2, 0.3), "bin layout: bin wall depth (along z)")
    # ---- materials
    p_munsell: float = Field(0.5, ge=0.0, le=1.0, description="P(Munsell) when not ColorChecker, else smooth random")
    p_dark: float = Field(0.1, ge=0.0, le=1.0, description="P(dark albedo, max reflectance < 0.05)")
    p_bright: float = Field(0.1, ge=0.0, le=1.0, description="P(bright albedo, max reflectance 0.9-0.95)")
    p_conductor: float = Field(0.12, ge=0.0, le=1.0, description="P(metal) per object")
    p_specular_given_conductor: float = Field(0.25, ge=0.0, le=1.0, description="P(smooth mirror-like metal | metal)")
    conductor_materials: list[str] = Field(
        default_factory=lambda: ["Al", "Au", "Cu", "Ag", "Cr"], description="measured metals (Mitsuba IOR data)"
    )
    conductor_alpha_range: tuple[float, float] = _range_field((0.02, 0.4), "rough-conductor GGX roughness")
    p_texture: float = Field(0.25, ge=0.0, le=1.0, description="P(procedural two-reflectance texture)")
    texture_kinds: list[str] = Field(
        default_factory=lambda: ["checker", "stripes", "text", "noise"], description="keys of synth.scene.textures.TEXTURE_MASKS"
    )
    texture_period_m: tuple[float, float] = _range_field((0.01, 0.1), "texture tile size (log-uniform)")
    # ---- ambient light
    ambient_ratio_range: tuple[float, float] | None = Field(
        (0.02, 0.5), description="ambient/projector ratio of the camera's response (QE-weighted, summed over the "
        "channels) on a white surface at the reference point (log-uniform; definition in synth.scene.lights): "
        "0.02 a dim lab, 0.3-0.5 a bright office, > 1 daylight from a window (the default stops at 0.5: brighter "
        "ambient light needs more render.ambient_spp to keep its Monte Carlo noise below the sensor's, see the "
        "README's noise budget); None: use ambient_radiance_range_w_m2_sr_nm for a constant environment",
    )
    ambient_reference_z_m: float = Field(1.0, gt=0.0, description="depth of the ratio's reference point on the projector axis")
    ambient_setups: dict[str, float] = Field(
        default_factory=lambda: {"constant": 2.0, "window": 1.0, "area": 1.0, "spot": 1.0},
        description="ambient setup -> weight (keys of synth.scene.lights.AMBIENT_SETUPS)",
    )

    @field_validator("object_families", "ambient_setups", "family_params", mode="after")
    @classmethod
    def _canonical_order(cls, v: dict, info) -> dict:
        """A mapping means the same whatever its key order (YAML, ``--set`` and a re-read config
        may order it differently), so the weighted draws see it in one canonical order: that of
        the registry (:data:`OBJECT_FAMILIES`, :data:`AMBIENT_SETUPS`; the order of the built-in
        defaults, so their scenes are those of earlier versions), names it does not hold after
        them by name (the range check rejects those). The same config and seed give the same scene."""
        from synth.scene.families import OBJECT_FAMILIES
        from synth.scene.lights import AMBIENT_SETUPS

        reg = AMBIENT_SETUPS if info.field_name == "ambient_setups" else OBJECT_FAMILIES
        rank = {name: i for i, name in enumerate(reg)}
        return dict(sorted(v.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))

    @model_validator(mode="after")
    def _check_ranges(self) -> SceneSamplerConfig:
        from synth.rig import spectra
        from synth.scene.families import OBJECT_FAMILIES, family_params
        from synth.scene.lights import AMBIENT_SETUPS
        from synth.scene.meshes import CLOSED_SHAPE_KINDS, SHAPE_BUILDERS
        from synth.scene.spec import CONDUCTOR_MATERIALS
        from synth.scene.textures import TEXTURE_MASKS

        for key in (
            "z_range_m",
            "wall_z_m",
            "floor_y_m",
            "table_y_m",
            "table_width_m",
            "table_near_z_m",
            "object_size_m",
            "alpha_range",
            "ambient_radiance_range_w_m2_sr_nm",
            "bin_bottom_z_m",
            "bin_size_m",
            "bin_depth_m",
            "conductor_alpha_range",
            "texture_period_m",
        ):
            lo, hi = getattr(self, key)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{key}: need finite lo <= hi, got ({lo}, {hi})")
        if self.min_objects > self.max_objects:
            raise ValueError(
                f"min_objects ({self.min_objects}) must not exceed max_objects ({self.max_objects})"
            )
        if self.z_range_m[0] <= 0:
            raise ValueError(
                f"z_range_m: must be in front of the cameras (> 0), got {self.z_range_m}"
            )
        if self.wall_z_m[0] <= self.z_range_m[1]:
            raise ValueError(
                f"wall_z_m: the wall {self.wall_z_m} must lie behind the objects' z_range_m "
                f"{self.z_range_m}"
            )
        if self.object_size_m[0] <= 0:
            raise ValueError(f"object_size_m: sizes must be > 0, got {self.object_size_m}")
        for key in ("floor_y_m", "table_y_m"):
            if getattr(self, key)[0] <= 0:
                raise ValueError(f"{key}: the support must be below the optical axis (y > 0)")
        if not (0 < self.alpha_range[0] and self.alpha_range[1] <= 1):
            raise ValueError(f"alpha_range: must lie in (0, 1], got {self.alpha_range}")
        if self.ambient_radiance_range_w_m2_sr_nm[0] <= 0:
            raise ValueError("ambient_radiance_range_w_m2_sr_nm: must be > 0 (log-uniform)")
        if not self.object_kinds:
            raise ValueError("object_kinds: must not be empty")
        for i, k in enumerate(self.object_kinds):
            SHAPE_BUILDERS.get_method(k, key=f"object_kinds.{i}")
            if k not in CLOSED_SHAPE_KINDS:
                raise ValueError(f"object_kinds.{i}: {k!r} is not a closed solid")
        if not self.ambient_illuminants:
            raise ValueError("ambient_illuminants: must not be empty")
        for name in self.ambient_illuminants:
            spectra.illuminant_sd(name)
        for key, weights, reg in (("object_families", self.object_families, OBJECT_FAMILIES),
                                  ("ambient_setups", self.ambient_setups, AMBIENT_SETUPS)):
            if (not weights or not all(math.isfinite(w) and w >= 0 for w in weights.values())
                    or not 0 < sum(weights.values()) < math.inf):
                raise ValueError(f"{key}: need finite non-negative weights with a positive sum, got {weights}")
            for name in weights:
                reg.get_method(name, key=key)
        for name, data in self.family_params.items():
            family_params(name, data)
        for i, m in enumerate(self.conductor_materials):
            if m not in CONDUCTOR_MATERIALS:
                raise ValueError(f"conductor_materials.{i}: unknown metal {m!r}; choose from {list(CONDUCTOR_MATERIALS)}")
        if not self.conductor_materials:
            raise ValueError("conductor_materials: must not be empty")
        for i, k in enumerate(self.texture_kinds):
            TEXTURE_MASKS.get_method(k, key=f"texture_kinds.{i}")
        if self.texture_period_m[0] <= 0:
            raise ValueError(f"texture_period_m: must be > 0, got {self.texture_period_m}")
        if self.ambient_ratio_range is not None:
            lo, hi = self.ambient_ratio_range
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"ambient_ratio_range: need finite 0 < lo <= hi, got {self.ambient_ratio_range}")
        if self.bin_depth_m[0] <= 0 or self.bin_size_m[0] <= 0:
            raise ValueError("bin_size_m, bin_depth_m: must be > 0")
        return self
