"""Camera optics in the camera stage: lens blur, chromatic aberration, distortion, vignetting and
the rectification of a real stereo pipeline. Functions of arrays plus the lens config
(:class:`synth.rig.lens.CameraOpticsConfig`) and the camera's intrinsics; never Mitsuba.

The render delivers the *ideal rectified* image (pinhole, or thin lens for defocus): the pixel
grid of the rig's rectified camera. Between that and the sensor, a real lens

1. blurs each channel with its point spread function: the Airy pattern of the f-number at the
   channel's wavelengths (diffraction, :func:`psf_kernel`) convolved with a Gaussian for the
   residual aberrations (``blur_sigma_px``);
2. magnifies each channel slightly differently (lateral chromatic aberration, ``lateral_ca_ppm``:
   the image of channel c is scaled by ``1 + ppm_c·1e-6`` about the principal point);
3. distorts the image (Brown-Conrady ``k1, k2, p1, p2``): the sensor records the *raw*, distorted
   image. 2 and 3 are one remap per channel (:func:`raw_to_ideal_maps`), from raw pixels to the
   ideal positions they see;
4. and loses light off axis (:func:`relative_illumination`): cos⁴ of the field angle (natural
   vignetting) times the two-circle model of mechanical vignetting.

Steps 1-4 give the optical image on the sensor (:func:`optical_image`), in the light collection of
the sensor stage. After the sensor and the ISP, the stereo pipeline rectifies the linear image with
OpenCV (``initUndistortRectifyMap`` + ``remap``, :func:`rectify`) using the *calibrated* lens: with
an exact calibration it returns the ideal rectified geometry, carrying the resampling loss of the
two warps; a calibration error (``rectification_error``) leaves the small homography it implies,
whose vertical offsets :func:`rectification_residual` measures. The GT is never warped: it is the
ideal rectified geometry.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from scipy import optimize, special

from synth.errors import ConfigError
from synth.registry import Registry
from synth.rig.geometry import PinholeCamera
from synth.rig.lens import CameraOpticsConfig, aperture_radius_m, disc_kernel

__all__ = [
    "OpticsPlan",
    "airy_psf",
    "channel_wavelengths_nm",
    "mechanical_vignetting",
    "optical_image",
    "optics_plan",
    "psf_kernel",
    "raw_to_ideal_maps",
    "rectification_residual",
    "rectify",
    "vertical_disparity_residual",
    "relative_illumination",
]

F32Array = npt.NDArray[np.float32]

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-14)
_INTERPOLATION = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC,
                  "lanczos4": cv2.INTER_LANCZOS4}
#: Airy energy left outside the diffraction kernel: its radius r keeps 1 - 2λN/(π² r) of the
#: energy (the asymptote of 1 - J0² - J1²); the far tail (a faint veil) is dropped and the kernel
#: renormalised
_PSF_TAIL = 0.02
_PSF_MAX_RADIUS_PX = 16


# --------------------------------------------------------------------------------------------
# Defocus from the depth
# --------------------------------------------------------------------------------------------

#: spacing of the depth layers of :func:`defocus_by_depth` (circle-of-confusion diameters, px)
DEFOCUS_LAYER_STEP_PX = 0.5
#: depth given to pixels without a surface (m): far, effectively at infinity
FAR_DEPTH_M = 1e3


def signed_coc_px(depth_m: np.ndarray, cam: PinholeCamera, optics: CameraOpticsConfig,
                  focus_distance_m: float | None = None) -> np.ndarray:
    """Per pixel, the signed circle-of-confusion diameter (render px) of a thin lens focused at
    ``focus_distance_m`` (default the lens's): ``2 R fx (1/z - 1/S)``, positive in front of the
    focus plane. It grows with 1/z, so it also orders the pixels by depth (nearer: larger)."""
    z = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, FAR_DEPTH_M).astype(np.float64)
    s = optics.focus_distance_m if focus_distance_m is None else focus_distance_m
    r = aperture_radius_m(cam.focal_length_mm, optics.f_number)
    return 2.0 * r * cam.fx_px * (1.0 / z - 1.0 / s)


def coc_diameter_px(depth_m: np.ndarray, cam: PinholeCamera, optics: CameraOpticsConfig) -> np.ndarray:
    """Per pixel, the circle-of-confusion diameter (render px) of a thin lens focused at
    ``focus_distance_m``: ``2 R fx |1/z - 1/S|`` (``synth.rig.lens.circle_of_confusion_px``)."""
    return np.abs(signed_coc_px(depth_m, cam, optics))


def _hat(x: np.ndarray, layer: int) -> np.ndarray:
    return np.clip(1.0 - np.abs(x - layer), 0.0, None).astype(np.float32)


def _disc_blur(a: np.ndarray, diameter_px: float) -> np.ndarray:
    # OpenCV drops a trailing singleton channel: keep the input's shape
    return cv2.filter2D(a, -1, disc_kernel(diameter_px), borderType=cv2.BORDER_REFLECT).reshape(a.shape)


def defocus_scatter(image: F32Array, coc_px: np.ndarray) -> F32Array:
    """The scatter of earlier releases: every pixel's light spread over its own circle of
    confusion, in layers of the unsigned diameter ``DEFOCUS_LAYER_STEP_PX`` apart,
    ``Σ_l disc(d_l) ⊛ (image · w_l)`` with hat weights w_l. Conserves light and is exact for a
    fronto-parallel surface, but ignores occlusion: at a depth edge a blurred foreground spreads
    over the background without hiding it, and a blurred background spreads over the foreground
    (bands of ±30-37 % on two equal-radiance planes)."""
    c = np.abs(coc_px)
    n = int(math.ceil(float(c.max()) / DEFOCUS_LAYER_STEP_PX)) if c.size else 0
    if n == 0:
        return image
    out = np.zeros_like(image, dtype=np.float32)
    x = c / DEFOCUS_LAYER_STEP_PX
    for layer in range(n + 1):
        w = _hat(x, layer)
        if not w.any():
            continue
        src = image * w[..., None]
        out += src if layer == 0 else _disc_blur(src, layer * DEFOCUS_LAYER_STEP_PX)
    return out


#: layers of :func:`defocus_layered` hide the layers at least this many steps behind them (a
#: continuous surface spread over two neighbouring layers does not occlude itself)
OCCLUSION_GAP_LAYERS = 2


def _support(m: np.ndarray, diameter_px: float) -> tuple[slice, slice] | None:
    """The rows and columns where the layer weight ``m`` is non-zero, grown by the disc's radius
    (the part of the image a layer's blur can reach); None for an empty layer. Blurring the crop
    equals blurring the whole image there: outside the layer the weight is 0, and the crop meets
    the image border only where the image's own border (reflected) is."""
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if not rows.size:
        return None
    r = disc_kernel(diameter_px).shape[0] // 2 if diameter_px > 0 else 0
    h, w = m.shape
    return (slice(max(0, rows[0] - r), min(h, rows[-1] + r + 1)), slice(max(0, cols[0] - r), min(w, cols[-1] + r + 1)))


def defocus_layered(image: F32Array, coc_px: np.ndarray) -> F32Array:
    """Thin-lens defocus with occlusion: layered compositing with coverage, front to back.

    The pixels are split into layers of the *signed* circle of confusion ``c`` (which orders them
    by depth) ``DEFOCUS_LAYER_STEP_PX`` apart, with hat weights w_l. Each layer's light and its
    coverage are blurred by the layer's disc, ``C_l = disc(|c_l|) ⊛ (image · w_l)``,
    ``A_l = disc(|c_l|) ⊛ w_l``, and composited front to back: a layer is seen through the
    transmittance ``T_l = Π_k (1 - A_k)`` of the layers ``OCCLUSION_GAP_LAYERS`` or more steps in
    front of it, ``out = Σ_l T_l C_l / Σ_l T_l A_l``. The normalisation stands in for what the
    pinhole image lacks, the background hidden behind a foreground that the lens partly sees
    around: it is filled with the visible neighbourhood of the same layer (``C_l / A_l``). So a
    blurred foreground edge becomes semi-transparent over the background, a sharp foreground
    hides a blurred background, and equal radiances stay flat across any depth edge.

    References
    ----------
    M. Kraus and M. Strengert, "Depth-of-field rendering by pyramidal image processing",
    Computer Graphics Forum 26(3), 2007 (layers, coverage, disocclusion by normalised blur).
    S. Lee, G. J. Kim and S. Choi, "Real-time depth-of-field rendering using point splatting on
    per-pixel layers", Computer Graphics Forum 27(7), 2008.
    """
    c = np.asarray(coc_px, dtype=np.float64)
    if not c.size or float(np.abs(c).max()) == 0.0:
        return image
    x = c / DEFOCUS_LAYER_STEP_PX
    lo, hi = int(math.floor(float(x.min()))), int(math.ceil(float(x.max())))
    h, w = c.shape
    out = np.zeros(image.shape, np.float32)
    weight = np.zeros((h, w), np.float32)
    trans = np.ones((h, w), np.float32)
    pending: list[tuple[int, np.ndarray]] = []  # coverages not yet applied to ``trans``
    for layer in range(hi, lo - 1, -1):  # nearest first
        while pending and pending[0][0] >= layer + OCCLUSION_GAP_LAYERS:
            trans *= 1.0 - np.minimum(pending.pop(0)[1], 1.0)
        m = _hat(x, layer)
        box = _support(m, abs(layer) * DEFOCUS_LAYER_STEP_PX)
        if box is None:
            continue
        d = abs(layer) * DEFOCUS_LAYER_STEP_PX
        cov = np.zeros((h, w), np.float32)
        ys, xs = box
        mb = np.ascontiguousarray(m[ys, xs])
        src = image[ys, xs] * mb[..., None]
        if d > 0:  # blurred within the layer's bounding box (the kernel's reach around it)
            src, mb = _disc_blur(src, d), _disc_blur(mb, d)
        cov[ys, xs] = mb
        out[ys, xs] += trans[ys, xs, None] * src
        weight[ys, xs] += trans[ys, xs] * mb
        pending.append((layer, cov))
    np.maximum(weight, 1e-6, out=weight)
    out /= weight[..., None]
    return out


#: ``fn(image [H, W, C] float32, signed circle of confusion [H, W] px) -> defocused image``
DEPTH_DEFOCUS_METHODS: Registry[Callable[[F32Array, np.ndarray], F32Array]] = Registry("depth defocus method")
DEPTH_DEFOCUS_METHODS.add("layered", defocus_layered)
DEPTH_DEFOCUS_METHODS.add("scatter", defocus_scatter)


def defocus_by_depth(image: F32Array, depth_m: np.ndarray, cam: PinholeCamera, optics: CameraOpticsConfig) -> F32Array:
    """Thin-lens defocus of the ideal (pinhole) image from its depth, by
    ``optics.depth_defocus`` (:data:`DEPTH_DEFOCUS_METHODS`): ``layered`` (occlusion-aware, the
    default, :func:`defocus_layered`) or ``scatter`` (:func:`defocus_scatter`); with axial colour
    (``axial_ca_um``) each channel about its own focus distance
    (:meth:`~synth.rig.lens.CameraOpticsConfig.channel_focus_distance_m`). The error against
    the ``render`` method is measured by ``python -m synth.bench.optics defocus``."""
    fn = DEPTH_DEFOCUS_METHODS.get_method(optics.depth_defocus, key="camera.optics.depth_defocus")
    if not any(optics.axial_ca_um):
        return fn(image, signed_coc_px(depth_m, cam, optics))
    # axial colour: each channel defocused about its own focus distance
    out = np.empty(image.shape, np.float32)
    for c in range(image.shape[-1]):
        s_c = optics.channel_focus_distance_m(c, cam.focal_length_mm)
        out[..., c] = fn(np.ascontiguousarray(image[..., c:c + 1]), signed_coc_px(depth_m, cam, optics, s_c))[..., 0]
    return out


# --------------------------------------------------------------------------------------------
# Blur: diffraction and aberrations
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def channel_wavelengths_nm(qe_name: str) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Per camera channel (R, G, B): wavelengths (nm) and weights (sum 1) of the channel's photon
    response ``QE_c(λ)·λ`` to an equal-energy spectrum, on the QE table's grid."""
    from synth.rig.spectra import camera_qe

    qe = camera_qe(qe_name)
    out = []
    for c in range(3):
        w = qe.values[:, c] * qe.wavelength_nm
        keep = w > 1e-3 * w.max()
        out.append((np.asarray(qe.wavelength_nm[keep]), np.asarray(w[keep] / w[keep].sum())))
    return tuple(out)


def airy_psf(r_um: npt.ArrayLike, wavelength_nm: float, f_number: float) -> np.ndarray:
    """Airy intensity of a circular aperture at image-side f-number N, normalised to unit volume
    (per µm²): ``I(r) = (π / (4 λ² N²)) · (2 J1(x) / x)²`` with ``x = π r / (λ N)``. Its first zero
    is at ``r = 1.22 λ N``, which encircles 83.8 % of the energy.

    >>> round(float(airy_psf(0.0, 550.0, 4.0)), 5)
    0.16227
    """
    lam_um = wavelength_nm * 1e-3
    x = math.pi * np.asarray(r_um, dtype=np.float64) / (lam_um * f_number)
    with np.errstate(invalid="ignore", divide="ignore"):
        core = np.where(x > 1e-8, 2.0 * special.j1(x) / x, 1.0)
    return core**2 * math.pi / (4.0 * lam_um**2 * f_number**2)


def _pixel_integrated(psf_fn, radius_px: int, pitch_um: float, oversample: int) -> np.ndarray:
    """``k[i, j] = ∫∫_pixel(i, j) psf`` on a (2R+1)² grid of pixels of side ``pitch_um``."""
    n = 2 * radius_px + 1
    s = (np.arange(n * oversample) + 0.5) / oversample - radius_px - 0.5  # sub-pixel centres, px
    xx, yy = np.meshgrid(s, s)
    fine = psf_fn(np.hypot(xx, yy) * pitch_um) * (pitch_um / oversample) ** 2
    return fine.reshape(n, oversample, n, oversample).sum(axis=(1, 3))


@functools.lru_cache(maxsize=32)
def psf_kernel(optics: CameraOpticsConfig, pixel_pitch_um: float, native_pixel_pitch_um: float, channel: int,
               qe_name: str, sigma_native_px: float | None = None) -> np.ndarray | None:
    """The lens PSF of one channel as a normalised float32 convolution kernel at the render pitch:
    the polychromatic Airy pattern (the channel's wavelengths, :func:`channel_wavelengths_nm`) at the
    working f-number, integrated over the pixel, convolved with a Gaussian of ``sigma_native_px``
    native pixels (default the lens's on-axis aberration blur at its f-number,
    :meth:`~synth.rig.lens.CameraOpticsConfig.aberration_sigma_native_px`). None when the lens is
    ideal (no blur)."""
    if sigma_native_px is None:
        sigma_native_px = float(optics.aberration_sigma_native_px(0.0))
    sigma_px = sigma_native_px * native_pixel_pitch_um / pixel_pitch_um
    kernel: np.ndarray | None = None
    if optics.diffraction:
        wl, wt = channel_wavelengths_nm(qe_name)[channel]
        n = optics.f_number

        def poly(r_um: np.ndarray) -> np.ndarray:
            return sum(w * airy_psf(r_um, float(lam), n) for lam, w in zip(wl, wt))

        lam_max = float(wl[np.cumsum(wt) >= 0.99][0])
        r_um = 2.0 * lam_max * 1e-3 * n / (math.pi**2 * _PSF_TAIL)
        radius = int(min(max(1, math.ceil(r_um / pixel_pitch_um)), _PSF_MAX_RADIUS_PX))
        oversample = int(min(64, max(8, math.ceil(8 * pixel_pitch_um / (lam_max * 1e-3 * n)))))
        kernel = _pixel_integrated(poly, radius, pixel_pitch_um, oversample)
    if sigma_px > 0:
        r = int(max(1, math.ceil(4.0 * sigma_px)))
        x = np.arange(-r, r + 1, dtype=np.float64)
        # the Gaussian integrated over each pixel (erf differences), separable
        g1 = special.erf((x + 0.5) / (math.sqrt(2) * sigma_px)) - special.erf((x - 0.5) / (math.sqrt(2) * sigma_px))
        g = np.outer(g1, g1)
        kernel = g if kernel is None else cv2.filter2D(np.pad(kernel, r), -1, g, borderType=cv2.BORDER_CONSTANT)
    if kernel is None:
        return None
    kernel = kernel / kernel.sum()
    out = kernel.astype(np.float32)
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------------------------
# Geometry: chromatic aberration, distortion, rectification
# --------------------------------------------------------------------------------------------


def _pixel_points(width: int, height: int) -> np.ndarray:
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u.ravel(), v.ravel()], axis=-1)


