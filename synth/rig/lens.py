"""The camera lens as data: its model, aperture, focus, aberrations, distortion and calibration.

A lens is hardware, so its description lives with the rig; two stages read it:

* the render (:mod:`synth.render.compile`): the ``thinlens`` model renders the radiance passes
  through Mitsuba's ``thinlens`` sensor (aperture radius ``f / (2N)``, focus plane at
  ``focus_distance_m``), which gives defocus; the GT pass always stays a pinhole through pixel
  centres, in the ideal rectified geometry;
* the camera stage (:mod:`synth.camera.optics`): the image-space effects (diffraction and
  aberration blur, lateral chromatic aberration, distortion and the rectification that undoes it,
  vignetting) and the light collection (the f-number sets the etendue).

Models (:data:`CAMERA_LENS_MODELS`) carry their own defaults: ``optics: {model: pinhole}`` is the
ideal camera of round one (no defocus, no blur, no aberration, no vignetting, no distortion; f/4
light collection), so it reproduces the earlier images bit for bit; ``optics: {model: thinlens}``
is the realistic lens of the paper's rig. Keys given next to ``model`` override the model's
defaults (``{model: pinhole, lateral_ca_ppm: [300, 0, -350]}`` is a pinhole camera with
chromatic aberration only).

Defaults of ``thinlens``, for a Basler acA1920-40gc (IMX249, 1/1.2", 5.86 µm) with a 12 mm C-mount
lens (labelled approximations: no lens was measured):

* ``f_number`` 4, ``focus_distance_m`` 0.75: the harmonic mean of the 0.5-1.5 m working range,
  where the circle of confusion is equal at both ends: ``D f |1/Z - 1/S|`` = 3 mm x 12 mm x
  (2 - 4/3) m^-1 = 24 µm = 4.2 px at full resolution (at 1 m: 1.0 px);
* ``blur_sigma_px`` 0.35 native px: the residual aberrations of a 5-MP-rated 12 mm lens at f/4
  (MTF50 about 0.3 cycles/px, a typical datasheet value), as a Gaussian, on top of diffraction
  (Airy radius 1.22 λ N = 2.7 µm = 0.46 px at 550 nm);
* ``lateral_ca_ppm`` (R, G, B) = (300, 0, -350): lateral colour of about 2 µm (0.34 px) at the
  image corner (radius 6.6 mm), typical of machine-vision lenses of this class;
* natural vignetting cos⁴θ (28.9° at the corner: 0.586) plus mechanical vignetting ``vignetting``
  0.08 (the two-circle model of the pupil clipped by a barrel, from ``vignetting_onset`` 0.6 of
  the corner radius);
* ``distortion`` (k1, k2, p1, p2) = (-0.05, 0.02, 1e-4, -1e-4): about 1.3 % barrel at the corner;
* ``rectification_error``: none (the calibration is exact). A rotation or focal error of one
  camera leaves a residual vertical disparity, recorded in ``meta.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from pydantic import Field, field_validator, model_validator

from synth.config_base import StrictModel
from synth.errors import ConfigError
from synth.registry import Registry

__all__ = [
    "CAMERA_LENS_MODELS",
    "CameraOpticsConfig",
    "LensModel",
    "RectificationErrorConfig",
    "aperture_radius_m",
    "circle_of_confusion_px",
    "disc_kernel",
    "working_f_number",
]


class RectificationErrorConfig(StrictModel):
    """A calibration error of one camera: the rectification uses these wrong values while the real
    camera has the ideal ones, so its rectified image is off by a small homography."""

    rotation_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="error of the calibrated camera rotation about the x, y, z axes (degrees); "
        "a rotation about x (pitch) shifts the rectified image vertically by about f·tan(angle)",
    )
    focal_error: float = Field(
        0.0, ge=-0.2, le=0.2, description="relative error of the calibrated focal length (0.001 = +0.1 %)"
    )

    @field_validator("rotation_deg")
    @classmethod
    def _small(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(a) and abs(a) <= 5.0 for a in v):
            raise ValueError(f"rotation_deg must be three finite angles within ±5°, got {list(v)}")
        return v

    def is_zero(self) -> bool:
        return self.focal_error == 0.0 and not any(self.rotation_deg)


@dataclass(frozen=True)
class LensModel:
    """A camera lens model: whether the render goes through a thin lens, and the default values of
    every optics key (user keys override them)."""

    name: str
    thin_lens_render: bool
    defaults: dict[str, Any] = field(default_factory=dict)
    doc: str = ""


_IDEAL: dict[str, Any] = {
    "f_number": 4.0,
    "focus_distance_m": 0.75,
    "transmittance": 0.9,
    "diffraction": False,
    "blur_sigma_px": 0.0,
    "lateral_ca_ppm": (0.0, 0.0, 0.0),
    "natural_vignetting": False,
    "vignetting": 0.0,
    "vignetting_onset": 0.6,
    "distortion": (0.0, 0.0, 0.0, 0.0),
    "rectification_error": {},
    "rectify_interpolation": "linear",
    "defocus": "none",
}

#: Lens models; ``optics.model`` picks one, its ``defaults`` fill the keys the user did not give.
CAMERA_LENS_MODELS: Registry[LensModel] = Registry("camera lens model")
CAMERA_LENS_MODELS.add("pinhole", LensModel(
    "pinhole", False, dict(_IDEAL),
    "ideal optics: pinhole projection, no blur, no aberration, no vignetting, no distortion "
    "(round one's camera); f_number still sets the light collection"))
CAMERA_LENS_MODELS.add("thinlens", LensModel(
    "thinlens", True, {
        **_IDEAL,
        "diffraction": True,
        "blur_sigma_px": 0.35,
        "lateral_ca_ppm": (300.0, 0.0, -350.0),
        "natural_vignetting": True,
        "vignetting": 0.08,
        "distortion": (-0.05, 0.02, 1e-4, -1e-4),
        "defocus": "depth",
    },
    "a 12 mm C-mount lens at f/4 focused at 0.75 m: defocus through Mitsuba's thinlens, "
    "diffraction, aberration blur, lateral colour, cos^4 and mechanical vignetting, "
    "Brown-Conrady distortion undone by an OpenCV rectification"))


class CameraOpticsConfig(StrictModel):
    """One camera's lens (``camera.optics``; ``camera.optics_right`` for a different right lens).
    Missing keys take the defaults of ``model`` (see :mod:`synth.rig.lens`)."""

    model: str = Field("thinlens", description="a key of CAMERA_LENS_MODELS: 'pinhole' (ideal) or 'thinlens'")
    f_number: float = Field(4.0, ge=0.7, le=64.0, description="working f-number N; sets the light collection "
                            "(etendue π/(4N²)) and, with the thin lens, the aperture radius f/(2N)")
    focus_distance_m: float = Field(0.75, ge=0.05, le=1000.0, description="distance of the plane in focus "
                                    "(thinlens only), metres along the optical axis")
    transmittance: float = Field(0.9, gt=0.0, le=1.0, description="lens transmittance (spectrally flat)")
    diffraction: bool = Field(False, description="blur each channel with the Airy pattern of its QE-weighted "
                              "wavelengths at the f-number (integrated over the pixel)")
    blur_sigma_px: float = Field(0.0, ge=0.0, le=20.0, description="Gaussian aberration blur, sigma in NATIVE "
                                 "pixels (the lens does not change with rig.resolution_scale)")
    lateral_ca_ppm: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="lateral chromatic aberration: radial magnification of R, G, B relative to "
        "the nominal image, parts per million (displacement at radius r = ppm·1e-6·r)")
    natural_vignetting: bool = Field(False, description="cos⁴ of the field angle in the light collection")
    vignetting: float = Field(0.0, ge=0.0, lt=1.0, description="mechanical vignetting: fraction of light lost "
                              "at the image corner (two-circle model: the pupil clipped by the lens barrel)")
    vignetting_onset: float = Field(0.6, ge=0.0, lt=1.0, description="radius, as a fraction of the corner "
                                    "radius, where mechanical vignetting starts")
    distortion: tuple[float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0), description="Brown-Conrady (k1, k2, p1, p2), OpenCV convention, on normalised "
        "image coordinates; the images are rectified with the calibration afterwards")
    rectification_error: RectificationErrorConfig = Field(
        RectificationErrorConfig(), description="calibration error of this camera (see RectificationErrorConfig)")
    defocus: Literal["depth", "render", "none"] = Field(
        "none", description="how the thin lens's defocus is made: 'depth' (in the camera stage, from the GT "
        "depth: each pixel's light spread over its circle of confusion, in depth layers; no Monte Carlo noise, "
        "sweepable; approximate at occlusion edges), 'render' (Mitsuba's thinlens sensor: exact, noisy, needs "
        "synth generate) or 'none'. The pinhole model has no defocus")
    rectify_interpolation: Literal["nearest", "linear", "cubic", "lanczos4"] = Field(
        "linear", description="interpolation of the rectification remap (OpenCV), as the user's stereo "
        "pipeline would run it")

    @model_validator(mode="before")
    @classmethod
    def _model_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        name = data.get("model", "thinlens")
        if not isinstance(name, str):
            return data  # the field validator reports it with its key path
        try:
            model = CAMERA_LENS_MODELS.get_method(name, key="model")
        except ConfigError as exc:
            raise ValueError(str(exc).removeprefix("model: ")) from None
        return {**model.defaults, **data}

    @field_validator("lateral_ca_ppm", "distortion")
    @classmethod
    def _finite(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"must be finite, got {list(v)}")
        return v

    @field_validator("lateral_ca_ppm")
    @classmethod
    def _ca_range(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(x) > 20000 for x in v):
            raise ValueError(f"lateral_ca_ppm must lie within ±20000 ppm (2 %), got {list(v)}")
        return v

    @field_validator("distortion")
    @classmethod
    def _distortion_range(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        k1, k2, p1, p2 = v
        if abs(k1) > 1.0 or abs(k2) > 1.0 or abs(p1) > 0.05 or abs(p2) > 0.05:
            raise ValueError(f"distortion (k1, k2, p1, p2) must satisfy |k1|, |k2| <= 1 and |p1|, |p2| <= 0.05, "
                             f"got {list(v)}")
        return v

    @property
    def lens_model(self) -> LensModel:
        return CAMERA_LENS_MODELS.get_method(self.model, key="camera.optics.model")

    @model_validator(mode="after")
    def _defocus_needs_a_thin_lens(self) -> "CameraOpticsConfig":
        if self.defocus != "none" and not self.lens_model.thin_lens_render:
            raise ValueError(f"defocus={self.defocus!r} needs a thin lens (model 'thinlens'); the {self.model!r} "
                             f"model has none")
        return self

    @property
    def thin_lens(self) -> bool:
        """Whether the lens is a thin lens (focused at ``focus_distance_m``: defocus, bellows)."""
        return self.lens_model.thin_lens_render

    @property
    def renders_defocus(self) -> bool:
        """Whether the radiance passes are rendered through Mitsuba's thinlens sensor."""
        return self.defocus == "render"


