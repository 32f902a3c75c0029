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
* ``blur_aperture_exponent`` 1 and ``blur_field_growth`` 0.5: the aberration blur grows as 1/N
  when the aperture opens (0.35 px at f/4, 1.0 px at f/1.4: the MTF50 of such lenses wide open,
  about 0.15 cycles/px on datasheets, against 0.3 at f/4) and by half from the axis to the corner
  (datasheet MTF50 at the corner about two thirds of the centre's); labelled approximations,
  between the Seidel terms (spherical 1/N³, coma 1/N², astigmatism and field curvature 1/N and r²);
* ``lateral_ca_ppm`` (R, G, B) = (300, 0, -350): lateral colour of about 2 µm (0.34 px) at the
  image corner (radius 6.6 mm), typical of machine-vision lenses of this class;
* ``axial_ca_um`` (R, G, B) = (6, 0, 6): the secondary spectrum of an achromat, about f/2000
  (Kingslake, *Lens Design Fundamentals*: f/2200 for a BK7/F2 doublet), 6 µm at 12 mm, red and blue
  both focusing behind green (a blur disc of 6 µm / N = 1.5 µm, 0.26 px, at f/4 on the focus plane);
* natural vignetting cos⁴θ (28.9° at the corner: 0.586) plus mechanical vignetting ``vignetting``
  0.08 (the two-circle model of the pupil clipped by a barrel, from ``vignetting_onset`` 0.6 of
  the corner radius);
* ``distortion`` (k1, k2, p1, p2) = (-0.05, 0.02, 1e-4, -1e-4): about 1.3 % barrel at the corner;
* ``rectification_error``: none (the calibration is exact). A rotation or focal error of one
  camera leaves a residual vertical disparity, recorded in ``meta.json``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal

import numpy as np

from pydantic import Field, field_validator, model_validator

from synth.config_base import RegistryName, StrictModel, render_if
from synth.errors import ConfigError
from synth.registry import Registry

__all__ = [
    "CAMERA_LENS_MODELS",
    "PROJECTOR_LENS_MODELS",
    "CameraOpticsConfig",
    "LensConfig",
    "LensModel",
    "ProjectorOpticsConfig",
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
    """A lens model (camera or projector): whether it is a thin lens (focused at
    ``focus_distance_m``, with a depth of field), and the default values of every optics key of
    its config (user keys override them)."""

    name: str
    thin_lens: bool
    defaults: dict[str, Any] = field(default_factory=dict)
    doc: str = ""


class LensConfig(StrictModel):
    """What the camera and projector lens configs share (:class:`CameraOpticsConfig`,
    :class:`ProjectorOpticsConfig`): a ``model`` from the subclass's :attr:`LENS_MODELS`, whose
    defaults fill the keys the user did not give; an ``f_number`` and a ``focus_distance_m``;
    finite, bounded ``lateral_ca_ppm`` and ``distortion``; the thin lens's entrance pupil
    (:func:`aperture_radius_m`) and circle of confusion (:func:`circle_of_confusion_px`). The
    subclasses declare the fields (so each keeps its own key order and bounds)."""

    LENS_MODELS: ClassVar[Registry[LensModel]]

    @model_validator(mode="before")
    @classmethod
    def _model_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        name = data.get("model", "thinlens")
        if not isinstance(name, str):
            return data  # the field validator reports it with its key path
        try:
            model = cls.LENS_MODELS.get_method(name, key="model")
        except ConfigError as exc:
            raise ValueError(str(exc).removeprefix("model: ")) from None
        return cls._for_model({**model.defaults, **data}, model)

    @classmethod
    def _for_model(cls, data: dict[str, Any], model: LensModel) -> dict[str, Any]:
        """The keys after the model's defaults are filled in, adapted to the model (the identity)."""
        return data

    @field_validator("model", check_fields=False)
    @classmethod
    def _known_model(cls, v: str) -> str:
        try:
            cls.LENS_MODELS.get_method(v)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return v

    @field_validator("lateral_ca_ppm", "distortion", check_fields=False)
    @classmethod
    def _finite(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"must be finite, got {list(v)}")
        return v

    @field_validator("lateral_ca_ppm", check_fields=False)
    @classmethod
    def _ca_range(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(x) > 20000 for x in v):
            raise ValueError(f"lateral_ca_ppm must lie within ±20000 ppm (2 %), got {list(v)}")
        return v

    @property
    def lens_model(self) -> LensModel:
        return self.LENS_MODELS.get_method(self.model, key="model")  # type: ignore[attr-defined]

    @property
    def thin_lens(self) -> bool:
        """Whether the lens is a thin lens (focused at ``focus_distance_m``: defocus, bellows)."""
        return self.lens_model.thin_lens

    def aperture_radius_for(self, focal_length_mm: float) -> float:
        """Entrance-pupil radius at this f-number for a lens of ``focal_length_mm``, m."""
        return aperture_radius_m(focal_length_mm, self.f_number)  # type: ignore[attr-defined]

    def coc_px(self, z_m: Any, fx_px: float, focal_length_mm: float) -> Any:
        """Blur-disc diameter of a point at depth ``z_m`` (scalar or array), pixels of focal
        length ``fx_px``: :func:`circle_of_confusion_px`; 0 for a lens that is not thin."""
        if not self.thin_lens:
            return 0.0 * np.asarray(z_m, dtype=np.float64) if np.ndim(z_m) else 0.0
        return circle_of_confusion_px(z_m, self.focus_distance_m,  # type: ignore[attr-defined]
                                      self.aperture_radius_for(focal_length_mm), fx_px)


_IDEAL: dict[str, Any] = {
    "f_number": 4.0,
    "focus_distance_m": 0.75,
    "transmittance": 0.9,
    "diffraction": False,
    "blur_sigma_px": 0.0,
    "blur_f_number_ref": 4.0,
    "blur_aperture_exponent": 0.0,
    "blur_field_growth": 0.0,
    "lateral_ca_ppm": (0.0, 0.0, 0.0),
    "axial_ca_um": (0.0, 0.0, 0.0),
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
        "blur_aperture_exponent": 1.0,
        "blur_field_growth": 0.5,
        "lateral_ca_ppm": (300.0, 0.0, -350.0),
        "axial_ca_um": (6.0, 0.0, 6.0),
        "natural_vignetting": True,
        "vignetting": 0.08,
        "distortion": (-0.05, 0.02, 1e-4, -1e-4),
        "defocus": "depth",
    },
    "a 12 mm C-mount lens at f/4 focused at 0.75 m: defocus through Mitsuba's thinlens, "
    "diffraction, aberration blur, lateral colour, cos^4 and mechanical vignetting, "
    "Brown-Conrady distortion undone by an OpenCV rectification"))


