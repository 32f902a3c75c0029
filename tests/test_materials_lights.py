"""Materials, textures and ambient light against closed forms (tiny real renders, 96x60)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from synth.scene.layouts import reference_point, sample_ambient
from synth.render.passes import render_sample
from synth.render.config import RenderConfig
from synth.rig.geometry import build_rig
from synth.rig.config import RigConfig
from synth.scene.analytic import plane_scene
from synth.scene.sampler import sample_scene
from synth.scene.config import SceneRig, SceneSamplerConfig
from synth.scene.spec import MaterialSpec, SpectrumSpec, TextureSpec, load_scene, save_scene

pytestmark = pytest.mark.render
H_J_S, C_M_S = 6.62607015e-34, 299792458.0
PROJ_W, PROJ_H = 1280, 720
RHO = 0.8
A_DRIVE = 0.5


@pytest.fixture(scope="module")
def rig():
    return build_rig(RigConfig(resolution_scale=0.05), PROJ_W, PROJ_H)


def _weights(spectra) -> np.ndarray:
    return spectra.camera_qe * (spectra.wavelength_nm * 1e-9 / (H_J_S * C_M_S))[:, None]


def _with_material(spec, mat):
    return spec.model_copy(update={"shapes": [spec.shapes[0].model_copy(update={"material": mat})]})


def _patch(img, u, v, half=2):
    return img[v - half : v + half + 1, u - half : u + half + 1].reshape(-1, 3).astype(np.float64)


@pytest.mark.parametrize("setup, ratio, illuminant", [("constant", 0.1, "A"), ("spot", 0.25, "A"), ("window", 0.05, "A"),
                                                     ("constant", 0.1, "D65"), ("constant", 1.5, "FL11")])
def test_ambient_ratio_on_white_plane(rig, spectral_inputs, setup, ratio, illuminant):
    """White Lambertian plane at the reference depth, uniform pattern of drive a: the ratio of
    the camera's responses (ambient pass over projector pass, R + G + B, at the reference point)
    is the configured ratio whatever the illuminant (synth.scene.lights), and the projector's
    irradiance is the closed form Σ P_k a / (A_1m z²)."""
    cfg = SceneSamplerConfig(ambient_setups={setup: 1.0}, ambient_ratio_range=(ratio, ratio),
                             ambient_illuminants=[illuminant])
    view = SceneRig.from_rig(rig, (A_DRIVE,) * 3, "camera_qe_imx249_approx", "projector_led_approx")
    amb = sample_ambient(cfg, view, np.random.default_rng(3))
    assert amb.ratio_to_projector == pytest.approx(ratio) and (setup == "constant") == (not amb.lights)
    spec = plane_scene(1.0).model_copy(update={"ambient": amb})
    pattern = np.full((PROJ_H, PROJ_W, 3), A_DRIVE, np.float32)
    r = render_sample(spec, rig, pattern, spectral_inputs, RenderConfig(projector_spp=4, ambient_spp=64), seed=2)
    ref = reference_point(cfg, view)
    u, v = np.rint(rig.left.project(ref[None])[0]).astype(int)
    w, wl = _weights(spectral_inputs), spectral_inputs.wavelength_nm
    pk = np.asarray(rig.projector.power_w)
    p_hat = spectral_inputs.projector_spd @ pk / pk.sum()
    resp_amb = _patch(r.ambient[0], u, v).mean(axis=0).sum()
    resp_proj = _patch(r.projector[0], u, v).mean(axis=0).sum()
    e_proj = resp_proj * math.pi / RHO / np.trapezoid(p_hat[:, None] * w, wl, axis=0).sum()
    e_proj_expected = float(pk.sum() * A_DRIVE / rig.projector.image_plane_area_m2)
    print(f"{setup}/{illuminant}: response ratio {resp_amb / resp_proj:.4f} (configured {ratio}), "
          f"E_proj {e_proj:.4f} vs {e_proj_expected:.4f} W/m2")
    assert e_proj == pytest.approx(e_proj_expected, rel=5e-3)
    # measured within 0.6 % (the ambient pass's Monte Carlo noise at 64 spp on the spot setup)
    assert resp_amb / resp_proj == pytest.approx(ratio, rel=0.02)


def test_checker_texture_ratio_between_cells(rig, spectral_inputs):
    """A checker of flat reflectances 0.8 / 0.2 under a white pattern: every cell interior equals
    the white-plane closed form times ρ_cell/0.8, so neighbouring cells differ by 4x exactly."""
    period = 0.2  # cells of 0.1 m, ~10 px at 1 m
    tex = TextureSpec(kind="checker", reflectance_b=SpectrumSpec.flat(0.2), period_m=period)
    base = plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0)
    spec = _with_material(base, MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(RHO), texture=tex))
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    tex_r = render_sample(spec, rig, white, spectral_inputs, RenderConfig(projector_spp=16), seed=1, passes=("projector",))
    flat_r = render_sample(base, rig, white, spectral_inputs, RenderConfig(projector_spp=16), seed=1, passes=("projector",))
    g = tex_r.gt[0]
    local = g.position_m.astype(np.float64) - np.asarray(base.shapes[0].to_world)[:3, 3]
    uv = local[..., :2] / period
    cell = (np.floor(2 * uv[..., 0]) + np.floor(2 * uv[..., 1])) % 2
    frac = np.mod(2 * uv, 1.0)
    margin = 0.15  # > half a pixel footprint of a 10 px cell
    interior = g.lit & np.all((frac > margin) & (frac < 1 - margin), axis=-1)
    num, den = tex_r.projector[0].astype(np.float64), flat_r.projector[0].astype(np.float64)
    rel = np.divide(num, den, out=np.zeros_like(num), where=den > 0)  # 0 outside the projector's frustum
    a, b = rel[interior & (cell == 0)], rel[interior & (cell == 1)]
    assert a.size > 50 and b.size > 50
    lo, hi = sorted([np.median(a), np.median(b)])
    print(f"checker: cell values / white plane = {lo:.5f}, {hi:.5f}; ratio {hi / lo:.5f}")
    assert hi == pytest.approx(1.0, abs=2e-3) and lo == pytest.approx(0.25, abs=1e-3)
    for x in (a, b):  # each class is one of the two cells (the UV v orientation may flip parity)
        assert np.all(np.minimum(np.abs(x - 1.0), np.abs(x - 0.25)) < 5e-3)
        assert np.std(x) < 5e-3


def _tilted(spec, angle_deg):
    t = math.radians(angle_deg)
    m = np.asarray(spec.shapes[0].to_world, float)
    m[:3, :3] = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    return spec.model_copy(update={"shapes": [spec.shapes[0].model_copy(update={"to_world": m.tolist()})]})


def _ggx_over_lambert_patch(rig, u0: int, v0: int, half: int, normal, alpha: float = 0.05, fresnel: float = 0.91,
                            sub: int = 8) -> float:
    """Closed form of the metal / white-diffuse radiance ratio on the plane through (B/2, 0, 1 m)
    with unit ``normal``, averaged over the (2·half+1)² pixel patch at (u0, v0) of the left camera
    (box filter: ``sub``² points per pixel). Both materials see the same incident light, so per
    point the ratio is the BRDF ratio f_GGX / (ρ/π), with f_GGX = F·D(h)·G / (4 cosθ_i cosθ_o),
    D(h) = α² / (π cos⁴θ_h (α² + tan²θ_h)²), Smith's G ≈ 1 (above 0.999 for α = 0.05 at these
    angles) and F the aluminium reflectance, ≈ 0.91 in the visible (taken constant)."""
    cam, n = rig.left, np.asarray(normal, dtype=np.float64)
    centre = np.array([0.5 * rig.baseline_m, 0.0, 1.0])
    s = (np.arange(sub) + 0.5) / sub - 0.5
    offsets = (np.arange(-half, half + 1)[:, None] + s).ravel()
    du, dv = np.meshgrid(offsets, offsets)
    ray = np.stack([(u0 + du.ravel() - cam.cx_px) / cam.fx_px, (v0 + dv.ravel() - cam.cy_px) / cam.fy_px,
                    np.ones(du.size)], -1)
    p = ray * ((centre @ n) / (ray @ n))[:, None]  # the camera sits at the origin
    wi = np.asarray(rig.projector.centre_m) - p
    wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    c = h @ n
    d = alpha**2 / (math.pi * c**4 * (alpha**2 + (1 - c**2) / c**2) ** 2)
    f = fresnel * d / (4 * (wi @ n) * (wo @ n))
    return float(np.mean(f / (RHO / math.pi)))


def test_rough_conductor_highlight_and_off_specular(rig, spectral_inputs):
    """Aluminium (measured IOR, GGX α = 0.05) vs white Lambertian: fronto-parallel, the camera
    sees the projector's mirror image near the centre, as bright as the GGX closed form says
    (~86x diffuse); tilted 40°, the mirror direction misses the rig and the metal is far darker
    than the diffuse plane."""
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    metal = MaterialSpec(kind="roughconductor", reflectance=SpectrumSpec.flat(1.0), alpha=0.05, conductor="Al")
    out = {}
    for name, geo in (("front", lambda s: s), ("tilted", lambda s: _tilted(s, 40.0))):
        base = geo(plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0))
        for mat_name, spec in (("diffuse", base), ("metal", _with_material(base, metal))):
            r = render_sample(spec, rig, white, spectral_inputs, RenderConfig(projector_spp=16), seed=4, passes=("projector",))
            img = r.projector[0].astype(np.float64)
            assert np.all(np.isfinite(img)) and np.all(img >= 0)
            out[name, mat_name] = img
    # the specular point between the left camera and the projector at z = 1: x = cx_proj / 2
    u, v = np.rint(rig.left.project(np.array([[0.5 * rig.projector.centre_m[0], 0.0, 1.0]]))[0]).astype(int)
    peak = _patch(out["front", "metal"], u, v).sum(axis=1).mean() / _patch(out["front", "diffuse"], u, v).sum(axis=1).mean()
    h, w = out["tilted", "metal"].shape[:2]
    off = _patch(out["tilted", "metal"], w // 2, h // 2, 6).sum(axis=1).mean() / _patch(out["tilted", "diffuse"], w // 2, h // 2, 6).sum(axis=1).mean()
    t = math.radians(40.0)
    expected = _ggx_over_lambert_patch(rig, u, v, 2, (0.0, 0.0, -1.0))
    expected_off = _ggx_over_lambert_patch(rig, w // 2, h // 2, 6, (-math.sin(t), 0.0, -math.cos(t)))
    print(f"roughconductor/diffuse: at the highlight {peak:.2f} (closed form {expected:.2f}), "
          f"tilted 40 deg (centre patch) {off:.4f} (closed form {expected_off:.4f})")
    # measured 86.5 against the closed form's 85.6, and 0.0066 against 0.0065 tilted (there
    # θ_h ≈ 40°, where GGX's D is 4e-5 of its peak); F_Al varies by a few % with λ and angle
    assert peak == pytest.approx(expected, rel=0.05)
    assert off == pytest.approx(expected_off, rel=0.1)


def test_saved_sampled_scene_rerenders_identically(tmp_path, rig, spectral_inputs):
    """A sampled bin scene (metals, textures, window/area/spot light) saved to YAML and loaded
    re-renders bit for bit; sampling is reproducible from the seed."""
    cfg = SceneSamplerConfig(layout="bin", p_texture=0.6, p_conductor=0.3, ambient_setups={"area": 1.0, "spot": 1.0})
    spec = sample_scene(cfg, 11)
    assert sample_scene(cfg, 11) == spec
    loaded = load_scene(save_scene(spec, tmp_path / "s.yaml"))
    assert loaded == spec
    pattern = np.random.default_rng(0).uniform(size=(PROJ_H, PROJ_W, 3)).astype(np.float32)
    rc = RenderConfig(projector_spp=4, ambient_spp=4, projector_spectral="factorised")
    a = render_sample(spec, rig, pattern, spectral_inputs, rc, seed=5)
    b = render_sample(loaded, rig, pattern, spectral_inputs, rc, seed=5)
    for x, y in zip(a.projector + a.ambient, b.projector + b.ambient):
        assert np.all(np.isfinite(x)) and x.max() > 0
        assert np.array_equal(x, y)
    assert np.array_equal(a.gt[0].depth_m, b.gt[0].depth_m)
