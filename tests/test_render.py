"""Rendering against closed forms: analytic plane GT, projector irradiance, constant-environment
ambient, the projected phase seen by the camera, determinism, and one sampled scene.

Every render here is a real (small) Mitsuba render: 96x60 pixels (``resolution_scale=0.05``),
each configuration rendered once per module.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from synth.render.ground_truth import check_left_disparity
from synth.rig.pattern import make_pattern
from synth.rig.config import PatternConfig
from synth.render.passes import render_sample
from synth.render.config import RenderConfig
from synth.rig.geometry import build_rig
from synth.rig.config import RigConfig
from synth.scene.analytic import plane_scene
from synth.scene.spec import load_scene
from synth.rig.spectra import illuminant_sd

pytestmark = pytest.mark.render

REPO_ROOT = Path(__file__).resolve().parents[1]

# CODATA exact values, independent of the library's constants
H_J_S = 6.62607015e-34
C_M_S = 299792458.0

SCALE = 0.05  # 1920x1200 -> 96x60
PROJ_W, PROJ_H = 1280, 720
REFLECTANCE = 0.8  # plane_scene's default
DEPTHS_M = (1.0, 0.75)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _photon_weight(spectra) -> np.ndarray:
    """[N, 3] QE_c(λ)·λ/(h·c): W m⁻² sr⁻¹ nm⁻¹ -> QE-weighted photons s⁻¹ m⁻² sr⁻¹ nm⁻¹."""
    wl = spectra.wavelength_nm
    return spectra.camera_qe * (wl * 1e-9 / (H_J_S * C_M_S))[:, None]


def _camera_response(radiance_w_m2_sr_nm: np.ndarray, spectra) -> np.ndarray:
    """Closed-form camera channels [3]: ∫ L(λ)·QE_c(λ)·λ/(h·c) dλ, trapezoid on the grid."""
    return np.trapezoid(radiance_w_m2_sr_nm[:, None] * _photon_weight(spectra), spectra.wavelength_nm, axis=0)


def _plane_points(cam, z_m: float) -> np.ndarray:
    """Analytic rig-frame points [H, W, 3] where each pixel-centre ray of ``cam`` meets z = z_m."""
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float64)
    zc = z_m - cam.centre_m[2]
    return np.stack(
        [cam.centre_m[0] + (u - cam.cx_px) / cam.fx_px * zc, cam.centre_m[1] + (v - cam.cy_px) / cam.fy_px * zc, np.full_like(u, z_m)],
        axis=-1,
    )


def _projector_edge_distance(rig, points_m: np.ndarray) -> np.ndarray:
    """Signed distance (projector pixels) of the projections to the projector image edge
    (edges at -0.5 and W-0.5): > 0 inside."""
    uv = rig.projector.project(points_m)
    w, h = rig.projector.width_px, rig.projector.height_px
    return np.minimum.reduce([uv[..., 0] + 0.5, w - 0.5 - uv[..., 0], uv[..., 1] + 0.5, h - 0.5 - uv[..., 1]])


def _footprint_proj_px(rig, cam) -> float:
    """Width of one camera pixel in projector pixels on any fronto-parallel plane (camera and
    projector both sit at z = 0, so the ratio does not depend on depth)."""
    assert cam.centre_m[2] == rig.projector.centre_m[2]
    return rig.projector.fx_px / cam.fx_px


def _centre_patch(img: np.ndarray, half: int = 6) -> np.ndarray:
    h, w = img.shape[:2]
    return img[h // 2 - half : h // 2 + half, w // 2 - half : w // 2 + half].reshape(-1, img.shape[-1])


def _crosstalk_matrix(spectra, power_w) -> np.ndarray:
    """M[c, k] = P_k·∫ SPD_k(λ)·QE_c(λ)·λ dλ: camera channel c's response to primary k at full
    drive (up to a common factor). The primary powers P_k differ (0.35, 0.45, 0.30 W), so they
    belong in M: without them the recovered drives are P_k·p_k and the decoded phase is biased."""
    wl = spectra.wavelength_nm
    m = np.trapezoid(spectra.camera_qe[:, :, None] * spectra.projector_spd[:, None, :] * wl[:, None, None], wl, axis=0)
    return m * np.asarray(power_w, dtype=np.float64)[None, :]


def _decode_phase(rgb: np.ndarray) -> np.ndarray:
    """Three-step decode of (R, G, B) = a + b·cos(φ + 2π/3, φ, φ − 2π/3)."""
    r, g, b = (rgb[..., i] for i in range(3))
    return np.arctan2(math.sqrt(3.0) * (b - r), 2.0 * g - r - b)


def _wrapped(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


# ---------------------------------------------------------------------------------------------
# renders (once per module)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rig():
    # the ideal projector (pinhole lens): these are the closed forms of round one's renderer; the
    # projector device and its thin lens are tested in tests/test_projector.py
    return build_rig(RigConfig(resolution_scale=SCALE, projector={"optics": {"model": "pinhole"}}), PROJ_W, PROJ_H)


@pytest.fixture(scope="module")
def white_planes(rig, spectral_inputs):
    """plane_scene(Z) under a fully white pattern, both passes, for each Z in DEPTHS_M."""
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    # round one's renderer settings (the ldsampler's stratification makes this uniform plane exact to
    # 1e-4; multijitter leaves 3e-4 of spectral Monte Carlo noise on a few pixels)
    cfg = RenderConfig(projector_spp=4, ambient_spp=16, projector_spectral="exact", sampler="ldsampler")
    out = {}
    for z in DEPTHS_M:
        spec = plane_scene(z)
        t0 = time.perf_counter()
        out[z] = (spec, render_sample(spec, rig, white, spectral_inputs, cfg, seed=1))
        print(f"white plane z={z} m: {time.perf_counter() - t0:.2f} s")
    return out


PHASE_CELL_PX = 32
PHASE_SPP = (4, 16, 256)


@pytest.fixture(scope="module")
def phase_renders(rig, spectral_inputs):
    """plane_scene(1 m) under the speckle pattern (cells of 32 projector px, ~2 camera px at
    this resolution), projector pass only (ambient off, no sensor), at several spp."""
    pattern = make_pattern(PatternConfig(width_px=PROJ_W, height_px=PROJ_H, cell_px=PHASE_CELL_PX))
    spec = plane_scene(1.0)
    out = {}
    for spp in PHASE_SPP:
        t0 = time.perf_counter()
        out[spp] = render_sample(spec, rig, pattern.rgb, spectral_inputs, RenderConfig(projector_spp=spp, projector_spectral="exact"), seed=3, passes=("projector",))
        print(f"phase plane spp={spp}: {time.perf_counter() - t0:.2f} s")
    return pattern, out


@pytest.fixture(scope="module")
def example_renders(rig, spectral_inputs):
    """scenes/example_000.yaml: seed 7 twice and seed 8 once."""
    spec = load_scene(REPO_ROOT / "scenes" / "example_000.yaml")
    pattern = make_pattern(PatternConfig(width_px=PROJ_W, height_px=PROJ_H))
    cfg = RenderConfig(projector_spp=4, ambient_spp=4, projector_spectral="exact")
    out = {}
    for key, seed in (("a", 7), ("a_again", 7), ("b", 8)):
        t0 = time.perf_counter()
        out[key] = render_sample(spec, rig, pattern.rgb, spectral_inputs, cfg, seed=seed)
        print(f"example_000 seed={seed}: {time.perf_counter() - t0:.2f} s")
    return spec, out


# ---------------------------------------------------------------------------------------------
# 1. analytic plane GT
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("z_m", DEPTHS_M)
def test_plane_gt_depth_disparity_and_check(white_planes, rig, z_m):
    _, r = white_planes[z_m]
    d_exact = rig.left.fx_px * rig.baseline_m / z_m
    for i, g in enumerate(r.gt):
        cam = rig.cameras[i]
        assert g.hit.all(), "the plane fills the view"
        assert g.depth_m.dtype == np.float32 and g.disparity_px.dtype == np.float32
        # Exact: the hit point is the pixel-centre ray's intersection with the plane in float64
        # (Mitsuba's own float32 point came out within one float32 ulp of Z; measured: 1 ulp at
        # some pixels), so z is Z to float64 precision and d = fx·B/Z is rounded once to float32.
        assert np.max(np.abs(g.position_m[..., 2] - z_m)) <= 2 * np.spacing(z_m)
        np.testing.assert_allclose(g.position_m, _plane_points(cam, z_m), rtol=0, atol=4 * np.spacing(2.0))
        assert np.all(g.depth_m == np.float32(z_m))
        assert np.all(g.disparity_px == np.float32(d_exact))
        assert np.all(np.abs(g.normal[..., 2]) > 1 - 1e-6)
    check = check_left_disparity(rig, r.gt[0], 1e-3, r.gt[1])
    print(f"z={z_m}: check {check.as_dict()}")
    assert check.passed
    # the float32 rounding of d (< half an ulp, 4e-6 px at d = 5-7 px) and of Mitsuba's points
    # (measured: 2.8e-5 px)
    assert check.max_error_px < 1e-5 and check.max_pixel_centre_error_px < 1e-9
    assert check.renderer_max_error_px < 1e-4 and check.ill_conditioned_pixels == 0
    assert check.max_outside_triangle_px < 1e-9
    assert check.checked_pixels == int(r.gt[0].nonoccluded.sum()) > 0


@pytest.mark.parametrize("z_m", DEPTHS_M)
def test_plane_gt_nonoccluded_is_the_other_image(white_planes, rig, z_m):
    """Nothing occludes on a plane: a left pixel is non-occluded iff its match u - d lands in
    the right image (u - d >= -0.5), a right pixel iff u + d < W - 0.5."""
    _, r = white_planes[z_m]
    w, h = rig.left.width_px, rig.left.height_px
    d = rig.left.fx_px * rig.baseline_m / z_m
    u = np.broadcast_to(np.arange(w, dtype=np.float64), (h, w))
    for g, match, expected in ((r.gt[0], u - d, u - d >= -0.5), (r.gt[1], u + d, u + d < w - 0.5)):
        edge_dist = np.minimum(np.abs(match + 0.5), np.abs(match - (w - 0.5)))
        ambiguous = edge_dist < 1e-3  # none at these depths; guards float ties at the edge
        assert np.array_equal(g.nonoccluded[~ambiguous], expected[~ambiguous])
        n_strip = int(np.ceil(d - 0.5))  # width of the strip the other camera does not see
        assert (~g.nonoccluded).all(axis=0).sum() == n_strip
        assert 0 < n_strip < w


@pytest.mark.parametrize("z_m", DEPTHS_M)
def test_plane_gt_lit_is_the_projector_frustum(white_planes, rig, z_m):
    """The lit mask is the projector frustum on the plane, computed from the analytic ray-plane
    points; the rendered projector pass (white pattern) is lit exactly there: fully inside
    pixels receive light, fully outside pixels none. Disagreement is allowed only on the band
    of pixels within one camera pixel of the frustum edge."""
    _, r = white_planes[z_m]
    for i, g in enumerate(r.gt):
        cam = rig.cameras[i]
        fp = _footprint_proj_px(rig, cam)
        dist = _projector_edge_distance(rig, _plane_points(cam, z_m))
        band = np.abs(dist) < fp
        inside = dist > 0
        assert inside.any() and (~inside).any(), "the frustum edge must cross the image"
        assert band.mean() < 0.15
        assert np.array_equal(g.lit[~band], inside[~band])
        img = r.projector[i]
        fully_in, fully_out = dist > 0.5 * fp + 1e-6, dist < -(0.5 * fp + 1e-6)
        assert np.all(img[fully_out] == 0.0)
        ref = np.median(img[fully_in], axis=0)
        np.testing.assert_allclose(img[fully_in], np.broadcast_to(ref, img[fully_in].shape), rtol=1e-4)


# ---------------------------------------------------------------------------------------------
# 2. irradiance and ambient closed forms
# ---------------------------------------------------------------------------------------------


def _projector_closed_form(rig, spectra, z_m: float) -> np.ndarray:
    """White pattern on a fronto-parallel Lambertian plane at z_m: E(λ) = Σ_k P_k·SPD_k(λ) /
    (A_1m·Z²), L = ρ·E/π, camera channel = ∫ L·QE_c·λ/(h·c) dλ."""
    e = spectra.projector_spd @ np.asarray(rig.projector.power_w) / (rig.projector.image_plane_area_m2 * z_m**2)
    return _camera_response(REFLECTANCE * e / math.pi, spectra)


@pytest.mark.parametrize("z_m", DEPTHS_M)
def test_projector_irradiance_closed_form(white_planes, rig, spectral_inputs, z_m):
    _, r = white_planes[z_m]
    expected = _projector_closed_form(rig, spectral_inputs, z_m)
    for i in range(2):
        patch = _centre_patch(r.projector[i]).astype(np.float64)
        ratio = patch.mean(axis=0) / expected
        rel_std = patch.std(axis=0) / patch.mean(axis=0)
        print(f"z={z_m} cam{i}: projector ratio {ratio}, per-pixel rel std {rel_std}")
        np.testing.assert_allclose(ratio, 1.0, atol=5e-3)
        # the LED lines live in the film bands: the spectral estimate is noise-free here
        assert np.all(rel_std < 1e-3)


@pytest.mark.parametrize("patch", ["red", "blue", "yellow green"])
def test_projector_spectral_methods_on_coloured_plane(rig, spectral_inputs, patch):
    """A plane with a strongly varying ColorChecker reflectance under the white pattern. The
    closed form integrates ρ(λ) against every LED line and QE curve. ``exact`` (nine renders)
    and ``primary`` (three renders with three-band films, the default) match it within their
    Monte Carlo noise; ``factorised`` (three renders, ρ taken constant across each
    LED line), whose error is second order in the line width but large on saturated colours:
    measured up to 4.7 % (B channel of "yellow green", whose reflectance falls steeply across
    the green LED line), while ``exact`` stays within its Monte Carlo noise (≤ 5e-4 at 64 spp).
    These use the multi-jittered sampler (unbiased). The default grid sampler puts the wavelength
    samples at fixed strata too, a deterministic quadrature of the spectrum: its colour error on
    these saturated patches is below 1 % with ``primary`` at 16 spp (measured up to 0.57 %,
    yellow green R; 0.13 % at 64 spp)."""
    from synth.scene.spec import MaterialSpec, SpectrumSpec
    from synth.rig.spectra import colorchecker_reflectance

    wl_r, refl = colorchecker_reflectance(patch)
    spec = plane_scene(1.0)
    shape = spec.shapes[0]
    mat = MaterialSpec(kind="diffuse", reflectance=SpectrumSpec(wavelength_nm=list(map(float, wl_r)), value=list(map(float, refl))), label=patch)
    spec = spec.model_copy(update={"shapes": [shape.model_copy(update={"material": mat})]})
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    # Mitsuba integrates continuous λ: the film band (tabulated on the 5 nm grid) and ρ (ditto)
    # are each linearly interpolated, so the closed form is the fine-grid integral of the two
    # interpolants (a trapezoid of their product on the 5 nm grid is off by ~0.3 % at the
    # narrow LED lines).
    wl = spectral_inputs.wavelength_nm
    fine = np.linspace(wl[0], wl[-1], 47001)
    rho = np.interp(fine, wl_r, refl)
    expected = np.zeros(3)
    for k in range(3):
        e_k = spectral_inputs.projector_spd[:, k] * rig.projector.power_w[k] / rig.projector.image_plane_area_m2
        band = e_k[:, None] * _photon_weight(spectral_inputs) / math.pi
        expected += np.trapezoid(rho[:, None] * np.stack([np.interp(fine, wl, band[:, c]) for c in range(3)], -1), fine, axis=0)
    errs = {}
    for method in ("exact", "primary", "factorised", "joint"):
        cfg = RenderConfig(projector_spectral=method, projector_spp=64, projector_sampler="multijitter")
        r = render_sample(spec, rig, white, spectral_inputs, cfg, seed=1, passes=("projector",))
        errs[method] = np.abs(_centre_patch(r.projector[0]).astype(np.float64).mean(axis=0) / expected - 1)
    r = render_sample(spec, rig, white, spectral_inputs, RenderConfig(), seed=1, passes=("projector",))
    errs["default"] = np.abs(r.projector[0][20:40, 30:60].astype(np.float64) / expected - 1).max(axis=(0, 1))
    assert np.all(errs["default"] < 1e-2)  # every pixel of the patch: a bias, not noise
    print(f"{patch}: relative error exact {errs['exact']}, primary {errs['primary']}, factorised {errs['factorised']}, "
          f"joint {errs['joint']}, default (grid, primary, 16 spp) per pixel {errs['default']}")
    assert np.all(errs["exact"] < 1e-3)
    assert np.all(errs["primary"] < 1e-3)
    # one render for all primaries: each primary's light outside its own wavelengths (<= 0.2 %) is dropped
    assert np.all(errs["joint"] < 3e-3)
    assert np.all(errs["factorised"] < 6e-2)
    assert errs["factorised"].max() > 3 * max(errs["exact"].max(), errs["primary"].max())


def test_projector_irradiance_inverse_square(white_planes):
    """Centre value ratio between the two depths is (Z1/Z2)² (each one also checked above)."""
    (z1, (_, r1)), (z2, (_, r2)) = white_planes.items()
    ratio = _centre_patch(r2.projector[0]).mean(0) / _centre_patch(r1.projector[0]).mean(0)
    print(f"E({z2})/E({z1}) = {ratio}, expected {(z1 / z2) ** 2}")
    np.testing.assert_allclose(ratio, (z1 / z2) ** 2, rtol=1e-3)


@pytest.mark.parametrize("z_m", DEPTHS_M)
def test_ambient_constant_environment_closed_form(white_planes, spectral_inputs, z_m):
    """A constant environment L_amb(λ) = L_560·S_illum(λ) on the only shape, a Lambertian plane
    that fills the view: its whole front hemisphere is open, so it reflects ρ·L_amb exactly."""
    spec, r = white_planes[z_m]
    assert len(spec.shapes) == 1
    wl, s = illuminant_sd(spec.ambient.illuminant)
    np.testing.assert_array_equal(wl, spectral_inputs.wavelength_nm)
    expected = _camera_response(REFLECTANCE * spec.ambient.radiance_w_m2_sr_nm * s, spectral_inputs)
    for i in range(2):
        img = r.ambient[i].astype(np.float64)
        ratio_c = _centre_patch(img).mean(axis=0) / expected
        ratio_all = img.reshape(-1, 3).mean(axis=0) / expected
        print(f"z={z_m} cam{i}: ambient ratio centre {ratio_c}, whole image {ratio_all}")
        np.testing.assert_allclose(ratio_c, 1.0, atol=1e-2)
        np.testing.assert_allclose(ratio_all, 1.0, atol=1e-2)


# ---------------------------------------------------------------------------------------------
# 3. the projected phase on the plane
# ---------------------------------------------------------------------------------------------


def _phase_errors(rig, spectra, pattern, sample, cam_index: int, unmix: bool = True) -> np.ndarray:
    """Circular error decoded - encoded phase over the lit pixels whose footprint lies inside one
    speckle cell (the projected pixel box, half a footprint each side, plus 1 projector px)."""
    cam, g = rig.cameras[cam_index], sample.gt[cam_index]
    img = sample.projector[cam_index].astype(np.float64)
    drives = np.einsum("ck,hwk->hwc", np.linalg.inv(_crosstalk_matrix(spectra, rig.projector.power_w)), img) if unmix else img
    uv = rig.projector.project(g.position_m.astype(np.float64))
    c = PHASE_CELL_PX
    margin = 0.5 * _footprint_proj_px(rig, cam) + 1.0
    fu, fv = np.mod(uv[..., 0] + 0.5, c), np.mod(uv[..., 1] + 0.5, c)  # cells span [k·c - 0.5, (k+1)·c - 0.5)
    iu, iv = np.rint(uv[..., 0]).astype(int), np.rint(uv[..., 1]).astype(int)
    ph_h, ph_w = pattern.phase_rad.shape
    ok = g.lit & (iu >= 0) & (iu < ph_w) & (iv >= 0) & (iv < ph_h)
    ok &= (fu > margin) & (fu < c - margin) & (fv > margin) & (fv < c - margin)
    ref = pattern.phase_rad[np.clip(iv, 0, ph_h - 1), np.clip(iu, 0, ph_w - 1)]
    return _wrapped(_decode_phase(drives) - ref)[ok]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_pattern_phase_on_plane(phase_renders, rig, spectral_inputs):
    """Undo the QE crosstalk with M⁻¹, decode, compare with the phase the projector pixel
    encodes. The projector pass is rendered per primary and channel with the LED line folded
    into the film band (synth.render.compile), so no spectral noise is left on this neutral
    plane. Measured at 96x60, cells of 32 projector px, seed 3: RMS below 1e-4 rad at 4 and
    256 spp (before the split into single-band renders: 0.19 rad at 4 spp)."""
    pattern, renders = phase_renders
    for i in range(2):
        e = _phase_errors(rig, spectral_inputs, pattern, renders[256], i)
        e_mixed = _phase_errors(rig, spectral_inputs, pattern, renders[256], i, unmix=False)
        e4 = _phase_errors(rig, spectral_inputs, pattern, renders[4], i)
        assert _rms(e4) < 1e-3  # RenderConfig's default projector_spp
        print(f"cam{i} @256 spp: {e.size} px, phase RMS {_rms(e):.2e} rad, max {np.abs(e).max():.2e}, "
              f"mean {e.mean():.1e}; without unmixing RMS {_rms(e_mixed):.3f} rad")
        assert e.size > 200
        assert _rms(e) < 1e-3
        assert abs(e.mean()) < 2e-4  # no bias
        # without the crosstalk inverse the QE overlap biases φ (measured 0.29 rad RMS)
        assert _rms(e_mixed) > 0.1


def test_pattern_phase_on_cell_interiors_is_exact_at_any_spp(phase_renders, rig, spectral_inputs):
    """On cell interiors the nine single-band renders of a camera share one seed, so their
    sub-pixel samples and paths are identical and the Monte Carlo error is common to all
    channels: the R:G:B ratios, hence φ, come out exact at any spp (measured 2.8e-7 rad RMS at
    4 spp; with one seed per render it was 7.4e-3 rad)."""
    pattern, renders = phase_renders
    rms = {spp: _rms(_phase_errors(rig, spectral_inputs, pattern, renders[spp], 0)) for spp in PHASE_SPP}
    print("phase RMS (rad) by spp:", {k: f"{v:.2e}" for k, v in rms.items()})
    assert all(v < 1e-4 for v in rms.values())

def test_projector_pass_is_crosstalk_times_drive(phase_renders, rig, spectral_inputs):
    """Absolute closed form for a coloured pattern: channel c = Σ_k p_k·P_k·∫ SPD_k·QE_c·λ/(h·c) dλ
    · ρ/(π·A_1m·Z²), with p_k the projector drive at the pixel's projection (cell interiors)."""
    pattern, renders = phase_renders
    r = renders[256]
    g, img = r.gt[0], r.projector[0].astype(np.float64)
    wl = spectral_inputs.wavelength_nm
    m_abs = np.trapezoid(
        _photon_weight(spectral_inputs)[:, :, None] * spectral_inputs.projector_spd[:, None, :], wl, axis=0
    ) * np.asarray(rig.projector.power_w)[None, :] * REFLECTANCE / (math.pi * rig.projector.image_plane_area_m2 * 1.0**2)
    uv = rig.projector.project(g.position_m.astype(np.float64))
    c, margin = PHASE_CELL_PX, 0.5 * _footprint_proj_px(rig, rig.left) + 1.0
    fu, fv = np.mod(uv[..., 0] + 0.5, c), np.mod(uv[..., 1] + 0.5, c)
    ok = g.lit & (_projector_edge_distance(rig, g.position_m.astype(np.float64)) > margin)
    ok &= (fu > margin) & (fu < c - margin) & (fv > margin) & (fv < c - margin)
    iu, iv = np.rint(uv[..., 0]).astype(int)[ok], np.rint(uv[..., 1]).astype(int)[ok]
    expected = pattern.rgb[iv, iu].astype(np.float64) @ m_abs.T
    # errors relative to each channel's full-white response (a dark channel's own value is tiny)
    rel = np.abs(img[ok] - expected) / m_abs.sum(axis=1)
    print(f"coloured pattern, 1024 spp, {int(ok.sum())} px: |measured - closed form| / white response: "
          f"max {rel.max():.2e}, mean {rel.mean():.1e}")
    assert ok.sum() > 200
    assert rel.max() < 5e-3 and rel.mean() < 1e-3


