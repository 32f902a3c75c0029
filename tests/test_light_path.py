"""The light path of round two (projector device -> camera lens -> sensor -> white balance)
against references written here: a timeline of the DLP colour segments, the response curves as
formulas, the raw DN of an EMVA camera computed in numpy from the primaries, the projector's white
from the spectral tables, the Gaussian and Airy blurs integrated over render pixels, the disc of
a circle of confusion, the working f-number of a thin lens, the two-circle model of vignetting
and the ambient ratio from the spectra. None of the expected values comes from the function
under test.

Everything here is a function of arrays (the stages never call Mitsuba), so no test renders; the
render only carries ``GenerationContext.projector_image``, which is checked directly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import special, stats
from synthtest import dlp_gains_reference

from synth.camera import optics as opt
from synth.camera.isp import IspConfig, illuminant_wb_gains
from synth.camera.pipeline import CameraSetup, develop_camera, develop_pair, sequence_start_phase
from synth.camera.ppn import PpnConfig
from synth.camera.sensor import SensorConfig
from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.rig import spectra
from synth.rig.geometry import RigConfig, build_rig
from synth.rig.lens import CameraOpticsConfig
from synth.rig.projector import ProjectorResponseConfig, ProjectorSequenceConfig, drive_to_emission, sequence_gains

QE = "camera_qe_imx249_approx"
SPDS = "projector_led_approx"


def small_rig(scale: float, width_px: int = 320, height_px: int = 200, **camera):
    """A rig whose native sensor is small (320x200 at 5.86 µm by default), so every resolution
    scale gives a small image while the render pitch is native / scale."""
    return build_rig(RigConfig(resolution_scale=scale, camera={"width_px": width_px, "height_px": height_px, **camera}),
                     1280, 720)


def wide_camera():
    """The default rig's camera (1920x1200, 12 mm: 57° across the diagonal) at scale 0.1 (192x120)."""
    return build_rig(RigConfig(resolution_scale=0.1), 1280, 720).left


def pinhole(**kw) -> CameraOpticsConfig:
    return CameraOpticsConfig(model="pinhole", **kw)


def quiet_sensor(**kw) -> SensorConfig:
    """No random term and no dark current: the raw DN is a closed form of the light. The mosaic at
    the render pitch (the references here are per render pixel; the native pitch has its own tests,
    tests/test_sensor.py)."""
    return SensorConfig(**{"noise": False, "dark_current_e_per_s": 0.0, "auto_exposure": False,
                           "mosaic_pitch": "binned", **kw})


def plain_isp(**kw) -> IspConfig:
    return IspConfig(**{"white_balance": "none", "ccm": "identity", "demosaic": "bilinear", **kw})


# --------------------------------------------------------------------------------------------
# DLP colour sequence: partial cycles and the start phase
# --------------------------------------------------------------------------------------------


def _random_sequence(rng: np.random.Generator) -> ProjectorSequenceConfig:
    """3 to 6 segments (every primary at least once, some twice, random order and lengths)."""
    prims = ["R", "G", "B"] + list(rng.choice(["R", "G", "B"], size=int(rng.integers(0, 4))))
    rng.shuffle(prims)
    f = rng.uniform(0.05, 1.0, len(prims))
    f /= f.sum()
    return ProjectorSequenceConfig(frame_rate_hz=float(rng.choice([24.0, 50.0, 60.0, 120.0, 144.0])),
                                   cycles_per_frame=int(rng.integers(1, 9)),
                                   segments=tuple((str(p), float(x)) for p, x in zip(prims, f)))


def test_dlp_gains_match_a_timeline_of_the_colour_segments():
    rng = np.random.default_rng(19)
    worst = 0.0
    for _ in range(400):
        seq = _random_sequence(rng)
        # from a twentieth of a cycle (inside one segment) to several frames
        t = float(np.exp(rng.uniform(np.log(0.05 * seq.cycle_s), np.log(3.7 / seq.frame_rate_hz))))
        phase = float(rng.uniform(0.0, 1.0))
        got = sequence_gains(seq, t, phase)
        ref = dlp_gains_reference(seq.segments, seq.frame_rate_hz, seq.cycles_per_frame, t, phase)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9, err_msg=f"{seq} T={t} phase={phase}")
        worst = max(worst, float(np.abs(ref - 1).max()))
    assert worst > 1.0  # the cases include strongly unbalanced exposures (short ones)


