"""Camera optics against closed forms: thin-lens defocus, the Airy PSF, lateral chromatic
aberration, cos⁴ and mechanical vignetting, distortion + rectification, calibration errors, the
pixel area at a resolution scale, the projector white balance, the identity model and the
invariance of the GT files.

Renders are small real Mitsuba renders (no mocks); the image-space effects are functions of
arrays, so most tests feed them synthetic images with a known answer."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import special
from synthtest import run_synth, tiny_config

from synth.camera import optics as opt
from synth.camera.isp import ProjectorWhite, illuminant_wb_gains
from synth.camera.pipeline import CameraSetup, develop_camera
from synth.camera.ppn import ppn
from synth.camera.config import PpnConfig
from synth.camera.sensor import pixel_etendue_m2_sr, simulate_raw
from synth.camera.config import SensorConfig
from synth.config import config_from_dict, load_config
from synth.errors import ConfigError
from synth.rig.geometry import build_rig
from synth.rig.config import RigConfig
from synth.rig.lens import (
    CameraOpticsConfig,
    aperture_radius_m,
    circle_of_confusion_px,
    working_f_number,
)

QE = "camera_qe_imx249_approx"


def rig_at(scale: float):
    return build_rig(RigConfig(resolution_scale=scale), 1280, 720)


def pinhole(**kw) -> CameraOpticsConfig:
    return CameraOpticsConfig(model="pinhole", **kw)


# --------------------------------------------------------------------------------------------
# Config: models carry their defaults; old keys say where they went
# --------------------------------------------------------------------------------------------


def test_pinhole_model_is_ideal_and_thinlens_is_realistic():
    p = CameraOpticsConfig(model="pinhole")
    assert not p.thin_lens and not p.diffraction and p.blur_sigma_px == 0 and p.lateral_ca_ppm == (0, 0, 0)
    assert not p.natural_vignetting and p.vignetting == 0 and p.distortion == (0, 0, 0, 0)
    t = CameraOpticsConfig()
    assert t.model == "thinlens" and t.thin_lens and t.diffraction and t.natural_vignetting
    assert t.lateral_ca_ppm != (0, 0, 0) and any(t.distortion)
    # a key next to the model overrides its default only
    mixed = CameraOpticsConfig(model="pinhole", lateral_ca_ppm=(300, 0, -300))
    assert mixed.lateral_ca_ppm == (300, 0, -300) and not mixed.diffraction


def test_optics_keys_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"camera\.optics.*unknown camera lens model 'fisheye'"):
        config_from_dict({"camera": {"optics": {"model": "fisheye"}}})
    with pytest.raises(ConfigError, match=r"camera\.optics\.f_number"):
        config_from_dict({"camera": {"optics": {"f_number": -1}}})
    with pytest.raises(ConfigError, match=r"camera\.sensor\.f_number: this key moved: use camera\.optics\.f_number"):
        config_from_dict({"camera": {"sensor": {"f_number": 4}}})
    with pytest.raises(ConfigError, match=r"camera\.sensor\.pixel_pitch_um: this key moved: use rig\.camera\.pixel_pitch_um"):
        config_from_dict({"camera": {"sensor": {"pixel_pitch_um": 5.86}}})


def test_thin_lens_closed_forms():
    # the figure: f/4, 12 mm, focus 1 m, a point at 0.5 m blurs over about 6 px
    r = aperture_radius_m(12.0, 4.0)
    assert r == pytest.approx(1.5e-3)
    assert circle_of_confusion_px(0.5, 1.0, r, 2047.8) == pytest.approx(6.14, abs=0.01)
    # the default focus (0.75 m, the harmonic mean of 0.5-1.5 m) balances both ends of the range
    c_near = circle_of_confusion_px(0.5, 0.75, r, 2047.8)
    c_far = circle_of_confusion_px(1.5, 0.75, r, 2047.8)
    assert c_near == pytest.approx(c_far, rel=1e-9) and c_near == pytest.approx(4.1, abs=0.05)
    # bellows factor at 0.75 m: N (1 + f/(S - f))
    assert working_f_number(4.0, 12.0, 0.75) == pytest.approx(4.0 * (1 + 0.012 / 0.738))


# --------------------------------------------------------------------------------------------
# Defocus: the thin-lens render against the circle of confusion
# --------------------------------------------------------------------------------------------


def _disc_kernel(diameter_px: float, oversample: int = 16) -> np.ndarray:
    """Uniform disc of the given diameter, integrated over pixels, normalised."""
    r = diameter_px / 2
    n = int(math.ceil(r)) + 1
    s = (np.arange((2 * n + 1) * oversample) + 0.5) / oversample - n - 0.5
    xx, yy = np.meshgrid(s, s)
    fine = (np.hypot(xx, yy) <= r).astype(np.float64)
    k = fine.reshape(2 * n + 1, oversample, 2 * n + 1, oversample).sum(axis=(1, 3))
    return (k / k.sum()).astype(np.float32)


DEFOCUS_SCALE = 0.15  # 288x180: fx = 307.2 px, 5 projector px per camera px
DEFOCUS_N = 1.0  # aperture radius 6 mm, to get a few pixels of blur at this small resolution
FRINGE = {"scramble": "none", "cell_px": 4, "period_cells": 10}  # a 40-projector-px fringe = 8 camera px
FRINGE_PERIOD_PX = 8.0


@pytest.fixture(scope="module")
def defocus_renders(spectral_inputs):
    from synth.render.passes import render_sample
    from synth.render.config import RenderConfig
    from synth.rig.pattern import make_pattern
    from synth.rig.config import PatternConfig
    from synth.scene.analytic import plane_scene

    pattern = make_pattern(PatternConfig(**FRINGE))
    rcfg = RenderConfig(projector_spp=64, ambient_spp=4, projector_max_depth=2, projector_spectral="primary")
    rig = build_rig(RigConfig(resolution_scale=DEFOCUS_SCALE, projector={"optics": {"model": "pinhole"}}), 1280, 720)
    out = {}
    for z in (0.5, 1.0):
        spec = plane_scene(z, ambient_radiance_w_m2_sr_nm=0.0)
        lens = CameraOpticsConfig(model="thinlens", f_number=DEFOCUS_N, focus_distance_m=1.0, defocus="render")
        out["pin", z] = render_sample(spec, rig, pattern.rgb, spectral_inputs, rcfg, 1, passes=("projector",)).projector[0]
        out["thin", z] = render_sample(spec, rig, pattern.rgb, spectral_inputs, rcfg, 1, passes=("projector",),
                                       lenses=(lens, lens)).projector[0]
    return rig, out


def _mean_modulation(img: np.ndarray) -> float:
    h, w, _ = img.shape
    m = ppn(img.astype(np.float64), PpnConfig(min_modulation=0)).modulation
    return float(m[h // 4: 3 * h // 4, w // 4: 3 * w // 4].mean())


@pytest.mark.render
def test_defocus_modulation_follows_the_circle_of_confusion(defocus_renders):
    rig, r = defocus_renders
    c = circle_of_confusion_px(0.5, 1.0, aperture_radius_m(12.0, DEFOCUS_N), rig.left.fx_px)
    assert c == pytest.approx(3.69, abs=0.01)
    pin, thin = r["pin", 0.5], r["thin", 0.5]
    # prediction: the pinhole image blurred by the uniform disc of the CoC (a linear operation on
    # the passes, so it commutes with the channel mixing of the QE)
    predicted = cv2.filter2D(pin, -1, _disc_kernel(c), borderType=cv2.BORDER_REFLECT)
    m_pin, m_thin, m_pred = _mean_modulation(pin), _mean_modulation(thin), _mean_modulation(predicted)
    # the disc's MTF at the fringe, 2 J1(x)/x at x = π c / T, sets the scale of the effect
    x = math.pi * c / FRINGE_PERIOD_PX
    assert m_pred / m_pin == pytest.approx(2 * special.j1(x) / x, abs=0.08)
    assert m_pred / m_pin < 0.8  # the effect is large enough for the test to mean something
    # measured: prediction 0.754, thin-lens render 0.770, 2 J1(x)/x 0.760; the issue asks 10 %
    assert m_thin / m_pin == pytest.approx(m_pred / m_pin, rel=0.10)


@pytest.mark.render
def test_defocus_from_depth_matches_the_thin_lens_render_on_a_plane(defocus_renders):
    """``defocus: depth`` (the camera stage spreads each pixel over its circle of confusion from
    the GT depth) against Mitsuba's thin lens on the fronto-parallel plane, where the depth
    method has no occlusion to get wrong."""
    rig, r = defocus_renders
    lens = CameraOpticsConfig(model="thinlens", f_number=DEFOCUS_N, focus_distance_m=1.0, defocus="depth")
    depth = np.full(r["pin", 0.5].shape[:2], 0.5, np.float32)
    post = opt.defocus_by_depth(r["pin", 0.5], depth, rig.left, lens)
    m_pin, m_thin, m_post = _mean_modulation(r["pin", 0.5]), _mean_modulation(r["thin", 0.5]), _mean_modulation(post)
    # measured: thin-lens render 0.770, depth method 0.753 (its discs are integrated over whole pixels)
    assert m_post / m_pin == pytest.approx(m_thin / m_pin, rel=0.05)
    assert float(post.mean()) == pytest.approx(float(r["pin", 0.5].mean()), rel=1e-4)  # light is conserved


@pytest.mark.render
def test_plane_at_the_focus_distance_is_as_sharp_as_the_pinhole(defocus_renders):
    _, r = defocus_renders
    m_pin, m_thin = _mean_modulation(r["pin", 1.0]), _mean_modulation(r["thin", 1.0])
    # measured 0.99998 at 64 spp (the residual is Monte Carlo noise of the aperture)
    assert m_thin / m_pin == pytest.approx(1.0, abs=0.03)


# --------------------------------------------------------------------------------------------
# Lens blur: diffraction
# --------------------------------------------------------------------------------------------


def test_airy_psf_closed_forms():
    lam, n = 550.0, 4.0
    zero = 1.21967 * lam * 1e-3 * n  # first zero of J1, r = 1.22 λ N (µm)
    assert airy_at(zero, lam, n) < 1e-10 * airy_at(0.0, lam, n)
    r = np.linspace(0.0, zero, 20001)
    ee = np.trapezoid(2 * np.pi * r * opt.airy_psf(r, lam, n), r)
    assert ee == pytest.approx(0.8378, abs=2e-4)  # energy within the first dark ring
    # FWHM of the Airy disc: 1.029 λ N
    rr = np.linspace(0, zero, 200001)
    half = rr[np.argmin(np.abs(opt.airy_psf(rr, lam, n) / opt.airy_psf(0.0, lam, n) - 0.5))]
    assert 2 * half == pytest.approx(1.0290 * lam * 1e-3 * n, rel=2e-3)


def airy_at(r_um: float, lam: float, n: float) -> float:
    return float(opt.airy_psf(np.array([r_um]), lam, n)[0])


def test_psf_kernel_is_normalised_and_wider_for_red_than_blue():
    o = pinhole(diffraction=True)
    ks = [opt.psf_kernel(o, 5.86, 5.86, c, QE) for c in range(3)]
    assert all(abs(float(k.sum()) - 1.0) < 1e-5 for k in ks)
    # peak (encircled energy in the central pixel) falls with the wavelength: R < G < B
    assert ks[0].max() < ks[1].max() < ks[2].max()
    # a Gaussian aberration of sigma s native px has variance s² (render px at scale 1)
    g = opt.psf_kernel(pinhole(blur_sigma_px=1.5), 5.86, 5.86, 1, QE).astype(np.float64)
    r = (g.shape[0] - 1) // 2
    x = np.arange(-r, r + 1)
    var = float((g.sum(axis=0) * x**2).sum())
    assert var == pytest.approx(1.5**2 + 1 / 12, rel=0.02)  # + the pixel box's 1/12
    # the ideal lens has no kernel at all
    assert opt.psf_kernel(pinhole(), 5.86, 5.86, 1, QE) is None


# --------------------------------------------------------------------------------------------
# Lateral chromatic aberration
# --------------------------------------------------------------------------------------------


def _spot_image(cam, centres, sigma=1.2):
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    img = np.zeros((cam.height_px, cam.width_px), np.float64)
    for (x, y) in centres:
        img += np.exp(-((u - x) ** 2 + (v - y) ** 2) / (2 * sigma**2))
    return np.repeat(img[..., None], 3, axis=2).astype(np.float32)


def _centroid(img: np.ndarray, x: float, y: float, half: int = 8) -> tuple[float, float]:
    x0, y0 = int(round(x)), int(round(y))
    win = img[y0 - half:y0 + half + 1, x0 - half:x0 + half + 1].astype(np.float64)
    v, u = np.mgrid[y0 - half:y0 + half + 1, x0 - half:x0 + half + 1]
    return float((win * u).sum() / win.sum()), float((win * v).sum() / win.sum())


def test_lateral_ca_displaces_each_channel_by_magnification_times_radius():
    cam = rig_at(0.5).left  # 960x600
    ppm = (800.0, 0.0, -1200.0)
    corner = (cam.width_px - 20.0, cam.height_px - 20.0)
    img = _spot_image(cam, [corner, (cam.cx_px, cam.cy_px)])
    plan = opt.optics_plan(cam, pinhole(lateral_ca_ppm=ppm), QE)
    out = opt.optical_image(img, plan)
    r = np.hypot(corner[0] - cam.cx_px, corner[1] - cam.cy_px)
    gx, gy = _centroid(out[..., 1], *corner)
    assert (gx, gy) == pytest.approx(corner, abs=1e-3)  # G: zero ppm, unmoved
    for c in (0, 2):
        cx, cy = _centroid(out[..., c], *corner)
        d = math.hypot(cx - gx, cy - gy)
        assert d == pytest.approx(abs(ppm[c]) * 1e-6 * r, rel=0.02)  # 0.63 px and 0.95 px here
        outward = (cx - gx) * (corner[0] - cam.cx_px) + (cy - gy) * (corner[1] - cam.cy_px)
        assert np.sign(outward) == np.sign(ppm[c])
        # the centre does not move
        assert _centroid(out[..., c], cam.cx_px, cam.cy_px) == pytest.approx((cam.cx_px, cam.cy_px), abs=1e-3)


# --------------------------------------------------------------------------------------------
# Vignetting and the pixel area
# --------------------------------------------------------------------------------------------


def test_mechanical_vignetting_two_circle_model():
    r = np.array([0.0, 0.3, 0.6, 0.8, 1.0])
    v = opt.mechanical_vignetting(r, 0.2, 0.6)
    assert v[:3] == pytest.approx([1.0, 1.0, 1.0])  # up to the onset nothing is clipped
    assert v[-1] == pytest.approx(0.8, abs=1e-9)  # the configured loss at the corner
    assert np.all(np.diff(v) <= 1e-12)
    # overlap of two unit circles at distance 1: 2π/3 - √3/2, over π
    assert opt._circle_overlap_fraction(np.array([1.0]), 1.0)[0] == pytest.approx(
        (2 * math.pi / 3 - math.sqrt(3) / 2) / math.pi)


def _flat_electrons(setup: CameraSetup, radiance: float = 1e17) -> np.ndarray:
    """Mean electrons of a flat white field through a camera's light collection (no noise)."""
    from synth.camera.sensor import passes_to_electrons

    cam = setup.camera
    flat = np.full((cam.height_px, cam.width_px, 3), radiance, np.float32)
    return passes_to_electrons(flat, None, setup.sensor.model_copy(update={"exposure_s": 1e-3}), setup.etendue_m2_sr)


