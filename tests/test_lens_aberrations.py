"""Axial chromatic aberration and the field- and aperture-dependent aberration blur of the camera
lens (``camera.optics.axial_ca_um``, ``blur_aperture_exponent``, ``blur_field_growth``) against
closed forms written here: the blur disc of a channel focused behind the sensor (thin lens,
``d = 2 R fx δ / (v (v + δ))`` with the image distance ``v = f S / (S - f)``: second moment
d²/16 per axis), and the Gaussian's variance σ(r)² = (σ₀ (N_ref/N)^p (1 + g r²))² at field radius
r, each measured on point images (a pixel-integrated kernel adds 1/12 px² per axis)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from synth.camera import optics as opt
from synth.rig.geometry import RigConfig, build_rig
from synth.rig.lens import CameraOpticsConfig

QE = "camera_qe_imx249_approx"


def camera(width_px: int = 320, height_px: int = 200):
    return build_rig(RigConfig(resolution_scale=1.0, camera={"width_px": width_px, "height_px": height_px}), 1280, 720).left


def ideal_thin(**kw) -> CameraOpticsConfig:
    base = dict(model="thinlens", diffraction=False, blur_sigma_px=0.0, lateral_ca_ppm=(0.0, 0.0, 0.0),
                axial_ca_um=(0.0, 0.0, 0.0), natural_vignetting=False, vignetting=0.0,
                distortion=(0.0, 0.0, 0.0, 0.0), defocus="none", blur_field_growth=0.0, blur_aperture_exponent=0.0)
    return CameraOpticsConfig(**{**base, **kw})


def spot_variance(img: np.ndarray, u: int, v: int, half: int) -> float:
    """Per-axis variance (px²) of the spot at (u, v), the mean of x and y."""
    win = img[v - half:v + half + 1, u - half:u + half + 1].astype(np.float64)
    y, x = np.mgrid[-half:half + 1, -half:half + 1]
    m = win.sum()
    cx, cy = (win * x).sum() / m, (win * y).sum() / m
    return float(0.5 * ((win * (x - cx) ** 2).sum() / m + (win * (y - cy) ** 2).sum() / m))


@pytest.mark.parametrize("delta_um", [(100.0, 0.0, -60.0), (40.0, 0.0, 150.0)])
def test_axial_colour_blurs_each_channel_by_its_focus_shift(delta_um):
    """A point on the focus plane: G (no shift) stays a point, R and B spread over discs of the
    thin-lens diameter of their image-plane shift."""
    cam = camera()
    lens = ideal_thin(f_number=2.0, focus_distance_m=0.75, defocus="depth", axial_ca_um=delta_um)
    img = np.zeros((cam.height_px, cam.width_px, 3), np.float32)
    img[100, 160] = 1.0
    depth = np.full(img.shape[:2], 0.75)
    plan = opt.optics_plan(cam, lens, QE)
    assert plan.axial_ca_active
    out = opt.optical_image(img, plan, depth)
    f, s = 12e-3, 0.75
    v = f * s / (s - f)
    radius = f / (2 * 2.0)
    for c in range(3):
        d = delta_um[c] * 1e-6
        diam = 2 * radius * cam.fx_px * abs(d) / (v * (v + d))
        var = spot_variance(out[..., c], 160, 100, 14)
        if d == 0:
            assert var == 0.0
        else:
            assert var == pytest.approx(diam**2 / 16 + 1 / 12, rel=0.04)
        assert out[..., c].sum() == pytest.approx(1.0, rel=1e-5)


def test_channel_focus_distance_inverts_the_thin_lens_equation():
    lens = ideal_thin(focus_distance_m=0.75, axial_ca_um=(50.0, 0.0, -50.0))
    f = 12e-3
    for c, sign in ((0, 1), (2, -1)):
        s_c = lens.channel_focus_distance_m(c, 12.0)
        v_c = 1.0 / (1.0 / f - 1.0 / s_c)  # where the sensor channel's own lens images S_c ...
        v = f * 0.75 / (0.75 - f)
        # ... is the sensor plane v for a lens whose own focus of S is at v + δ
        assert 1.0 / s_c + 1.0 / v == pytest.approx(1.0 / 0.75 + 1.0 / (v + sign * 50e-6), rel=1e-12)
        assert (s_c > 0.75) == (sign > 0) and v_c > 0


def test_pinhole_has_no_axial_colour():
    plan = opt.optics_plan(camera(), CameraOpticsConfig(model="pinhole", axial_ca_um=(10.0, 0.0, 10.0)), QE)
    assert not plan.axial_ca_active and plan.optics.defocus == "none"


@pytest.mark.parametrize("f_number", [1.4, 4.0])
def test_aberration_blur_grows_with_the_field_and_the_aperture(f_number):
    """Spots along the diagonal: the per-axis variance minus the pixel's 1/12 is σ(r)² with
    σ(r) = σ₀ (4/N)^1 (1 + 1.0 r²)."""
    cam = camera(400, 300)
    lens = ideal_thin(f_number=f_number, blur_sigma_px=0.8, blur_f_number_ref=4.0, blur_aperture_exponent=1.0,
                      blur_field_growth=1.0)
    img = np.zeros((cam.height_px, cam.width_px, 3), np.float32)
    spots = [(int(round(cam.cx_px + t * 0.5 * (cam.width_px - 1))), int(round(cam.cy_px + t * 0.5 * (cam.height_px - 1))))
             for t in (0.0, 0.35, 0.6, 0.8)]
    for u, v in spots:
        img[v, u] = 1.0
    out = opt.optical_image(img, opt.optics_plan(cam, lens, QE))
    corner = math.hypot(0.5 * (cam.width_px - 1), 0.5 * (cam.height_px - 1))
    for u, v in spots:
        r = math.hypot(u - cam.cx_px, v - cam.cy_px) / corner
        sigma = 0.8 * (4.0 / f_number) * (1.0 + r**2)
        half = int(math.ceil(5 * sigma)) + 2
        assert spot_variance(out[..., 1], u, v, half) - 1 / 12 == pytest.approx(sigma**2, rel=0.04)


def test_the_aperture_and_field_terms_off_give_the_uniform_blur_bit_for_bit():
    cam = camera()
    rng = np.random.default_rng(0)
    img = rng.random((cam.height_px, cam.width_px, 3)).astype(np.float32)
    a = opt.optical_image(img, opt.optics_plan(cam, ideal_thin(blur_sigma_px=0.5, diffraction=True), QE))
    b = opt.optical_image(img, opt.optics_plan(cam, ideal_thin(blur_sigma_px=0.5, diffraction=True, f_number=2.0,
                                                               blur_f_number_ref=2.0, blur_aperture_exponent=2.0), QE))
    c = opt.optical_image(img, opt.optics_plan(cam, ideal_thin(blur_sigma_px=0.5, diffraction=True, f_number=2.0,
                                                               blur_aperture_exponent=0.0), QE))
    assert np.array_equal(b, c)  # at the reference f-number the exponent does nothing
    assert opt.optics_plan(cam, ideal_thin(blur_sigma_px=0.5), QE).field_weight is None
    assert not np.array_equal(a, b)  # the f-number changes the diffraction


@pytest.mark.parametrize("method", ["spline3", "opencv_cubic", "opencv_lanczos4"])
def test_every_lens_warp_moves_a_resolved_spot_by_magnification_times_radius(method):
    """Lateral colour of 1500 ppm on a Gaussian spot (σ 1.5 px, what the PSF leaves of a point)
    near the corner: the centroid moves by ppm·1e-6·r (0.30 px here), within 0.002 px for the
    B-spline; OpenCV's remap (positions tabulated to 1/32 px, its kernels) overshoots by up to
    0.07 px (measured 0.066 cubic, 0.029 Lanczos; light within 0.3 %), which is why 'spline3' is the default. The spot's
    light grows by the magnification's area, (1 + ppm·1e-6)²."""
    cam = camera(400, 300)
    u0, v0 = cam.width_px - 40.0, cam.height_px - 30.0
    y, x = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    spot = np.exp(-((x - u0) ** 2 + (y - v0) ** 2) / (2 * 1.5**2))
    img = np.repeat(spot[..., None], 3, axis=2).astype(np.float32)
    lens = ideal_thin(lateral_ca_ppm=(1500.0, 0.0, 0.0), warp_interpolation=method)
    out = opt.optical_image(img, opt.optics_plan(cam, lens, QE))[..., 0].astype(np.float64)
    r = math.hypot(u0 - cam.cx_px, v0 - cam.cy_px)
    m = out.sum()
    cx, cy = (out * x).sum() / m, (out * y).sum() / m
    shift = 1500e-6 * r
    assert math.hypot(cx - u0, cy - v0) == pytest.approx(shift, abs=0.002 if method == "spline3" else 0.07)
    assert m == pytest.approx(spot.sum() * (1 + 1500e-6) ** 2, rel=2e-4 if method == "spline3" else 3e-3)