def _distortion(optics: CameraOpticsConfig) -> np.ndarray:
    return np.asarray(optics.distortion, dtype=np.float64)


@functools.lru_cache(maxsize=12)
def raw_to_ideal_maps(cam: PinholeCamera, distortion: tuple[float, float, float, float],
                      ca_ppm: float) -> tuple[F32Array, F32Array] | None:
    """For every raw (distorted) pixel of one channel, the ideal rectified position it sees:
    float32 maps (x, y) [H, W] for ``cv2.remap``. The channel's image is magnified by
    ``1 + ca_ppm·1e-6`` about the principal point (lateral colour), then undistorted with the true
    lens (``cv2.undistortPoints``, iterated to 1e-14). None when the map is the identity."""
    if not any(distortion) and ca_ppm == 0:
        return None
    pts = _pixel_points(cam.width_px, cam.height_px)
    c = np.array([cam.cx_px, cam.cy_px])
    nominal = c + (pts - c) / (1.0 + ca_ppm * 1e-6)
    if any(distortion):
        ideal = cv2.undistortPoints(nominal[:, None, :], cam.K, np.asarray(distortion), None, cam.K,
                                    criteria=_UNDISTORT_CRITERIA)[:, 0, :]
    else:
        ideal = nominal
    shape = (cam.height_px, cam.width_px)
    mx = np.ascontiguousarray(ideal[:, 0].reshape(shape), dtype=np.float32)
    my = np.ascontiguousarray(ideal[:, 1].reshape(shape), dtype=np.float32)
    mx.setflags(write=False)
    my.setflags(write=False)
    return mx, my