def test_dlp_start_phase_is_a_fraction_of_the_frame():
    """The default sequence (R 0.32, G 0.40, B 0.28 of each of 4 cycles per 60 Hz frame): an
    exposure of exactly the red segment, started where red starts, sees red only; started 0.32
    cycles later (0.08 of a frame) it sees green only, and a quarter frame (one cycle) later it
    sees red again. Gains are on-time over duty·T: 1/0.32 for red alone, 1/0.40 for green."""
    seq = ProjectorSequenceConfig()
    c = seq.cycle_s
    t_red = 0.32 * c
    np.testing.assert_allclose(sequence_gains(seq, t_red, 0.0), [1 / 0.32, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(sequence_gains(seq, t_red, 0.32 / 4), [0.0, 0.32 / 0.32 / 0.40, 0.0], atol=1e-9)
    np.testing.assert_allclose(sequence_gains(seq, t_red, 0.25), [1 / 0.32, 0.0, 0.0], atol=1e-9)
    # half of the blue segment and half of the next red one: started at 0.86 of a cycle
    t = 0.3 * c
    g = sequence_gains(seq, t, 0.86 / 4)
    np.testing.assert_allclose(g, [(0.16 * c) / (0.32 * t), 0.0, (0.14 * c) / (0.28 * t)], rtol=1e-9, atol=1e-9)
    # a start phase near the end of a frame carries over into the next frame
    np.testing.assert_allclose(sequence_gains(seq, t_red, 0.999), sequence_gains(seq, t_red, 0.749), atol=1e-9)


def test_sequence_start_phase_is_the_configured_one_or_uniform_and_shared_by_both_cameras():
    fixed = ProjectorSequenceConfig(start_phase=0.3)
    assert sequence_start_phase(7, fixed) == 0.3
    assert sequence_start_phase(7, ProjectorSequenceConfig(start_phase=0.0)) == 0.0  # 0 is a phase, not "unset"
    free = ProjectorSequenceConfig()
    phases = np.array([sequence_start_phase(s, free) for s in range(3000)])
    assert sequence_start_phase(11, free) == sequence_start_phase(11, free)
    assert stats.kstest(phases, "uniform").pvalue > 1e-3  # uniform on [0, 1)
    assert phases.min() >= 0.0 and phases.max() < 1.0
    # develop_pair: both exposures start at the sample's phase
    cam = small_rig(0.2).left
    prims = np.random.default_rng(0).uniform(1e14, 2e14, (3, cam.height_px, cam.width_px, 3)).astype(np.float32)
    setup = CameraSetup(cam, pinhole(), quiet_sensor(exposure_s=0.0013), plain_isp(), QE, (1.0, 1.0, 1.0), free)
    amb = np.zeros_like(prims[0])
    images = develop_pair((prims.sum(0),) * 2, (amb, amb), (setup, setup), PpnConfig(), "D65", 42, (prims, prims))
    got = [im.info["sensor"]["projector_sequence"]["start_phase"] for im in images]
    assert got == [sequence_start_phase(42, free)] * 2
    g = dlp_gains_reference(free.segments, free.frame_rate_hz, free.cycles_per_frame, 0.0013, got[0])
    for im in images:
        np.testing.assert_allclose(im.info["sensor"]["projector_primary_gains"], g, rtol=1e-9)


# --------------------------------------------------------------------------------------------
# Response curves and the black level
# --------------------------------------------------------------------------------------------

#: the shipped LUT's model, from its provenance line: sRGB EOTF(p) ** (gamma_k / 2.2)
LUT_GAMMAS = (2.30, 2.20, 2.10)


def _srgb_eotf(p):
    return np.where(p <= 0.04045, p / 12.92, ((p + 0.055) / 1.055) ** 2.4)


def test_emission_is_the_black_level_plus_each_primarys_curve():
    rng = np.random.default_rng(3)
    drive = rng.uniform(0.0, 1.0, (50, 3))
    drive[0], drive[1] = 0.0, 1.0
    gam = (2.4, 2.0, 1.7)
    cr = 250.0
    b = 1.0 / cr
    cfg = ProjectorResponseConfig(model="gamma", gamma=gam, contrast_ratio=cr)
    ref = b + (1.0 - b) * drive ** np.asarray(gam)
    np.testing.assert_allclose(drive_to_emission(drive, cfg), ref, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(drive_to_emission(drive, cfg)[0], [b] * 3, rtol=1e-6)  # full off: 1/contrast
    np.testing.assert_allclose(drive_to_emission(drive, cfg)[1], [1.0] * 3, rtol=1e-6)  # full on: the white
    # one exponent for all primaries
    one = ProjectorResponseConfig(model="gamma", gamma=2.2, contrast_ratio=cr)
    np.testing.assert_allclose(drive_to_emission(drive, one), b + (1 - b) * drive**2.2, rtol=1e-6, atol=1e-7)
    # the linear curve with a contrast ratio: a black level, so not the identity
    lin = ProjectorResponseConfig(model="linear", contrast_ratio=40.0)
    np.testing.assert_allclose(drive_to_emission(drive, lin), 1 / 40 + (1 - 1 / 40) * drive, rtol=1e-6, atol=1e-7)
    # the shipped per-primary table: the formula at its 8-bit nodes, its own interpolation between
    lut = ProjectorResponseConfig(model="lut", contrast_ratio=cr)
    nodes = np.repeat((np.arange(256) / 255.0)[:, None], 3, axis=1)
    nodes[:, 1] = nodes[::-1, 1]  # the primaries at different drives
    ref_nodes = b + (1 - b) * _srgb_eotf(nodes) ** (np.asarray(LUT_GAMMAS) / 2.2)
    np.testing.assert_allclose(drive_to_emission(nodes, lut), ref_nodes, atol=2e-7)
    table = np.loadtxt(spectra.spectra_dir() / "projector_response_dlp_approx.csv", delimiter=",", comments="#",
                       skiprows=1 + sum(1 for ln in (spectra.spectra_dir() / "projector_response_dlp_approx.csv")
                                        .read_text().splitlines() if ln.startswith("#")))
    ref_mid = b + (1 - b) * np.stack([np.interp(drive[:, k], table[:, 0], table[:, 1 + k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(drive_to_emission(drive, lut), ref_mid, atol=2e-7)
    # inline rows (a measured curve, as synth fit writes it): each primary its own column
    rows = ((0.0, 0.0, 0.0, 0.0), (0.3, 0.05, 0.2, 0.4), (0.7, 0.5, 0.45, 0.8), (1.0, 1.0, 1.0, 1.0))
    inline = ProjectorResponseConfig(model="lut", lut=rows, contrast_ratio=cr)
    t = np.asarray(rows)
    ref_rows = b + (1 - b) * np.stack([np.interp(drive[:, k], t[:, 0], t[:, 1 + k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(drive_to_emission(drive, inline), ref_rows, atol=2e-7)


def test_projector_image_is_the_emission_of_the_pattern():
    """What the render carries: the pattern's drive through each primary's curve above the
    black level; with ``pattern.precompensate`` the emission is the black level plus the ideal
    pattern (the curve undone, the black level kept)."""
    resp = "rig.projector.response={model: gamma, gamma: [2.4, 2.0, 1.8], contrast_ratio: 80}"
    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", resp]))
    drive = ctx.pattern.rgb.astype(np.float64)
    b = 1.0 / 80.0
    shown = np.round(drive * 255.0) / 255.0  # the default 8-bit drive (rig.projector.bit_depth)
    ref = b + (1 - b) * shown ** np.array([2.4, 2.0, 1.8])
    np.testing.assert_allclose(ctx.projector_image, ref, atol=2e-6)  # float32 image: measured 3e-8
    cont = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", resp, "rig.projector.bit_depth=null"]))
    np.testing.assert_allclose(cont.projector_image, b + (1 - b) * drive ** np.array([2.4, 2.0, 1.8]), atol=2e-6)
    pre = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", resp, "pattern.precompensate=true",
                                                     "rig.projector.bit_depth=null"]))
    np.testing.assert_allclose(pre.projector_image, b + (1 - b) * drive, atol=2e-6)


# --------------------------------------------------------------------------------------------
# Device gains and the colour sequence in the camera: raw DN from the primaries
# --------------------------------------------------------------------------------------------

#: camera channel c's share of primary k's light (rows c, columns k), a crosstalk-like mixing
CHANNEL_MIX = np.array([[0.80, 0.15, 0.02], [0.25, 0.90, 0.20], [0.01, 0.10, 0.70]])


def _primaries(cam, peak: float) -> np.ndarray:
    """[3, H, W, 3]: primary k's light is a three-step fringe in its own phase, spread over the
    camera channels by CHANNEL_MIX."""
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    out = np.empty((3, cam.height_px, cam.width_px, 3))
    for k in range(3):
        s = 0.5 + 0.4 * np.cos(0.37 * u + 0.21 * v + k * 2 * np.pi / 3)
        out[k] = s[..., None] * CHANNEL_MIX[:, k][None, None, :] * peak
    return out.astype(np.float32)


def _mosaic_rggb(e: np.ndarray) -> np.ndarray:
    m = np.empty(e.shape[:2])
    m[0::2, 0::2], m[0::2, 1::2] = e[0::2, 0::2, 0], e[0::2, 1::2, 1]
    m[1::2, 0::2], m[1::2, 1::2] = e[1::2, 0::2, 1], e[1::2, 1::2, 2]
    return m


def _reference_raw(light: np.ndarray, s: SensorConfig, pitch_um: float, f_number: float, tau: float,
                   exposure_s: float) -> np.ndarray:
    """EMVA 1288 without noise: electrons = L · A_pix · π τ / (4 N²) · t, mosaic, K e + black."""
    etendue = (pitch_um * 1e-6) ** 2 * math.pi * tau / (4.0 * f_number**2)
    e = np.minimum(_mosaic_rggb(light.astype(np.float64) * etendue * exposure_s), s.saturation_e)
    return np.clip(np.rint(e * s.gain_dn_per_e + s.black_level_dn), 0, s.full_scale_dn)


#: unequal per-primary gains, green at 1 (some primaries changed, not all)
DEVICE_GAIN = (1.3, 1.0, 0.6)


@pytest.mark.parametrize("case", ["dlp_and_device_gain", "continuous_and_device_gain", "dlp_unit_gain",
                                  "auto_exposure", "repeated_segments", "no_sequence"])
def test_raw_is_the_sum_of_the_primaries_times_device_gain_and_sequence_share(case):
    sets = ["rig.resolution_scale=0.05"]
    if case != "dlp_unit_gain":
        sets.append(f"rig.projector.response.gain={list(DEVICE_GAIN)}")
    if case in ("continuous_and_device_gain", "no_sequence"):
        sets.append("rig.projector.sequence.model=continuous")
    if case == "repeated_segments":
        sets.append("rig.projector.sequence={frame_rate_hz: 50, cycles_per_frame: 3, "
                    "segments: [[R, 0.2], [G, 0.3], [B, 0.2], [G, 0.3]]}")
    ctx = GenerationContext.build(load_config(None, sets))
    setup = ctx.camera_setups()[0]  # the rig's gains and sequence, as generate passes them
    seq = setup.sequence
    cam = setup.camera
    t = 1.3 * seq.cycle_s
    phase = 0.2 if case != "repeated_segments" else 0.61
    sensor = quiet_sensor(exposure_s=t, projector_gain=0.8, ambient_level=1.5)
    if case == "auto_exposure":
        sensor = quiet_sensor(exposure_s=0.05, auto_exposure=True, auto_exposure_sync="free",
                              auto_exposure_metering="percentile", auto_exposure_target=0.8,
                              projector_gain=0.8, ambient_level=1.5)
    setup = dataclasses.replace(setup, optics=pinhole(), sensor=sensor, isp=plain_isp())
    if case == "no_sequence":  # a library caller's set-up without a colour sequence: the gains alone
        setup = dataclasses.replace(setup, sequence=None)
    tau, n = 0.9, 4.0  # the pinhole model's transmittance and f-number
    etendue = (cam.pixel_pitch_um * 1e-6) ** 2 * math.pi * tau / (4.0 * n**2)
    peak = 0.45 * sensor.saturation_e / (etendue * t * 1.4)
    if case == "auto_exposure":
        # metered on the average light (every primary gain 1): its 99th percentile at 0.8 of the
        # well; the light is scaled so that this gives 1.3 colour cycles
        unit = _primaries(cam, 1.0).astype(np.float64)
        average = (0.8 * unit.sum(0) + 1.5 * 0.05 * np.ones_like(unit[0])) * etendue
        peak = 0.8 * sensor.saturation_e / (t * float(np.percentile(average, 99.0)))
    prims = _primaries(cam, peak)
    amb = np.full_like(prims[0], 0.05 * peak)
    device = np.asarray(DEVICE_GAIN if case != "dlp_unit_gain" else (1.0, 1.0, 1.0))
    if case == "auto_exposure":
        average = (0.8 * prims.astype(np.float64).sum(0) + 1.5 * amb) * etendue
        t = min(0.05, 0.8 * sensor.saturation_e / float(np.percentile(average, 99.0)))
    share = (np.ones(3) if seq.model == "continuous"
             else dlp_gains_reference(seq.segments, seq.frame_rate_hz, seq.cycles_per_frame, t, phase))
    g = device * share
    light = 0.8 * np.einsum("k,khwc->hwc", g, prims.astype(np.float64)) + 1.5 * amb
    ref = _reference_raw(light, sensor, cam.pixel_pitch_um, n, tau, t)
    out = develop_camera(prims.sum(axis=0), amb, setup, PpnConfig(), "D65", np.random.default_rng(0), prims, phase)
    assert out.info["sensor"]["exposure_s_used"] == pytest.approx(t, rel=1e-6)
    diff = np.abs(out.raw_u16.astype(np.float64) - ref)
    # one DN: the float32 electrons of the camera against float64 here, rounded to DN
    assert diff.max() <= 1.0, f"{case}: raw differs from the reference by up to {diff.max()} DN"
    assert ref.max() < sensor.full_scale_dn and ref.min() > 2 * sensor.black_level_dn  # nothing clipped
    if case not in ("continuous_and_device_gain", "no_sequence"):
        assert np.abs(share - 1).max() > 0.05  # the sequence matters in these cases


@pytest.mark.parametrize("sync, metered_quanta, expected_quanta, expected_led", [
    ("projector_cycle", 2.6, 2, 1.0),  # rounded down to whole colour cycles: every primary in full
    ("projector_frame", 1.7, 1, 1.0),  # whole frames
    ("projector_cycle", 0.9, 1, 0.9),  # under one cycle: one cycle, the LEDs dimmed to 0.9
    ("projector_cycle", 0.5, 1, 0.5),  # ... and to 0.5: never shorter than one cycle
    ("free", 2.6, None, 1.0),
    ("free", 0.5, None, 1.0),  # free-running: as metered, the sequence unbalances, flagged
])
def test_anti_flicker_exposure_is_whole_quanta_of_the_sequence(sync, metered_quanta, expected_quanta, expected_led):
    """Auto exposure with ``auto_exposure_sync``: the metered exposure t_m (here the 99th
    percentile of the average light at 0.8 of the well) becomes n >= 1 quanta, n = floor(t_m / q),
    q a colour cycle or a frame of the projector; where t_m < q the projector's LEDs are dimmed to
    s = t_m / q (the percentile of s·P is linear in s, no ambient), so one quantum meters exactly;
    the raw DN then carries each primary's share at that exposure (1 for whole cycles) times s.
    A free-running exposure under one cycle stays, flagged ``below_one_cycle``."""
    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05",
                                                     f"rig.projector.response.gain={list(DEVICE_GAIN)}"]))
    setup = ctx.camera_setups()[0]
    seq, cam = setup.sequence, setup.camera
    q = seq.cycle_s if sync != "projector_frame" else 1.0 / seq.frame_rate_hz
    sensor = quiet_sensor(exposure_s=0.05, auto_exposure=True, auto_exposure_sync=sync,
                          auto_exposure_metering="percentile", auto_exposure_target=0.8)
    setup = dataclasses.replace(setup, optics=pinhole(), sensor=sensor, isp=plain_isp())
    etendue = (cam.pixel_pitch_um * 1e-6) ** 2 * math.pi * 0.9 / 64.0
    t_m = metered_quanta * q
    unit = _primaries(cam, 1.0).astype(np.float64)
    peak = 0.8 * sensor.saturation_e / (t_m * float(np.percentile(unit.sum(0) * etendue, 99.0)))
    prims = _primaries(cam, peak)
    t = t_m if expected_quanta is None else expected_quanta * q
    share = dlp_gains_reference(seq.segments, seq.frame_rate_hz, seq.cycles_per_frame, t, 0.37)
    light = expected_led * np.einsum("k,khwc->hwc", np.asarray(DEVICE_GAIN) * share, prims.astype(np.float64))
    ref = _reference_raw(light, sensor, cam.pixel_pitch_um, 4.0, 0.9, t)
    out = develop_camera(prims.sum(axis=0), np.zeros_like(prims[0]), setup, PpnConfig(), "D65",
                         np.random.default_rng(0), prims, 0.37)
    info = out.info["sensor"]
    assert info["exposure_s_used"] == pytest.approx(t, rel=1e-6)
    assert info["projector_led_scale"] == pytest.approx(expected_led, rel=1e-5)
    assert np.abs(out.raw_u16.astype(np.float64) - ref).max() <= 1.0
    assert info["colour_cycle"]["below_one_cycle"] == (t < seq.cycle_s * (1 - 1e-9))
    if sync != "free":
        assert info["exposure_s_used"] >= q * (1 - 1e-9)
    if expected_quanta is not None and sync == "projector_cycle":
        np.testing.assert_allclose(share, 1.0, atol=1e-9)


# --------------------------------------------------------------------------------------------
# White balance under the projector: its white includes the device gains
# --------------------------------------------------------------------------------------------


def _primary_channel_response(power_w, qe_name: str = QE, spds: str = SPDS) -> np.ndarray:
    """W[c, k] = P_k Σ_λ ŝ_k(λ) QE_c(λ) λ: camera channel c's photon response to primary k at full
    drive (a common factor dropped), from the spectral tables."""
    qe, spd = spectra.camera_qe(qe_name), spectra.projector_spds(spds)
    assert np.array_equal(qe.wavelength_nm, spd.wavelength_nm)
    wl = qe.wavelength_nm
    return np.einsum("lc,lk,l->ck", qe.values, spd.values, wl) * np.asarray(power_w)[None, :]


def test_projector_white_and_its_wb_gains_include_the_device_gains():
    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05",
                                                     f"rig.projector.response.gain={list(DEVICE_GAIN)}"]))
    white = _primary_channel_response(np.asarray(ctx.rig.projector.power_w) * np.asarray(DEVICE_GAIN)).sum(axis=1)
    ref = white[1] / white
    np.testing.assert_allclose(illuminant_wb_gains(QE, ctx.projector_white), ref, rtol=1e-6)
    plain = _primary_channel_response(ctx.rig.projector.power_w).sum(axis=1)
    assert abs((ref / (plain[1] / plain))[0] - 1) > 0.1  # the gains move the white point


def test_grey_surface_under_a_gained_projector_comes_out_neutral():
    """A grey surface lit by the projector's full white (every primary at full drive, with its
    device gain): the 'illuminant' white balance for ``ctx.projector_white`` makes it neutral."""
    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05",
                                                     f"rig.projector.response.gain={list(DEVICE_GAIN)}",
                                                     "rig.projector.sequence.model=continuous"]))
    setup = ctx.camera_setups()[0]
    cam = setup.camera
    w = _primary_channel_response(ctx.rig.projector.power_w)  # ungained: the gains act in the camera
    etendue = (cam.pixel_pitch_um * 1e-6) ** 2 * math.pi * 0.9 / 64.0
    t = 0.004
    scale = 0.5 * 32400 / (etendue * t * (w * np.asarray(DEVICE_GAIN)[None, :]).sum(axis=1).max())
    prims = np.broadcast_to((w.T * scale)[:, None, None, :], (3, cam.height_px, cam.width_px, 3)).astype(np.float32)
    setup = dataclasses.replace(setup, optics=pinhole(), sensor=quiet_sensor(exposure_s=t),
                                isp=plain_isp(white_balance="illuminant"))
    out = develop_camera(prims.sum(axis=0), np.zeros_like(prims[0]), setup, PpnConfig(), ctx.projector_white,
                         np.random.default_rng(0), np.ascontiguousarray(prims), 0.0)
    m = out.linear_rgb[4:-4, 4:-4].reshape(-1, 3).astype(np.float64).mean(axis=0)
    assert m[1] > 0.3
    # measured 4.2e-4 (12-bit quantisation of each channel at half the well)
    np.testing.assert_allclose(m / m[1], 1.0, atol=1e-3)