@pytest.mark.render
def test_white_plane_follows_cos4(spectral_inputs):
    """A white Lambertian plane under the constant ambient light (uniform radiance, rendered)
    through a lens with natural vignetting only: each pixel gets cos⁴θ of the axis."""
    from synth.render.passes import render_sample
    from synth.render.config import RenderConfig
    from synth.rig.pattern import make_pattern
    from synth.rig.config import PatternConfig
    from synth.scene.analytic import plane_scene

    rig = rig_at(0.1)
    cam = rig.left
    spec = plane_scene(0.8, width_m=4.0, height_m=3.0, reflectance=0.9, ambient_radiance_w_m2_sr_nm=1e-3)
    rcfg = RenderConfig(projector_spp=4, ambient_spp=64, projector_max_depth=2)
    amb = render_sample(spec, rig, make_pattern(PatternConfig()).rgb, spectral_inputs, rcfg, 2, passes=("ambient",)).ambient[0]
    setup = CameraSetup(cam, pinhole(natural_vignetting=True), SensorConfig(), None, QE)  # type: ignore[arg-type]
    sensor = SensorConfig(noise=False, dark_current_e_per_s=0.0, auto_exposure=True, exposure_s=1.0)
    raw, _ = simulate_raw(None, amb, sensor, None, setup.etendue_m2_sr,
                          lambda r: opt.optical_image(r, opt.optics_plan(cam, setup.optics, QE)))
    e = raw.astype(np.float64) - sensor.black_level_dn
    raw0, _ = simulate_raw(None, amb, sensor.model_copy(update={"auto_exposure": False,
                                                                "exposure_s": _["exposure_s_used"]}),
                           None, setup.etendue_m2_sr)
    e0 = raw0.astype(np.float64) - sensor.black_level_dn
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    cos4 = 1.0 / (1.0 + ((u - cam.cx_px) / cam.fx_px) ** 2 + ((v - cam.cy_px) / cam.fy_px) ** 2) ** 2
    ratio = e / e0
    assert cos4.min() < 0.65  # the corner of this field of view: cos⁴(28.9°) = 0.586
    np.testing.assert_allclose(ratio[2:-2, 2:-2], cos4[2:-2, 2:-2], rtol=0.01)