def _rotation(rotation_deg: tuple[float, float, float]) -> np.ndarray:
    rvec = np.radians(np.asarray(rotation_deg, dtype=np.float64))
    return cv2.Rodrigues(rvec)[0]


@functools.lru_cache(maxsize=8)
def rectification_maps(cam: PinholeCamera, optics: CameraOpticsConfig) -> tuple[F32Array, F32Array] | None:
    """The stereo pipeline's rectification (``cv2.initUndistortRectifyMap``) with the *calibrated*
    lens: the true distortion, intrinsics with ``1 + focal_error``, and the rotation error as the
    rectification rotation. For every rectified pixel, the raw pixel it takes. None: identity."""
    err = optics.rectification_error
    if not any(optics.distortion) and err.is_zero():
        return None
    k_cal = cam.K.copy()
    k_cal[0, 0] *= 1.0 + err.focal_error
    k_cal[1, 1] *= 1.0 + err.focal_error
    m1, m2 = cv2.initUndistortRectifyMap(k_cal, _distortion(optics), _rotation(err.rotation_deg), cam.K,
                                         (cam.width_px, cam.height_px), cv2.CV_32FC1)
    m1.setflags(write=False)
    m2.setflags(write=False)
    return m1, m2


@functools.lru_cache(maxsize=4)
def rectification_residual(cam: PinholeCamera, optics: CameraOpticsConfig) -> dict[str, Any]:
    """Where each pixel of the rectified output really looks, against the ideal rectified
    geometry: ``T(u) = raw_to_ideal(rectification(u)) − u`` (G channel, px). An exact
    calibration gives ~0 (the map round trip, < 1e-3 px); a calibration error gives the residual
    of its homography. Returns the maps (``dx``, ``dy``, float32 [H, W]) and max/RMS statistics
    over the pixels whose raw source lies on the sensor."""
    rect = rectification_maps(cam, optics)
    h, w = cam.height_px, cam.width_px
    if rect is None:
        z = np.zeros((h, w), np.float32)
        return {"dx": z, "dy": z, "max_abs_dy_px": 0.0, "rms_dy_px": 0.0, "max_abs_dx_px": 0.0, "rms_dx_px": 0.0,
                "valid_fraction": 1.0}
    m1, m2 = rect
    src = np.stack([m1.ravel(), m2.ravel()], axis=-1).astype(np.float64)
    if any(optics.distortion):
        ideal = cv2.undistortPoints(src[:, None, :], cam.K, _distortion(optics), None, cam.K,
                                    criteria=_UNDISTORT_CRITERIA)[:, 0, :]
    else:
        ideal = src
    pts = _pixel_points(w, h)
    d = (ideal - pts).reshape(h, w, 2)
    inside = ((m1 >= 0) & (m1 <= w - 1) & (m2 >= 0) & (m2 <= h - 1))
    dx, dy = d[..., 0][inside], d[..., 1][inside]
    maps = d.astype(np.float32)
    maps.setflags(write=False)
    return {
        "dx": maps[..., 0], "dy": maps[..., 1],
        "max_abs_dy_px": float(np.abs(dy).max()) if dy.size else 0.0,
        "rms_dy_px": float(np.sqrt(np.mean(dy**2))) if dy.size else 0.0,
        "max_abs_dx_px": float(np.abs(dx).max()) if dx.size else 0.0,
        "rms_dx_px": float(np.sqrt(np.mean(dx**2))) if dx.size else 0.0,
        "valid_fraction": float(inside.mean()),
    }


