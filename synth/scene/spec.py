"""Scene specs: plain, seeded data describing geometry, materials and ambient light.

A :class:`SceneSpec` knows nothing of Mitsuba; :func:`synth.render.compile.compile_scene` turns
it into a ``mi.load_dict`` dictionary. Specs round-trip through YAML exactly (:func:`save_scene`,
:func:`load_scene`). This module holds the data and its YAML round trip only: the procedural
sampler that draws a spec from a seed is :mod:`synth.scene.sampler`, the analytic test scenes
are :mod:`synth.scene.analytic`. The registries that validate spec fields (shape kinds, texture
kinds, ambient light kinds) live below it, in :mod:`synth.scene.meshes`,
:mod:`synth.scene.textures` and :mod:`synth.scene.lights`.

World frame = rig frame: origin at the left camera centre, metres, OpenCV axes (x right towards
the right camera at ``(baseline_m, 0, 0)``, y DOWN, z forward along the optical axes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import (
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from synth.rig import spectra
from synth.scene.lights import AmbientLightSpec
from synth.config_base import RegistryName, StrictModel, validation_error_to_config_error
from synth.errors import ConfigError, InputFileError

__all__ = [
    "SCHEMA_VERSION",
    "SpectrumSpec",
    "TextureSpec",
    "MaterialSpec",
    "CONDUCTOR_MATERIALS",
    "ShapeSpec",
    "AmbientSpec",
    "SceneSpec",
    "scene_from_dict",
    "scene_to_yaml",
    "save_scene",
    "load_scene",
]

SCHEMA_VERSION = 1
FloatArray = npt.NDArray[np.float64]

#: Grid used to store sampled spectra compactly in YAML (nm).
SPEC_STORAGE_GRID_NM: tuple[float, ...] = tuple(float(x) for x in range(360, 831, 10))
_SPECTRUM_DECIMALS = 5


# --------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------


class SpectrumSpec(StrictModel):
    """A tabulated spectrum (piecewise linear, held constant beyond its ends)."""

    wavelength_nm: list[float] = Field(description="strictly increasing wavelengths, nm (>= 2)")
    value: list[float] = Field(description="values at wavelength_nm (unit set by the user)")

    @model_validator(mode="after")
    def _check(self) -> SpectrumSpec:
        wl, v = self.wavelength_nm, self.value
        if len(wl) < 2:
            raise ValueError(f"wavelength_nm needs at least 2 samples, got {len(wl)}")
        if len(v) != len(wl):
            raise ValueError(
                f"value has {len(v)} samples but wavelength_nm has {len(wl)}; they must match"
            )
        if not all(math.isfinite(x) for x in (*wl, *v)):
            raise ValueError("wavelength_nm and value must be finite")
        if any(b <= a for a, b in zip(wl, wl[1:])):
            raise ValueError("wavelength_nm must be strictly increasing")
        return self

    @classmethod
    def from_arrays(
        cls,
        wavelength_nm: npt.ArrayLike,
        value: npt.ArrayLike,
        grid_nm: Sequence[float] | None = SPEC_STORAGE_GRID_NM,
        decimals: int | None = _SPECTRUM_DECIMALS,
    ) -> SpectrumSpec:
        """Build from arrays, resampled to ``grid_nm`` (default: 10 nm, 360..830) and rounded to
        ``decimals`` so that the YAML stays compact; ``None`` keeps either as is."""
        wl = np.asarray(wavelength_nm, dtype=np.float64)
        v = np.asarray(value, dtype=np.float64)
        if grid_nm is not None:
            v = spectra.resample(wl, v, grid_nm)
            wl = np.asarray(grid_nm, dtype=np.float64)
        if decimals is not None:
            v = np.round(v, decimals)
        return cls(wavelength_nm=[float(x) for x in wl], value=[float(x) for x in v])

    @classmethod
    def flat(cls, value: float) -> SpectrumSpec:
        """A constant spectrum over Mitsuba's range 360..830 nm."""
        return cls(
            wavelength_nm=[spectra.WAVELENGTH_MIN_NM, spectra.WAVELENGTH_MAX_NM],
            value=[float(value), float(value)],
        )

    def to_grid(self, target_nm: npt.ArrayLike | None = None) -> FloatArray:
        """Values resampled to ``target_nm`` (default :data:`synth.rig.spectra.WAVELENGTH_GRID_NM`)."""
        t = spectra.WAVELENGTH_GRID_NM if target_nm is None else target_nm
        return spectra.resample(self.wavelength_nm, self.value, t)