def test_binned_pixel_collects_its_whole_area():
    """At rig.resolution_scale s a render pixel is a bin of (1/s)² native pixels: a flat field
    gives (1/s)² the electrons of a native pixel at the same exposure (README, rig docstring)."""
    e = {}
    for s in (1.0, 0.5, 0.25):
        cam = build_rig(RigConfig(resolution_scale=s, camera={"width_px": 64, "height_px": 40}), 1280, 720).left
        setup = CameraSetup(cam, pinhole(), SensorConfig(), None, QE)  # type: ignore[arg-type]
        e[s] = float(_flat_electrons(setup).mean())
    assert e[0.5] / e[1.0] == pytest.approx(4.0, rel=1e-6)
    assert e[0.25] / e[1.0] == pytest.approx(16.0, rel=1e-6)
    # and a native pixel collects what the EMVA model's light collection says: A π/(4N²) τ L t
    assert e[1.0] == pytest.approx((5.86e-6) ** 2 * math.pi / 64 * 0.9 * 1e17 * 1e-3, rel=1e-6)
    assert pixel_etendue_m2_sr(5.86 * 2, 4.0, 0.9) == pytest.approx(4 * pixel_etendue_m2_sr(5.86, 4.0, 0.9))


# --------------------------------------------------------------------------------------------
# Distortion and rectification
# --------------------------------------------------------------------------------------------