def vertical_disparity_residual(dy_left: np.ndarray, dy_right: np.ndarray, disparity_px: np.ndarray,
                                valid: np.ndarray) -> dict[str, float]:
    """The vertical disparity the rectification leaves at each left pixel with GT: the rectified
    left pixel (u, v) shows the scene point at v + dy_L(u, v), its match in the rectified right
    image at (u - d, v) shows it at v + dy_R(u - d, v): the residual is dy_R(u - d, v) - dy_L(u, v)
    (px; 0 for an exact calibration). ``valid``: bool [H, W], pixels with a correspondence."""
    h, w = dy_left.shape
    v, u = np.nonzero(valid & np.isfinite(disparity_px))
    if u.size == 0:
        return {"max_abs_px": 0.0, "rms_px": 0.0, "pixels": 0}
    ur = u - disparity_px[v, u].astype(np.float64)
    ok = (ur >= 0) & (ur <= w - 1)
    u, v, ur = u[ok], v[ok], ur[ok]
    # linear interpolation of the right map along the row
    u0 = np.floor(ur).astype(np.int64)
    u1 = np.minimum(u0 + 1, w - 1)
    f = ur - u0
    dyr = (1 - f) * dy_right[v, u0] + f * dy_right[v, u1]
    r = dyr - dy_left[v, u]
    return {"max_abs_px": float(np.abs(r).max()) if r.size else 0.0,
            "rms_px": float(np.sqrt(np.mean(r**2))) if r.size else 0.0, "pixels": int(r.size)}


