"""The projector as a device, against closed forms: the three-step phase error of a gamma
response (and its precompensation), the DLP colour sequence's gains and phase bias, the thin-lens
projector's defocus, the slide warps of its lens, sweeps of the post-render parts, and the
invariance of the GT files."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from synthtest import crosstalk_matrix, decode_phase, dlp_gains_reference, run_synth, tiny_config, wrapped

from synth.config import config_from_dict
from synth.errors import ConfigError
from synth.rig.geometry import build_rig
from synth.rig.config import RigConfig
from synth.rig.pattern import make_pattern, phase_to_rgb
from synth.rig.config import PatternConfig
from synth.rig.projector import drive_to_emission, emission_to_drive, load_response_lut, sequence_gains
from synth.rig.lens import ProjectorOpticsConfig
from synth.rig.config import ProjectorResponseConfig, ProjectorSequenceConfig

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# Response: the three-step phase error of a gamma curve
# --------------------------------------------------------------------------------------------


def gamma_phase_error(phi: np.ndarray, gamma: float, a: float = 0.5, b: float = 0.5, n_terms: int = 24) -> np.ndarray:
    """The analytic three-step error of I_k = f(a + b cos(φ + δ_k)), f(x) = x^γ: with the cosine
    series f(a + b cos θ) = Σ c_n cos nθ, the decoder keeps the harmonics n ≢ 0 (mod 3), the
    n ≡ 2 ones with the opposite sign of sin: φ' = atan2(Σ± c_n sin nφ, Σ c_n cos nφ). The leading
    term is the third harmonic -(c_2/c_1) sin 3φ."""
    theta = np.linspace(0.0, 2 * np.pi, 4097)[:-1]
    vals = np.clip(a + b * np.cos(theta), 0, None) ** gamma
    c = [np.mean(vals * np.cos(n * theta)) * (1 if n == 0 else 2) for n in range(n_terms)]
    phi = np.asarray(phi, dtype=np.float64)
    ys = sum((1 if n % 3 == 1 else -1) * c[n] * np.sin(n * phi) for n in range(1, n_terms) if n % 3)
    xs = sum(c[n] * np.cos(n * phi) for n in range(1, n_terms) if n % 3)
    return wrapped(np.arctan2(ys, xs) - phi)


def test_gamma_phase_error_closed_form_and_its_size():
    phi = np.linspace(-np.pi, np.pi, 721)
    drive = phase_to_rgb(phi, 0.5, 0.5)
    cfg = ProjectorResponseConfig(model="gamma", gamma=2.2, contrast_ratio=1e30)
    measured = wrapped(decode_phase(drive_to_emission(drive, cfg).astype(np.float64)) - phi)
    predicted = gamma_phase_error(phi, 2.2)
    np.testing.assert_allclose(measured, predicted, atol=2e-6)
    rms = float(np.sqrt(np.mean(predicted**2)))
    assert rms == pytest.approx(0.2, abs=0.02)  # the guide's figure: 0.2 rad RMS at γ = 2.2, a = b = 0.5
    # dominated by the third harmonic
    third = 2 * np.mean(predicted * np.sin(3 * phi))
    assert np.sqrt(np.mean((predicted - third * np.sin(3 * phi)) ** 2)) < 0.15 * rms
    # and a black level is a constant the decoder cancels
    with_black = ProjectorResponseConfig(model="gamma", gamma=2.2, contrast_ratio=200)
    e2 = wrapped(decode_phase(drive_to_emission(drive, with_black).astype(np.float64)) - phi)
    np.testing.assert_allclose(e2, predicted, atol=2e-6)


def test_precompensation_inverts_every_response_model():
    x = np.linspace(0, 1, 101)[:, None].repeat(3, axis=1)
    for cfg in (ProjectorResponseConfig(model="gamma", gamma=(2.4, 2.2, 1.9), contrast_ratio=1e30),
                ProjectorResponseConfig(model="lut", contrast_ratio=1e30),
                ProjectorResponseConfig(model="linear")):
        np.testing.assert_allclose(drive_to_emission(emission_to_drive(x, cfg), cfg), x, atol=2e-6)
    drive, light = load_response_lut("projector_response_dlp_approx")
    assert drive.shape == (256,) and np.all(np.diff(light, axis=0) >= 0)
    # the identity curve hands the array back untouched
    a = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    assert drive_to_emission(a, ProjectorResponseConfig(model="linear")) is a


def test_response_and_sequence_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"rig\.projector\.response\.model"):
        config_from_dict({"rig": {"projector": {"response": {"model": "s_curve"}}}})
    with pytest.raises(ConfigError, match=r"rig\.projector\.sequence\.segments"):
        config_from_dict({"rig": {"projector": {"sequence": {"segments": [["R", 0.5], ["G", 0.6], ["B", 0.1]]}}}})
    with pytest.raises(ConfigError, match=r"rig\.projector\.optics.*unknown projector lens model"):
        config_from_dict({"rig": {"projector": {"optics": {"model": "zoom"}}}})
    with pytest.raises(ConfigError, match="pattern.precompensate"):
        make_pattern(PatternConfig(precompensate=True))


# --------------------------------------------------------------------------------------------
# Rendered plane: gamma error and precompensation
# --------------------------------------------------------------------------------------------

SCALE = 0.05
CELL = 32


def _plane_phase_errors(spectral_inputs, sets: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Render plane_1m's projector pass through a projector configured by ``sets`` (camera and
    projector pinholes), unmix the QE crosstalk, decode, and compare with the ideal pattern phase
    at each pixel's projection, on cell interiors. Returns (errors, pattern phases)."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene

    cfg = load_config(None, [f"rig.resolution_scale={SCALE}", f"pattern.cell_px={CELL}", "camera.optics.model=pinhole",
                             "rig.projector.optics.model=pinhole", "render.projector_spectral=exact",
                             "render.projector_spp=4", "render.projector_max_depth=2", *sets])
    ctx = GenerationContext.build(cfg)
    r = render_sample(plane_scene(1.0), ctx.rig, ctx.projector_image, ctx.spectra, cfg.render, 3, passes=("projector",))
    rig, g = ctx.rig, r.gt[0]
    drives = np.einsum("ck,hwk->hwc", np.linalg.inv(crosstalk_matrix(ctx.spectra, rig.projector.power_w)),
                       r.projector[0].astype(np.float64))
    uv = rig.projector.project(g.position_m.astype(np.float64))
    margin = 0.5 * rig.projector.fx_px / rig.left.fx_px + 1.0
    fu, fv = np.mod(uv[..., 0] + 0.5, CELL), np.mod(uv[..., 1] + 0.5, CELL)
    iu, iv = np.rint(uv[..., 0]).astype(int), np.rint(uv[..., 1]).astype(int)
    h, w = ctx.pattern.phase_rad.shape
    ok = g.lit & (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    ok &= (fu > margin) & (fu < CELL - margin) & (fv > margin) & (fv < CELL - margin)
    ref = ctx.pattern.phase_rad[np.clip(iv, 0, h - 1), np.clip(iu, 0, w - 1)].astype(np.float64)
    return wrapped(decode_phase(drives) - ref)[ok], ref[ok]


@pytest.mark.render
def test_rendered_gamma_error_matches_the_closed_form(spectral_inputs):
    e, phi = _plane_phase_errors(spectral_inputs, ["rig.projector.response={model: gamma, gamma: 2.2}"])
    predicted = gamma_phase_error(phi, 2.2)
    assert e.size > 200
    rms_e, rms_p = float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean(predicted**2)))
    print(f"gamma 2.2 on a rendered plane: {e.size} px, RMS {rms_e:.4f} rad, predicted {rms_p:.4f} rad")
    assert rms_e == pytest.approx(rms_p, rel=0.05)  # the issue's 5 %
    assert float(np.sqrt(np.mean((e - predicted) ** 2))) < 0.05 * rms_p


@pytest.mark.render
def test_precompensated_pattern_brings_the_error_under_5_mrad(spectral_inputs):
    e, _ = _plane_phase_errors(spectral_inputs, ["rig.projector.response={model: gamma, gamma: 2.2}",
                                                 "pattern.precompensate=true"])
    rms = float(np.sqrt(np.mean(e**2)))
    print(f"precompensated: RMS {rms * 1e3:.3f} mrad")
    assert e.size > 200 and rms <= 5e-3
    # the shipped per-primary LUT, precompensated, too
    e_lut, _ = _plane_phase_errors(spectral_inputs, ["rig.projector.response={model: lut}", "pattern.precompensate=true"])
    assert float(np.sqrt(np.mean(e_lut**2))) <= 5e-3


@pytest.mark.render
@pytest.mark.parametrize("bits", [8, 6])
def test_rendered_quantisation_residual_matches_its_closed_form(spectral_inputs, bits):
    """The precompensated γ 2.2 pattern shown at ``bits`` bits: the RMS phase error on a rendered
    plane is the closed form q/√12 propagated through the three-step decoder (the precompensated
    continuous drive gives 0); uncompensated, the bit depth adds its own closed form to the gamma
    error (pixel by pixel difference to the continuous drive)."""
    from synth.rig.projector import quantisation_phase_error_rad

    # iid phases per cell: the default fringe permutation has only 16 distinct phases, whose
    # quantisation errors are 16 fixed draws, not the uniform distribution (2.39 mrad, not 2.81)
    gam = "rig.projector.response={model: gamma, gamma: 2.2}"
    cfg = ProjectorResponseConfig(model="gamma", gamma=2.2)
    iid = "pattern.scramble=iid_uniform"
    e, _ = _plane_phase_errors(spectral_inputs, [gam, iid, "pattern.precompensate=true", f"rig.projector.bit_depth={bits}"])
    e0, _ = _plane_phase_errors(spectral_inputs, [gam, iid, "pattern.precompensate=true", "rig.projector.bit_depth=null"])
    rms, rms0 = float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean(e0**2)))
    predicted = quantisation_phase_error_rad(bits, cfg, precompensate=True)
    # an independent check of the closed form: q/(b √18) for a linear response
    q = 1.0 / (2**bits - 1)
    assert quantisation_phase_error_rad(bits, ProjectorResponseConfig(model="linear")) == pytest.approx(q / (0.5 * math.sqrt(18)), rel=1e-6)
    print(f"{bits}-bit precompensated: RMS {rms * 1e3:.3f} mrad on {e.size} px, closed form {predicted * 1e3:.3f} mrad "
          f"(continuous drive {rms0 * 1e3:.4f} mrad)")
    assert rms0 < 0.05 * predicted and e.size > 200
    assert rms == pytest.approx(predicted, rel=0.08)  # ~900 iid cells: their RMS is known to ~3 % (measured 3.4 %, 0.8 %)
    raw, _ = _plane_phase_errors(spectral_inputs, [gam, iid, f"rig.projector.bit_depth={bits}"])
    raw0, _ = _plane_phase_errors(spectral_inputs, [gam, iid, "rig.projector.bit_depth=null"])
    added = float(np.sqrt(np.mean(wrapped(raw - raw0) ** 2)))
    predicted_raw = quantisation_phase_error_rad(bits, cfg, precompensate=False)
    print(f"{bits}-bit uncompensated: added RMS {added * 1e3:.3f} mrad, closed form {predicted_raw * 1e3:.3f} mrad")
    assert added == pytest.approx(predicted_raw, rel=0.15)  # first order: measured 2.9 % (8 bits), 11 % (6 bits)


def test_bit_depth_quantises_the_displayed_drive_and_zero_is_refused():
    from synth.rig.projector import quantise_drive

    d = np.array([0.0, 0.3, 0.5, 1 / 255 * 0.49, 1 / 255 * 0.51, 1.0])
    np.testing.assert_array_equal(quantise_drive(d, 8) * 255.0, np.round(d * 255.0).astype(np.float32))
    assert quantise_drive(d, None) is d
    with pytest.raises(ConfigError, match=r"^rig\.projector\.bit_depth: .*greater than or equal to 1") as exc:
        config_from_dict({"rig": {"projector": {"bit_depth": 0}}})
    assert "\n" not in str(exc.value)


# --------------------------------------------------------------------------------------------
# The ambient ratio against the emitted light
# --------------------------------------------------------------------------------------------


@pytest.mark.render
@pytest.mark.parametrize("name, sets", [
    ("gamma 2.2", ["rig.projector.response={model: gamma, gamma: 2.2}"]),
    ("gamma 2.2 precompensated", ["rig.projector.response={model: gamma, gamma: 2.2}", "pattern.precompensate=true"]),
    ("shipped LUT", ["rig.projector.response={model: lut}"]),
    ("shipped LUT precompensated", ["rig.projector.response={model: lut}", "pattern.precompensate=true"]),
    ("offset lens with fall-off", ["rig.projector.response={model: gamma, gamma: 2.2}",
                                   "rig.projector.optics={model: pinhole, lens_offset: [0.6, 0.2], falloff_exponent: 4}"]),
])
def test_ambient_ratio_label_equals_the_rendered_ratio(spectral_inputs, name, sets):
    """A white plane at the reference depth under the real pattern and a constant environment
    drawn at ratio 0.2: the ambient pass over the projector pass (R + G + B, on the lit pixels,
    where a constant environment and a perspective projector both light a fronto-parallel plane
    uniformly) equals the label within 1 %, whatever the response and precompensation."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene
    from synth.scene.config import SceneSamplerConfig
    from synth.scene.layouts import reference_point, sample_ambient

    optics = [] if any(x.startswith("rig.projector.optics") for x in sets) else ["rig.projector.optics.model=pinhole"]
    cfg = load_config(None, ["rig.resolution_scale=0.05", "camera.optics.model=pinhole", *optics,
                             "render.projector_spp=4", "render.ambient_spp=16", "render.projector_max_depth=2", *sets])
    ctx = GenerationContext.build(cfg)
    ratio = 0.2
    scfg = SceneSamplerConfig(ambient_setups={"constant": 1.0}, ambient_ratio_range=(ratio, ratio),
                              ambient_illuminants=["D65"])
    amb = sample_ambient(scfg, ctx.scene_rig, np.random.default_rng(0))
    spec = plane_scene(scfg.ambient_reference_z_m).model_copy(update={"ambient": amb})
    r = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, cfg.render, 1)
    lit = cv2.erode(r.gt[0].lit.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    proj = r.projector[0].astype(np.float64)
    p = ctx.rig.projector
    if p.optics.falloff_exponent > 0:  # undo the fall-off to the image centre's (the closed form, per pixel)
        uv = p.project(r.gt[0].position_m.astype(np.float64))
        cx, cy = p.principal_point_px
        f2 = p.fx_px**2
        ri = (f2 / (f2 + (uv[..., 0] - cx) ** 2 + (uv[..., 1] - cy) ** 2)) ** (0.5 * p.optics.falloff_exponent)
        proj = proj / np.where(lit, ri, 1.0)[..., None] * p.centre_relative_illumination()
        # the reference point lies on the image centre's ray
        ref = reference_point(scfg, ctx.scene_rig)
        assert np.allclose(p.project(ref[None])[0], [(p.width_px - 1) / 2, (p.height_px - 1) / 2])
    measured = float(r.ambient[0][lit].astype(np.float64).sum() / proj[lit].sum())
    # the round-two label weighted each primary by its mean drive: how far off that was
    drive = ctx.pattern.rgb.astype(np.float64).reshape(-1, 3).mean(axis=0)
    emitted = np.asarray(ctx.scene_rig.projector_mean_emission)
    print(f"{name}: label {amb.ratio_to_projector:.4f}, measured {measured:.4f} ({measured / ratio:.4f}x) on "
          f"{int(lit.sum())} px; mean emission {np.round(emitted, 4).tolist()} vs mean drive {np.round(drive, 4).tolist()}")
    assert lit.sum() > 100 and amb.ratio_to_projector == pytest.approx(ratio)
    assert measured == pytest.approx(ratio, rel=0.01)


# --------------------------------------------------------------------------------------------
# DLP colour sequence
# --------------------------------------------------------------------------------------------


def test_whole_cycles_give_balanced_primaries():
    """Exactly 1, not 1 ± a few 1e-16 from summing on-times: a synchronised frame then integrates
    the average light itself (the camera stage forms no second optical image for it)."""
    seq = ProjectorSequenceConfig()
    for k in (1, 2, 3, 7, 8):
        for phase in (0.0, 0.13, 0.5, 0.5196393612684599, 0.99):
            assert np.all(sequence_gains(seq, k / seq.frame_rate_hz, phase) == 1.0), (k, phase)
            assert np.all(sequence_gains(seq, k * seq.cycle_s, phase) == 1.0), (k, phase)
    assert np.all(sequence_gains(ProjectorSequenceConfig(model="continuous"), 0.0123, 0.4) == 1.0)


def test_half_segment_offset_gives_the_predicted_imbalance():
    """n cycles plus half of the red segment, starting where red starts: red gets δ = d_R C / 2
    more than n cycles give it, the others nothing more: g_R = (n d_R C + δ) / (d_R T),
    g_G = n d_G C / (d_G T), g_B likewise, T = n C + δ."""
    seq = ProjectorSequenceConfig()
    c = seq.cycle_s
    d = seq.duty()
    n = 3
    delta = 0.5 * d[0] * c
    t = n * c + delta
    g = sequence_gains(seq, t, 0.0)
    expected = np.array([(n * d[0] * c + delta) / (d[0] * t), n * c / t, n * c / t])
    np.testing.assert_allclose(g, expected, rtol=1e-12)
    assert g[0] > 1.0 > g[1]


def test_bitplanes_over_whole_cycles_reproduce_every_level_exactly():
    from synth.rig.projector import bitplane_emission

    levels = np.arange(256)[:, None].repeat(3, axis=1)
    for order in ("msb_first", "lsb_first"):
        seq = ProjectorSequenceConfig(model="dlp_bitplane", bitplane_order=order)
        for n, phase in ((1, 0.0), (3, 0.13), (4, 0.7), (9, 0.99)):
            for black in (0.0, 1e-3):
                got = bitplane_emission(levels, seq, black, n * seq.cycle_s, phase).astype(np.float64)
                np.testing.assert_allclose(got, black + (1 - black) * levels / 255.0, atol=1e-7)


@pytest.mark.parametrize("order, plane", [("msb_first", 7), ("lsb_first", 0), ("msb_first", None)])
def test_a_cut_red_segment_gives_the_predicted_error_per_level(order, plane):
    """n cycles plus τ, starting where red starts: red also collects the planes that lie inside
    τ, each for the part of it that does. For τ = the first plane's length (the MSB with msb_first,
    the LSB with lsb_first) only that bit counts: ê_R(L) = (n f C L/255 + bit(L)·τ) / (f T);
    green and blue collect n whole cycles: n C L / (255 T). ``plane=None``: τ = 0.7 of the red
    segment, msb_first: the MSB plane (128/255 of the segment) whole and part of bit 6's plane
    (overlaps of a timeline built here)."""
    from synth.rig.projector import bitplane_emission

    seq = ProjectorSequenceConfig(model="dlp_bitplane", bitplane_order=order)
    c, f, n = seq.cycle_s, 0.32, 3
    assert seq.segments[0] == ("R", f)
    levels = np.arange(256)[:, None].repeat(3, axis=1)
    if plane is not None:
        tau = f * c * 2.0**plane / 255.0
        extra = ((levels[:, 0] >> plane) & 1) * tau
    else:
        tau = 0.7 * f * c
        widths = [f * c * 2.0**j / 255.0 for j in range(7, -1, -1)]  # msb first
        starts = np.cumsum([0.0] + widths[:-1])
        extra = sum(((levels[:, 0] >> j) & 1) * np.clip(tau - s0, 0.0, w) for j, s0, w in zip(range(7, -1, -1), starts, widths))
    t = n * c + tau
    got = bitplane_emission(levels, seq, 0.0, t, 0.0).astype(np.float64)
    np.testing.assert_allclose(got[:, 0], (n * f * c * levels[:, 0] / 255.0 + extra) / (f * t), rtol=2e-6, atol=1e-7)
    np.testing.assert_allclose(got[:, 1:], n * c * levels[:, 1:] / 255.0 / t, rtol=2e-6, atol=1e-7)
    # unlike the uniform gain of model 'dlp', the error depends on the level
    uniform = sequence_gains(ProjectorSequenceConfig(), t, 0.0)[0] * levels[:, 0] / 255.0
    err = got[:, 0] - uniform
    assert np.ptp(err) > 1e-3 and abs(np.corrcoef(err, levels[:, 0])[0, 1]) < 0.99


def test_bitplane_exposure_errors_name_the_key():
    from synth.pipeline import GenerationContext
    from synth.config import load_config
    from synth.rig.projector import bitplane_emission

    seq = ProjectorSequenceConfig(model="dlp_bitplane")
    shortest = 0.28 * seq.cycle_s / 255.0  # the blue LSB
    with pytest.raises(ConfigError, match=r"^camera\.sensor\.exposure_s: .* holds no whole bit-plane") as exc:
        bitplane_emission(np.zeros((1, 3), np.int64), seq, 0.0, 0.9 * shortest, 0.0)
    assert "\n" not in str(exc.value)
    bitplane_emission(np.zeros((1, 3), np.int64), seq, 0.0, 1.1 * shortest, 0.0)
    base = ["rig.resolution_scale=0.05", "rig.projector.sequence.model=dlp_bitplane"]
    with pytest.raises(ConfigError, match=r"^rig\.projector\.sequence\.model: dlp_bitplane .*auto_exposure: false"):
        GenerationContext.build(load_config(None, base))
    with pytest.raises(ConfigError, match=r"camera\.sensor\.exposure_s"):
        GenerationContext.build(load_config(None, [*base, "camera.sensor.auto_exposure=false",
                                                   f"camera.sensor.exposure_s={0.5 * shortest!r}"]))
    # the render depends on the exposure now: a sweep of it is refused
    a = load_config(None, [*base, "camera.sensor.auto_exposure=false", "camera.sensor.exposure_s=0.01"])
    b = load_config(None, [*base, "camera.sensor.auto_exposure=false", "camera.sensor.exposure_s=0.02"])
    assert a.render_fingerprint() != b.render_fingerprint()
    assert a.rig.projector.sequence.renders_bitplanes
    plain = load_config(None, ["camera.sensor.exposure_s=0.02"])
    assert "rig.projector.sequence.start_phase" not in plain.render_fingerprint()
    assert "rig.projector.sequence.start_phase" in a.render_fingerprint()


@pytest.mark.render
def test_rendered_bitplane_exposure_carries_each_levels_light(spectral_inputs):
    """generate's render (render_and_develop) of a plane with dlp_bitplane and an exposure of 2.4
    colour cycles: the phase decoded from the projector pass at each pixel is the phase of the
    light the pixel's bit-planes send in that window (the model), which differs from the
    whole-cycle light by tens of mrad."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext, render_and_develop
    from synth.rig.projector import bitplane_emission
    from synth.scene.analytic import plane_scene

    seq = ProjectorSequenceConfig()
    t = 2.4 * seq.cycle_s
    cfg = load_config(None, [f"rig.resolution_scale={SCALE}", f"pattern.cell_px={CELL}", "camera.optics.model=pinhole",
                             "rig.projector.optics.model=pinhole", "render.projector_spectral=exact",
                             "rig.projector.response={model: gamma, gamma: 2.2}", "pattern.precompensate=true",
                             "render.projector_spp=4", "render.projector_max_depth=2", "pattern.scramble=iid_uniform",
                             "rig.projector.sequence={model: dlp_bitplane, start_phase: 0.05}",
                             f"camera.sensor={{auto_exposure: false, exposure_s: {t!r}}}"])
    ctx = GenerationContext.build(cfg)
    r, _, _ = render_and_develop(ctx, plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0), 3)
    rig, g = ctx.rig, r.gt[0]
    drives = np.einsum("ck,hwk->hwc", np.linalg.inv(crosstalk_matrix(ctx.spectra, rig.projector.power_w)),
                       r.projector[0].astype(np.float64))
    uv = rig.projector.project(g.position_m.astype(np.float64))
    margin = 0.5 * rig.projector.fx_px / rig.left.fx_px + 1.0
    fu, fv = np.mod(uv[..., 0] + 0.5, CELL), np.mod(uv[..., 1] + 0.5, CELL)
    iu, iv = np.rint(uv[..., 0]).astype(int), np.rint(uv[..., 1]).astype(int)
    h, w = ctx.pattern.phase_rad.shape
    ok = g.lit & (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    ok &= (fu > margin) & (fu < CELL - margin) & (fv > margin) & (fv < CELL - margin)
    iu, iv = np.clip(iu, 0, w - 1)[ok], np.clip(iv, 0, h - 1)[ok]
    # the model at each pixel's level, computed from the levels (not from the context's image)
    levels = np.rint((ctx.projector_image.astype(np.float64) - 1e-3) / (1 - 1e-3) * 255.0).astype(np.int64)[iv, iu]
    model = bitplane_emission(levels, seq, 1e-3, t, 0.05).astype(np.float64)
    whole = ctx.projector_image.astype(np.float64)[iv, iu]
    measured = decode_phase(drives[ok])
    cut = float(np.sqrt(np.mean(wrapped(decode_phase(model) - decode_phase(whole)) ** 2)))
    miss = float(np.sqrt(np.mean(wrapped(measured - decode_phase(model)) ** 2)))
    print(f"dlp_bitplane at 2.4 cycles: bit-plane phase error {cut * 1e3:.2f} mrad RMS; render vs model {miss * 1e3:.3f} mrad")
    assert ok.sum() > 200 and cut > 0.02 and miss < 0.05 * cut


@pytest.mark.render
def test_dlp_imbalance_scales_each_primary_and_biases_the_phase(spectral_inputs):
    """Through the camera stage (noise off, no WB/CCM, pinhole lens): the light of each primary
    recovered with M⁻¹ scales by its closed-form gain, and the decoded phase moves by the
    closed-form bias of unequal gains on a + b cos(φ + δ_k)."""
    from synth.camera.pipeline import develop_camera
    from synth.camera.config import PpnConfig
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene

    cell = 64
    seq = ProjectorSequenceConfig()
    t = 1.3 * seq.cycle_s  # 1.3 colour cycles: 30 % of a cycle more for some primaries
    base = ["rig.resolution_scale=0.2", f"pattern.cell_px={cell}", "camera.optics.model=pinhole",
            "rig.projector.optics.model=pinhole", "rig.projector.response.model=linear",
            "render.projector_spectral=exact", "render.projector_spp=4", "render.projector_max_depth=2",
            # 5.4 ms at this binning would saturate: the projector pass is scaled to < 60 % of the full well;
            # the big-pixel mosaic: at the native pitch each pixel holds 1/25 of the electrons and the
            # 12-bit DN steps bias the per-pixel ratios by 1-3 % (measured after the native-pitch merge)
            f"camera.sensor={{noise: false, auto_exposure: false, exposure_s: {t!r}, dark_current_e_per_s: 0, projector_gain: 0.1, "
            "mosaic_pitch: binned}",
            "camera.isp={white_balance: none, ccm: identity, demosaic: bilinear}"]
    ctx = GenerationContext.build(load_config(None, base))
    r = render_sample(plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, ctx.projector_image, ctx.spectra,
                      ctx.cfg.render, 3, passes=("projector",))
    # the closed form from a timeline of the segments (not the function under test)
    g = dlp_gains_reference(seq.segments, seq.frame_rate_hz, seq.cycles_per_frame, t, 0.2)
    np.testing.assert_allclose(sequence_gains(seq, t, 0.2), g, rtol=1e-9)
    setups = {name: ctx.camera_setups()[0] for name in ("flat", "dlp")}
    import dataclasses

    setups["flat"] = dataclasses.replace(setups["flat"], sequence=ProjectorSequenceConfig(model="continuous"))
    setups["dlp"] = dataclasses.replace(setups["dlp"], sequence=seq)
    lin = {k: develop_camera(r.projector[0], r.ambient[0], s, PpnConfig(), "D65", np.random.default_rng(0),
                             r.projector_primaries[0], 0.2).linear_rgb.astype(np.float64) for k, s in setups.items()}
    minv = np.linalg.inv(crosstalk_matrix(ctx.spectra, ctx.rig.projector.power_w))
    uv = ctx.rig.projector.project(r.gt[0].position_m.astype(np.float64))
    margin = 2 * ctx.rig.projector.fx_px / ctx.rig.left.fx_px + 2
    fu, fv = np.mod(uv[..., 0] + 0.5, cell), np.mod(uv[..., 1] + 0.5, cell)
    ok = r.gt[0].lit & (fu > margin) & (fu < cell - margin) & (fv > margin) & (fv < cell - margin)
    pw, ph = ctx.rig.projector.width_px, ctx.rig.projector.height_px
    ok &= (uv[..., 0] > margin) & (uv[..., 0] < pw - margin) & (uv[..., 1] > margin) & (uv[..., 1] < ph - margin)
    ok[:3], ok[-3:], ok[:, :3], ok[:, -3:] = False, False, False, False  # the demosaicer's image border
    prim = {k: np.einsum("kc,nc->nk", minv, v[ok]) for k, v in lin.items()}  # M⁻¹ per pixel
    ratio = np.median(prim["dlp"] / prim["flat"], axis=0)
    print("primary gains: closed form", g, "measured", ratio)
    np.testing.assert_allclose(ratio, g, rtol=5e-3, atol=2e-3)  # 12-bit quantisation of the camera
    # phase: unequal gains on the three-step signal
    phi_flat, phi_dlp = decode_phase(prim["flat"]), decode_phase(prim["dlp"])
    iu, iv = np.rint(uv[..., 0]).astype(int)[ok], np.rint(uv[..., 1]).astype(int)[ok]
    phi = ctx.pattern.phase_rad[iv, iu].astype(np.float64)
    ideal = phase_to_rgb(phi, 0.5, 0.5)
    bias = wrapped(decode_phase(ideal * g) - decode_phase(ideal))
    np.testing.assert_allclose(wrapped(phi_dlp - phi_flat), bias, atol=5e-3)
    assert np.sqrt(np.mean(bias**2)) > 0.05  # the imbalance matters


# --------------------------------------------------------------------------------------------
# Projector defocus (the thin-lens emitter)
# --------------------------------------------------------------------------------------------


def _disc(diameter_px: float, oversample: int = 16) -> np.ndarray:
    r = diameter_px / 2
    n = int(math.ceil(r)) + 1
    s = (np.arange((2 * n + 1) * oversample) + 0.5) / oversample - n - 0.5
    xx, yy = np.meshgrid(s, s)
    k = (np.hypot(xx, yy) <= r).reshape(2 * n + 1, oversample, 2 * n + 1, oversample).sum(axis=(1, 3))
    return (k / k.sum()).astype(np.float32)


def _modulation(img: np.ndarray) -> float:
    from synth.camera.ppn import ppn
    from synth.camera.config import PpnConfig

    h, w, _ = img.shape
    return float(ppn(img.astype(np.float64), PpnConfig(min_modulation=0)).modulation[h // 4:3 * h // 4, w // 4:3 * w // 4].mean())


@pytest.fixture(scope="module")
def projector_defocus(spectral_inputs):
    """A fringe (8 camera px at 0.15 scale) on planes at 0.6 m and at the focus distance (1 m),
    with the pinhole and a thin-lens projector of aperture radius 6 mm, and the pinhole projector
    showing the pattern blurred by the closed-form circle of confusion at 0.6 m."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene

    out = {}
    lens = ("{model: thinlens, f_number: 1.0, focal_length_mm: 12.0, focus_distance_m: 1.0, lateral_ca_ppm: [0, 0, 0], "
            "distortion: [0, 0], falloff_exponent: 0}")
    for name, optics in (("pin", "{model: pinhole}"), ("thin", lens)):
        cfg = load_config(None, ["rig.resolution_scale=0.15", "pattern={scramble: none, cell_px: 4, period_cells: 10}",
                                 "camera.optics.model=pinhole", f"rig.projector.optics={optics}",
                                 "rig.projector.response.model=linear", "render.projector_spp=64",
                                 "render.projector_max_depth=2"])
        ctx = GenerationContext.build(cfg)
        for z in (0.6, 1.0):
            out[name, z] = render_sample(plane_scene(z, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, ctx.projector_image,
                                         ctx.spectra, cfg.render, 2, passes=("projector",)).projector[0]
        out["rig"], out["optics", name], out["ctx", name] = ctx.rig, cfg.rig.projector.optics, ctx
    ctx = out["ctx", "pin"]
    c = out["optics", "thin"].circle_of_confusion_px(0.6, ctx.rig.projector.fx_px)
    blurred = cv2.filter2D(np.ascontiguousarray(ctx.projector_image), -1, _disc(c), borderType=cv2.BORDER_REFLECT)
    out["predicted"] = render_sample(plane_scene(0.6, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, blurred, ctx.spectra,
                                     ctx.cfg.render, 2, passes=("projector",)).projector[0]
    return out


@pytest.mark.render
def test_projector_defocus_follows_its_circle_of_confusion(projector_defocus):
    r = projector_defocus
    rig = r["rig"]
    c_proj = r["optics", "thin"].circle_of_confusion_px(0.6, rig.projector.fx_px)
    assert c_proj == pytest.approx(12.29, abs=0.01)  # 2 R fx |1/z - 1/S|, projector pixels
    m_pin, m_thin, m_pred = _modulation(r["pin", 0.6]), _modulation(r["thin", 0.6]), _modulation(r["predicted"])
    print(f"projector defocus at 0.6 m: CoC {c_proj:.2f} proj px; modulation of the pattern blurred by that disc "
          f"{m_pred / m_pin:.3f}, thin-lens render {m_thin / m_pin:.3f}")
    assert m_pred / m_pin < 0.92
    # measured 0.897 and 0.898 (with ldsampler's correlated dimensions the render gave 0.923)
    assert m_thin / m_pin == pytest.approx(m_pred / m_pin, rel=0.10)
    assert m_thin / m_pin == pytest.approx(m_pred / m_pin, abs=0.01)
    # in focus: as sharp as the pinhole projector, and the same light
    assert _modulation(r["thin", 1.0]) / _modulation(r["pin", 1.0]) == pytest.approx(1.0, abs=0.02)
    assert float(r["thin", 1.0].mean()) == pytest.approx(float(r["pin", 1.0].mean()), rel=0.01)


def _offset_render(spectral_inputs, offset, falloff: float = 0.0, scale: float = 0.1):
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene

    cfg = load_config(None, [f"rig.resolution_scale={scale}", "camera.optics.model=pinhole",
                             f"rig.projector.optics={{model: pinhole, lens_offset: {list(offset)}, falloff_exponent: {falloff}}}",
                             "render.projector_spp=4", "render.projector_max_depth=2"])
    ctx = GenerationContext.build(cfg)
    white = np.ones_like(ctx.projector_image)
    r = render_sample(plane_scene(1.0, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, white, ctx.spectra, cfg.render, 1,
                      passes=("projector",))
    return ctx.rig, r


@pytest.mark.render
def test_lens_offset_moves_the_lit_region_by_the_predicted_rows(spectral_inputs):
    """An image shifted up by half its half-height (offset 0.5, '50 %'): on a plane at 1 m the GT
    lit mask is the offset frustum computed here from the pinhole geometry, its lower edge moves
    up by (f_cam / f_proj) · 0.5 · H/2 camera rows, and the rendered light (a white slide) moves
    with it, with the same irradiance where both images light the plane."""
    rig0, r0 = _offset_render(spectral_inputs, (0.0, 0.0))
    rig1, r1 = _offset_render(spectral_inputs, (0.5, 0.0))
    cam, p = rig1.left, rig1.projector
    assert p.principal_point_px == ((p.width_px - 1) / 2, (p.height_px - 1) / 2 + 180)
    rows, cols = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    x, y = (cols - cam.cx_px) / cam.fx_px, (rows - cam.cy_px) / cam.fy_px  # on the plane z = 1
    u = p.fx_px * (x - p.centre_m[0]) + (p.width_px - 1) / 2
    v = p.fx_px * (y - p.centre_m[1]) + (p.height_px - 1) / 2 + 180
    predicted = (u >= -0.5) & (u < p.width_px - 0.5) & (v >= -0.5) & (v < p.height_px - 0.5)
    assert np.array_equal(r1.gt[0].lit, predicted)
    col = cam.width_px // 2
    bottom = [int(np.nonzero(r.gt[0].lit[:, col])[0].max()) for r in (r0, r1)]
    shift = cam.fy_px / p.fx_px * 0.5 * p.height_px / 2
    print(f"lens offset 0.5: lit region's lower edge at row {bottom[0]} -> {bottom[1]}, predicted shift {-shift:.2f} rows")
    assert abs((bottom[1] - bottom[0]) + shift) <= 1.0 and shift > 4
    # the light follows: dark where unlit (away from the edge), the same irradiance where both are lit
    lit0, lit1 = (cv2.erode(r.gt[0].lit.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) for r in (r0, r1))
    dark1 = ~cv2.dilate(r1.gt[0].lit.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    a, b = r0.projector[0].astype(np.float64), r1.projector[0].astype(np.float64)
    assert dark1.sum() > 100 and np.all(b[dark1] == 0.0)
    both = lit0 & lit1
    np.testing.assert_allclose(b[both], a[both], rtol=1e-5)
    assert rig0.projector.canvas_px == (1280, 720, 0, 0) and rig1.projector.canvas_px == (1280, 1080, 0, 0)


@pytest.mark.render
def test_projector_falloff_follows_cos_n_of_the_angle_from_the_axis(spectral_inputs):
    """cos⁴θ with an offset lens: the rendered white plane divided by the same without fall-off is
    (f² / (f² + (u - cx)² + (v - cy)²))² at each pixel's projector point (nearest lookup: the
    projector pixel's centre), the axis (cx, cy) at the offset principal point."""
    # the image below and right of the axis: the slide sits in the lower right of the axis's frustum
    rig, r4 = _offset_render(spectral_inputs, (-0.5, 0.3), falloff=4.0)
    _, r0 = _offset_render(spectral_inputs, (-0.5, 0.3), falloff=0.0)
    p = rig.projector
    cx, cy = p.principal_point_px
    assert (cx, cy) == ((p.width_px - 1) / 2 - 192, (p.height_px - 1) / 2 - 180)
    assert p.canvas_px == (1280 + 384, 720 + 360, 384, 360)
    uv = np.rint(p.project(r4.gt[0].position_m.astype(np.float64)))
    lit = cv2.erode(r4.gt[0].lit.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    f2 = p.fx_px**2
    predicted = (f2 / (f2 + (uv[..., 0] - cx) ** 2 + (uv[..., 1] - cy) ** 2)) ** 2
    ratio = r4.projector[0].astype(np.float64).sum(-1)[lit] / r0.projector[0].astype(np.float64).sum(-1)[lit]
    err = np.abs(ratio - predicted[lit])
    print(f"cos^4 fall-off: {int(lit.sum())} px, ratio {ratio.min():.4f}..{ratio.max():.4f}, max |error| {err.max():.2e}")
    assert lit.sum() > 500 and ratio.min() < 0.8 and err.max() < 2e-3


def test_a_lens_offset_that_lights_nothing_is_refused():
    from synth.config import load_config
    from synth.pipeline import GenerationContext

    with pytest.raises(ConfigError, match=r"^rig\.projector\.optics\.lens_offset: \[6\.0, 0\.0\] .*nothing would be lit") as exc:
        GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", "rig.projector.optics.lens_offset=[6, 0]"]))
    assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match=r"rig\.projector\.optics\.lens_offset"):
        load_config(None, ["rig.projector.optics.lens_offset=[11, 0]"])
    GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", "rig.projector.optics.lens_offset=[1.2, 0]"]))


@pytest.mark.render
def test_aperture_sampled_projector_casts_the_closed_form_penumbra(spectral_inputs):
    """``defocus: aperture`` traces each shadow ray from a random point of the lens disc, so an
    occluder's shadow edge has a penumbra: a wall point at z_r sees the part of the disc
    (diameter D) whose rays pass the board edge at z_o, a circular segment; the full width is
    D (z_r - z_o) / z_o (18.4 projector px here), its 10-90 % width 0.687 of that, blurred by the
    camera pixel. The rendered profile across the edge (rows averaged) follows it."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.analytic import plane_scene, translation_matrix
    from synth.scene.spec import MaterialSpec, ShapeSpec, SpectrumSpec

    z_o, z_r, x_e = 0.75, 1.2, 0.093  # the board fills x > x_e at z_o; its shadow edge on the wall at x = 0.099
    cfg = load_config(None, ["rig.resolution_scale=0.2", "camera.optics.model=pinhole",
                             f"rig.projector.optics={{model: thinlens, f_number: 1.0, focal_length_mm: 24.0, "
                             f"focus_distance_m: {z_r}, lateral_ca_ppm: [0, 0, 0], distortion: [0, 0], falloff_exponent: 0, "
                             "defocus: aperture}", "rig.projector.response.model=linear", "rig.projector.bit_depth=null",
                             "render.projector_spp=64", "render.projector_max_depth=2"])
    ctx = GenerationContext.build(cfg)
    base = plane_scene(z_r, ambient_radiance_w_m2_sr_nm=0.0)
    board = ShapeSpec(name="board", kind="rectangle", params={"width_m": 1.0, "height_m": 2.0},
                      to_world=translation_matrix(x_e + 0.5, 0.0, z_o), role="object",
                      material=MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(0.8), label="flat:0.8"))
    spec = base.model_copy(update={"shapes": [*base.shapes, board]})
    r = render_sample(spec, ctx.rig, np.ones_like(ctx.projector_image), ctx.spectra, cfg.render, 1, passes=("projector",))
    g, img = r.gt[0], r.projector[0].astype(np.float64).sum(-1)
    cam, p = ctx.rig.left, ctx.rig.projector
    pos = g.position_m.astype(np.float64)
    wall = g.hit & (np.abs(g.depth_m - z_r) < 1e-3) & (pos[..., 0] > 0.0)
    level = np.median(img[wall & g.lit & (pos[..., 0] < 0.06)])
    rows = slice(cam.height_px // 2 - 15, cam.height_px // 2 + 15)
    cols = [c for c in range(cam.width_px) if wall[rows, c].sum() >= 20]
    xs = np.array([np.median(pos[rows, c, 0][wall[rows, c]]) for c in cols])
    vals = np.array([img[rows, c][wall[rows, c]].mean() / level for c in cols])
    radius, k, xp = p.optics.aperture_radius_m, 1.0 - z_o / z_r, p.centre_m[0]

    def visible(x):  # the part of the lens disc whose ray to the wall point x passes the board edge
        s = np.clip((x_e - xp - (x - xp) * z_o / z_r) / k / radius, -1.0, 1.0)
        return (np.arccos(-s) + s * np.sqrt(1.0 - s * s)) / np.pi

    dx = z_r / cam.fx_px  # the camera pixel's footprint on the wall
    pred = np.array([visible(x + dx * ((np.arange(64) + 0.5) / 64 - 0.5)).mean() for x in xs])

    def width_10_90(x, v):
        def cross(level):
            i = int(np.nonzero((v[:-1] >= level) & (v[1:] < level))[0][0])
            return x[i] + (v[i] - level) / (v[i] - v[i + 1]) * (x[i + 1] - x[i])
        return cross(0.1) - cross(0.9)

    to_px = p.fx_px / z_r
    full = 2 * radius * (z_r - z_o) / z_o * to_px
    w_meas, w_pred = width_10_90(xs, vals) * to_px, width_10_90(xs, pred) * to_px
    band = (pred > 1e-3) & (pred < 1 - 1e-3)
    rms = float(np.sqrt(np.mean((vals - pred)[band] ** 2)))
    print(f"penumbra: full width D(zr-zo)/zo = {full:.2f} projector px; 10-90 % width measured {w_meas:.2f}, "
          f"predicted {w_pred:.2f} (the disc alone {0.687 * full:.2f}); profile RMS {rms:.4f} over {int(band.sum())} columns")
    assert full == pytest.approx(18.43, abs=0.01) and band.sum() >= 4
    assert w_meas == pytest.approx(w_pred, rel=0.08) and rms < 0.03


def test_projector_lens_defaults_and_circle_of_confusion():
    o = ProjectorOpticsConfig()
    assert o.thin_lens and o.focus_distance_m == 0.75 and o.warps_slide
    fx = build_rig(RigConfig(), 1280, 720).projector.fx_px
    assert o.circle_of_confusion_px(0.5, fx) == pytest.approx(o.circle_of_confusion_px(1.5, fx), rel=1e-9)
    assert ProjectorOpticsConfig(model="pinhole").circle_of_confusion_px(0.5, fx) == 0.0
    assert not ProjectorOpticsConfig(model="pinhole").warps_slide


@pytest.mark.render
def test_slide_warps_move_each_primary_by_magnification_and_distortion():
    """The texture lookup of primary k towards the direction x comes from the slide point s with
    s (1 + k1 s²) = x / (1 + m_k) (radial distortion, lateral colour): a slide whose value encodes
    its column shows where each primary's lookup lands."""
    import drjit as dr

    from synth.render.backend import mitsuba
    from synth.render.projector import pattern_texture_class, slide_warps

    mi = mitsuba()
    pattern_texture_class()
    w, h, fov, k1 = 1280, 720, 45.0, 0.05
    optics = ProjectorOpticsConfig(model="pinhole", lateral_ca_ppm=(5000.0, 0.0, -5000.0), distortion=(k1, 0.0))
    warps = slide_warps(optics, w, h, fov)
    fx = warps[1]
    tex = mi.load_dict({"type": "synth_spectral_pattern"})
    col = np.repeat(((np.arange(w) + 0.5) / w)[None, :, None], h, axis=0).repeat(3, axis=2).astype(np.float32)
    tex.configure(col, 400.0, 300.0, np.ones((2, 3)), warps)  # spectral coefficient 1 over 400-700 nm
    u = np.array([0.5, 0.6, 0.75, 0.9])
    for k, m in enumerate(optics.lateral_ca_ppm):
        tex.set_primary(k)
        si = dr.zeros(mi.SurfaceInteraction3f, len(u))
        si.uv = mi.Point2f(u, np.full_like(u, 0.5))
        si.wavelengths = mi.UnpolarizedSpectrum(500.0)
        val = np.array(tex.eval(si))[0]
        x = (u * w - 0.5 * w) / fx / (1 + m * 1e-6)
        s = np.array([min((r.real for r in np.roots([k1, 0, 1, -xi]) if abs(r.imag) < 1e-9), key=abs) for xi in x])
        expected = (np.floor(s * fx + 0.5 * w) + 0.5) / w  # the nearest lookup returns the column's centre
        np.testing.assert_allclose(val, expected, atol=1.01 / w)
        if k == 0:  # red is magnified outwards: at the edge it looks further in than green
            red = val
        if k == 1:
            assert red[-1] < val[-1] and abs(red[0] - val[0]) < 1e-6
    tex.set_primary(None)


# --------------------------------------------------------------------------------------------
# Datasets: GT invariance, sweeps of the post-render parts
# --------------------------------------------------------------------------------------------

GT_FILES = ("disp0.pfm", "disp1.pfm", "depth0.exr", "depth1.exr", "mask0nocc.png", "mask1nocc.png",
            "mask0lit.png", "mask1lit.png", "calib.txt")


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def projector_dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("projds")
    # a free-running exposure: the anti-flicker default (whole colour cycles) would balance the
    # primaries whatever the start phase, and so would a cap at a whole number of cycles (the
    # default 1/60 s is 4), which the metered exposure reaches under the native-pitch mosaic:
    # a cap of 10.1 ms (2.42 cycles)
    cfg = tiny_config(d / "tiny.yaml", seed=2, camera={"sensor": {"auto_exposure_sync": "free", "exposure_s": 0.0101}})
    out = {}
    for name, sets in (("ideal", ["rig.projector.response.model=linear", "rig.projector.optics.model=pinhole",
                                  "rig.projector.sequence.model=continuous", "rig.projector.bit_depth=null"]),
                       ("device", []),
                       ("phase", ["rig.projector.sequence.start_phase=0.3"]),
                       ("bitplane", ["rig.projector.sequence.model=dlp_bitplane", "camera.sensor.auto_exposure=false",
                                     "camera.sensor.exposure_s=0.0101"])):
        out[name] = d / name
        run_synth("generate", "--config", str(cfg), "--num", "1", "--out", str(out[name]), "--workers", "1",
                  "--no-progress", *sum((["--set", s] for s in sets), []))
    return out


@pytest.mark.render
def test_gt_files_are_identical_whatever_the_projector(projector_dataset):
    s = {k: v / "samples" / "000000" for k, v in projector_dataset.items()}
    for f in GT_FILES:
        assert _digest(s["ideal"] / f) == _digest(s["device"] / f), f
        assert _digest(s["ideal"] / f) == _digest(s["bitplane"] / f), f
    assert _digest(s["ideal"] / "im0.png") != _digest(s["device"] / "im0.png")
    # the bit depth and its residual are recorded: the closed form and the pattern's own value
    import json

    meta = {k: json.loads((v / "meta.json").read_text())["rig"]["projector"] for k, v in s.items()}
    assert meta["ideal"]["bit_depth"] is None and meta["ideal"]["quantisation_phase_error_rad"] is None
    from synth.rig.projector import quantisation_phase_error_rad

    assert meta["device"]["bit_depth"] == 8
    assert meta["device"]["quantisation_phase_error_rad"] == pytest.approx(
        quantisation_phase_error_rad(8, ProjectorResponseConfig(), precompensate=False))
    assert 0.5e-3 < meta["device"]["quantisation_phase_error_pattern_rad"] < 5e-3
    # the pattern phase saved with the dataset stays the ideal one
    assert _digest(projector_dataset["ideal"] / "pattern_phase.npy") == _digest(projector_dataset["device"] / "pattern_phase.npy")


@pytest.mark.render
def test_sweeping_the_colour_sequence_equals_generate(projector_dataset, tmp_path):
    out = tmp_path / "sw"
    run_synth("sweep", str(projector_dataset["device"]), "--set", "projector.sequence.start_phase=0.3",
              "--out", str(out), "--no-progress")
    a = out / "v000" / "samples" / "000000"
    b = projector_dataset["phase"] / "samples" / "000000"
    for f in ("im0.png", "im1.png", "raw0.png", "ppn0.png", "ppn1.exr"):
        assert _digest(a / f) == _digest(b / f), f
    assert _digest(a / "im0.png") != _digest(projector_dataset["device"] / "samples" / "000000" / "im0.png")


def test_rendered_projector_keys_are_refused_by_sweep(projector_dataset, tmp_path):
    r = run_synth("sweep", str(projector_dataset["device"]), "--set", "projector.response.gamma=1.8", "--out",
                  str(tmp_path / "x"), check=False)
    assert r.returncode == 2 and "needs synth generate" in r.stderr, r.stderr
    r = run_synth("sweep", str(projector_dataset["device"]), "--set", "rig.projector.optics.focus_distance_m=1.0",
                  "--out", str(tmp_path / "y"), check=False)
    assert r.returncode == 2 and "synth generate" in r.stderr, r.stderr