# --------------------------------------------------------------------------------------------
# Blur at the render pitch (rig.resolution_scale < 1: a render pixel is a bin of native pixels)
# --------------------------------------------------------------------------------------------


def _spot_moments(img: np.ndarray) -> tuple[float, float, float]:
    """(mean x, mean y, variance along x) of a non-negative image, px."""
    v, u = np.mgrid[0:img.shape[0], 0:img.shape[1]].astype(np.float64)
    w = img.astype(np.float64) / img.sum(dtype=np.float64)
    mx, my = float((w * u).sum()), float((w * v).sum())
    return mx, my, float((w * (u - mx) ** 2).sum())


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.25])
def test_aberration_blur_keeps_its_size_in_native_pixels(scale):
    """``blur_sigma_px`` is in native pixels: at scale s it is s·sigma render pixels, and a point
    comes out with variance (s·sigma)² + 1/12 (the render pixel's own box)."""
    sigma_native = 4.0
    cam = small_rig(scale).left
    assert cam.pixel_pitch_um == pytest.approx(5.86 / scale)
    img = np.zeros((cam.height_px, cam.width_px, 3), np.float32)
    img[cam.height_px // 2, cam.width_px // 2] = 1.0
    out = opt.optical_image(img, opt.optics_plan(cam, pinhole(blur_sigma_px=sigma_native), QE))
    for c in range(3):
        _, _, var = _spot_moments(out[..., c])
        # measured within 0.07 % (the kernel's truncation at 4 sigma)
        assert var == pytest.approx((sigma_native * scale) ** 2 + 1 / 12, rel=0.003), (scale, c)


def _airy_kernel_reference(channel: int, pitch_um: float, f_number: float, size: int, oversample: int = 64) -> np.ndarray:
    """The polychromatic Airy pattern I(r) = Σ_λ w_λ π/(4 λ² N²) (2 J1(x)/x)², x = π r/(λ N), with
    the weights w_λ ∝ QE_c(λ)·λ of the channel, integrated over pixels of side ``pitch_um`` on a
    size x size window and normalised over it."""
    qe = spectra.camera_qe(QE)
    lam = qe.wavelength_nm * 1e-3
    wt = qe.values[:, channel] * qe.wavelength_nm
    wt = wt / wt.sum()
    half = size / 2.0
    r = np.linspace(0.0, math.sqrt(2) * half * pitch_um + 1.0, 40001)
    x = np.pi * r[:, None] / (lam[None, :] * f_number)
    with np.errstate(invalid="ignore", divide="ignore"):
        core = np.where(x > 1e-9, 2 * special.j1(x) / x, 1.0)
    radial = (core**2 * np.pi / (4 * lam**2 * f_number**2)[None, :]) @ wt
    s = (np.arange(size * oversample) + 0.5) / oversample - half
    xx, yy = np.meshgrid(s, s)
    fine = np.interp(np.hypot(xx, yy) * pitch_um, r, radial)
    k = fine.reshape(size, oversample, size, oversample).sum(axis=(1, 3))
    return k / k.sum()


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.25])
def test_diffraction_blur_is_the_airy_pattern_over_the_render_pixel(scale):
    cam = small_rig(scale).left
    plan = opt.optics_plan(cam, pinhole(diffraction=True), QE)
    centre = []
    for c in range(3):
        k = plan.kernels[c].astype(np.float64)
        ref = _airy_kernel_reference(c, cam.pixel_pitch_um, 4.0, k.shape[0])
        # measured 1.2e-4 at most (scale 1: the weights of the far-red tail the kernel drops)
        np.testing.assert_allclose(k, ref, atol=5e-4, err_msg=f"scale {scale}, channel {c}")
        centre.append(k.max())
    # the binned pixel holds more of the spot: at 23.4 µm nearly all of it
    if scale == 0.25:
        assert min(centre) > 0.9