# --------------------------------------------------------------------------------------------
# Vignetting
# --------------------------------------------------------------------------------------------


def _circle_overlap_fraction(d: np.ndarray, rho: float) -> np.ndarray:
    """Area of the unit circle inside a circle of radius ``rho >= 1`` at centre distance ``d``,
    as a fraction of π (the pupil clipped by a barrel aperture)."""
    d = np.asarray(d, dtype=np.float64)
    out = np.ones_like(d)
    part = (d > rho - 1.0) & (d < rho + 1.0)
    dd = np.maximum(d[part], 1e-12)
    a1 = np.arccos(np.clip((dd**2 + 1.0 - rho**2) / (2.0 * dd), -1.0, 1.0))
    a2 = np.arccos(np.clip((dd**2 + rho**2 - 1.0) / (2.0 * dd * rho), -1.0, 1.0))
    tri = 0.5 * np.sqrt(np.clip((-dd + 1 + rho) * (dd + 1 - rho) * (dd - 1 + rho) * (dd + 1 + rho), 0, None))
    out[part] = (a1 + rho**2 * a2 - tri) / math.pi
    out[d >= rho + 1.0] = 0.0
    return out


@functools.lru_cache(maxsize=32)
def _barrel_geometry(loss_at_corner: float, onset: float) -> tuple[float, float]:
    """(c, rho): barrel radius rho = 1 + c·onset and pupil offset c at the corner such that the
    corner keeps ``1 - loss_at_corner`` of its light."""
    target = 1.0 - loss_at_corner

    def f(c: float) -> float:
        return float(_circle_overlap_fraction(np.array([c]), 1.0 + c * onset)[0]) - target

    hi = 1.0
    while f(hi) > 0:
        hi *= 2.0
    c = optimize.brentq(f, 1e-9, hi, xtol=1e-13)
    return c, 1.0 + c * onset