# ---------------------------------------------------------------------------------------------
# 4. determinism
# ---------------------------------------------------------------------------------------------


def test_render_is_deterministic(example_renders):
    _, r = example_renders
    a, b = r["a"], r["a_again"]
    for x, y in zip(a.projector + a.ambient, b.projector + b.ambient):
        assert np.array_equal(x, y)
    for ga, gb in zip(a.gt, b.gt):
        for f in ("position_m", "normal", "hit", "depth_m", "disparity_px", "nonoccluded", "lit"):
            assert np.array_equal(getattr(ga, f), getattr(gb, f)), f


def test_seed_changes_noise_not_ground_truth(example_renders):
    _, r = example_renders
    a, b = r["a"], r["b"]
    for x, y in zip(a.ambient, b.ambient):
        diff = np.abs(x.astype(np.float64) - y) / x.mean()
        print(f"ambient seed 7 vs 8: mean |diff|/mean {diff.mean():.3f}")
        assert diff.mean() > 1e-3  # the ambient pass has Monte Carlo noise (4 spp)
        # same expectation: the means agree far better than single pixels
        np.testing.assert_allclose(x.mean(axis=(0, 1)), y.mean(axis=(0, 1)), rtol=0.05)
    for ga, gb in zip(a.gt, b.gt):  # the GT pass does not depend on the seed
        assert np.array_equal(ga.depth_m, gb.depth_m) and np.array_equal(ga.lit, gb.lit)


