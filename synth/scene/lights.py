"""Ambient light sources besides the constant environment, and the ambient-to-projector ratio.

All ambient sources of a scene share ONE illuminant spectrum ``S_illum(λ)`` (normalised to 1 at
560 nm): the renderer folds it into the film band of the ambient pass and gives every emitter a
flat spectrum (see :mod:`synth.render.compile`), so a spectrally different second light would
need its own pass; a coloured cast is a different illuminant. Each source is a level at 560 nm
times ``S_illum`` and a spatial/angular distribution:

* ``constant`` environment (:class:`~synth.scene.spec.AmbientSpec.radiance_w_m2_sr_nm`);
* ``window``: a bright patch of a procedural environment map, a distant emissive rectangle
  (``distance_m`` away from the working-volume centre in the direction given by azimuth and
  elevation), radiance ``radiance_w_m2_sr_nm``; it replaces the environment where it is;
* ``area``: an emissive rectangle (ceiling panel, soft box) with one emitting side;
* ``spot``: a point source with a cone (Mitsuba ``spot``), intensity ``intensity_w_sr_nm``.

Ambient ratio (the sampler's ``ambient_ratio_range``), precisely: what the camera sees of the
two lights on a white (ρ = 1) fronto-parallel surface (normal towards the rig, -z) at the
reference point ``p_ref`` = the projector centre + ``(0, 0, z_ref)``, nothing occluding,

    ratio = R_amb / R_proj,   R = ∫ E(λ) · r(λ) dλ,   r(λ) = (λ/560 nm) · Σ_c QE_c(λ)
    E_proj(λ) = Σ_k P_k·e_k·ŝ_k(λ) / (A_1m·z_ref²)
    E_amb(λ) = S_illum(λ) · (L_env·(π - Σ_rect Ω⊥_rect) + Σ_rect L_rect·Ω⊥_rect + Σ_spot I·cos θ/d²)

with ``r`` the camera's response per joule (electrons per photon summed over the three channels,
times photons per joule; :func:`camera_response_weights`), ``P_k`` the primaries' powers, ``ŝ_k``
their SPDs (each integrating to 1), ``e_k`` the mean light each primary emits over the pattern
relative to its full white (the emitted image the projector pass renders: the displayed drive
through the response curve, black level included; not the mean drive), ``A_1m`` the
projected image's area at 1 m and ``Ω⊥`` the projected solid angle ∫cos θ dω a rectangle subtends
at ``p_ref`` (visible front side, front hemisphere). So one number means one thing whatever the
illuminant: the ratio of the summed camera responses (``amb`` over ``proj`` pass, R + G + B) on
that surface. (Round two defined it with broadband irradiances, whose camera response varied
0.19x-1.09x across illuminants and channels.)
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from synth.config_base import StrictModel
from synth.rig import spectra

__all__ = ["AmbientLightSpec", "rect_frame", "projected_solid_angle", "light_irradiance_factor", "projector_irradiance_w_m2"]

Vec3 = tuple[float, float, float]


class AmbientLightSpec(StrictModel):
    """One ambient source besides the constant environment (all share the illuminant)."""

    kind: Literal["window", "area", "spot"] = Field(description="source type")
    # window
    azimuth_deg: float = Field(0.0, ge=-180.0, le=180.0, description="window: direction about the vertical, 0 = towards -z (behind the rig)")
    elevation_deg: float = Field(30.0, ge=-89.0, le=89.0, description="window: elevation above the horizontal (up = -y)")
    distance_m: float = Field(20.0, gt=0.0, le=1000.0, description="window: distance from the working-volume centre")
    # area / window size
    width_m: float = Field(1.0, gt=0.0, le=1000.0, description="window/area: rectangle width")
    height_m: float = Field(1.0, gt=0.0, le=1000.0, description="window/area: rectangle height")
    radiance_w_m2_sr_nm: float = Field(0.0, ge=0.0, description="window/area: radiance at 560 nm")
    # area / spot
    position_m: Vec3 = Field((0.0, -1.0, 0.5), description="area: centre; spot: position (rig frame)")
    target_m: Vec3 = Field((0.0, 0.0, 1.0), description="area/spot: the point it faces / aims at")
    # spot
    intensity_w_sr_nm: float = Field(0.0, ge=0.0, description="spot: radiant intensity at 560 nm on its axis")
    cutoff_deg: float = Field(30.0, gt=0.0, le=90.0, description="spot: cone half-angle (no light beyond)")
    beam_width_deg: float = Field(20.0, gt=0.0, le=90.0, description="spot: half-angle of full intensity")
    centre_m: Vec3 = Field((0.0825, 0.0, 1.0), description="window: working-volume centre it is placed from")

    @model_validator(mode="after")
    def _check(self) -> "AmbientLightSpec":
        if self.kind == "spot" and self.beam_width_deg > self.cutoff_deg:
            raise ValueError(f"beam_width_deg {self.beam_width_deg} must not exceed cutoff_deg {self.cutoff_deg}")
        if self.kind in ("area", "spot") and np.allclose(self.position_m, self.target_m):
            raise ValueError("position_m and target_m must differ")
        return self

    def level(self) -> float:
        """The level at 560 nm (radiance, or intensity for a spot)."""
        return self.intensity_w_sr_nm if self.kind == "spot" else self.radiance_w_m2_sr_nm

    def with_level(self, value: float) -> "AmbientLightSpec":
        key = "intensity_w_sr_nm" if self.kind == "spot" else "radiance_w_m2_sr_nm"
        return self.model_copy(update={key: float(value)})

    def window_direction(self) -> np.ndarray:
        """Unit vector from the centre towards the window (rig frame, y down)."""
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return np.array([math.sin(az) * math.cos(el), -math.sin(el), -math.cos(az) * math.cos(el)])

    def rect(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(centre, unit normal of the emitting side, half-width vector, half-height vector)."""
        if self.kind == "window":
            d = self.window_direction()
            c = np.asarray(self.centre_m) + self.distance_m * d
            return (c, *rect_frame(-d, self.width_m, self.height_m))
        if self.kind == "area":
            c = np.asarray(self.position_m, float)
            n = np.asarray(self.target_m, float) - c
            return (c, *rect_frame(n / np.linalg.norm(n), self.width_m, self.height_m))
        raise ValueError("a spot has no rectangle")