def mechanical_vignetting(r_rel: npt.ArrayLike, loss_at_corner: float, onset: float) -> np.ndarray:
    """Relative illumination of mechanical vignetting at radius ``r_rel`` (1 = the image corner):
    the unit pupil seen through a barrel aperture of radius rho whose centre moves out linearly
    with the field, ``d = c·r_rel``; 1 up to ``onset``, ``1 - loss_at_corner`` at the corner."""
    r = np.asarray(r_rel, dtype=np.float64)
    if loss_at_corner == 0:
        return np.ones_like(r)
    c, rho = _barrel_geometry(float(loss_at_corner), float(onset))
    return _circle_overlap_fraction(c * r, rho)


@functools.lru_cache(maxsize=8)
def relative_illumination(cam: PinholeCamera, optics: CameraOpticsConfig) -> F32Array | None:
    """float32 [H, W]: the light a raw pixel receives relative to the axis, cos⁴θ (θ the field
    angle of the ideal ray the pixel sees) times :func:`mechanical_vignetting`. None: no
    vignetting."""
    if not optics.natural_vignetting and optics.vignetting == 0:
        return None
    maps = raw_to_ideal_maps(cam, tuple(optics.distortion), 0.0)
    if maps is None:
        v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    else:
        u, v = maps[0].astype(np.float64), maps[1].astype(np.float64)
    x = (u - cam.cx_px) / cam.fx_px
    y = (v - cam.cy_px) / cam.fy_px
    r2 = x * x + y * y
    out = np.ones_like(r2)
    if optics.natural_vignetting:
        out /= (1.0 + r2) ** 2  # cos⁴θ with tan²θ = r²
    if optics.vignetting > 0:
        corner = math.hypot(0.5 * (cam.width_px - 1) / cam.fx_px, 0.5 * (cam.height_px - 1) / cam.fy_px)
        out *= mechanical_vignetting(np.sqrt(r2) / corner, optics.vignetting, optics.vignetting_onset)
    res = out.astype(np.float32)
    res.setflags(write=False)
    return res


# --------------------------------------------------------------------------------------------
# Field-dependent aberration blur
# --------------------------------------------------------------------------------------------


def field_radius_rel(cam: PinholeCamera) -> np.ndarray:
    """float64 [H, W]: each pixel's radius from the principal point in the ideal image, relative to
    the corner's."""
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    corner = math.hypot(0.5 * (cam.width_px - 1), 0.5 * (cam.height_px - 1))
    return np.hypot(u - cam.cx_px, v - cam.cy_px) / corner


