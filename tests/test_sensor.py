"""Sensor physics: EMVA 1288 photon transfer, crosstalk and phase, Bayer, determinism."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from pydantic import ValidationError

from synth.errors import ConfigError
from synth.camera.ppn import ppn, rgb_to_wrapped_phase
from synth.camera.config import PpnConfig
from synth.camera.sensor import BAYER_LAYOUTS, apply_crosstalk, apply_spatial_crosstalk, bayer_channel_index, bayer_mosaic, crosstalk_matrix, electrons_to_dn, pixel_etendue_m2_sr, exposure_for_fraction, fixed_pattern_maps, passes_to_electrons, simulate_raw
from synth.camera.config import SensorConfig

#: A native 5.86 µm pixel behind an f/4 lens of transmittance 0.9 (the default lens's light collection).
ETENDUE = pixel_etendue_m2_sr(5.86, 4.0, 0.9)

SHIFTS = np.array([2 * np.pi / 3, 0.0, -2 * np.pi / 3])  # (R, G, B): cos(φ + shift)


def three_step(phi: np.ndarray, a: float, b: float) -> np.ndarray:
    """[..., 3] (R, G, B) = a + b cos(φ + (2π/3, 0, -2π/3)), float64."""
    return a + b * np.cos(phi[..., None] + SHIFTS)


def circ_diff(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * (np.asarray(p, np.float64) - np.asarray(q, np.float64))))


# ------------------------------------------------------------------------------------------
# Photon transfer (EMVA 1288)
# ------------------------------------------------------------------------------------------


def _photon_transfer(cfg: SensorConfig, shape=(256, 256), n_levels: int = 9):
    """Mean-variance pairs from flat fields, two frames per level (difference method)."""
    # A flat white photon radiance; the exposure time sets the level (0 = dark, up to 70 %).
    radiance = 1e17
    fractions = np.linspace(0.0, 0.7, n_levels)
    mu, var = [], []
    rng = np.random.default_rng(1234)
    for f in fractions:
        t = max(f, 1e-9) * cfg.saturation_e / (radiance * ETENDUE)
        c = cfg.model_copy(update={"exposure_s": t})
        proj = np.full((*shape, 3), radiance if f > 0 else 0.0, dtype=np.float32)
        ya, _ = simulate_raw(proj, None, c, rng, ETENDUE)
        yb, _ = simulate_raw(proj, None, c, rng, ETENDUE)
        ya, yb = ya.astype(np.float64), yb.astype(np.float64)
        mu.append(0.5 * (ya.mean() + yb.mean()))
        var.append(0.5 * np.var(ya - yb))  # fixed patterns (PRNU, DSNU) cancel
    return np.array(mu), np.array(var)


@pytest.mark.parametrize(
    "overrides",
    [
        {},  # IMX249-like defaults
        {"gain_dn_per_e": 0.5, "dark_noise_e": 3.0, "saturation_e": 8000.0, "bit_depth": 12},
        {"shot_noise": "gaussian"},  # N(μ, μ): the same photon transfer as Poisson
    ],
)
def test_photon_transfer_recovers_gain_and_dark_noise(overrides):
    cfg = SensorConfig(  # EMVA 1288 measures with the camera's auto gain off
        prnu_pct=1.0, dsnu_e=3.0, dark_current_e_per_s=0.0, serial=11, auto_gain_max=1.0, **overrides
    )
    mu, var = _photon_transfer(cfg)
    dmu, dvar = mu[1:] - mu[0], var[1:] - var[0]
    k_fit = float(np.sum(dmu * dvar) / np.sum(dmu * dmu))  # σ²_y - σ²_dark = K (μ_y - μ_dark)
    sigma_d_fit = math.sqrt(var[0] - 1.0 / 12.0) / k_fit  # σ²_dark = K² σ_d² + σ_q²
    assert k_fit == pytest.approx(cfg.gain_dn_per_e, rel=0.03)
    assert sigma_d_fit == pytest.approx(cfg.dark_noise_e, rel=0.03)
    # The dark mean sits at the black level (no clipping), the levels are linear in exposure.
    assert mu[0] == pytest.approx(cfg.black_level_dn, abs=0.05)


def test_noise_off_is_deterministic_and_exact():
    cfg = SensorConfig(noise=False, dark_current_e_per_s=0.0)
    e = np.full((4, 6, 3), 1000.0, dtype=np.float32)
    raw = electrons_to_dn(bayer_mosaic(e, "RGGB"), cfg, None)
    assert raw.dtype == np.uint16 and raw.shape == (4, 6)
    assert np.all(raw == round(1000 * cfg.gain_dn_per_e + cfg.black_level_dn))


def test_saturation_and_quantisation_clip():
    cfg = SensorConfig(noise=False, black_level_dn=0, gain_dn_per_e=0.5, saturation_e=1000.0)
    raw = electrons_to_dn(np.array([[0.0, 500.0, 5000.0]], np.float32), cfg, None)
    assert raw.tolist() == [[0, 250, 500]]  # clipped at the full well, not at 4095
    cfg8 = SensorConfig(noise=False, black_level_dn=0, bit_depth=8, gain_dn_per_e=1.0)
    raw8 = electrons_to_dn(np.array([[300.0, 254.6]], np.float32), cfg8, None)
    assert raw8.tolist() == [[255, 255]]


def test_dark_current_mean():
    cfg = SensorConfig(noise=False, dark_current_e_per_s=2000.0, exposure_s=0.01)
    raw = electrons_to_dn(np.zeros((2, 2), np.float32), cfg, None)
    assert np.all(raw == round(20.0 * cfg.gain_dn_per_e + cfg.black_level_dn))


def test_passes_to_electrons_units():
    cfg = SensorConfig(projector_gain=2.0, ambient_level=0.5, exposure_s=0.01)
    p = np.full((2, 2, 3), 1e17, np.float32)
    a = np.full((2, 2, 3), 4e16, np.float32)
    e = passes_to_electrons(p, a, cfg, ETENDUE)
    expected = (2.0 * 1e17 + 0.5 * 4e16) * ETENDUE * 0.01
    assert e.dtype == np.float32
    np.testing.assert_allclose(e, expected, rtol=1e-6)
    # Thin-lens etendue: A_pix π / (4 N²) τ.
    assert ETENDUE == pytest.approx((5.86e-6) ** 2 * math.pi / 64 * 0.9)
    # 10 ms (the sensor docstring's reference exposure) puts a white plane at 1 m under the
    # default projector (G channel ≈ 7.0e17 photons/s/m²/sr by the closed form of
    # tests/test_render.py) at 25-45 % of the full well of a native pixel at f/4.
    frac = 7.0e17 * ETENDUE * 0.01 / 32400
    assert 0.25 < frac < 0.45
    assert exposure_for_fraction(2.5e17, cfg, ETENDUE, 0.6) * 2.5e17 * ETENDUE == (
        pytest.approx(0.6 * cfg.saturation_e)
    )


def test_passes_reject_nan_and_bad_shape():
    cfg = SensorConfig()
    bad = np.zeros((2, 2, 3), np.float32)
    bad[0, 0, 1] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        passes_to_electrons(bad, None, cfg, ETENDUE)
    with pytest.raises(ConfigError, match="shape"):
        passes_to_electrons(np.zeros((2, 2), np.float32), None, cfg, ETENDUE)
    with pytest.raises(ConfigError):
        passes_to_electrons(None, None, cfg, ETENDUE)


# ------------------------------------------------------------------------------------------
# Config validation
# ------------------------------------------------------------------------------------------


def test_config_validation():
    with pytest.raises(ValidationError, match="mutually exclusive"):
        SensorConfig(crosstalk=0.05, crosstalk_matrix=((1, 0, 0), (0, 1, 0), (0, 0, 1)))
    with pytest.raises(ValidationError, match="invertible"):
        SensorConfig(crosstalk_matrix=((1, 0, 0), (1, 0, 0), (0, 0, 1)))
    with pytest.raises(ValidationError):
        SensorConfig(bayer_pattern="RGBG")
    with pytest.raises(ValidationError):
        SensorConfig(exposure_ms=3)  # unknown key
    with pytest.raises(ValidationError):
        SensorConfig(bit_depth=14)
    with pytest.raises(ValidationError):
        SensorConfig(crosstalk=0.4)


# ------------------------------------------------------------------------------------------
# Crosstalk and phase
# ------------------------------------------------------------------------------------------


def test_symmetric_crosstalk_rows_sum_to_one_and_phase_unbiased():
    cfg = SensorConfig(crosstalk=0.08, noise=False)
    m = crosstalk_matrix(cfg)
    np.testing.assert_allclose(m.sum(axis=1), 1.0)
    np.testing.assert_allclose(np.diag(m), 1 - 2 * 0.08)
    phi = np.linspace(-np.pi, np.pi, 2001)[None, :]
    e = three_step(phi, a=0.5, b=0.3)
    mixed = apply_crosstalk(e, cfg)
    err = circ_diff(rgb_to_wrapped_phase(mixed), phi)
    assert np.max(np.abs(err)) <= 1e-6
    # The float32 production path (passes -> electrons -> crosstalk -> ppn) stays within 1e-6.
    proj = (2e17 * e).astype(np.float32)
    plain = ppn(passes_to_electrons(proj, None, SensorConfig(), ETENDUE), PpnConfig(min_modulation=0))
    mixed32 = apply_crosstalk(passes_to_electrons(proj, None, cfg, ETENDUE), cfg)
    assert mixed32.dtype == np.float32
    err32 = circ_diff(ppn(mixed32, PpnConfig(min_modulation=0)).phase_rad, plain.phase_rad)
    assert np.max(np.abs(err32)) <= 1e-6


def _decoder_functionals():
    # X = vᵀI = 2G - R - B, Y = uᵀI = √3 (B - R); the ideal signal is a 1 + (b/2)(v cos + u sin).
    v = np.array([-1.0, 2.0, -1.0])
    u = math.sqrt(3.0) * np.array([-1.0, 0.0, 1.0])
    return v, u


def predicted_phase_exact(m: np.ndarray, phi: np.ndarray, a: float, b: float) -> np.ndarray:
    """Decoded phase of M (a 1 + b c(φ)), in closed form (independent of the decoder code).

    (X', Y') = 3b [A (cos φ, sin φ)ᵀ + (a/b) o], A = (1/6)[[vᵀMv, vᵀMu], [uᵀMv, uᵀMu]],
    o = (1/3)(vᵀM1, uᵀM1).
    """
    v, u = _decoder_functionals()
    one = np.ones(3)
    A = np.array([[v @ m @ v, v @ m @ u], [u @ m @ v, u @ m @ u]]) / 6.0
    o = np.array([v @ m @ one, u @ m @ one]) / 3.0
    x = A[0, 0] * np.cos(phi) + A[0, 1] * np.sin(phi) + (a / b) * o[0]
    y = A[1, 0] * np.cos(phi) + A[1, 1] * np.sin(phi) + (a / b) * o[1]
    return np.arctan2(y, x)


def predicted_phase_error_first_order(
    e_mat: np.ndarray, eps: float, phi: np.ndarray, a: float, b: float
) -> np.ndarray:
    """First order in ε of the phase error of M = I + ε E:

    Δφ ≈ ε [ (Â21 - Â12)/2 + (Â21 + Â12)/2 cos 2φ + (Â22 - Â11)/2 sin 2φ
             + (a/b)(ô_y cos φ - ô_x sin φ) ],

    with Â, ô the A, o above for E: a constant ε₀, a 2φ harmonic, and a 1φ harmonic that only
    appears when the ambient offset leaks (rows of M not summing to a common value).
    """
    v, u = _decoder_functionals()
    one = np.ones(3)
    Ah = np.array([[v @ e_mat @ v, v @ e_mat @ u], [u @ e_mat @ v, u @ e_mat @ u]]) / 6.0
    oh = np.array([v @ e_mat @ one, u @ e_mat @ one]) / 3.0
    return eps * (
        (Ah[1, 0] - Ah[0, 1]) / 2
        + (Ah[1, 0] + Ah[0, 1]) / 2 * np.cos(2 * phi)
        + (Ah[1, 1] - Ah[0, 0]) / 2 * np.sin(2 * phi)
        + (a / b) * (oh[1] * np.cos(phi) - oh[0] * np.sin(phi))
    )


R, G, B = 0, 1, 2


def _unit(i: int, j: int) -> np.ndarray:
    e = np.zeros((3, 3))
    e[i, j] = 1.0
    return e


@pytest.mark.parametrize(
    "name,e_mat",
    [
        # G pixels see a fraction of the R signal, rows sum to 1: pure ε₀ + 2φ error.
        ("R->G, rows sum to 1", _unit(G, R) - _unit(G, G)),
        # R photons counted in G (charge conserved, columns sum to 1): ambient leaks too.
        ("R->G, charge conserving", _unit(G, R) - _unit(R, R)),
    ],
)
def test_asymmetric_crosstalk_gives_predicted_phase_error(name, e_mat):
    a, b, eps = 0.5, 0.3, 0.02
    phi = np.linspace(-np.pi, np.pi, 4001)[None, :]
    m = np.eye(3) + eps * e_mat
    cfg = SensorConfig(crosstalk_matrix=tuple(map(tuple, m)), noise=False)
    decoded = rgb_to_wrapped_phase(apply_crosstalk(three_step(phi, a, b), cfg))
    err_sim = circ_diff(decoded, phi)
    err_exact = circ_diff(predicted_phase_exact(m, phi, a, b), phi)
    err_first = predicted_phase_error_first_order(e_mat, eps, phi, a, b)
    scale = np.max(np.abs(err_exact))
    assert scale > 5e-3, "the test must see a real error to be able to fail"
    assert np.max(np.abs(err_sim - err_exact)) <= 0.05 * scale
    assert np.max(np.abs(err_sim - err_first)) <= 0.05 * scale
    # The 2φ harmonic is there (the paper's Δφ), not only a constant offset.
    c2 = np.abs(np.mean(err_sim * np.exp(-2j * phi)))
    assert c2 > 0.1 * scale


def test_colour_correction_inverse_restores_phase():
    m = np.array([[0.9, 0.08, 0.02], [0.05, 0.85, 0.1], [0.0, 0.12, 0.88]])
    phi = np.linspace(-np.pi, np.pi, 1001)[None, :]
    e = three_step(phi, 0.5, 0.3)
    mixed = apply_crosstalk(e, SensorConfig(crosstalk_matrix=tuple(map(tuple, m))))
    assert np.max(np.abs(circ_diff(rgb_to_wrapped_phase(mixed), phi))) > 1e-2
    inv = np.linalg.inv(m)
    restored = apply_crosstalk(mixed, SensorConfig(crosstalk_matrix=tuple(map(tuple, inv))))
    assert np.max(np.abs(circ_diff(rgb_to_wrapped_phase(restored), phi))) <= 1e-6


def test_spatial_crosstalk_preserves_charge():
    rng = np.random.default_rng(0)
    mosaic = rng.uniform(0, 1000, (37, 50)).astype(np.float32)
    out = apply_spatial_crosstalk(mosaic, 0.2)
    assert out.sum(dtype=np.float64) == pytest.approx(mosaic.sum(dtype=np.float64), rel=1e-6)
    impulse = np.zeros((5, 5), np.float32)
    impulse[2, 2] = 1.0
    k = apply_spatial_crosstalk(impulse, 0.2)
    assert k[2, 2] == pytest.approx(0.8) and k[1, 2] == pytest.approx(0.05)
    assert k[2, 1] == pytest.approx(0.05) and k[1, 1] == 0.0
    assert apply_spatial_crosstalk(mosaic, 0.0) is mosaic


# ------------------------------------------------------------------------------------------
# Bayer
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("pattern", sorted(BAYER_LAYOUTS))
def test_bayer_mosaic_layouts(pattern):
    rgb = np.empty((4, 6, 3))
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 10.0, 20.0, 30.0
    m = bayer_mosaic(rgb, pattern)
    letters = {10.0: "R", 20.0: "G", 30.0: "B"}
    assert "".join(letters[m[y, x]] for y, x in ((0, 0), (0, 1), (1, 0), (1, 1))) == pattern
    idx = bayer_channel_index(pattern, (4, 6))
    np.testing.assert_array_equal(np.take_along_axis(rgb, idx[..., None], 2)[..., 0], m)
    with pytest.raises(ConfigError, match="did you mean"):
        bayer_mosaic(rgb, "RGBG")


# ------------------------------------------------------------------------------------------
# Determinism
# ------------------------------------------------------------------------------------------


def test_same_seed_same_raw_and_different_seed_differs():
    cfg = SensorConfig(serial="cam-left")
    proj = np.full((32, 40, 3), 2e17, np.float32)
    amb = np.full((32, 40, 3), 1e16, np.float32)
    r1, _ = simulate_raw(proj, amb, cfg, np.random.default_rng(42), ETENDUE)
    r2, _ = simulate_raw(proj, amb, cfg, np.random.default_rng(42), ETENDUE)
    r3, _ = simulate_raw(proj, amb, cfg, np.random.default_rng(43), ETENDUE)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(r1, r3)


def test_fixed_patterns_follow_the_serial():
    g1, o1 = fixed_pattern_maps("SN123", (16, 24), 1.0, 2.0)
    g2, o2 = fixed_pattern_maps("SN123", (16, 24), 1.0, 2.0)
    g3, o3 = fixed_pattern_maps("SN124", (16, 24), 1.0, 2.0)
    np.testing.assert_array_equal(g1, g2)
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(g1, g3) and not np.array_equal(o1, o3)
    # The maps are 1 + (prnu_pct/100)·n1 and dsnu_e·n2 with n1, n2 independent standard normal
    # white noise. On 256x256 pixels (n = 65536) a sample std has a relative standard error of
    # 1/√(2n) = 0.28 % and a sample mean / correlation an error of 1/√n = 0.39 % (of σ): 1.5 %
    # is 5 standard errors of a std and 3.8 of a mean (measured for SN123: std +0.32 % and
    # +0.17 %, means -0.06 % and +0.43 % of σ, correlation 0.0007).
    g, o = fixed_pattern_maps("SN123", (256, 256), 1.0, 2.0)
    assert np.std(g - 1) == pytest.approx(0.01, rel=0.015)
    assert np.std(o) == pytest.approx(2.0, rel=0.015)
    assert abs(np.mean(g - 1)) < 0.015 * 0.01 and abs(np.mean(o)) < 0.015 * 2.0
    assert abs(np.corrcoef((g - 1).ravel(), o.ravel())[0, 1]) < 0.015
    # the unit patterns scale with the configured rms values
    g2, o2 = fixed_pattern_maps("SN123", (256, 256), 3.0, 0.5)
    # (the gain maps are float32 around 1: each carries half an ulp of 1.0, 6e-8, of rounding)
    np.testing.assert_allclose(g2 - 1, 3.0 * (g - 1), rtol=1e-5, atol=3e-7)
    np.testing.assert_allclose(o2, 0.25 * o, rtol=1e-6)
    # The pattern is fixed across processes too (stable hash of the serial, not Python's hash()).
    code = (
        "from synth.camera.sensor import fixed_pattern_maps; "
        "g, o = fixed_pattern_maps('SN123', (16, 24), 1.0, 2.0); "
        "print(repr(float(g.sum())), repr(float(o.sum())))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert float(out[0]) == float(g1.sum()) and float(out[1]) == float(o1.sum())


def test_row_and_column_noise_follow_the_emva_1288_decomposition():
    """Row and column fixed-pattern noise, against the EMVA 1288 4.0 split of the non-uniformity
    (section 8.3): averaged over L dark frames (temporal noise / L), the variance of the row means
    is σ_row² + (σ_dsnu² + σ_t²/L + q)/W and that of the column means σ_col² + (σ_dsnu² + σ_t²/L + q)/H,
    in e² with K = 1 DN/e- (q = 1/12, the quantisation). H = W = 1000 rows/columns: a sample
    variance of 1000 values has a relative standard error of √(2/1000) = 4.5 %; 15 % is 3.3 of them
    (measured: row -7.4 %, column -2.8 %). The offsets are fixed (the same in every frame of a
    serial), another serial gives others, and both off leaves the raw frame bit for bit."""
    sig_row, sig_col, sig_dsnu, sig_t, frames, n = 1.5, 0.8, 1.0, 2.0, 4, 1000
    cfg = SensorConfig(dark_noise_e=sig_t, dsnu_e=sig_dsnu, prnu_pct=0.0, dark_current_e_per_s=0.0,
                       gain_dn_per_e=1.0, black_level_dn=100.0, saturation_e=3000.0,
                       row_noise_e=sig_row, column_noise_e=sig_col, serial="RC1")
    zero = np.zeros((n, n), np.float32)
    rng = np.random.default_rng(5)
    mean = np.mean([electrons_to_dn(zero, cfg, rng).astype(np.float64) for _ in range(frames)], axis=0)
    rest = (sig_dsnu**2 + sig_t**2 / frames + 1 / 12) / n
    print(f"row var {mean.mean(axis=1).var(ddof=1):.4f} vs {sig_row**2 + rest:.4f}, "
          f"column var {mean.mean(axis=0).var(ddof=1):.4f} vs {sig_col**2 + rest:.4f}")
    assert mean.mean(axis=1).var(ddof=1) == pytest.approx(sig_row**2 + rest, rel=0.15)
    assert mean.mean(axis=0).var(ddof=1) == pytest.approx(sig_col**2 + rest, rel=0.15)
    # a fixed pattern: another frame (another temporal stream) has the same row/column profile
    # within the temporal noise of the profile (σ_t/√W per row: 0.063 e-), another serial not
    other = electrons_to_dn(zero, cfg, np.random.default_rng(6)).astype(np.float64)
    assert np.corrcoef(other.mean(axis=1), mean.mean(axis=1))[0, 1] > 0.99
    moved = electrons_to_dn(zero, cfg.model_copy(update={"serial": "RC2"}), rng).astype(np.float64)
    assert abs(np.corrcoef(moved.mean(axis=1), mean.mean(axis=1))[0, 1]) < 0.15
    # off: the earlier bytes (no draw from any stream moves)
    off = cfg.model_copy(update={"row_noise_e": 0.0, "column_noise_e": 0.0})
    base = SensorConfig(**{k: v for k, v in off.model_dump().items() if k not in ("row_noise_e", "column_noise_e")})
    np.testing.assert_array_equal(electrons_to_dn(zero[:64, :64], off, np.random.default_rng(9)),
                                  electrons_to_dn(zero[:64, :64], base, np.random.default_rng(9)))


def test_row_and_column_noise_act_after_the_render_from_its_marker_alone():
    """The new effect declares itself post-render on its field (by the camera section it sits
    in); the sweep and the render fingerprint follow from that alone."""
    from synth.config import GenerateConfig
    from synth.dataset.sweep import check_key, sweepable_keys, variant_config

    assert {"camera.sensor.row_noise_e", "camera.sensor.column_noise_e"} <= set(sweepable_keys())
    check_key("sensor.row_noise_e")
    base = GenerateConfig()
    cfg, resolved = variant_config(base, {"sensor.row_noise_e": 0.4, "sensor.column_noise_e": 0.3})
    assert cfg.render_fingerprint() == base.render_fingerprint()
    assert resolved == {"camera.sensor.row_noise_e": 0.4, "camera.sensor.column_noise_e": 0.3}


def test_fixed_pattern_identical_across_frames_in_raw():
    # No temporal noise except the fixed pattern: two frames with different rngs agree where
    # the shot and dark noise are off (noise=True but σ_d = 0 and no signal, only DSNU).
    cfg = SensorConfig(dark_noise_e=0.0, dsnu_e=5.0, prnu_pct=0.0, dark_current_e_per_s=0.0)
    zero = np.zeros((16, 16, 3), np.float32)
    r1, _ = simulate_raw(zero, None, cfg, np.random.default_rng(1), ETENDUE)
    r2, _ = simulate_raw(zero, None, cfg, np.random.default_rng(2), ETENDUE)
    np.testing.assert_array_equal(r1, r2)
    other = cfg.model_copy(update={"serial": 99})
    r3, _ = simulate_raw(zero, None, other, np.random.default_rng(1), ETENDUE)
    assert not np.array_equal(r1, r3)


def test_simulate_raw_info_and_rng_required():
    cfg = SensorConfig()
    proj = np.full((8, 8, 3), 1e17, np.float32)
    raw, info = simulate_raw(proj, None, cfg, np.random.default_rng(0), ETENDUE)
    assert raw.dtype == np.uint16 and raw.shape == (8, 8)
    gain = info["auto_exposure"]["gain_factor"]  # auto gain: raised where the exposure reached its cap
    assert info["config"]["gain_dn_per_e"] == pytest.approx(cfg.gain_dn_per_e * gain, rel=1e-12)
    assert info["etendue_m2_sr"] == pytest.approx(ETENDUE)
    with pytest.raises(ConfigError, match="rng"):
        simulate_raw(proj, None, cfg, None, ETENDUE)


def test_auto_exposure_meters_the_percentile_and_is_invariant_to_brightness():
    """The metered percentile lands at the target fraction of the full well; scaling the scene
    brightness by 2 halves the exposure and gives the same mean electrons; the cap holds."""
    from synth.camera.sensor import auto_exposed

    rng = np.random.default_rng(1)
    proj = (rng.random((64, 64, 3)) * 3e17).astype(np.float32)
    amb = np.full((64, 64, 3), 2e16, np.float32)
    cfg = SensorConfig(auto_exposure=True, exposure_s=10.0, noise=False, auto_exposure_metering="percentile",
                       auto_exposure_target=0.8)
    c1, info1 = auto_exposed(proj, amb, cfg, ETENDUE)
    e1 = passes_to_electrons(proj, amb, c1, ETENDUE)
    assert np.percentile(e1, 99.0) == pytest.approx(0.8 * cfg.saturation_e, rel=1e-4)
    c2, _ = auto_exposed(2 * proj, 2 * amb, cfg, ETENDUE)
    assert c2.exposure_s == pytest.approx(c1.exposure_s / 2, rel=1e-6)
    np.testing.assert_allclose(passes_to_electrons(2 * proj, 2 * amb, c2, ETENDUE), e1, rtol=1e-5)
    capped, _ = auto_exposed(proj * 1e-6, amb * 1e-6, cfg, ETENDUE)
    assert capped.exposure_s == cfg.exposure_s
    raw, info = simulate_raw(proj, amb, cfg, np.random.default_rng(0), ETENDUE)
    assert info["exposure_s_used"] == pytest.approx(c1.exposure_s)