# ---------------------------------------------------------------------------------------------
# 5. a sampled scene
# ---------------------------------------------------------------------------------------------


def test_sampled_scene_renders_with_valid_gt(example_renders, rig):
    spec, r = example_renders
    s = r["a"]
    assert len(spec.shapes) > 1
    check = check_left_disparity(rig, s.gt[0], RenderConfig().gt_tolerance_px, s.gt[1])
    print(f"example_000: {check.as_dict()}, timing {s.timing_s}")
    assert check.passed
    for img in s.projector + s.ambient:
        assert img.dtype == np.float32 and np.all(np.isfinite(img)) and np.all(img >= 0) and img.max() > 0
    for i, g in enumerate(s.gt):
        other = rig.cameras[1 - i]
        assert g.hit.any()
        z = g.depth_m[g.hit]
        assert z.min() >= 0.5 and z.max() <= 2.0
        assert np.all(np.isinf(g.depth_m[~g.hit]))
        # occlusions by the objects, beyond the border strip the other camera cannot see
        uv = other.project(g.position_m.astype(np.float64))
        in_other = g.hit & (uv[..., 0] >= -0.5) & (uv[..., 0] < other.width_px - 0.5)
        occluded_inside = in_other & ~g.nonoccluded
        print(f"cam{i}: occluded inside the other image {int(occluded_inside.sum())} px, lit {g.lit.mean():.3f}")
        assert occluded_inside.sum() > 0
        assert 0.2 < g.lit.mean() < 1.0
        assert not np.any(g.nonoccluded & ~g.hit) and not np.any(g.lit & ~g.hit)