@functools.lru_cache(maxsize=8)
def field_blur_weight(cam: PinholeCamera, optics: CameraOpticsConfig) -> F32Array | None:
    """float32 [H, W]: the weight of the corner's PSF (the Gaussian at ``sigma_axis (1 + g)``)
    against the axis's PSF in the field-dependent blur (``blur_field_growth`` g): linear in the
    variance, ``w = (σ(r)² - σ_axis²) / (σ_corner² - σ_axis²)``, so that the blend of the two kernels
    has the second moment of the Gaussian of σ(r) (convolved with the same diffraction pattern).
    None: the blur does not depend on the field."""
    if optics.blur_field_growth == 0 or optics.blur_sigma_px == 0:
        return None
    s_axis = float(optics.aberration_sigma_native_px(0.0))
    s_corner = float(optics.aberration_sigma_native_px(1.0))
    s_r = optics.aberration_sigma_native_px(field_radius_rel(cam))
    w = ((s_r**2 - s_axis**2) / (s_corner**2 - s_axis**2)).astype(np.float32)
    w.setflags(write=False)
    return w


# --------------------------------------------------------------------------------------------
# The plan and the stage
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OpticsPlan:
    """Everything the camera stage applies for one camera and lens (kernels and maps are cached)."""

    cam: PinholeCamera
    optics: CameraOpticsConfig
    kernels: tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]
    raw_maps: tuple[tuple[F32Array, F32Array] | None, ...]
    illumination: F32Array | None
    rect_maps: tuple[F32Array, F32Array] | None
    #: the PSF at the image corner per channel, and its weight per pixel (field-dependent blur)
    corner_kernels: tuple[np.ndarray | None, ...] = (None, None, None)
    field_weight: F32Array | None = None

    @property
    def forms_image(self) -> bool:
        """Whether the lens changes the optical image (defocus, blur, aberration, distortion,
        vignetting)."""
        return (self.optics.defocus == "depth" or any(k is not None for k in self.kernels)
                or any(m is not None for m in self.raw_maps) or self.illumination is not None)

    @property
    def axial_ca_active(self) -> bool:
        """Whether the channels defocus with their own focus distances (``axial_ca_um`` with
        ``defocus: depth``)."""
        return self.optics.defocus == "depth" and any(self.optics.axial_ca_um)

    @property
    def is_identity(self) -> bool:
        """No image-space effect at all (the pinhole model)."""
        return not self.forms_image and self.rect_maps is None

    def info(self) -> dict[str, Any]:
        """What meta.json records of the optics of this camera."""
        res = rectification_residual(self.cam, self.optics)
        return {
            "stage": "optics",
            "model": self.optics.model,
            "config": self.optics.model_dump(mode="json"),
            "defocus": self.optics.defocus,
            "thin_lens_render": self.optics.renders_defocus,
            "psf_kernel_size_px": [None if k is None else int(k.shape[0]) for k in self.kernels],
            "aberration_sigma_native_px": {"axis": float(self.optics.aberration_sigma_native_px(0.0)),
                                           "corner": float(self.optics.aberration_sigma_native_px(1.0))},
            "axial_ca": {"active": self.axial_ca_active,
                         "focus_distance_m": [self.optics.channel_focus_distance_m(c, self.cam.focal_length_mm)
                                              for c in range(3)]},
            "corner_relative_illumination": None if self.illumination is None else float(
                min(self.illumination[0, 0], self.illumination[-1, -1], self.illumination[0, -1],
                    self.illumination[-1, 0])),
            "rectification_residual": {k: v for k, v in res.items() if k not in ("dx", "dy")},
        }


def optics_plan(cam: PinholeCamera, optics: CameraOpticsConfig, qe_name: str) -> OpticsPlan:
    """The kernels and maps of one camera's lens at the render resolution (cached)."""
    kernels = tuple(psf_kernel(optics, cam.pixel_pitch_um, cam.native_pixel_pitch_um, c, qe_name) for c in range(3))
    dist = tuple(float(x) for x in optics.distortion)
    raw_maps = tuple(raw_to_ideal_maps(cam, dist, float(optics.lateral_ca_ppm[c])) for c in range(3))
    weight = field_blur_weight(cam, optics)
    corner: tuple[np.ndarray | None, ...] = (None, None, None)
    if weight is not None:
        s_corner = float(optics.aberration_sigma_native_px(1.0))
        corner = tuple(psf_kernel(optics, cam.pixel_pitch_um, cam.native_pixel_pitch_um, c, qe_name, s_corner)
                       for c in range(3))
    return OpticsPlan(cam, optics, kernels, raw_maps, relative_illumination(cam, optics),
                      rectification_maps(cam, optics), corner, weight)