def aperture_radius_m(focal_length_mm: float, f_number: float) -> float:
    """Entrance-pupil radius of a thin lens, metres: ``f / (2N)``.

    >>> round(aperture_radius_m(12.0, 4.0) * 1e3, 6)
    1.5
    """
    return focal_length_mm * 1e-3 / (2.0 * f_number)


def working_f_number(f_number: float, focal_length_mm: float, focus_distance_m: float | None) -> float:
    """Image-side working f-number ``N (1 + m)`` with the magnification ``m = f / (S - f)`` at the
    focus distance S (``None``: focused at infinity, ``N``).

    >>> round(working_f_number(4.0, 12.0, 0.75), 4)
    4.065
    """
    if focus_distance_m is None:
        return f_number
    f = focal_length_mm * 1e-3
    if not focus_distance_m > f:
        raise ConfigError(f"focus_distance_m={focus_distance_m} must exceed the focal length {f} m")
    return f_number * (1.0 + f / (focus_distance_m - f))


def circle_of_confusion_px(z_m: float, focus_distance_m: float, aperture_radius: float, fx_px: float) -> float:
    """Diameter of the defocus blur disc of a point at depth ``z_m``, pixels, for a thin lens with
    entrance-pupil radius ``aperture_radius`` (m) focused at ``focus_distance_m``, imaged with the
    pinhole focal length ``fx_px`` (as Mitsuba's ``thinlens``: the rays from the aperture through
    the focus plane): ``c = 2 R fx |1/Z - 1/S|``.

    >>> round(circle_of_confusion_px(0.5, 1.0, 1.5e-3, 2047.8), 3)
    6.143
    """
    return 2.0 * aperture_radius * fx_px * abs(1.0 / z_m - 1.0 / focus_distance_m)


def disc_kernel(diameter_px: float, oversample: int = 16) -> np.ndarray:
    """The uniform disc of a defocus blur (the circle of confusion), integrated over pixels and
    normalised: float32 [2n+1, 2n+1]. A diameter below one pixel leaves a nearly delta kernel.

    >>> k = disc_kernel(3.0); k.shape, round(float(k.sum()), 6), bool(k[2, 2] == k.max())
    ((5, 5), 1.0, True)
    """
    r = max(float(diameter_px), 1e-6) / 2.0
    n = int(math.ceil(r - 0.5)) if r > 0.5 else 0
    size = 2 * n + 1
    s = (np.arange(size * oversample) + 0.5) / oversample - n - 0.5
    xx, yy = np.meshgrid(s, s)
    k = (np.hypot(xx, yy) <= r).reshape(size, oversample, size, oversample).sum(axis=(1, 3)).astype(np.float64)
    if k.sum() == 0:
        k[n, n] = 1.0
    return (k / k.sum()).astype(np.float32)
