"""ISP: Bayer code mapping of every demosaicer, white balance, CCM quality, tone curves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from synth.rig import spectra
from synth.errors import ConfigError
from synth.camera.isp import CCMS, DEMOSAICERS, OPENCV_BAYER_CODES, TONE_CURVES, fit_ccm, illuminant_wb_gains, linear_to_u8, process_raw, u8_to_linear
from synth.camera.config import IspConfig
from synth.camera.sensor import BAYER_LAYOUTS, bayer_mosaic, electrons_to_dn
from synth.camera.config import SensorConfig

FLAT = np.array([0.7, 0.4, 0.2])  # distinct channels: any R/G/B mix-up shows


def _flat_raw(pattern: str, colour=FLAT, shape=(16, 20)) -> tuple[np.ndarray, SensorConfig]:
    cfg = SensorConfig(noise=False, bayer_pattern=pattern, dark_current_e_per_s=0.0)
    # Electrons chosen so that normalised raw = colour (K maps the full well to full scale).
    e = np.ones((*shape, 3)) * np.asarray(colour) * cfg.saturation_e
    return electrons_to_dn(bayer_mosaic(e, pattern), cfg, None), cfg


@pytest.mark.parametrize("method", sorted(DEMOSAICERS))
@pytest.mark.parametrize("pattern", sorted(BAYER_LAYOUTS))
def test_demosaic_returns_flat_colours_for_every_layout(pattern, method):
    raw, cfg = _flat_raw(pattern)
    isp = IspConfig(demosaic=method, white_balance="none", ccm="identity", tone="linear")
    rgb_u8, lin, info = process_raw(raw, cfg, isp)
    interior = lin[3:-3, 3:-3].reshape(-1, 3)
    tol = 2.5 / 255 if method == "vng" else 2e-3  # VNG runs on 8-bit input in OpenCV
    np.testing.assert_allclose(interior, np.broadcast_to(FLAT, interior.shape), atol=tol)
    assert info["demosaic"]["method"] == method
    assert rgb_u8.dtype == np.uint8 and rgb_u8.shape == (*raw.shape, 3)


@pytest.mark.parametrize("pattern", sorted(BAYER_LAYOUTS))
def test_opencv_naming_is_second_row_and_a_naive_mapping_fails(pattern):
    """OpenCV names the code after row 2, pixels 2-3: 'RGGB' -> BayerBG. Check the naive name
    (BayerRG for RGGB) swaps the colours, so the mapping test above can fail."""
    raw, cfg = _flat_raw(pattern)
    black = int(cfg.black_level_dn)
    raw_b = (raw - black).astype(np.uint16)
    naive = {"RGGB": cv2.COLOR_BayerRG2RGB, "BGGR": cv2.COLOR_BayerBG2RGB,
             "GRBG": cv2.COLOR_BayerGR2RGB, "GBRG": cv2.COLOR_BayerGB2RGB}[pattern]
    fs = cfg.full_scale_dn - black
    right = cv2.cvtColor(raw_b, OPENCV_BAYER_CODES["bilinear"][pattern])[5, 5] / fs
    wrong = cv2.cvtColor(raw_b, naive)[5, 5] / fs
    np.testing.assert_allclose(right, FLAT, atol=2e-3)
    assert np.max(np.abs(wrong - FLAT)) > 0.1


def test_vng_needs_8_bit_in_opencv():
    raw16 = np.zeros((8, 8), np.uint16)
    with pytest.raises(cv2.error):
        cv2.cvtColor(raw16, cv2.COLOR_BayerBG2RGB_VNG)
    raw, cfg = _flat_raw("RGGB")
    _, _, info = process_raw(raw, cfg, IspConfig(demosaic="vng", ccm="identity"))
    assert info["demosaic"]["input_quantised_to_bits"] == 8


def test_ccm_delta_e_under_d65_default_camera():
    fit = fit_ccm("camera_qe_imx249_approx", "D65")
    assert fit.delta_e00_mean < 3.0
    assert fit.delta_e00_max < 8.0
    m = np.asarray(fit.matrix)
    np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-9)  # white preserving
    assert fit_ccm("camera_qe_imx249_approx", "D65") is fit  # cached
    # Without the white-point constraint the fit is at least as good in the mean squared sense.
    assert fit_ccm("camera_qe_imx249_approx", "D65", white_preserving=False).delta_e00_mean < 3.0


def test_illuminant_white_balance_makes_white_neutral():
    qe = spectra.camera_qe()
    for name in ("D65", "A"):
        wl, e = spectra.illuminant_sd(name)
        white = (e[:, None] * qe.values * wl[:, None]).sum(axis=0)
        gains = np.asarray(illuminant_wb_gains("camera_qe_imx249_approx", name))
        assert gains[1] == 1.0
        np.testing.assert_allclose(white * gains, white[1], rtol=1e-12)
    # Tungsten needs more blue gain than daylight.
    assert illuminant_wb_gains("camera_qe_imx249_approx", "A")[2] > illuminant_wb_gains(
        "camera_qe_imx249_approx", "D65"
    )[2]


def test_grey_world_and_fixed_gains():
    raw, cfg = _flat_raw("RGGB", colour=(0.2, 0.4, 0.3))
    _, lin, info = process_raw(raw, cfg, IspConfig(white_balance="grey_world", ccm="identity"))
    np.testing.assert_allclose(info["white_balance"]["gains"], [2.0, 1.0, 4 / 3], rtol=2e-3)
    np.testing.assert_allclose(lin[5, 5], 0.4, atol=2e-3)
    isp = IspConfig(white_balance="fixed", wb_gains=(1.5, 1.0, 2.0), ccm="identity")
    _, lin, _ = process_raw(raw, cfg, isp)
    np.testing.assert_allclose(lin[5, 5], [0.3, 0.4, 0.6], atol=2e-3)


def test_process_raw_records_every_stage_and_full_scale_is_one():
    raw, cfg = _flat_raw("GRBG", colour=(1.0, 1.0, 1.0))
    rgb_u8, lin, info = process_raw(raw, cfg, IspConfig(), "D65")
    for key in ("demosaic", "white_balance", "ccm", "tone", "wb_ccm_matrix", "full_scale_dn"):
        assert key in info
    assert np.asarray(info["ccm"]["matrix"]).shape == (3, 3)
    assert info["ccm"]["delta_e00_mean"] < 3.0
    assert lin.dtype == np.float32
    # Equal raw in all channels, D65 gains then a white-preserving CCM: not neutral in general,
    # but with WB 'none' and CCM 'identity' the full scale maps to exactly 1 and to 255.
    _, lin1, _ = process_raw(raw, cfg, IspConfig(white_balance="none", ccm="identity"))
    np.testing.assert_allclose(lin1, 1.0, atol=1e-6)
    u8, _, _ = process_raw(raw, cfg, IspConfig(white_balance="none", ccm="identity"))
    assert np.all(u8 == 255)


def test_tone_curves_match_colour_and_invert():
    import colour

    x = np.linspace(0, 1, 1001, dtype=np.float32)[None, :, None].repeat(3, axis=2)
    u8 = linear_to_u8(x, "srgb")
    ref = np.rint(colour.cctf_encoding(x.astype(np.float64), "sRGB") * 255)
    assert np.max(np.abs(u8.astype(int) - ref)) <= 1
    assert linear_to_u8(np.full((1, 1, 3), 0.5, np.float32), "linear")[0, 0, 0] in (127, 128)
    g = linear_to_u8(np.full((1, 1, 3), 0.25, np.float32), "gamma", gamma=2.0)
    assert g[0, 0, 0] in (127, 128)
    bright = linear_to_u8(np.full((1, 1, 3), 0.25, np.float32), "linear", exposure_scale=4)
    assert bright[0, 0, 0] == 255
    for name in TONE_CURVES:
        back = u8_to_linear(linear_to_u8(x, name, 2.2), name, 2.2)
        assert np.max(np.abs(back - x)[x > 0.05]) < 0.02


def test_config_errors():
    with pytest.raises(ValidationError, match="did you mean 'bilinear'"):
        IspConfig(demosaic="bilinaer")
    with pytest.raises(ValidationError, match="wb_gains"):
        IspConfig(white_balance="fixed")
    with pytest.raises(ValidationError):
        IspConfig(wb_gains=(1, 1, 1))
    with pytest.raises(ValidationError):
        IspConfig(tone="log")
    with pytest.raises(ValidationError):
        IspConfig(exposure_scale=0)
    assert set(CCMS) == {"identity", "fitted"}
    with pytest.raises(ConfigError, match="uint16"):
        process_raw(np.zeros((4, 4), np.float32), SensorConfig(), IspConfig())
    with pytest.raises(ConfigError, match="illuminant"):
        process_raw(np.zeros((4, 4), np.uint16), SensorConfig(), IspConfig(), "D66")