def _warp_opencv(flag: int) -> Callable[[F32Array, tuple[F32Array, F32Array]], F32Array]:
    def warp(ch: F32Array, maps: tuple[F32Array, F32Array]) -> F32Array:
        """``cv2.remap`` with the float32 maps (OpenCV tabulates the sub-pixel positions to 1/32 px);
        light is never negative; raw pixels whose ray leaves the rendered field get 0."""
        mx, my = maps
        out = cv2.remap(ch, mx, my, flag, borderMode=cv2.BORDER_REFLECT)  # scipy's 'reflect'
        h, w = ch.shape
        out[(mx < -0.5) | (mx > w - 0.5) | (my < -0.5) | (my > h - 0.5)] = 0.0
        np.maximum(out, 0.0, out=out)
        return out

    return warp


def _warp(ch: F32Array, maps: tuple[F32Array, F32Array]) -> F32Array:
    """``out[v, u] = ch(my[v, u], mx[v, u])`` by the interpolating cubic B-spline
    (``scipy.ndimage.map_coordinates``, order 3, prefiltered): exact sub-pixel positions (OpenCV's
    ``remap`` quantises them to 1/32 px and its bicubic kernel moves a spot's centroid by up to
    0.05 px, as large as the chromatic aberration it should model). Light is never negative
    (the spline's overshoot is clipped at 0); raw pixels whose ray leaves the rendered field get 0."""
    from scipy import ndimage

    mx, my = maps
    h, w = ch.shape
    out = ndimage.map_coordinates(ch, (my, mx), order=3, mode="reflect", output=np.float32)
    outside = (mx < -0.5) | (mx > w - 0.5) | (my < -0.5) | (my > h - 0.5)
    out[outside] = 0.0
    np.maximum(out, 0.0, out=out)
    return out


#: the lens warp's interpolation (``camera.optics.warp_interpolation``): ``fn(channel, maps)``
WARP_METHODS: Registry[Callable[[F32Array, tuple[F32Array, F32Array]], F32Array]] = Registry("lens warp interpolation")
WARP_METHODS.add("opencv_cubic", _warp_opencv(cv2.INTER_CUBIC))
WARP_METHODS.add("opencv_lanczos4", _warp_opencv(cv2.INTER_LANCZOS4))
WARP_METHODS.add("spline3", _warp)


def optical_image(rate: F32Array, plan: OpticsPlan, depth_m: np.ndarray | None = None) -> F32Array:
    """The ideal rectified image (float32 [H, W, 3], any linear unit) -> the optical image on the
    raw sensor: defocus from the depth (``defocus: depth``, :func:`defocus_by_depth`; ``depth_m``
    the GT z-depth [H, W]), then per channel the PSF blur, the chromatic-aberration + distortion
    warp (:data:`WARP_METHODS`, ``warp_interpolation``), then the relative illumination."""
    if not plan.forms_image:
        return rate
    if plan.optics.defocus == "depth":
        if depth_m is None:
            raise ConfigError("camera.optics.defocus=depth needs the GT depth of the camera (depth{i}.exr)")
        rate = defocus_by_depth(rate, depth_m, plan.cam, plan.optics)
    out = np.empty_like(rate, dtype=np.float32)
    for c in range(3):
        ch = np.ascontiguousarray(rate[..., c], dtype=np.float32)
        k = plan.kernels[c]
        if k is not None:
            blurred = cv2.filter2D(ch, -1, k, borderType=cv2.BORDER_REFLECT)
            if plan.field_weight is not None:  # the field-dependent blur: axis and corner PSFs blended
                corner = cv2.filter2D(ch, -1, plan.corner_kernels[c], borderType=cv2.BORDER_REFLECT)
                blurred += plan.field_weight * (corner - blurred)
            ch = blurred
        m = plan.raw_maps[c]
        if m is not None:
            ch = WARP_METHODS.get_method(plan.optics.warp_interpolation, key="camera.optics.warp_interpolation")(ch, m)
        out[..., c] = ch
    if plan.illumination is not None:
        out *= plan.illumination[..., None]
    return out


def rectify(image: np.ndarray, plan: OpticsPlan) -> np.ndarray:
    """Rectify a raw-frame image (the ISP's linear RGB, [H, W, 3]) with the calibrated lens, as
    the stereo pipeline does (``cv2.remap`` with ``rectify_interpolation``); pixels whose source
    falls off the sensor are 0. The identity when nothing distorts or miscalibrates."""
    if plan.rect_maps is None:
        return image
    m1, m2 = plan.rect_maps
    flag = _INTERPOLATION[plan.optics.rectify_interpolation]
    return cv2.remap(np.ascontiguousarray(image), m1, m2, flag, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
