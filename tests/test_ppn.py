"""PPN (paper §3.2, eq. 4): decoders, invariances, phase noise, encodings, the CLI."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from synth.cli import main
from synth.errors import ConfigError
from synth.camera.isp import linear_to_u8
from synth.camera.ppn import ENCODINGS, PHASE_DECODERS, paper_to_standard_phase, ppn, ppn_to_u8, rgb_to_modulation, rgb_to_wrapped_phase
from synth.camera.config import PpnConfig

SHIFTS = np.array([2 * np.pi / 3, 0.0, -2 * np.pi / 3])  # R, G, B


def three_step(phi, a, b):
    return a + b * np.cos(np.asarray(phi)[..., None] + SHIFTS)


def circ_diff(p, q):
    return np.angle(np.exp(1j * (np.asarray(p, np.float64) - np.asarray(q, np.float64))))


PHI = np.linspace(-np.pi, np.pi, 2001)[1:][None, :]  # (-π, π]


def test_standard_decoder_recovers_phase_exactly():
    phase = rgb_to_wrapped_phase(three_step(PHI, 0.5, 0.3))
    assert np.max(np.abs(circ_diff(phase, PHI))) <= 1e-12
    assert phase.min() > -np.pi and phase.max() <= np.pi
    np.testing.assert_allclose(rgb_to_modulation(three_step(PHI, 0.5, 0.3)), 0.3, rtol=1e-12)


def test_wrap_is_half_open():
    # atan2(-0.0, -1) = -π: the decoder must report +π for the (-π, π] convention.
    rgb = np.array([[[0.5, 0.0, 0.5]]])  # B = R, 2G - R - B < 0: φ = π
    assert rgb_to_wrapped_phase(rgb)[0, 0] == pytest.approx(np.pi)
    res = ppn(np.array([[[0.5, 0.0, 0.5]]], np.float32), PpnConfig(min_modulation=0))
    assert res.phase_rad[0, 0] == np.float32(np.pi)


def test_paper_decoder_is_the_stated_warp_of_the_standard_phase():
    """φ_p = atan2(2G-R-B, R-B) = W(φ + π/2), W(α) = atan2(√3 sin α, cos α)."""
    rgb = three_step(PHI, 0.4, 0.25)
    p = rgb_to_wrapped_phase(rgb, "paper")
    alpha = PHI + np.pi / 2
    predicted = np.arctan2(math.sqrt(3) * np.sin(alpha), np.cos(alpha))
    assert np.max(np.abs(circ_diff(p, predicted))) <= 1e-12
    assert np.max(np.abs(circ_diff(paper_to_standard_phase(p), PHI))) <= 1e-12
    assert p.min() > -np.pi and p.max() <= np.pi
    # It is a genuine non-linear warp, not a shift: the difference is not constant.
    assert np.ptp(circ_diff(p, PHI)) > 0.3


@pytest.mark.parametrize("decoder", sorted(PHASE_DECODERS))
def test_invariance_to_reflectance_gain_and_ambient_offset(decoder):
    rgb = three_step(PHI, 0.45, 0.3)
    base = rgb_to_wrapped_phase(rgb, decoder)
    for rho, offset in ((0.37, 0.2), (2.5, 0.0), (1.0, 3.0), (0.05, 0.9)):
        other = rgb_to_wrapped_phase(rho * rgb + offset, decoder)
        assert np.max(np.abs(circ_diff(other, base))) <= 1e-6, (rho, offset)
        np.testing.assert_allclose(rgb_to_modulation(rho * rgb + offset), rho * 0.3, rtol=1e-9)
    # Through ppn() on float32 data (the ISP's linear output), same tolerance.
    cfg = PpnConfig(decoder=decoder, min_modulation=0.0)
    r1 = ppn(rgb.astype(np.float32), cfg)
    r2 = ppn((0.37 * rgb + 0.2).astype(np.float32), cfg)
    assert r1.decoder == decoder
    assert np.max(np.abs(circ_diff(r1.phase_rad, r2.phase_rad))) <= 1e-6


def test_phase_noise_matches_prediction():
    """σ_φ ≈ √(2/3) σ / b for i.i.d. Gaussian noise σ per channel (standard decoder)."""
    rng = np.random.default_rng(7)
    n = 200_000
    phi = rng.uniform(-np.pi, np.pi, n)
    b, sigma = 0.2, 0.004
    clean = three_step(phi, 0.5, b)
    noisy = clean + rng.normal(0.0, sigma, clean.shape)
    err = circ_diff(rgb_to_wrapped_phase(noisy), phi)
    expected = math.sqrt(2 / 3) * sigma / b
    assert np.std(err) == pytest.approx(expected, rel=0.10)
    # And it would fail for a wrong formula (σ/b without the √(2/3)).
    assert abs(np.std(err) / (sigma / b) - 1) > 0.10


def test_mask_threshold_absolute_and_relative():
    rgb = np.stack([three_step(PHI[0, :100], 0.5, 0.3), three_step(PHI[0, :100], 0.5, 0.001)])
    res = ppn(rgb.astype(np.float32), PpnConfig(min_modulation=0.01))
    assert res.mask[0].all() and not res.mask[1].any()
    assert np.all(res.phase_rad[1] == 0.0)
    assert res.threshold == 0.01
    rel_cfg = PpnConfig(min_modulation=0.5, modulation_threshold="relative")
    rel = ppn(rgb.astype(np.float32), rel_cfg)
    assert rel.threshold == pytest.approx(0.15, rel=1e-5)
    assert rel.mask[0].all() and not rel.mask[1].any()
    nan = rgb.astype(np.float32)
    nan[0, 0, 1] = np.nan
    assert not ppn(nan, PpnConfig()).mask[0, 0]


def test_cos_sin_mod_is_continuous_across_the_wrap():
    eps = 1e-3
    phases = np.array([[np.pi - eps, -np.pi + eps]])
    rgb = three_step(phases, 0.5, 0.4).astype(np.float32)
    cfg = PpnConfig(min_modulation=0.0)
    res = ppn(rgb, cfg)
    enc = ppn_to_u8(res, "cos_sin_mod").astype(int)
    assert np.max(np.abs(enc[0, 0] - enc[0, 1])) <= 1
    assert enc[0, 0, 2] == round(0.4 / 0.5 * 255)
    # phase_gray has the documented wrap discontinuity: a jump of ~255 levels.
    gray = ppn_to_u8(res, "phase_gray").astype(int)
    assert abs(gray[0, 0, 0] - gray[0, 1, 0]) > 250
    # A smooth phase ramp gives a smooth cos/sin encoding everywhere (no false edges).
    ramp = ppn(three_step(np.linspace(-3 * np.pi, 3 * np.pi, 3000)[None, :], 0.5, 0.4), cfg)
    enc_ramp = ppn_to_u8(ramp).astype(int)
    assert np.max(np.abs(np.diff(enc_ramp[..., :2], axis=1))) <= 2


def test_masked_pixels_encode_to_neutral():
    rgb = np.full((2, 3, 3), 0.5, np.float32)  # no modulation at all
    res = ppn(rgb, PpnConfig())
    assert not res.mask.any()
    enc = ppn_to_u8(res, "cos_sin_mod")
    assert np.all(enc == np.array([128, 128, 0], np.uint8))
    assert set(ENCODINGS) >= {"cos_sin_mod", "phase_gray"}


def test_ppn_on_tone_mapped_8_bit_with_inverse_tone():
    phi = np.linspace(-np.pi, np.pi, 512, endpoint=False)[None, :]
    lin = three_step(phi, 0.4, 0.3).astype(np.float32)
    u8 = linear_to_u8(lin, "srgb")
    good = ppn(u8, PpnConfig(inverse_tone="srgb", min_modulation=0.0))
    bad = ppn(u8, PpnConfig(inverse_tone="linear", min_modulation=0.0))
    err_good = np.max(np.abs(circ_diff(good.phase_rad, phi)))
    err_bad = np.max(np.abs(circ_diff(bad.phase_rad, phi)))
    assert err_good < 0.03 < err_bad  # the tone curve distorts the phase unless it is undone


def test_config_and_input_errors():
    with pytest.raises(ValidationError, match="did you mean 'paper'"):
        PpnConfig(decoder="papr")
    with pytest.raises(ValidationError):
        PpnConfig(encoding="rgb")
    with pytest.raises(ValidationError):
        PpnConfig(min_modulation=-1)
    with pytest.raises(ConfigError):
        ppn(np.zeros((4, 4)), PpnConfig())
    with pytest.raises(ConfigError, match="did you mean"):
        rgb_to_wrapped_phase(np.zeros((2, 3)), "standart")


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------


def _write_pair(tmp_path):
    phi = np.linspace(-np.pi, np.pi, 64 * 48, endpoint=False).reshape(48, 64)
    lin = three_step(phi, 0.45, 0.35).astype(np.float32)
    u8 = linear_to_u8(lin, "srgb")
    paths = []
    for i, img in enumerate((u8, np.roll(u8, 3, axis=1))):
        p = tmp_path / f"im{i}.png"
        cv2.imwrite(str(p), img[..., ::-1])
        paths.append(p)
    return paths, phi


def test_cli_writes_png_exr_and_sidecar(tmp_path):
    (left, right), phi = _write_pair(tmp_path)
    out = tmp_path / "out"
    assert main(["ppn", str(left), str(right), "--out", str(out), "--decoder", "standard",
                   "--inverse-tone", "srgb", "--min-modulation", "0.02"]) == 0
    for name in ("ppn0.png", "ppn1.png", "ppn0.exr", "ppn1.exr", "ppn.json"):
        assert (out / name).is_file(), name
    png = cv2.imread(str(out / "ppn0.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == (48, 64, 3) and png.dtype == np.uint8
    from synth.io.exr import read_exr

    ch = read_exr(out / "ppn0.exr")
    assert ch["phase"].dtype == np.float32 and ch["phase"].shape == (48, 64)
    assert np.max(np.abs(circ_diff(ch["phase"], phi))) < 0.03
    assert ch["modulation"] == pytest.approx(np.full((48, 64), 0.35), abs=0.01)
    meta = json.loads((out / "ppn.json").read_text())
    assert meta["decoder"] == "standard" and meta["encoding"] == "cos_sin_mod"


def test_cli_bad_arguments_return_2(tmp_path, capsys):
    (left, right), _ = _write_pair(tmp_path)
    assert main(["ppn", str(left), str(right), "--out", str(tmp_path / "o"), "--decoder", "x"]) == 2
    assert "decoder" in capsys.readouterr().err
    assert main(["ppn", str(left), str(tmp_path / "missing.png"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.png" in capsys.readouterr().err
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.zeros((4, 4), np.uint8))
    assert main(["ppn", str(grey), str(grey), "--out", str(tmp_path / "o")]) == 2


def test_cos_sin_visibility_carries_no_albedo():
    # I = ρ (a + b cos(φ + shift) + e): the visibility V = M / Ī = b / (a + e) for every albedo ρ
    a, b, e = 0.3, 0.15, 0.1
    phi = np.linspace(-3.0, 3.0, 40)[None, :]
    rows = [rho * (three_step(phi, a, b) + e) for rho in (0.1, 0.4, 1.0)]
    cfg = PpnConfig(min_modulation=0.0, encoding="cos_sin_visibility")
    enc = [ppn_to_u8(ppn(r.astype(np.float32), cfg), cfg.encoding) for r in rows]
    expected = round(255 * b / (a + e))  # 96 (b / (a + e) = 0.375)
    for im in enc:
        assert np.all(im[..., 2] == expected)
        assert np.array_equal(im[..., :2], enc[0][..., :2])  # cos, sin as cos_sin_mod's
    mod = ppn_to_u8(ppn(rows[0].astype(np.float32), cfg), "cos_sin_mod")
    assert np.array_equal(mod[..., :2], enc[0][..., :2])
    # the modulation channel of cos_sin_mod does carry the albedo
    assert len({int(ppn_to_u8(ppn(r.astype(np.float32), cfg), "cos_sin_mod")[0, 0, 2]) for r in rows}) == 3
    # masked pixels: the neutral (128, 128, 0)
    masked = ppn_to_u8(ppn(np.zeros((2, 3, 3), np.float32), PpnConfig()), "cos_sin_visibility")
    assert np.all(masked == np.array([128, 128, 0], np.uint8))


def test_ppn_decodes_the_8_bit_image_when_asked():
    """``ppn.source: image_u8`` decodes the camera's 8-bit output (its tone curve undone), not the
    ISP's float output; the reference: numpy's sRGB decode of the same PNG bytes and atan2."""
    from synth.camera.isp import IspConfig
    from synth.camera.pipeline import CameraSetup, develop_camera, temporal_noise_rng
    from synth.camera.sensor import SensorConfig
    from synth.rig.geometry import RigConfig, build_rig
    from synth.rig.lens import CameraOpticsConfig

    cam = build_rig(RigConfig(resolution_scale=0.05), 1280, 720).left
    rng = np.random.default_rng(3)
    phi = rng.uniform(-np.pi, np.pi, (cam.height_px, cam.width_px))
    proj = (three_step(phi, 0.5, 0.4) * 4e17).astype(np.float32)
    amb = np.full_like(proj, 4e16)
    setup = CameraSetup(cam, CameraOpticsConfig(model="pinhole"), SensorConfig(), IspConfig(tone="srgb"),
                        "camera_qe_imx249_approx")
    lin_cfg, u8_cfg = PpnConfig(), PpnConfig(source="image_u8")
    a = develop_camera(proj, amb, setup, lin_cfg, "D65", temporal_noise_rng(1, 0))
    b = develop_camera(proj, amb, setup, u8_cfg, "D65", temporal_noise_rng(1, 0))
    assert np.array_equal(a.rgb_u8, b.rgb_u8) and np.array_equal(a.ppn_u8, ppn_to_u8(ppn(a.linear_rgb, lin_cfg)))
    y = b.rgb_u8.astype(np.float64) / 255.0
    lin = np.where(y <= 0.04045, y / 12.92, ((y + 0.055) / 1.055) ** 2.4)  # IEC 61966-2-1
    r, g, bl = lin[..., 0], lin[..., 1], lin[..., 2]
    ref = np.arctan2(math.sqrt(3) * (bl - r), 2 * g - r - bl)
    ok = b.ppn.mask
    assert ok.mean() > 0.9
    assert np.max(np.abs(circ_diff(b.ppn.phase_rad[ok], ref[ok]))) < 1e-5  # float32 vs float64
    # the 8-bit decode differs from the float one (quantisation): the source is really the PNG
    assert np.max(np.abs(circ_diff(b.ppn.phase_rad[ok], a.ppn.phase_rad[ok]))) > 1e-3
    assert "8-bit" in b.info["ppn"]["input"] and "linear" in a.info["ppn"]["input"]