# ---------------------------------------------------------------------------------------------
# edge cases
# ---------------------------------------------------------------------------------------------


def test_zero_ambient_radiance_renders(rig, spectral_inputs):
    """No ambient light: the ambient scene is not built and its passes are exactly zero."""
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    r = render_sample(plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0), rig, white, spectral_inputs, RenderConfig(), seed=0)
    assert all(np.all(a == 0) for a in r.ambient)
    assert all(np.all(p[r.gt[i].lit] > 0) for i, p in enumerate(r.projector))


def test_ldsampler_spp_must_be_a_power_of_four():
    """Mitsuba's ldsampler rounds other counts (1 -> 4): refuse them instead of rendering
    something else than asked."""
    from pydantic import ValidationError

    for bad in (1, 2, 8, 12):
        with pytest.raises(ValidationError, match="power of four"):
            RenderConfig(projector_spp=bad, sampler="ldsampler", projector_sampler=None)
    RenderConfig(projector_spp=1, ambient_spp=1, sampler="independent", projector_sampler=None)


def test_square_samplers_refuse_counts_mitsuba_would_round():
    """multijitter, stratified and the grid take square counts (Mitsuba's multijitter would turn
    32 into 35 silently); the grid also refuses odd roots (measured: far off a converged
    reference)."""
    from pydantic import ValidationError

    for kw, bad in (({"sampler": "multijitter"}, "ambient_spp"), ({"projector_sampler": "grid"}, "projector_spp"),
                    ({"projector_sampler": "multijitter"}, "projector_spp")):
        with pytest.raises(ValidationError, match=f"{bad}=32: .* square number"):
            RenderConfig(**kw, **{bad: 32})
    for odd in (1, 9, 25):
        with pytest.raises(ValidationError, match=f"projector_spp={odd}: the grid sampler needs an even square"):
            RenderConfig(projector_spp=odd)
    for ok in (4, 16, 36, 64):
        RenderConfig(projector_spp=ok)