def test_depth_defocus_spreads_over_the_circle_of_confusion_in_render_pixels():
    """At scale 0.25 the render focal length is fx = f/pitch = 12 mm / 23.44 µm = 512 px: a point at
    the depth where 2 R fx |1/z - 1/S| = 8 render px spreads over that disc, variance r²/4 + 1/12."""
    scale = 0.25
    cam = small_rig(scale).left
    f_number, focus = 1.4, 1.0
    fx = 12.0e-3 / (5.86e-6 / scale)
    assert cam.fx_px == pytest.approx(fx)
    r_ap = 12.0e-3 / (2 * f_number)
    coc = 8.0
    z = 1.0 / (1.0 / focus + coc / (2 * r_ap * fx))
    lens = CameraOpticsConfig(model="thinlens", f_number=f_number, focus_distance_m=focus, diffraction=False,
                              blur_sigma_px=0.0, lateral_ca_ppm=(0.0, 0.0, 0.0), natural_vignetting=False,
                              vignetting=0.0, distortion=(0.0, 0.0, 0.0, 0.0), defocus="depth")
    img = np.zeros((cam.height_px, cam.width_px, 3), np.float32)
    img[cam.height_px // 2, cam.width_px // 2] = 1.0
    depth = np.full(img.shape[:2], z, np.float32)
    out = opt.optical_image(img, opt.optics_plan(cam, lens, QE), depth)
    _, _, var = _spot_moments(out[..., 1])
    assert float(out[..., 1].sum()) == pytest.approx(1.0, rel=1e-5)
    # measured 4.113 against 4.083: the disc's sharp edge aliases on the pixel grid (at 4 px: 3 %)
    assert var == pytest.approx((coc / 2) ** 2 / 4 + 1 / 12, rel=0.015)


# --------------------------------------------------------------------------------------------
# Light collection: the thin lens's working f-number
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("f_number, focus_m, focal_mm", [(2.8, 0.3, 12.0), (4.0, 0.75, 12.0), (2.0, 0.25, 25.0),
                                                         (4.0, 50.0, 12.0)])
def test_thin_lens_collects_light_through_its_working_f_number(f_number, focus_m, focal_mm):
    """Image-side f-number N (1 + m), m = f / (S - f) (the bellows factor of a lens focused at S):
    raw DN of a flat field = K · L A π τ / (4 N² (1 + m)²) · t + black. The pinhole model is
    focused at infinity (N alone)."""
    cam = small_rig(0.2, focal_length_mm=focal_mm).left
    flat = np.full((cam.height_px, cam.width_px, 3), 1.0, np.float32)
    n_work = f_number * (1.0 + focal_mm * 1e-3 / (focus_m - focal_mm * 1e-3))
    t = 0.002
    etendue = (cam.pixel_pitch_um * 1e-6) ** 2 * math.pi * 0.9 / (4 * n_work**2)
    radiance = 0.4 * 32400 / (etendue * t)
    lens = CameraOpticsConfig(model="thinlens", f_number=f_number, focus_distance_m=focus_m, diffraction=False,
                              blur_sigma_px=0.0, lateral_ca_ppm=(0.0, 0.0, 0.0), natural_vignetting=False,
                              vignetting=0.0, distortion=(0.0, 0.0, 0.0, 0.0), defocus="none")
    sensor = quiet_sensor(exposure_s=t)
    for optics, n in ((lens, n_work), (pinhole(f_number=f_number), f_number)):
        setup = CameraSetup(cam, optics, sensor, plain_isp(), QE)
        raw = develop_camera(flat * radiance, np.zeros_like(flat), setup, PpnConfig(), "D65",
                             np.random.default_rng(0)).raw_u16.astype(np.float64)
        ref = _reference_raw(flat * radiance, sensor, cam.pixel_pitch_um, n, 0.9, t)
        assert np.abs(raw - ref).max() <= 1.0, (optics.model, raw.mean(), ref.mean())
    if focus_m < 1:
        assert (1 + focal_mm * 1e-3 / (focus_m - focal_mm * 1e-3)) ** 2 > 1.03  # the bellows factor matters here


# --------------------------------------------------------------------------------------------
# Vignetting in the optical image
# --------------------------------------------------------------------------------------------


def _lens_area(d: float, r1: float, r2: float) -> float:
    """Area of the intersection of two circles of radii r1, r2 at centre distance d (the
    circular-segment formula)."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r2 - r1):
        return math.pi * min(r1, r2) ** 2
    d1 = (d * d - r2 * r2 + r1 * r1) / (2 * d)
    d2 = d - d1
    seg = lambda r, h: r * r * math.acos(h / r) - h * math.sqrt(r * r - h * h)  # noqa: E731
    return seg(r1, d1) + seg(r2, d2)


def _two_circle_reference(r_rel: np.ndarray, loss: float, onset: float) -> np.ndarray:
    """The unit pupil seen through a barrel of radius rho = 1 + c·onset whose centre moves out to
    c·r at relative field radius r; c is solved (bisection) so the corner keeps 1 - loss."""
    def kept(c: float, r: float) -> float:
        return _lens_area(c * r, 1.0, 1.0 + c * onset) / math.pi

    lo, hi = 1e-9, 64.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if kept(mid, 1.0) > 1.0 - loss else (lo, mid)
    c = 0.5 * (lo + hi)
    return np.vectorize(lambda r: kept(c, r))(r_rel)


@pytest.mark.parametrize("natural", [False, True])
def test_vignetting_of_a_flat_field_is_the_two_circle_model_times_cos4(natural):
    cam = wide_camera()
    loss, onset = 0.25, 0.4
    plan = opt.optics_plan(cam, pinhole(vignetting=loss, vignetting_onset=onset, natural_vignetting=natural), QE)
    flat = np.full((cam.height_px, cam.width_px, 3), 2.0, np.float32)
    got = opt.optical_image(flat, plan)[..., 1].astype(np.float64) / 2.0
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    x, y = (u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px
    corner = math.hypot((cam.width_px - 1) / 2 / cam.fx_px, (cam.height_px - 1) / 2 / cam.fy_px)
    ref = _two_circle_reference(np.hypot(x, y) / corner, loss, onset)
    if natural:
        ref = ref / (1 + x * x + y * y) ** 2
    np.testing.assert_allclose(got, ref, atol=2e-6)  # measured 3e-8 (the float32 map)
    assert got[0, 0] == pytest.approx((1 - loss) * (1 / (1 + corner**2) ** 2 if natural else 1.0), rel=1e-5)
    assert np.count_nonzero(got == 1.0) > 0.1 * got.size or natural  # inside the onset nothing is lost


def test_vignetting_follows_the_ideal_ray_of_each_distorted_pixel():
    """With distortion, a raw pixel at normalised position x_d sees the ideal ray x with
    x (1 + k1 |x|² + k2 |x|⁴) = x_d (radial terms only here), and cos⁴ is that ray's."""
    cam = wide_camera()
    k1, k2 = -0.2, 0.05
    plan = opt.optics_plan(cam, pinhole(natural_vignetting=True, distortion=(k1, k2, 0.0, 0.0)), QE)
    flat = np.ones((cam.height_px, cam.width_px, 3), np.float32)
    # the warp resamples the flat field too (1 inside the field); compare where it stays 1
    got = opt.optical_image(flat, dataclasses.replace(plan, raw_maps=(None, None, None)))[..., 1].astype(np.float64)
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    xd, yd = (u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px
    x, y = xd.copy(), yd.copy()
    for _ in range(100):  # fixed point of the radial distortion
        r2 = x * x + y * y
        f = 1 + k1 * r2 + k2 * r2 * r2
        x, y = xd / f, yd / f
    ref = 1.0 / (1 + x * x + y * y) ** 2
    np.testing.assert_allclose(got, ref, atol=1e-6)  # measured 6.7e-8 (float32 maps)
    assert np.abs(ref - 1 / (1 + xd**2 + yd**2) ** 2).max() > 0.01  # the distortion matters


# --------------------------------------------------------------------------------------------
# Ambient ratio: each primary weighted by its mean drive
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("drive, illuminant", [((0.75, 0.15, 0.45), "A"), ((0.1, 0.9, 0.3), "D65"),
                                               ((0.5, 0.5, 0.05), "FL11")])
def test_ambient_ratio_weights_each_primary_by_its_mean_emission(drive, illuminant):
    """constant setup: R_amb = L_env · π · ∫ S(λ) r(λ) dλ; R_proj = Σ_k P_k a_k ∫ ŝ_k r dλ / (A z²),
    r(λ) = (λ/560) Σ_c QE_c(λ) (the camera's response per joule); the drawn ratio is R_amb/R_proj."""
    from synth.scene.config import SceneRig
    from synth.scene.layouts import sample_ambient
    from synth.scene.sampler import SceneSamplerConfig

    power, area, z, ratio = (0.35, 0.45, 0.30), 0.39, 1.3, 0.3
    cfg = SceneSamplerConfig(ambient_setups={"constant": 1.0}, ambient_ratio_range=(ratio, ratio),
                             ambient_illuminants=[illuminant], ambient_reference_z_m=z)
    rig = SceneRig(baseline_m=0.165, tan_half_fov_x=0.47, tan_half_fov_y=0.29, projector_centre_m=(0.0825, 0.0, 0.0),
                   projector_power_w=power, projector_image_area_1m_m2=area, projector_mean_emission=drive, camera_qe=QE,
                   projector_spds=SPDS)
    amb = sample_ambient(cfg, rig, np.random.default_rng(5))
    qe, spd = spectra.camera_qe(QE), spectra.projector_spds(SPDS)
    wl = qe.wavelength_nm
    resp = wl / 560.0 * qe.values.sum(axis=1)
    s = spectra.resample(*spectra.illuminant_sd(illuminant), wl)
    r_amb = amb.radiance_w_m2_sr_nm * math.pi * np.trapezoid(s * resp, wl)
    r_proj = sum(power[k] * drive[k] * np.trapezoid(spd.values[:, k] * resp, wl) for k in range(3)) / (area * z * z)
    assert amb.ratio_to_projector == pytest.approx(ratio)
    assert r_amb / r_proj == pytest.approx(ratio, rel=1e-6)


def test_the_sampler_takes_each_primarys_mean_emission_from_the_emitted_image():
    """A precompensated pattern for unequal gammas: each primary's mean emitted light, from a numpy
    model of the device (8-bit levels, γ_k, black level 1/1000), not the mean drive."""
    gammas = (2.6, 2.0, 1.4)
    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05", "pattern.precompensate=true",
                                                     f"rig.projector.response={{model: gamma, gamma: {list(gammas)}}}"]))
    drive = ctx.pattern.rgb.astype(np.float64).reshape(-1, 3)
    shown = np.round(drive * 255.0) / 255.0
    black = 1e-3
    emitted = black + (1 - black) * shown ** np.asarray(gammas)
    expected = emitted.mean(axis=0)
    assert np.ptp(drive.mean(axis=0)) > 0.05 and np.all(np.abs(expected - drive.mean(axis=0)) > 0.05)
    np.testing.assert_allclose(ctx.scene_rig.projector_mean_emission, expected, rtol=1e-6)