def _unit_range(v: SpectrumSpec, key: str = "reflectance") -> SpectrumSpec:
    bad = [x for x in v.value if not 0.0 <= x <= 1.0]
    if bad:
        raise ValueError(f"{key} values must lie in [0, 1], got e.g. {bad[0]!r}")
    return v


#: Mitsuba's measured complex IORs (``data/ior/*.spd``, Palik et al. via Mitsuba) accepted as
#: ``MaterialSpec.conductor``; ``"none"`` is Mitsuba's perfect mirror (reflectance 1).
CONDUCTOR_MATERIALS: tuple[str, ...] = (
    "Ag", "Al", "Au", "Be", "Cr", "Cu", "Hg", "Ir", "K", "Li", "Mo", "Nb", "Rh", "Ta", "TiN", "VN", "W", "none",
)


class TextureSpec(StrictModel):
    """A procedural two-reflectance texture (see :mod:`synth.scene.textures`): where the periodic
    mask is 1 the material's reflectance is replaced by ``reflectance_b`` (a ``blendbsdf``)."""

    kind: RegistryName("synth.scene.textures:TEXTURE_MASKS") = Field(
        description="a key of synth.scene.textures.TEXTURE_MASKS: checker, stripes, text, noise")
    reflectance_b: SpectrumSpec = Field(description="reflectance where the mask is 1, unitless in [0, 1]")
    period_m: float = Field(gt=0.0, le=100.0, description="tile size in local metres (checker cell = period/2)")
    mapping: Literal["planar", "box", "spherical"] = Field("planar", description="UV mapping of local coordinates")
    angle_deg: float = Field(0.0, ge=-360.0, le=360.0, description="rotation of the pattern in the UV plane")
    duty: float = Field(0.5, ge=0.0, le=1.0, description="stripes: bar fraction; text: ink density; noise: fraction above 0.5")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the random kinds (text, noise)")
    resolution_px: int = Field(256, ge=2, le=4096, description="mask tile resolution (nearest lookup)")

    @field_validator("reflectance_b")
    @classmethod
    def _in_unit_range(cls, v: SpectrumSpec) -> SpectrumSpec:
        return _unit_range(v, "reflectance_b")