class CameraOpticsConfig(LensConfig):
    """One camera's lens (``camera.optics``; ``camera.optics_right`` for a different right lens).
    Missing keys take the defaults of ``model`` (see :mod:`synth.rig.lens`)."""

    LENS_MODELS: ClassVar[Registry[LensModel]] = CAMERA_LENS_MODELS

    model: Annotated[str, render_if("renders_defocus")] = Field("thinlens", description="a key of CAMERA_LENS_MODELS: 'pinhole' (ideal) or 'thinlens'")
    f_number: Annotated[float, render_if("renders_defocus")] = Field(4.0, ge=0.7, le=64.0, description="working f-number N; sets the light collection "
                            "(etendue π/(4N²)) and, with the thin lens, the aperture radius f/(2N)")
    focus_distance_m: Annotated[float, render_if("renders_defocus")] = Field(0.75, ge=0.05, le=1000.0, description="distance of the plane in focus "
                                    "(thinlens only), metres along the optical axis")
    transmittance: float = Field(0.9, gt=0.0, le=1.0, description="lens transmittance (spectrally flat)")
    diffraction: bool = Field(False, description="blur each channel with the Airy pattern of its QE-weighted "
                              "wavelengths at the f-number (integrated over the pixel)")
    blur_sigma_px: float = Field(0.0, ge=0.0, le=20.0, description="Gaussian aberration blur, sigma in NATIVE "
                                 "pixels (the lens does not change with rig.resolution_scale), on axis at "
                                 "blur_f_number_ref (see blur_aperture_exponent, blur_field_growth)")
    blur_f_number_ref: float = Field(4.0, ge=0.7, le=64.0, description="f-number at which blur_sigma_px is "
                                     "quoted; at another f-number N the on-axis aberration blur is blur_sigma_px x "
                                     "(blur_f_number_ref / N)^blur_aperture_exponent")
    blur_aperture_exponent: float = Field(0.0, ge=0.0, le=3.0, description="how the aberration blur grows as "
                                          "the aperture opens, sigma ∝ N^-p (Seidel: spherical p = 3, coma 2, "
                                          "astigmatism and field curvature 1; 0 = the same blur at every f-number)")
    blur_field_growth: float = Field(0.0, ge=0.0, le=10.0, description="field dependence of the aberration blur: "
                                     "sigma(r) = sigma_axis (1 + g (r / r_corner)²), r the radius in the ideal "
                                     "image (off-axis astigmatism, coma and field curvature grow with the field; "
                                     "0 = uniform)")
    lateral_ca_ppm: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="lateral chromatic aberration: radial magnification of R, G, B relative to "
        "the nominal image, parts per million (displacement at radius r = ppm·1e-6·r)")
    axial_ca_um: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="axial (longitudinal) chromatic aberration: where the image of R, G, B forms "
        "relative to the sensor plane along the axis, µm (positive: behind the sensor, so the channel is focused "
        "farther than focus_distance_m). Each channel gets its own focus distance in the depth defocus "
        "(defocus='depth'; a pinhole has none, and the 'render' method does not model it)")
    natural_vignetting: bool = Field(False, description="cos⁴ of the field angle in the light collection")
    vignetting: float = Field(0.0, ge=0.0, lt=1.0, description="mechanical vignetting: fraction of light lost "
                              "at the image corner (two-circle model: the pupil clipped by the lens barrel)")
    vignetting_onset: float = Field(0.6, ge=0.0, lt=1.0, description="radius, as a fraction of the corner "
                                    "radius, where mechanical vignetting starts")
    distortion: tuple[float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0), description="Brown-Conrady (k1, k2, p1, p2), OpenCV convention, on normalised "
        "image coordinates; the images are rectified with the calibration afterwards")
    rectification_error: RectificationErrorConfig = Field(
        default_factory=RectificationErrorConfig, description="calibration error of this camera (see RectificationErrorConfig)")
    defocus: Annotated[Literal["depth", "render", "none"], render_if("renders_defocus")] = Field(
        "none", description="how the thin lens's defocus is made: 'depth' (in the camera stage, from the GT "
        "depth: each pixel's light spread over its circle of confusion, in depth layers; no Monte Carlo noise, "
        "sweepable; approximate at occlusion edges), 'render' (Mitsuba's thinlens sensor: exact, noisy, needs "
        "synth generate) or 'none'. The pinhole model has no defocus: 'depth' reads as 'none' there, 'render' is "
        "refused")
    depth_defocus: RegistryName("synth.camera.optics:DEPTH_DEFOCUS_METHODS") = Field(
        "layered", description="how defocus='depth' spreads the light, a key of DEPTH_DEFOCUS_METHODS: 'layered' "
        "(depth layers composited front to back with their blurred coverage: a blurred foreground edge lets the "
        "background show through, a sharp one hides a blurred background; the default) or 'scatter' (each "
        "pixel spread over its circle of confusion without occlusion, the method before 'layered': bands of "
        "±30-37 % at depth edges)")
    warp_interpolation: Literal["spline3", "opencv_cubic", "opencv_lanczos4"] = Field(
        "spline3", description="interpolation of the lens's own warp (lateral colour + distortion, ideal -> raw): "
        "'spline3' (scipy's interpolating cubic B-spline at exact positions: a spot's centroid moves by the "
        "lateral colour exactly), 'opencv_cubic' (cv2.remap with float32 maps, positions to 1/32 px: about 20x "
        "faster, 0.8 % RMS of the image and 0.016 rad of phase from 'spline3' on the full-resolution plane, X or 'opencv_lanczos4' (5x faster, 0.4 %, "
        "0.008 rad). Measured by `python -m synth.bench.optics warp`")
    rectify_interpolation: Literal["nearest", "linear", "cubic", "lanczos4"] = Field(
        "linear", description="interpolation of the rectification remap (OpenCV), as the user's stereo "
        "pipeline would run it")

    @field_validator("axial_ca_um")
    @classmethod
    def _axial_range(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(x) and abs(x) <= 500.0 for x in v):
            raise ValueError(f"axial_ca_um must be three finite shifts within ±500 µm, got {list(v)}")
        return v

    def channel_focus_distance_m(self, channel: int, focal_length_mm: float) -> float:
        """The distance channel ``channel`` is focused at, m: the thin-lens image of
        ``focus_distance_m`` at ``v = f S / (S - f)`` moved by ``axial_ca_um``, ``1/S_c = 1/S +
        1/(v + δ_c) - 1/v`` (infinity, 1e6 m, where the shift puts the focus beyond it)."""
        d = float(self.axial_ca_um[channel]) * 1e-6
        if d == 0.0:
            return self.focus_distance_m
        f, s = focal_length_mm * 1e-3, self.focus_distance_m
        v = f * s / (s - f)
        inv = 1.0 / s + 1.0 / (v + d) - 1.0 / v
        return 1.0 / inv if inv > 1e-6 else 1e6

    def aberration_sigma_native_px(self, r_rel: Any = 0.0) -> Any:
        """Gaussian aberration blur, sigma in native px, at the relative field radius ``r_rel``
        (1 = the image corner): ``blur_sigma_px (N_ref/N)^p (1 + g r_rel²)``."""
        axis = self.blur_sigma_px * (self.blur_f_number_ref / self.f_number) ** self.blur_aperture_exponent
        return axis * (1.0 + self.blur_field_growth * np.square(r_rel))

    @field_validator("distortion")
    @classmethod
    def _distortion_range(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        k1, k2, p1, p2 = v
        if abs(k1) > 1.0 or abs(k2) > 1.0 or abs(p1) > 0.05 or abs(p2) > 0.05:
            raise ValueError(f"distortion (k1, k2, p1, p2) must satisfy |k1|, |k2| <= 1 and |p1|, |p2| <= 0.05, "
                             f"got {list(v)}")
        return v

    @classmethod
    def _for_model(cls, data: dict[str, Any], model: LensModel) -> dict[str, Any]:
        # a pinhole has no depth of field: the defocus from the depth is none (so that
        # `--set camera.optics.model=pinhole` works over a config that spells out a thin lens's keys)
        if not model.thin_lens and data.get("defocus") == "depth":
            return {**data, "defocus": "none"}
        return data

    @model_validator(mode="after")
    def _defocus_needs_a_thin_lens(self) -> "CameraOpticsConfig":
        if self.defocus != "none" and not self.thin_lens:
            raise ValueError(f"defocus={self.defocus!r} needs a thin lens (model 'thinlens'); the {self.model!r} "
                             f"model has none")
        return self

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


def circle_of_confusion_px(z_m: Any, focus_distance_m: float, aperture_radius: float, fx_px: float) -> Any:
    """Diameter of the defocus blur disc of a point at depth ``z_m``, pixels, for a thin lens with
    entrance-pupil radius ``aperture_radius`` (m) focused at ``focus_distance_m``, imaged with the
    pinhole focal length ``fx_px`` (as Mitsuba's ``thinlens``: the rays from the aperture through
    the focus plane): ``c = 2 R fx |1/Z - 1/S|``.

    >>> round(circle_of_confusion_px(0.5, 1.0, 1.5e-3, 2047.8), 3)
    6.143
    """
    c = 2.0 * aperture_radius * fx_px * np.abs(1.0 / np.asarray(z_m, dtype=np.float64) - 1.0 / focus_distance_m)
    return float(c) if np.ndim(c) == 0 else c


@functools.lru_cache(maxsize=1024)
def disc_kernel(diameter_px: float, oversample: int = 16) -> np.ndarray:
    """The uniform disc of a defocus blur (the circle of confusion), integrated over pixels and
    normalised: float32 [2n+1, 2n+1], read-only (cached: the depth defocus asks for the same
    layer diameters for every image, a fit for thousands). A diameter below one pixel leaves a
    nearly delta kernel.

    >>> k = disc_kernel(3.0); k.shape, round(float(k.sum()), 6), bool(k[1, 1] == k.max())
    ((3, 3), 1.0, True)
    """
    r = max(float(diameter_px), 1e-6) / 2.0
    n = int(math.ceil(r - 0.5)) if r > 0.5 else 0
    size = 2 * n + 1
    s = (np.arange(size * oversample) + 0.5) / oversample - n - 0.5
    xx, yy = np.meshgrid(s, s)
    k = (np.hypot(xx, yy) <= r).reshape(size, oversample, size, oversample).sum(axis=(1, 3)).astype(np.float64)
    if k.sum() == 0:
        k[n, n] = 1.0
    out = (k / k.sum()).astype(np.float32)
    out.setflags(write=False)
    return out


_PROJ_IDEAL: dict[str, Any] = {
    "f_number": 1.8, "focal_length_mm": 6.1, "focus_distance_m": 0.75,
    "lateral_ca_ppm": (0.0, 0.0, 0.0), "distortion": (0.0, 0.0), "falloff_exponent": 0.0,
}


#: the prefiltered defocus stack covers the circles of confusion of this depth range (m)
DEFOCUS_STACK_Z_RANGE_M = (0.4, 2.5)


DEFOCUS_STACK_STEP_PX = 0.25


DEFOCUS_STACK_MAX_LEVELS = 17


PROJECTOR_LENS_MODELS: Registry[LensModel] = Registry("projector lens model")
PROJECTOR_LENS_MODELS.add("pinhole", LensModel("pinhole", False, dict(_PROJ_IDEAL), "an ideal pinhole projector"))
PROJECTOR_LENS_MODELS.add("thinlens", LensModel("thinlens", True, {
    **_PROJ_IDEAL, "lateral_ca_ppm": (400.0, 0.0, -500.0), "distortion": (0.02, 0.0), "falloff_exponent": 2.0},
    "a pico-projector lens at f/1.8 focused at 0.75 m: defocus, lateral colour, radial distortion, cos² fall-off"))


class ProjectorOpticsConfig(LensConfig):
    """``rig.projector.optics``: the projector lens. Missing keys take the model's defaults."""

    LENS_MODELS: ClassVar[Registry[LensModel]] = PROJECTOR_LENS_MODELS

    model: str = Field("thinlens", description="a key of PROJECTOR_LENS_MODELS: pinhole (ideal) or thinlens")
    f_number: float = Field(1.8, ge=0.7, le=32.0, description="the lens f-number (thinlens)")
    focal_length_mm: float = Field(6.1, gt=0.5, le=100.0, description="the lens focal length (sets the aperture "
                                   "diameter f/N of the thin lens)")
    focus_distance_m: float = Field(0.75, gt=0.05, le=1000.0, description="distance of the plane in focus (thinlens)")
    lateral_ca_ppm: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="radial magnification of the R, G, B slide images, ppm")
    distortion: tuple[float, float] = Field((0.0, 0.0), description="radial distortion (k1, k2) of the projected "
                                            "image on normalised coordinates (positive: pincushion)")
    lens_offset: tuple[float, float] = Field(
        (0.0, 0.0), description="(vertical, horizontal) shift of the projected image's centre from the lens axis, "
        "as a fraction of half the image's height / width (the projector industry's offset: 1.0 = '100 %', the "
        "image's bottom edge on the axis; positive: up, right). Real DLPs sit at 100-120 % vertical (TI pico "
        "designs, the XGIMI class), which, untilted, lights only the upper half of the rig's views: the rig's "
        "projector has no tilt, so the default 0 stands for a projector aimed at the views (labelled choice, "
        "not a measurement); shifts are rounded to whole projector pixels")
    falloff_exponent: float = Field(0.0, ge=0.0, le=8.0, description="relative illumination cos^n(θ) of the "
                                    "projected image (θ from the lens axis; 4: the natural cos⁴ law). thinlens "
                                    "default 2: 0.81 at the corner of the default image, inside the 75-90 % "
                                    "ANSI uniformity of small DLP datasheets (projection lenses beat cos⁴, 0.66 "
                                    "there, by design); an approximation, not a measurement")
    defocus: Literal["prefiltered", "aperture"] = Field(
        "prefiltered", description="how the thin lens's defocus is rendered: 'prefiltered' (the pattern "
        "blurred by the circle of confusion at each point's distance, from a stack of disc-blurred patterns "
        "blended between levels 0.25 projector px apart: no Monte Carlo noise) or 'aperture' (a random point "
        "of the lens per sample: exact in the mean, noisy)")

    @field_validator("distortion")
    @classmethod
    def _dist(cls, v: tuple[float, float]) -> tuple[float, float]:
        if any(abs(x) > 0.5 for x in v):
            raise ValueError(f"distortion (k1, k2) must lie within ±0.5, got {list(v)}")
        return v

    @field_validator("lens_offset")
    @classmethod
    def _offset(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not all(math.isfinite(x) and abs(x) <= 10.0 for x in v):
            raise ValueError(f"lens_offset (vertical, horizontal) must lie within ±10 (fractions of half the image), got {list(v)}")
        return v

    @property
    def aperture_radius_m(self) -> float:
        """Entrance-pupil radius ``f / (2N)`` of the projector lens, m."""
        return self.aperture_radius_for(self.focal_length_mm)

    @property
    def warps_slide(self) -> bool:
        """Whether the slide is warped per primary (chromatic aberration or distortion)."""
        return any(self.lateral_ca_ppm) or any(self.distortion)

    def defocus_levels(self, fx_px: float, z_range_m: tuple[float, float] = DEFOCUS_STACK_Z_RANGE_M) -> tuple[float, int]:
        """(step, count) of the disc radii (projector px) of the prefiltered defocus stack: steps
        of at least ``DEFOCUS_STACK_STEP_PX`` up to the largest circle of confusion over
        ``z_range_m`` (nearer or farther points take the last level), at most
        ``DEFOCUS_STACK_MAX_LEVELS`` levels."""
        r_max = max(0.5 * self.circle_of_confusion_px(z, fx_px) for z in z_range_m)
        step = max(DEFOCUS_STACK_STEP_PX, r_max / (DEFOCUS_STACK_MAX_LEVELS - 1))
        return step, int(math.ceil(r_max / step)) + 1

    def circle_of_confusion_px(self, z_m: float, fx_px: float) -> float:
        """Blur-disc diameter of the projected pattern on a plane at ``z_m``, projector pixels:
        ``2 R fx |1/z - 1/S|`` (0 for the pinhole)."""
        return self.coc_px(z_m, fx_px, self.focal_length_mm)