def _smooth_image(cam, seed=0, sigma=2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.random((cam.height_px, cam.width_px, 3)).astype(np.float32)
    return cv2.GaussianBlur(img, (0, 0), sigma)


def test_rectification_undoes_distortion_within_the_resampling_error():
    cam = rig_at(0.5).left
    o = pinhole(distortion=(-0.05, 0.02, 1e-4, -1e-4))
    plan = opt.optics_plan(cam, o, QE)
    # geometry: the composed maps return every pixel to itself
    res = opt.rectification_residual(cam, o)
    assert res["max_abs_dx_px"] < 1e-3 and res["max_abs_dy_px"] < 1e-3
    # image: distort (the lens) then rectify (the calibration) against the same two resamplings
    # as pure half-pixel shifts, the worst interpolation phase
    img = _smooth_image(cam)
    back = opt.rectify(opt.optical_image(img, plan), plan)
    m = 40
    err = np.sqrt(np.mean((back - img)[m:-m, m:-m] ** 2))
    shift = np.float32([[1, 0, 0.5], [0, 1, 0.5]])
    unshift = np.float32([[1, 0, -0.5], [0, 1, -0.5]])
    s = cv2.warpAffine(img, shift, (cam.width_px, cam.height_px), flags=cv2.INTER_CUBIC)
    s = cv2.warpAffine(s, unshift, (cam.width_px, cam.height_px), flags=cv2.INTER_LINEAR)
    ref = np.sqrt(np.mean((s - img)[m:-m, m:-m] ** 2))
    assert err <= 1.05 * ref
    # and the distortion is real: without the rectification the image is far off
    raw = opt.optical_image(img, plan)
    assert np.sqrt(np.mean((raw - img)[m:-m, m:-m] ** 2)) > 3 * ref


def test_rectification_error_gives_the_predicted_vertical_offset():
    cam = rig_at(0.5).left
    pitch_deg = 0.1
    o = pinhole(rectification_error={"rotation_deg": (pitch_deg, 0.0, 0.0)})
    res = opt.rectification_residual(cam, o)
    # the rectification rotates the rays by the angle about x: at the principal point the image
    # moves vertically by fy·tan(angle) (the homography K R K⁻¹)
    predicted = cam.fy_px * math.tan(math.radians(pitch_deg))
    cy, cx = int(round(cam.cy_px)), int(round(cam.cx_px))
    assert abs(float(res["dy"][cy, cx])) == pytest.approx(predicted, rel=0.01)
    assert res["rms_dy_px"] == pytest.approx(predicted, rel=0.05)
    # and in the image: a spot at the principal point moves by that much in the rectified image
    spot = (cam.cx_px, cam.cy_px)
    out = opt.rectify(_spot_image(cam, [spot], sigma=1.5), opt.optics_plan(cam, o, QE))
    mx, my = _centroid(out[..., 1], *spot)
    assert abs(my - spot[1]) == pytest.approx(predicted, rel=0.01) and abs(mx - spot[0]) < 0.01
    # a focal error e of the calibration scales the image about the principal point: the
    # rectified pixel v takes the raw pixel cy + (1 + e)(v - cy), dy = e (v - cy)
    of = pinhole(rectification_error={"focal_error": 0.002})
    rf = opt.rectification_residual(cam, of)
    for v in (5, cy, cam.height_px - 3):
        assert float(rf["dy"][v, cx]) == pytest.approx(0.002 * (v - cam.cy_px), abs=1e-4)


def test_vertical_disparity_residual_pairs_the_matches():
    h, w = 20, 40
    dl = np.zeros((h, w), np.float32)
    dr = np.tile(np.linspace(0.0, 3.9, w, dtype=np.float32), (h, 1))  # grows 0.1 px per column
    disp = np.full((h, w), 10.0, np.float32)
    valid = np.zeros((h, w), bool)
    valid[:, 15:] = True
    r = opt.vertical_disparity_residual(dl, dr, disp, valid)
    # left column u sees its match at u - 10 in the right image: dy_R = 0.1 (u - 10)
    cols = np.arange(15, w) - 10
    assert r["max_abs_px"] == pytest.approx(0.1 * cols.max(), abs=1e-5)
    assert r["rms_px"] == pytest.approx(math.sqrt(np.mean((0.1 * cols) ** 2)), abs=1e-5)


# --------------------------------------------------------------------------------------------
# White balance under the projector (issue 15's fault: the WB ignored the LED powers)
# --------------------------------------------------------------------------------------------


def test_projector_white_uses_the_led_powers():
    eq = illuminant_wb_gains(QE, ProjectorWhite("projector_led_approx", (1.0, 1.0, 1.0)))
    real = illuminant_wb_gains(QE, ProjectorWhite("projector_led_approx", (0.35, 0.45, 0.30)))
    assert abs(real[0] / eq[0] - 1) > 0.1 and abs(real[2] / eq[2] - 1) > 0.1


def _means(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(mean of the linearised image, mean of the 8-bit values) over the central half of a
    sample's PNG, linearised with the tone curve its meta.json records."""
    from synth.camera.isp import u8_to_linear

    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[..., ::-1]
    tone = json.loads((path.parent / "meta.json").read_text())["cameras"][0]["isp"]["tone"]["curve"]
    h, w, _ = im.shape
    win = (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4))
    lin = u8_to_linear(im, tone)[win].reshape(-1, 3).astype(np.float64).mean(axis=0)
    return lin, im[win].reshape(-1, 3).astype(np.float64).mean(axis=0)


@pytest.mark.render
def test_grey_plane_under_the_projector_comes_out_neutral(tmp_path):
    """The issue's check, as a user runs it: ``synth render scenes/plane_1m.yaml --config
    render_configs/default.yaml``. Round one gave im0.png a mean of (130, 179, 146): R/G 0.72,
    B/G 0.81, because the 'projector' white ignored the LEDs' powers.

    Two renders: the speckle pattern, and a uniform bright projection (a = 0.95, b ≈ 0; a dim one
    would let the plane's D65 ambient light tint it: the projector's gamma makes drive 0.5 emit
    22 % of full white, and the ambient then pulls R/G to 0.966). The default tone
    curve is linear (a machine-vision camera's), so the 8-bit means of both are neutral; with
    ``isp.tone: srgb`` the concave curve shifts a speckle's 8-bit mean colour by its per-channel
    modulation (up to 5 %), which is why the linearised mean is checked as well."""
    repo = Path(__file__).resolve().parents[1]
    base = ("render", str(repo / "scenes" / "plane_1m.yaml"), "--config", str(repo / "render_configs" / "default.yaml"))
    run_synth(*base, "--out", str(tmp_path / "speckle"))
    run_synth(*base, "--out", str(tmp_path / "grey"), "--set", "pattern={a: 0.95, b: 0.001}")
    lin, u8 = _means(tmp_path / "speckle" / "im0.png")
    # measured 0.989 / 1.031 with the native-pitch mosaic (a full-resolution render of the same
    # scene, the native camera itself, gives 0.982 / 1.045; the big-pixel sensor 1.000 / 1.018): the
    # plane's dim D65 ambient light is bluer than the projector, and the native pixels' dark speckle
    # cells sit near the black level. Round one's white (the LEDs' powers ignored) gave 0.72 / 0.81.
    assert lin[0] / lin[1] == pytest.approx(1.0, abs=0.05) and lin[2] / lin[1] == pytest.approx(1.0, abs=0.05)
    assert u8[0] / u8[1] == pytest.approx(1.0, abs=0.05) and u8[2] / u8[1] == pytest.approx(1.0, abs=0.05)
    lin, u8 = _means(tmp_path / "grey" / "im0.png")
    # measured 0.990 / 1.008 in 8 bit (0.9998 / 0.9999 without the ambient light)
    assert u8[0] / u8[1] == pytest.approx(1.0, abs=0.03) and u8[2] / u8[1] == pytest.approx(1.0, abs=0.03)
    meta = json.loads((tmp_path / "grey" / "meta.json").read_text())
    assert meta["cameras"][0]["illuminant_for_wb_ccm"].startswith("projector white")


# --------------------------------------------------------------------------------------------
# Identity model and GT invariance
# --------------------------------------------------------------------------------------------


def _digests(folder: Path, names) -> dict[str, str]:
    return {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in names}


GT_FILES = ("disp0.pfm", "disp1.pfm", "depth0.exr", "depth1.exr", "mask0nocc.png", "mask1nocc.png",
            "mask0lit.png", "mask1lit.png", "calib.txt", "normal0.exr", "normal1.exr")


@pytest.fixture(scope="module")
def optics_samples(tmp_path_factory):
    """One tiny scene rendered with the pinhole model, the default thin lens, and the thin lens
    with a calibration error of the right camera."""
    d = tmp_path_factory.mktemp("optics")
    cfg = tiny_config(d / "tiny.yaml", seed=4)
    repo = Path(__file__).resolve().parents[1]
    scene = str(repo / "scenes" / "example_000.yaml")
    out = {}
    for name, sets in (
        ("pinhole", ["camera.optics.model=pinhole"]),
        ("thinlens", []),
        ("miscal", ["camera.optics_right={model: thinlens, rectification_error: {rotation_deg: [0.2, 0, 0]}}"]),
    ):
        out[name] = d / name
        run_synth("render", scene, "--config", str(cfg), "--out", str(out[name]), *sum((["--set", s] for s in sets), []))
    return out


@pytest.mark.render
def test_gt_files_are_identical_whatever_the_optics(optics_samples):
    ref = _digests(optics_samples["pinhole"], GT_FILES)
    for name in ("thinlens", "miscal"):
        assert _digests(optics_samples[name], GT_FILES) == ref, name
    # ... while the images differ
    assert _digests(optics_samples["thinlens"], ["im0.png"]) != _digests(optics_samples["pinhole"], ["im0.png"])


@pytest.mark.render
def test_meta_records_the_optics_and_the_rectification_residual(optics_samples):
    m = json.loads((optics_samples["miscal"] / "meta.json").read_text())
    assert m["cameras"][1]["optics"]["config"]["rectification_error"]["rotation_deg"] == [0.2, 0.0, 0.0]
    cal = build_rig(load_config(None, ["rig.resolution_scale=0.05"]).rig, 1280, 720).right
    predicted = cal.fy_px * math.tan(math.radians(0.2))
    assert m["cameras"][1]["optics"]["rectification_residual"]["rms_dy_px"] == pytest.approx(predicted, rel=0.05)
    assert m["rectification_vertical_disparity_px"]["rms_px"] == pytest.approx(predicted, rel=0.05)
    exact = json.loads((optics_samples["thinlens"] / "meta.json").read_text())
    assert exact["rectification_vertical_disparity_px"]["max_abs_px"] < 1e-3
    assert exact["cameras"][0]["optics"]["defocus"] == "depth"  # the thin lens's default: blur from the GT depth
    assert exact["cameras"][0]["optics"]["thin_lens_render"] is False
    assert exact["cameras"][0]["optics"]["corner_relative_illumination"] < 0.7


def test_pinhole_model_adds_nothing_to_the_camera_stages():
    """The identity model: ``optics: {model: pinhole}`` develops a pass exactly as the sensor
    and ISP stages alone do (no optics call anywhere), bit for bit."""
    from synth.camera.isp import isp_clip_matrix, process_raw
    from synth.camera.config import IspConfig
    from synth.camera.pipeline import temporal_noise_rng
    from synth.camera.ppn import ppn_to_u8

    cam = rig_at(0.05).left
    rng = np.random.default_rng(5)
    proj = (rng.random((cam.height_px, cam.width_px, 3)) * 5e17).astype(np.float32)
    amb = (rng.random((cam.height_px, cam.width_px, 3)) * 5e16).astype(np.float32)
    sensor = SensorConfig(auto_exposure=True, exposure_s=0.05, mosaic_pitch="binned")  # the sensor at the render pitch
    setup = CameraSetup(cam, pinhole(), sensor, IspConfig(), QE)
    got = develop_camera(proj, amb, setup, PpnConfig(), "D65", temporal_noise_rng(9, 0))
    raw, _ = simulate_raw(proj, amb, sensor, temporal_noise_rng(9, 0), pixel_etendue_m2_sr(cam.pixel_pitch_um, 4.0, 0.9),
                          output_clip=isp_clip_matrix(IspConfig(), "D65"))  # the highlight limit in the 8-bit image
    u8, lin, _ = process_raw(raw, sensor, IspConfig(), "D65")
    assert np.array_equal(got.raw_u16, raw) and np.array_equal(got.rgb_u8, u8) and np.array_equal(got.linear_rgb, lin)
    assert np.array_equal(got.ppn_u8, ppn_to_u8(ppn(lin, PpnConfig())))
    assert opt.optics_plan(cam, pinhole(), QE).is_identity