class MaterialSpec(StrictModel):
    """A surface material (BSDF).

    ``diffuse`` (Lambertian), ``roughplastic`` (GGX coat over a diffuse base), ``roughconductor``
    (GGX metal with the measured complex IOR of ``conductor``) and ``conductor`` (smooth metal, a
    mirror-like specular). For the conductors, ``reflectance`` multiplies the Fresnel term
    (Mitsuba's ``specular_reflectance``; flat 1 = the measured metal)."""

    kind: Literal["diffuse", "roughplastic", "roughconductor", "conductor"] = Field(description="BSDF family")
    reflectance: SpectrumSpec = Field(description="diffuse reflectance (conductors: specular tint), unitless in [0, 1]")
    alpha: float = Field(0.1, gt=0.0, le=1.0, description="GGX roughness (roughplastic, roughconductor)")
    int_ior: float = Field(1.49, gt=1.0, le=3.0, description="interior IOR (roughplastic only)")
    label: str = Field("", description='provenance, e.g. "colorchecker:dark skin", "random"')
    conductor: str = Field("Al", description="measured metal of roughconductor/conductor (CONDUCTOR_MATERIALS)")
    texture: TextureSpec | None = Field(None, description="optional procedural two-reflectance texture")

    @field_validator("reflectance")
    @classmethod
    def _in_unit_range(cls, v: SpectrumSpec) -> SpectrumSpec:
        return _unit_range(v)

    @field_validator("conductor")
    @classmethod
    def _known_conductor(cls, v: str) -> str:
        if v not in CONDUCTOR_MATERIALS:
            import difflib

            close = difflib.get_close_matches(v, CONDUCTOR_MATERIALS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown conductor {v!r}; choose one of {list(CONDUCTOR_MATERIALS)}{hint}")
        return v


def _check_to_world(m: list[list[float]]) -> None:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"to_world must be a 4x4 row-major matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("to_world must be finite")
    if not np.array_equal(a[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"to_world's last row must be [0, 0, 0, 1], got {a[3].tolist()}")
    r = a[:3, :3]
    det = float(np.linalg.det(r))
    if not det > 0:
        raise ValueError(f"to_world's 3x3 part must have a positive determinant, got {det:g}")
    s = det ** (1.0 / 3.0)
    if not np.allclose(r.T @ r, (s * s) * np.eye(3), rtol=0.0, atol=1e-6 * s * s):
        raise ValueError("to_world must be a rigid motion with a uniform scale (R^T R = s^2 I)")


class ShapeSpec(StrictModel):
    """One shape: a mesh kind with parameters, a pose and a material."""

    name: str = Field(description="unique within the scene")
    kind: RegistryName("synth.scene.meshes:SHAPE_BUILDERS") = Field(description="a key of synth.scene.meshes.SHAPE_BUILDERS")
    params: dict[str, int | float | list[float] | str] = Field(
        default_factory=dict, description="the kind's parameters (metres), see synth.scene.meshes"
    )
    to_world: list[list[float]] = Field(
        description="4x4 row-major local-to-world matrix (rigid motion times uniform scale)"
    )
    material: MaterialSpec
    role: Literal["background", "object"] = "object"

    @field_validator("to_world")
    @classmethod
    def _rigid(cls, v: list[list[float]]) -> list[list[float]]:
        _check_to_world(v)
        return v

    @field_validator("params")
    @classmethod
    def _params_ok(cls, v: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "kind" in info.data:  # an unknown kind is reported on its own
            from synth.scene.meshes import validate_shape_params

            validate_shape_params(info.data["kind"], v, key="")
        return v


class AmbientSpec(StrictModel):
    """Ambient illumination: a constant environment plus optional window, area and spot sources
    (:class:`synth.scene.lights.AmbientLightSpec`), all with the ONE spectrum ``S_illum`` of
    ``illuminant`` (see :mod:`synth.scene.lights` for why, and for the ambient-ratio definition)."""

    kind: Literal["constant"] = "constant"
    illuminant: str = Field("D65", description="colour-science illuminant name (spectral shape)")
    radiance_w_m2_sr_nm: float = Field(
        ge=0.0,
        description="environment spectral radiance at 560 nm, W m^-2 sr^-1 nm^-1; the spectrum "
        "is illuminant_sd(illuminant) (1 at 560 nm) times this value. An upward-facing white "
        "Lambertian surface receives irradiance pi times it (1.3e-3 ~ 300 lux for D65)",
    )

    @field_validator("illuminant")
    @classmethod
    def _known_illuminant(cls, v: str) -> str:
        spectra.illuminant_sd(v)
        return v

    lights: list[AmbientLightSpec] = Field(
        default_factory=list, description="window / area / spot sources, same illuminant spectrum"
    )
    ratio_to_projector: float | None = Field(
        None, ge=0.0, description="provenance: the ambient/projector irradiance ratio the levels were set from"
    )
    reference_z_m: float | None = Field(None, gt=0.0, description="provenance: depth of the ratio's reference point")

    def spectrum(self) -> tuple[FloatArray, FloatArray]:
        """(wavelength_nm [95], radiance W m^-2 sr^-1 nm^-1 [95]) on the 5 nm grid."""
        wl, rel = spectra.illuminant_sd(self.illuminant)
        return wl, rel * self.radiance_w_m2_sr_nm

    def is_on(self) -> bool:
        """Whether any ambient source emits (else the ambient pass is exactly zero)."""
        return self.radiance_w_m2_sr_nm > 0 or any(li.level() > 0 for li in self.lights)

    def irradiance_at_560(self, point_m: Sequence[float], normal: Sequence[float] = (0.0, 0.0, -1.0)) -> float:
        """Unoccluded spectral irradiance at 560 nm (W m^-2 nm^-1) on a surface at ``point_m``
        with ``normal``: ``L_env·(π - Σ Ω⊥_rect) + Σ L_rect·Ω⊥_rect + Σ I cos θ/d²``."""
        from synth.scene.lights import light_irradiance_factor

        p, n = np.asarray(point_m, float), np.asarray(normal, float)
        env_sr = math.pi
        total = 0.0
        for li in self.lights:
            g = light_irradiance_factor(li, p, n)
            total += li.level() * g
            if li.kind != "spot":
                env_sr -= g
        return total + self.radiance_w_m2_sr_nm * env_sr


class SceneSpec(StrictModel):
    """A whole scene: shapes in the rig frame plus one ambient light."""

    schema_version: int = SCHEMA_VERSION
    seed: int = Field(description="seed the scene was sampled from (0 for hand-made scenes)")
    shapes: list[ShapeSpec]
    ambient: AmbientSpec
    notes: str = ""

    @field_validator("schema_version")
    @classmethod
    def _version(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            raise ValueError(f"unsupported schema_version {v}; this synth reads {SCHEMA_VERSION}")
        return v

    @field_validator("shapes")
    @classmethod
    def _unique_names(cls, v: list[ShapeSpec]) -> list[ShapeSpec]:
        seen: set[str] = set()
        for s in v:
            if s.name in seen:
                raise ValueError(f"duplicate shape name {s.name!r}")
            seen.add(s.name)
        return v


# --------------------------------------------------------------------------------------------
# YAML round trip with key-path errors
# --------------------------------------------------------------------------------------------


def scene_from_dict(data: Any, source: str = "") -> SceneSpec:
    """Validate plain data (e.g. from YAML) into a :class:`SceneSpec`; :class:`ConfigError`
    naming the key path on failure."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source or 'scene'}: expected a mapping, got {type(data).__name__}")
    try:
        return SceneSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, SceneSpec, source) from None


def scene_to_yaml(spec: SceneSpec) -> str:
    """Deterministic YAML text of a spec (plain data, no Python tags; short lists inline)."""
    from synth.io.text import yaml_safe_dump

    return yaml_safe_dump(
        spec.model_dump(mode="json"),
        sort_keys=False,
        default_flow_style=None,
        width=100,
        allow_unicode=True,
    )


def save_scene(spec: SceneSpec, path: str | Path) -> Path:
    """Write ``spec`` as YAML to ``path`` (parent folders are created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    from synth.io.files import write_text

    write_text(p, scene_to_yaml(spec))
    return p


def load_scene(path: str | Path) -> SceneSpec:
    """Read a scene YAML written by :func:`save_scene` (or by hand).

    Raises
    ------
    ConfigError
        (:class:`~synth.errors.InputFileError` for the file itself) Missing file, a folder, bytes
        that are not UTF-8, an empty file, invalid YAML, or invalid content; the message names the
        file and the key path.
    """
    from synth.io.text import read_yaml_file

    p = Path(path)
    if not p.exists():
        raise InputFileError(f"scene file {str(p)!r} does not exist")
    data = read_yaml_file(p, "scene spec YAML")
    if data is None:
        raise InputFileError(f"{p}: empty file, expected a scene spec (a mapping with shapes, ambient, ...)")
    return scene_from_dict(data, source=str(p))