# ---------------------------------------------------------------------------------------------
# the pixel footprint: grid sampler + box pre-filter (the default) against the closed form
# ---------------------------------------------------------------------------------------------


def _box_average(img: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """Exact mean of a pixel-constant image [H, W, C] (pixel j covers [j - 1/2, j + 1/2]) over the
    box [x0, x1] x [y0, y1] (pixel coordinates)."""
    def weights(a: float, b: float, n: int) -> tuple[int, np.ndarray]:
        j0, j1 = int(np.floor(a + 0.5)), int(np.floor(b + 0.5))
        j = np.arange(j0, j1 + 1)
        w = np.clip(np.minimum(j + 0.5, b) - np.maximum(j - 0.5, a), 0.0, None)
        return j0, w

    jx, wx = weights(x0, x1, img.shape[1])
    jy, wy = weights(y0, y1, img.shape[0])
    block = img[jy:jy + len(wy), jx:jx + len(wx)].astype(np.float64)
    return np.einsum("y,x,yxc->c", wy, wx, block) / (wx.sum() * wy.sum())


def test_grid_and_box_filter_integrate_the_pixel_footprint_exactly(rig, spectral_inputs):
    """A fronto-parallel plane at 1 m under the speckle pattern; a camera pixel covers 15x15
    projector px here, so it integrates many speckle cells, and a stratum of a 16 x 16 grid
    0.94 projector px (the box pre-filter is exact up to one projector pixel). With the
    spectrally exact split (no wavelength noise), the grid + box render at 16 x 16 equals the
    one at 32 x 32 to 1e-4 of the white level (measured 1.6e-5): the strata integrate the
    footprint exactly, not as a quadrature. The point lookup on the same grid is off by percent
    (measured 1.3 % RMS). Closed form per pixel: Σ_k W_kc · (mean of the primary-k pattern over
    the pixel's footprint in the projector image), W_kc the pixel under a white pattern: matched
    to 1e-4 (measured 3.5e-6 RMS; the footprint shifted by half a projector px: 1.1e-2). (With
    the one-render 'joint' split the same comparison gives 2e-3: which wavelength meets which
    sub-pixel position then matters.)"""
    pattern = make_pattern(PatternConfig(width_px=PROJ_W, height_px=PROJ_H))
    spec = plane_scene(1.0)
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)

    def cfg(spp: int, filt: str) -> RenderConfig:
        return RenderConfig(projector_spp=spp, projector_sampler="grid", projector_filter=filt, projector_spectral="exact")

    w_ref = render_sample(spec, rig, white, spectral_inputs, cfg(256, "box"), seed=1, passes=("projector",))
    got = {name: render_sample(spec, rig, pattern.rgb, spectral_inputs, c, seed=2, passes=("projector",)).projector[0]
           .astype(np.float64) for name, c in (("box16", cfg(256, "box")), ("box32", cfg(1024, "box")),
                                               ("point16", cfg(256, "nearest")))}
    cam, gt = rig.left, w_ref.gt[0]
    W = w_ref.projector_primaries[0].astype(np.float64)  # [k, H, W, c]
    level = float(W.sum(axis=0)[gt.lit].max())
    lit = gt.lit
    box_conv = np.abs(got["box16"] - got["box32"]).max(axis=-1)[lit] / level
    point_conv = np.abs(got["point16"] - got["box32"]).max(axis=-1)[lit] / level
    print(f"16x16 vs 32x32 grid: box max {box_conv.max():.1e}, point lookup RMS {np.sqrt(np.mean(point_conv ** 2)):.1e}")
    assert box_conv.max() < 1e-4
    assert np.sqrt(np.mean(point_conv ** 2)) > 5e-3

    def proj_xy(u: float, v: float) -> np.ndarray:
        p = np.array([cam.centre_m[0] + (u - cam.cx_px) / cam.fx_px, cam.centre_m[1] + (v - cam.cy_px) / cam.fy_px, 1.0])
        return rig.projector.project(p[None])[0]

    errs = {0.0: [], 0.5: []}
    for v in range(cam.height_px):
        for u in range(cam.width_px):
            (x0, y0), (x1, y1) = proj_xy(u - 0.5, v - 0.5), proj_xy(u + 0.5, v + 0.5)
            x0, x1 = sorted((x0, x1))
            y0, y1 = sorted((y0, y1))
            if not lit[v, u] or x0 < 1 or y0 < 1 or x1 > PROJ_W - 2 or y1 > PROJ_H - 2:
                continue
            for shift in errs:
                avg = _box_average(pattern.rgb, x0 + shift, x1 + shift, y0 + shift, y1 + shift)  # [k]
                expected = np.einsum("k,kc->c", avg, W[:, v, u, :])
                errs[shift].append(np.max(np.abs(got["box16"][v, u] - expected)) / level)
    rms = {k: float(np.sqrt(np.mean(np.square(e)))) for k, e in errs.items()}
    print(f"{len(errs[0.0])} px: closed form RMS {rms[0.0]:.1e} (footprint shifted by half a projector px: {rms[0.5]:.1e})")
    assert len(errs[0.0]) > 3000
    assert rms[0.0] < 1e-4
    assert rms[0.5] > 100 * rms[0.0]