def rect_frame(normal: np.ndarray, width_m: float, height_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(normal, half-width vector, half-height vector) of a rectangle facing ``normal``, its
    width horizontal (perpendicular to y) unless it faces straight up or down."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    up = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.99 else np.array([0.0, 0.0, 1.0])
    ex = np.cross(up, n)
    ex /= np.linalg.norm(ex)
    ey = np.cross(n, ex)
    return n, 0.5 * width_m * ex, 0.5 * height_m * ey


def projected_solid_angle(point: np.ndarray, normal: np.ndarray, centre: np.ndarray, emit_normal: np.ndarray,
                          hx: np.ndarray, hy: np.ndarray, n: int = 96) -> float:
    """Ω⊥ = ∫ cos θ_r dω of a one-sided rectangle seen from ``point`` with surface ``normal``
    (midpoint rule on n x n cells: < 1e-4 relative error beyond a few rectangle sizes)."""
    s = (np.arange(n) + 0.5) / n * 2 - 1
    gx, gy = np.meshgrid(s, s)
    q = centre + gx[..., None] * hx + gy[..., None] * hy  # [n, n, 3]
    d = q - point
    r2 = np.sum(d * d, axis=-1)
    w = d / np.sqrt(r2)[..., None]
    cos_r = np.clip(w @ normal, 0.0, None)
    cos_e = np.clip(-(w @ emit_normal), 0.0, None)
    area = 4.0 * np.linalg.norm(hx) * np.linalg.norm(hy)
    return float(np.sum(cos_r * cos_e / r2) * area / (n * n))


def light_irradiance_factor(light: AmbientLightSpec, point: np.ndarray, normal: np.ndarray) -> float:
    """Irradiance at ``point`` (surface ``normal``) per unit level, unoccluded (sr, or sr/m² x m²
    for a spot: cos θ/d²; inside the spot's full-intensity cone)."""
    if light.kind == "spot":
        d = point - np.asarray(light.position_m, float)
        r = float(np.linalg.norm(d))
        axis = np.asarray(light.target_m, float) - np.asarray(light.position_m, float)
        off = math.degrees(math.acos(np.clip(np.dot(d, axis) / (r * np.linalg.norm(axis)), -1, 1)))
        if off > light.beam_width_deg:
            raise ValueError(f"the reference point is {off:.1f} deg off the spot's axis, outside its beam {light.beam_width_deg}")
        return max(float(np.dot(-d / r, normal)), 0.0) / (r * r)
    c, en, hx, hy = light.rect()
    return projected_solid_angle(point, normal, c, en, hx, hy)


@dataclass(frozen=True)
class CameraResponse:
    """The camera's response per joule of light, relative: ``per_nm = (λ/560 nm)·Σ_c QE_c(λ)``
    (photons per joule grow with λ; electrons per photon summed over R, G, B) on ``wavelength_nm``."""

    wavelength_nm: np.ndarray
    per_nm: np.ndarray


@functools.lru_cache(maxsize=8)
def camera_response_weights(camera_qe: str) -> CameraResponse:
    """:class:`CameraResponse` of the ``spectra/`` QE table ``camera_qe`` (the rig's)."""
    t = spectra.camera_qe(camera_qe)
    per = (t.wavelength_nm / 560.0) * t.values.sum(axis=1)
    return CameraResponse(t.wavelength_nm, per)


def projector_irradiance_w_m2(power_w, mean_emission, image_area_1m_m2: float, z_m: float) -> float:
    """``E_proj = Σ_k P_k·e_k / (A_1m·z²)`` on the projector axis at depth ``z_m`` (W/m²), ``e_k``
    the mean emitted light of each primary relative to its full white."""
    return float(np.dot(power_w, mean_emission)) / (image_area_1m_m2 * z_m * z_m)


# --------------------------------------------------------------------------------------------
# Ambient setups: the sampler's choice of sources (levels are set afterwards from the ratio)
# --------------------------------------------------------------------------------------------

from collections.abc import Callable  # noqa: E402

from synth.registry import Registry  # noqa: E402

SetupFn = Callable[[np.random.Generator, np.ndarray], list[AmbientLightSpec]]
#: setup -> ``fn(rng, reference_point) -> lights`` (unit levels; the constant environment is
#: always present and the lights take a share of the reference irradiance, see the sampler).
AMBIENT_SETUPS: Registry[SetupFn] = Registry("ambient setup")


@AMBIENT_SETUPS.register("constant")
def _setup_constant(rng: np.random.Generator, ref: np.ndarray) -> list[AmbientLightSpec]:
    return []


@AMBIENT_SETUPS.register("window")
def _setup_window(rng: np.random.Generator, ref: np.ndarray) -> list[AmbientLightSpec]:
    """A bright window of 0.05..0.3 sr, 20 m away, behind/beside the rig and above the horizon."""
    omega = rng.uniform(0.05, 0.3)
    side = 20.0 * math.sqrt(omega)
    aspect = rng.uniform(0.6, 1.6)
    return [AmbientLightSpec(kind="window", azimuth_deg=round(float(rng.uniform(-100, 100)), 3),
                             elevation_deg=round(float(rng.uniform(5, 50)), 3), distance_m=20.0,
                             width_m=round(side * math.sqrt(aspect), 6), height_m=round(side / math.sqrt(aspect), 6),
                             radiance_w_m2_sr_nm=1.0, centre_m=tuple(float(x) for x in ref))]


def _above_rig(rng: np.random.Generator, ref: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    pos = (float(ref[0] + rng.uniform(-0.6, 0.6)), float(rng.uniform(-1.2, -0.8)), float(rng.uniform(-0.2, 0.6)))
    return tuple(round(x, 6) for x in pos), tuple(round(float(x), 6) for x in ref)


@AMBIENT_SETUPS.register("area")
def _setup_area(rng: np.random.Generator, ref: np.ndarray) -> list[AmbientLightSpec]:
    """A ceiling panel (0.3..1 m) above the rig, facing the reference point."""
    pos, tgt = _above_rig(rng, ref)
    return [AmbientLightSpec(kind="area", position_m=pos, target_m=tgt, width_m=round(float(rng.uniform(0.3, 1.0)), 6),
                             height_m=round(float(rng.uniform(0.3, 1.0)), 6), radiance_w_m2_sr_nm=1.0)]


@AMBIENT_SETUPS.register("spot")
def _setup_spot(rng: np.random.Generator, ref: np.ndarray) -> list[AmbientLightSpec]:
    """A spot above the rig aimed at the reference point (cone 20..40 deg)."""
    pos, tgt = _above_rig(rng, ref)
    cutoff = round(float(rng.uniform(20, 40)), 3)
    return [AmbientLightSpec(kind="spot", position_m=pos, target_m=tgt, cutoff_deg=cutoff,
                             beam_width_deg=round(0.75 * cutoff, 3), intensity_w_sr_nm=1.0)]


def levels_for_ratio(ratio: float, e_proj_w_m2: float, illum_integral_nm: float, env_sr: float,
                     light_factors: list[float], light_shares: list[float]) -> tuple[float, list[float]]:
    """Levels (env radiance, per-light level) at 560 nm such that ``E_amb = ratio·E_proj`` and
    light i carries ``light_shares[i]`` of ``E_amb`` (the environment the rest).

    ``E_amb = ∫S dλ · (L_env·env_sr + Σ level_i·g_i)``, ``g_i`` = :func:`light_irradiance_factor`.
    In camera-response terms (the sampler's use) ``e_proj_w_m2`` is the projector's response
    ``R_proj`` and ``illum_integral_nm`` is ``∫ S·r dλ``: the same equation, weighted.
    """
    env_share = 1.0 - sum(light_shares)
    if not env_share > 0:
        raise ValueError("the lights' shares must leave a positive share to the environment")
    e560 = ratio * e_proj_w_m2 / illum_integral_nm
    env = env_share * e560 / env_sr
    return env, [s * e560 / g for s, g in zip(light_shares, light_factors)]
